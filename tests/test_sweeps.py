"""Hydra sweeps with the plugins: joblib parallel jobs, the Optuna search, the SLURM preset, and the
hyperparameters every run logs for TensorBoard's HParams tab."""

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import yaml
from hydra import compose, initialize_config_dir

from conftest import CONFIG_DIR, compose_config, run_cli, run_main

SMOKE = ("experiment=smoke", "progress=none")


def compose_with_hydra(*overrides: str):
    """The composed config including its ``hydra`` node (launcher, sweeper), as a run would see it."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides), return_hydra_config=True)


def summaries(sweep: Path) -> dict[str, dict]:
    return {p.parent.name: json.loads(p.read_text()) for p in sorted(sweep.glob("*/summary.json"))}


def hparams_of(run: Path) -> tuple[dict, dict]:
    """(hyperparameters, final metrics) that TensorBoard's HParams plugin reads from a run's events."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    events = EventAccumulator(str(run / "tb" / "hparams"))
    events.Reload()
    content = events.PluginTagToContent("hparams")["_hparams_/session_start_info"]
    start = plugin_data_pb2.HParamsPluginData.FromString(content).session_start_info
    hparams = {k: v.number_value if v.HasField("number_value") else v.string_value for k, v in start.hparams.items()}
    metrics = {tag: events.Scalars(tag)[-1].value for tag in events.Tags()["scalars"]}
    return hparams, metrics


def test_optuna_search_on_the_joblib_launcher_ends_with_optimization_results(tmp_path):
    # One sweep checks both plugins: the sweeper asks for 3 trials at once, joblib runs them 2 at a time.
    sweep = tmp_path / "optuna"
    result = run_cli("train", "hparams_search=a2c_cartpole", *SMOKE, "hydra.sweeper.n_trials=3",
                     "hydra.sweeper.n_jobs=3", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
                     f"hydra.sweep.dir={sweep}", timeout=240)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "Joblib.Parallel(n_jobs=2" in result.stdout + result.stderr
    assert "\x1b[" not in result.stdout + result.stderr  # piped: Optuna's log lines come without colour codes
    trials = summaries(sweep)
    assert sorted(trials) == ["0", "1", "2"]
    assert all(s["status"] == "completed" and s["env_steps"] >= 1500 for s in trials.values())
    results = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert results["name"] == "optuna"
    assert set(results["best_params"]) == {"algo.lr", "algo.n_steps", "algo.gae_lambda", "algo.entropy_coef",
                                           "env.num_envs"}
    # The objective is each trial's best_eval_return (optimized_metric), maximized.
    assert results["best_value"] == pytest.approx(max(s["best_eval_return"] for s in trials.values()))
    assert 1e-4 <= results["best_params"]["algo.lr"] <= 3e-3

    for name, summary in trials.items():
        config = yaml.safe_load((sweep / name / ".hydra" / "config.yaml").read_text())
        assert config["torch_threads"] == 1  # parallel jobs do not oversubscribe the cores
        # Every run logs its hyperparameters and final metrics for TensorBoard's HParams tab.
        hparams, metrics = hparams_of(sweep / name)
        assert hparams["algo"] == "a2c" and hparams["seed"] == summary["seed"]
        assert hparams["algo.lr"] == pytest.approx(config["algo"]["lr"])
        assert hparams["algo.n_steps"] == config["algo"]["n_steps"]
        assert metrics["hparam/best_eval_return"] == pytest.approx(summary["best_eval_return"])
        assert metrics["hparam/final_eval_return"] == pytest.approx(summary["final_eval_return"])


def test_hparams_search_config_sets_a_seeded_tpe_sweeper():
    cfg = compose_with_hydra("hparams_search=a2c_cartpole")
    sweeper = cfg.hydra.sweeper
    assert sweeper._target_.endswith("OptunaSweeper")
    assert sweeper.sampler._target_ == "optuna.samplers.TPESampler" and sweeper.sampler.seed is not None
    assert sweeper.direction == "maximize" and sweeper.n_trials >= 1
    assert cfg.optimized_metric == "best_eval_return" and cfg.hydra.mode.name == "MULTIRUN"
    assert {"algo.lr", "algo.n_steps", "env.num_envs", "algo.gae_lambda"} <= set(sweeper.params)
    ppo = compose_with_hydra("hparams_search=ppo_cartpole")  # PPO's: its own keys, its own study
    assert ppo.algo.name == "ppo" and ppo.hydra.sweeper.study_name == "ppo_cartpole"
    assert {"algo.n_epochs", "algo.clip_range"} <= set(ppo.hydra.sweeper.params)


@pytest.mark.parametrize("launcher", ["submitit_slurm", "slurm"])
def test_slurm_launcher_configs_compose(launcher):
    cfg = compose_with_hydra(f"hydra/launcher={launcher}", "hydra.launcher.partition=cpu")
    assert cfg.hydra.launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    assert cfg.hydra.launcher.partition == "cpu"
    if launcher == "slurm":  # rlgrad's preset: one core per run, no requeue from scratch
        assert cfg.hydra.launcher.cpus_per_task == 1 and cfg.hydra.launcher.max_num_timeout == 0
        assert cfg.hydra.launcher.timeout_min == 240


def test_joblib_launcher_config_composes():
    cfg = compose_with_hydra("hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
    assert cfg.hydra.launcher.n_jobs == 2 and cfg.torch_threads == 1


def test_trial_seeds_run_every_seed_and_return_their_aggregate(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    result = run_cli("train", "-m", *SMOKE, "total_steps=400", "eval.every_steps=0", "algo.lr=0.001,0.002",
                     "trial_seeds=3", "optimized_metric=final_eval_return", "trial_aggregate=min",
                     f"hydra.sweep.dir={sweep}", timeout=240)
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"sweep directory: {sweep}" in result.stdout
    for job in ("0", "1"):
        trial = json.loads((sweep / job / "trial.json").read_text())
        finals = [summaries(sweep / job)[f"seed_{s}"]["final_eval_return"] for s in (0, 1, 2)]
        assert trial["seeds"] == [0, 1, 2] and trial["values"] == pytest.approx(finals)
        assert trial["aggregate"] == "min" and trial["value"] == pytest.approx(min(finals))
        seeds = {summaries(sweep / job)[f"seed_{s}"]["seed"] for s in (0, 1, 2)}
        assert seeds == {0, 1, 2}  # each sub-run its own seed, its own summary
    # rlgrad report groups each trial's seeds.
    report = run_main(capsys, "report", str(sweep), "plot=false")
    assert report.returncode == 0, report.stderr
    assert "6 runs in 2 groups" in report.stdout and "3/3" in report.stdout

    # A trial is not a run: eval names its seed runs ...
    refused = run_main(capsys, "eval", str(sweep / "1"), "episodes=1")
    assert refused.returncode == 2 and "is a trial of 3 seed runs, not a run: give one of them" in refused.stderr
    assert str(sweep / "1" / "seed_2") in refused.stderr and len(refused.stderr.strip().splitlines()) == 1
    # ... and a search's directory stands for its best trial's best seed.
    (sweep / "optimization_results.yaml").write_text(yaml.safe_dump(
        {"name": "optuna", "direction": "maximize", "best_value": 1.0, "best_trial": {"number": 1, "job": 1}}))
    values = json.loads((sweep / "1" / "trial.json").read_text())["values"]
    best_seed = values.index(max(values))
    evaluated = run_main(capsys, "eval", str(sweep), "episodes=1")
    assert evaluated.returncode == 0, evaluated.stderr
    assert f"its best seed run: {sweep / '1' / f'seed_{best_seed}'}" in evaluated.stdout
    assert list((sweep / "1" / f"seed_{best_seed}").glob("eval_*.json"))


def test_a_killed_optuna_sweep_continues_its_study(tmp_path):
    import optuna
    from optuna.trial import TrialState

    from conftest import start_cli, wait_for

    command = ("train", "hparams_search=a2c_cartpole", *SMOKE, "total_steps=3000", "eval.every_steps=1000",
               "hydra.sweeper.n_trials=3", "trial_seeds=2", f"hydra.sweep.dir={tmp_path / 'study'}")
    first = start_cli(*command)
    study_dir = tmp_path / "study"
    try:
        # Kill the launcher (no goodbye) while its second trial is running.
        wait_for(lambda: (study_dir / "0" / "trial.json").exists() and (study_dir / "1" / "seed_0").exists(),
                 timeout=120, what="the second trial to start")
        first.kill()
        first.wait(timeout=10)
    finally:
        first.kill()
    storage = f"sqlite:///{study_dir / 'optuna.db'}"
    states = [t.state for t in optuna.load_study(study_name="a2c_cartpole", storage=storage).trials]
    assert states == [TrialState.COMPLETE, TrialState.RUNNING]  # one done, one cut short

    again = run_cli(*command, timeout=240)  # the same command
    assert again.returncode == 0, again.stderr[-2000:]
    assert "continuing study a2c_cartpole: 1 trial(s) finished, 1 left running" in again.stdout + again.stderr
    trials = optuna.load_study(study_name="a2c_cartpole", storage=storage).trials
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    assert [t.state for t in trials][:2] == [TrialState.COMPLETE, TrialState.FAIL]  # the first kept as it was
    assert len(complete) == 3  # n_trials finished in all, not 3 more
    assert complete[1].params == trials[1].params  # the interrupted trial re-run first, same parameters
    # The seeded sampler goes on with a new stream: started again from its seed it would propose
    # the first trial's parameters once more.
    assert complete[2].params not in (trials[0].params, trials[1].params)
    assert sorted(p.name for p in study_dir.iterdir() if p.name.isdigit()) == ["0", "1", "2", "3"]  # nothing overwritten
    results = yaml.safe_load((study_dir / "optimization_results.yaml").read_text())
    assert results["best_value"] == pytest.approx(max(t.value for t in complete))


class NaNRewardsAfter(gym.Wrapper):
    """Rewards turn NaN after 300 steps: every seed of a trial diverges."""

    def __init__(self, env):
        super().__init__(env)
        self.count = 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.count += 1
        return obs, float("nan") if self.count > 300 else reward, terminated, truncated, info


def test_a_trial_runs_every_seed_when_one_fails_and_stays_a_trial_for_report(tmp_path):
    from rlgrad.analysis.runs import find_run_dirs
    from rlgrad.commands.train import run_trial
    from rlgrad.config.validate import load_config
    from rlgrad.errors import Diverged

    if "tests/TrialNaNCartPole-v0" not in gym.registry:
        gym.register("tests/TrialNaNCartPole-v0", entry_point=lambda **kw: NaNRewardsAfter(gym.make("CartPole-v1", **kw)),
                     max_episode_steps=500)
    config = load_config(compose_config(*SMOKE, "env.id=tests/TrialNaNCartPole-v0", "env.vectorization=sync",
                                        "env.num_envs=1", "trial_seeds=2", "optimized_metric=final_eval_return"))
    trial = tmp_path / "trial"
    with pytest.raises(Diverged):
        run_trial(config, trial)
    record = json.loads((trial / "trial.json").read_text())
    assert record["seeds"] == [0, 1] and record["statuses"] == ["failed", "failed"]  # the second seed ran too
    assert "value" not in record  # no aggregate of failed seeds
    assert find_run_dirs([tmp_path]) == [(trial / f"seed_{s}").resolve() for s in (0, 1)]  # the seeds, not the trial


def test_without_the_sweep_extra_the_plugin_module_imports_quietly():
    # Hydra imports every module under hydra_plugins at start-up, installed extra or not.
    code = ("import sys; sys.modules['optuna'] = None; "
            "from rlgrad.cli import main; main(['train', '--cfg', 'job'])")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "Error importing" not in result.stderr and "rlgrad_sweeper" not in result.stderr, result.stderr


def test_a_search_without_optuna_is_a_one_line_error_naming_the_extra(tmp_path):
    code = ("import sys; sys.modules['optuna'] = None; from rlgrad.cli import main; "
            f"main(['train', 'hparams_search=a2c_cartpole', 'experiment=smoke', 'hydra.sweep.dir={tmp_path / 's'}'])")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'rlgrad[sweep]'" in lines[0], lines


def fake_study(tmp_path, storage: str | None = None):
    """A study with one finished trial and one a dead launcher left running."""
    import optuna

    storage = storage or f"sqlite:///{tmp_path / 'optuna.db'}"
    study = optuna.create_study(study_name="s", storage=storage)
    done = study.ask()
    study.tell(done, 1.0)
    study.ask()
    return storage


def continued(storage: str, n_trials: int = 5):
    """What the sweeper makes of the study when the same sweep is started again."""
    import optuna

    from hydra_plugins.rlgrad_sweeper import OptunaSweeper

    sweeper = OptunaSweeper(storage=storage, study_name="s", n_trials=n_trials)
    return sweeper._continue(optuna.load_study(study_name="s", storage=storage))


def test_a_trial_cut_short_twice_is_not_counted_twice(tmp_path):
    import optuna

    storage = fake_study(tmp_path)
    assert continued(storage) == (4, 2)  # one finished: 4 to go, jobs from 2 on
    optuna.load_study(study_name="s", storage=storage).ask()  # the re-queued trial starts; its launcher dies too
    assert continued(storage) == (4, 3)  # still one finished; nothing overwritten


def test_the_journal_file_storage_keeps_a_study(tmp_path):
    import optuna

    from hydra_plugins.rlgrad_sweeper import make_storage

    storage = make_storage(f"journal:{tmp_path / 'deep' / 'study.log'}")
    study = optuna.create_study(study_name="s", storage=storage)
    study.tell(study.ask(), 2.0)
    again = optuna.load_study(study_name="s", storage=make_storage(f"journal:{tmp_path / 'deep' / 'study.log'}"))
    assert [t.value for t in again.trials] == [2.0]


def test_sweep_syntax_becomes_optuna_distributions():
    from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

    from hydra_plugins.rlgrad_sweeper import search_space

    space, fixed = search_space({"algo.lr": "tag(log, interval(1e-4, 3e-3))", "algo.n_steps": "choice(5, 8)",
                                 "env.num_envs": "range(4, 16, 4)", "algo.gamma": "interval(0.9, 0.99)"},
                                ["seed=3", "algo.n_steps=choice(5, 16)"])
    assert space["algo.lr"] == FloatDistribution(1e-4, 3e-3, log=True)
    assert space["algo.n_steps"] == CategoricalDistribution([5, 16])  # the command line wins
    assert space["env.num_envs"] == IntDistribution(4, 12, step=4)  # Hydra's range(4, 16, 4): 4, 8, 12
    assert space["algo.gamma"] == FloatDistribution(0.9, 0.99)
    assert fixed == {"seed": "3"}


def test_a_study_refuses_a_sweep_of_another_experiment(tmp_path, capsys):
    sweep = tmp_path / "study"
    first = run_main(capsys, "train", "hparams_search=a2c_cartpole", *SMOKE, "total_steps=400", "eval.every_steps=0",
                     "hydra.sweeper.n_trials=1", f"hydra.sweep.dir={sweep}")
    assert first.returncode == 0, first.stderr
    results = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert results["best_trial"]["number"] == 0 and results["best_trial"]["directory"] == str(sweep / "0")
    assert results["direction"] == "maximize"
    best = run_main(capsys, "eval", str(sweep), "episodes=1")  # the search's directory: its best trial
    assert best.returncode == 0 and f"the search's best trial: {sweep / '0'}" in best.stdout, best.stderr
    results = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert (sweep / "0" / "summary.json").exists()
    other = run_main(capsys, "train", "hparams_search=a2c_cartpole", *SMOKE, "env=acrobot", "total_steps=400",
                     "eval.every_steps=0", "hydra.sweeper.n_trials=2", f"hydra.sweep.dir={sweep}")
    assert other.returncode == 2
    lines = other.stderr.strip().splitlines()
    assert len(lines) == 1 and "study a2c_cartpole optimises env 'CartPole-v1', this sweep 'Acrobot-v1'" in lines[0]
    assert "hydra.sweeper.study_name=" in lines[0]
    assert sorted(p.name for p in sweep.iterdir() if p.name.isdigit()) == ["0"]  # nothing of the refused sweep
    assert yaml.safe_load((sweep / "optimization_results.yaml").read_text()) == results
