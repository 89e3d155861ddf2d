"""Training runs end to end: every algorithm on each kind of env, determinism, the CLI's run directory."""

import json
import re

import pytest
import torch

from conftest import compose_config, learning_rows, read_csv, run_cli, run_main
from rlgrad.run import train

SUMMARY_KEYS = {"status", "algo", "env", "seed", "env_steps", "episodes", "wall_seconds", "final_eval_return",
                "best_eval_return", "solved_at_step", "error"}


TINY = ("experiment=smoke", "progress=none", "total_steps=300", "log_every_steps=100", "eval.every_steps=0",
        "eval.episodes=1", "checkpoint.every_steps=0")


@pytest.mark.parametrize("env", ["cartpole", "pendulum", "gridworld"])
@pytest.mark.parametrize("algo", ["reinforce", "a2c", "nstep"])
def test_every_algorithm_runs_on_every_kind_of_env(algo, env, tmp_path):
    # Discrete (CartPole), Gaussian (Pendulum) and one-hot board (Gridworld) policies.
    summary = train(compose_config(f"algo={algo}", f"env={env}", *TINY), tmp_path)
    assert summary["status"] == "completed"
    assert summary["env_steps"] >= 300 and summary["episodes"] > 0
    rows = read_csv(tmp_path / "metrics.csv")
    assert rows and all(float(r["step"]) > 0 for r in rows)
    losses = {"policy_loss"} if algo == "reinforce" else {"policy_loss", "value_loss", "entropy", "explained_variance"}
    assert losses <= set(rows[0])
    assert len(read_csv(tmp_path / "eval.csv")) >= 1


def test_same_seed_same_metrics(tmp_path):
    overrides = ("experiment=smoke", "progress=none", "seed=3")
    train(compose_config(*overrides), tmp_path / "a")
    train(compose_config(*overrides), tmp_path / "b")
    assert learning_rows(tmp_path / "a" / "metrics.csv") == learning_rows(tmp_path / "b" / "metrics.csv")
    assert read_csv(tmp_path / "a" / "eval.csv") == read_csv(tmp_path / "b" / "eval.csv")
    other = tmp_path / "c"
    train(compose_config("experiment=smoke", "progress=none", "seed=4"), other)
    assert learning_rows(tmp_path / "a" / "metrics.csv") != learning_rows(other / "metrics.csv")


def test_reinforce_same_seed_same_metrics(tmp_path):
    overrides = ("algo=reinforce", "experiment=smoke", "progress=none", "seed=0")
    train(compose_config(*overrides), tmp_path / "a")
    train(compose_config(*overrides), tmp_path / "b")
    assert learning_rows(tmp_path / "a" / "metrics.csv") == learning_rows(tmp_path / "b" / "metrics.csv")


def test_stop_return_ends_the_run_as_solved(tmp_path):
    # Any policy reaches a return of 5 on CartPole, so the first evaluation solves it.
    summary = train(compose_config("experiment=smoke", "progress=none", "stop_return=5"), tmp_path)
    assert summary["status"] == "solved"
    assert summary["solved_at_step"] == summary["env_steps"] < 1500
    assert summary["best_eval_return"] >= 5


def test_cli_run_directory(tmp_path, capsys):
    run_dir = tmp_path / "run"
    result = run_main(capsys, "train", "algo=a2c", "experiment=smoke", f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr
    assert f"run directory: {run_dir}" in result.stdout
    assert "final evaluation return:" in result.stdout
    assert f"tensorboard --logdir {run_dir / 'tb'}" in result.stdout
    # No bar without a terminal: plain progress lines instead.
    assert "step " in result.stdout

    assert (run_dir / ".hydra" / "config.yaml").is_file()
    log = (run_dir / "train.log").read_text()  # the run's own account, not an empty file
    assert "started: a2c on CartPole-v1" in log and "evaluation at step" in log and "completed at step" in log
    assert re.search(r"step [\d,]+: episode return [\d.]+ over \d+ episode\(s\), loss", log) and "checkpoint at step" in log
    rows = read_csv(run_dir / "metrics.csv")
    assert {"step", "episode", "episode_return", "episode_length", "policy_loss", "value_loss", "sps",
            "wall_seconds"} <= set(rows[0])
    assert list(read_csv(run_dir / "eval.csv")[0]) == ["step", "return_mean", "return_std", "episodes", "length_mean",
                                                       "episode"]
    assert list((run_dir / "tb").glob("events.out.tfevents.*"))

    summary = json.loads((run_dir / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary) and summary["status"] == "completed" and summary["error"] is None
    assert summary["algo"] == "a2c" and summary["env"] == "CartPole-v1" and summary["seed"] == 0

    for name in ("best.pt", "last.pt"):
        payload = torch.load(run_dir / "checkpoints" / name, weights_only=True)
        assert {"model", "optimizer", "counters", "config", "rng"} <= set(payload)
        assert payload["config"]["env"]["id"] == "CartPole-v1"
    last = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)
    assert last["counters"]["env_steps"] == summary["env_steps"]


def test_tensorboard_tags(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    train(compose_config("experiment=smoke", "progress=none"), tmp_path)
    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"charts/episodic_return", "charts/sps", "losses/policy_loss", "losses/value_loss",
            "eval/return_mean"} <= tags


def test_a_resumed_tensorboard_log_drops_the_old_points_past_the_checkpoint_whatever_the_file_names(tmp_path):
    """TensorBoard reads event files in name order, and a purge only drops points already read:
    an old file made in the same second whose pid sorts after ours (99999999 > this pid) must
    not keep its points past the resume step."""
    import socket

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from torch.utils.tensorboard import SummaryWriter

    from rlgrad.sinks.tensorboard import TensorBoardSink

    tb = tmp_path / "tb"
    old = SummaryWriter(str(tb))
    for step in range(1, 6):
        old.add_scalar("losses/loss", float(step), step)
    old.close()
    (made,) = tb.glob("events.out.tfevents.*")
    seconds = made.name.split(".")[3]
    made.rename(tb / f"events.out.tfevents.{seconds}.{socket.gethostname()}.99999999.9")
    resumed = TensorBoardSink(tmp_path, resume_step=2)
    for step in range(3, 6):
        resumed.log_row({"step": step, "loss": 100.0 + step})
    resumed.close()
    events = EventAccumulator(str(tb))
    events.Reload()
    assert [(e.step, e.value) for e in events.Scalars("losses/loss")] == [(1, 1.0), (2, 2.0), (3, 103.0),
                                                                         (4, 104.0), (5, 105.0)]


def test_cli_help_lists_commands_and_groups():
    top = run_cli("--help")
    assert top.returncode == 0 and all(c in top.stdout for c in ("train", "eval", "report", "export"))
    train_help = run_cli("train", "--help")
    assert train_help.returncode == 0
    assert all(group in train_help.stdout for group in ("algo:", "env:", "model:"))
    # Only what a user chooses from: not the schema nodes, nor the tuned files the options pick themselves.
    assert "schema/algo" not in train_help.stdout and "tuned:" not in train_help.stdout
    # Every key with its default and help text, from the schema's metadata (the chosen algorithm's keys first).
    assert re.search(r"^  total_episodes=null +budget in training episodes", train_help.stdout, re.M)
    assert re.search(r"^  model.activation=tanh +the trunk's activation \(one of: tanh, relu", train_help.stdout, re.M)
    nstep_help = run_cli("train", "algo=reinforce", "--help")
    assert re.search(r"^  algo.episodes_per_update=1 ", nstep_help.stdout, re.M)
    job = run_cli("train", "algo=reinforce", "--cfg", "job")
    assert job.returncode == 0 and "name: reinforce" in job.stdout


# ---- total_episodes: a budget in training episodes ---------------------------------------------
EPISODE_BUDGET = ("experiment=smoke", "progress=none", "total_steps=1000000", "eval.every_steps=0",
                  "checkpoint.every_steps=0", "log_every_steps=1000")


@pytest.mark.parametrize("extra, episodes", [
    (("env.num_envs=1", "env.max_episode_steps=20"), 500),  # the book's REINFORCE: one episode per update
    # Rounds of 3 episodes, 2 wanted per update: the last update keeps only the episodes left.
    (("env.num_envs=3", "algo.episodes_per_update=2"), 7),
], ids=["one-env", "rounds-of-3"])
def test_total_episodes_ends_reinforce_after_exactly_that_many_training_episodes(tmp_path, extra, episodes):
    summary = train(compose_config("algo=reinforce", *EPISODE_BUDGET, *extra, f"total_episodes={episodes}"), tmp_path)
    assert summary["status"] == "completed" and summary["episodes"] == episodes
    rows = read_csv(tmp_path / "episodes.csv")
    assert [int(r["episode"]) for r in rows] == list(range(1, episodes + 1))
    assert summary["env_steps"] == sum(int(r["length"]) for r in rows) < 1000000  # the dropped episodes not counted
    assert int(read_csv(tmp_path / "metrics.csv")[-1]["episode"]) == episodes
    assert int(read_csv(tmp_path / "eval.csv")[-1]["episode"]) == episodes  # the final evaluation's


def test_total_episodes_ends_an_a2c_run_after_the_update_that_reaches_it(tmp_path):
    summary = train(compose_config("algo=a2c", *EPISODE_BUDGET, "total_episodes=20"), tmp_path)
    assert summary["status"] == "completed" and summary["episodes"] >= 20
    rows = read_csv(tmp_path / "episodes.csv")
    last_update = summary["env_steps"]
    assert sum(int(r["step"]) < last_update for r in rows) < 20 <= len(rows)  # the update before had fewer


def test_total_steps_still_ends_a_run_with_an_episode_budget_left(tmp_path):
    summary = train(compose_config("algo=reinforce", *TINY, "total_episodes=100000"), tmp_path)
    assert summary["status"] == "completed" and 300 <= summary["env_steps"] and summary["episodes"] < 100000


@pytest.mark.parametrize("value", ["0", "-3"])
def test_a_total_episodes_below_one_is_a_one_line_error(value, capsys):
    result = run_main(capsys, "train", "experiment=smoke", f"total_episodes={value}")
    assert result.returncode == 2
    assert result.stderr.strip() == (f"rlgrad: error: total_episodes={value} is invalid: it must be >= 1 (a budget in "
                                     "training episodes, for example total_episodes=500), or null for none")


def test_eval_csv_and_summary_hold_the_evaluation_episode_length(tmp_path):
    summary = train(compose_config("experiment=smoke", "progress=none"), tmp_path)
    rows = read_csv(tmp_path / "eval.csv")
    assert list(rows[0]) == ["step", "return_mean", "return_std", "episodes", "length_mean", "episode"]
    for row in rows:  # CartPole pays 1 per step: the mean length is the mean return
        assert float(row["length_mean"]) == pytest.approx(float(row["return_mean"]))
    episodes = read_csv(tmp_path / "episodes.csv")
    assert [int(r["episode"]) for r in rows] == [sum(int(e["step"]) <= int(r["step"]) for e in episodes) for r in rows]
    assert summary["final_eval_length"] == pytest.approx(float(rows[-1]["length_mean"]))


# ---- what the CLI prints at the end of a run ------------------------------------------------------
def test_the_outcome_names_only_files_the_run_wrote(tmp_path, capsys):
    run_dir = tmp_path / "run"
    result = run_main(capsys, "train", "experiment=smoke", "progress=none", "logger=[csv]", f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr
    assert not (run_dir / "tb").exists() and "tensorboard" not in result.stdout
    summary = json.loads((run_dir / "summary.json").read_text())
    assert (f"final evaluation return: {summary['final_eval_return']:.2f} ± {summary['final_eval_std']:.2f}, "
            f"mean episode length {summary['final_eval_length']:.1f}  [completed; {summary['env_steps']:,} steps, "
            f"{summary['episodes']:,} episodes, ") in result.stdout
    assert "no metrics.csv" not in result.stdout


def test_an_outcome_without_csv_says_what_rlgrad_report_will_miss(tmp_path, capsys):
    run_dir = tmp_path / "run"
    result = run_main(capsys, "train", "experiment=smoke", "progress=none", "logger=[tensorboard]",
                      f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr
    assert not (run_dir / "metrics.csv").exists()
    assert ("no metrics.csv, eval.csv or episodes.csv: logger=[tensorboard] leaves out csv, so rlgrad report has no "
            "learning curves of this run; keep them with logger=[csv,tensorboard]") in result.stdout
    assert f"tensorboard --logdir {run_dir / 'tb'}" in result.stdout


def test_the_outcome_shows_paths_from_where_the_command_started_under_hydra_job_chdir(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = run_main(capsys, "train", "experiment=smoke", "progress=none", "hydra.job.chdir=true",
                      "hydra.run.dir=outputs/run")
    assert result.returncode == 0, result.stderr
    assert "run directory: outputs/run\n" in result.stdout
    assert "tensorboard --logdir outputs/run/tb\n" in result.stdout
    assert (tmp_path / "outputs" / "run" / "tb").is_dir()


def test_the_outcome_points_at_the_best_checkpoint_when_the_final_return_is_below_it(tmp_path, capsys):
    from rlgrad.commands.train import print_outcome
    from rlgrad.config.validate import load_config

    summary = {"status": "completed", "final_eval_return": -87.9, "final_eval_std": 20.0, "final_eval_length": 1000.0,
               "best_eval_return": 17.8, "solved_at_step": None, "env_steps": 100000, "episodes": 412,
               "wall_seconds": 60.0}
    print_outcome(summary, tmp_path, load_config({"algo": {"name": "a2c"}}))
    out = capsys.readouterr().out
    assert "final evaluation return: -87.90 ± 20.00, mean episode length 1000.0  [completed; 100,000 steps, " in out
    assert "best evaluation return: 17.80 (checkpoints/best.pt, what rlgrad eval loads)" in out


def test_the_readme_shows_the_ending_that_make_train_prints(tmp_path, capsys, monkeypatch):
    """README's sample ending of ``make train`` is what the CLI prints for those numbers."""
    from conftest import ROOT
    from rlgrad.commands.train import print_outcome
    from rlgrad.config.validate import load_config

    readme = (ROOT / "README.md").read_text()
    lines = readme.split("`make train` shows a progress bar", 1)[1].split("```\n", 2)[1].splitlines()
    match = re.fullmatch(r"final evaluation return: ([\d.]+) ± ([\d.]+), mean episode length ([\d.]+)  "
                         r"\[solved at step ([\d,]+) \(([\d.]+) s\); ([\d,]+) steps, ([\d,]+) episodes, ([\d.]+) s\]",
                         lines[1])
    assert match, lines[1]
    ret, std, length, solved_at, solved_s, steps, episodes, wall = (float(g.replace(",", "")) for g in match.groups())
    run_dir = lines[0].removeprefix("run directory: ")
    (tmp_path / run_dir / "tb").mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    summary = {"status": "solved", "final_eval_return": ret, "final_eval_std": std, "final_eval_length": length,
               "best_eval_return": ret, "solved_at_step": int(solved_at), "solved_at_seconds": solved_s,
               "env_steps": int(steps), "episodes": int(episodes), "wall_seconds": wall}
    print_outcome(summary, tmp_path / run_dir, load_config({"algo": {"name": "a2c"}}))  # make train's loggers
    assert capsys.readouterr().out.splitlines() == lines


def files_of(directory):
    """Every file under a directory, with its bytes: what a refused command must leave as it was."""
    from pathlib import Path

    return {p.relative_to(directory): p.read_bytes() for p in Path(directory).rglob("*") if p.is_file()}


def test_a_directory_holding_a_run_is_refused_unless_overwrite(tmp_path, capsys):
    import yaml

    from rlgrad.errors import RunDirError

    run_dir = tmp_path / "run"
    first = run_main(capsys, "train", *TINY, "seed=1", f"hydra.run.dir={run_dir}")
    assert first.returncode == 0, first.stderr
    (run_dir / "notes.txt").write_text("mine")
    (run_dir / "eval_2026-01-01_00-00-00-000000.json").write_text("{}")  # what rlgrad eval wrote
    before = files_of(run_dir)

    second = run_main(capsys, "train", *TINY, "seed=2", f"hydra.run.dir={run_dir}")
    lines = second.stderr.strip().splitlines()
    assert second.returncode == 2 and len(lines) == 1, second.stderr
    assert lines[0].startswith(f"rlgrad: error: {run_dir} already holds a run (completed, seed 1, "), lines[0]
    assert f"resume={run_dir} and a larger total_steps" in lines[0] and "add overwrite=true to replace it" in lines[0]
    assert files_of(run_dir) == before  # metrics, checkpoints, summary, .hydra/ and train.log as they were
    with pytest.raises(RunDirError, match=r"already holds a run \(completed, seed 1"):  # the Python API too
        train(compose_config(*TINY, "seed=2"), run_dir)
    both = run_main(capsys, "train", f"resume={run_dir}", "total_steps=600", "overwrite=true")
    assert both.returncode == 2 and "overwrite=true would replace it: drop one of them" in both.stderr, both.stderr
    assert files_of(run_dir) == before

    third = run_main(capsys, "train", *TINY, "seed=2", "overwrite=true", f"hydra.run.dir={run_dir}")
    assert third.returncode == 0, third.stderr
    assert json.loads((run_dir / "summary.json").read_text())["seed"] == 2
    assert yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text())["seed"] == 2
    assert "seed=2" in yaml.safe_load((run_dir / ".hydra" / "overrides.yaml").read_text())
    assert len(list((run_dir / "tb").glob("events.out.tfevents.*"))) == 1  # the old run's events are gone
    assert not list(run_dir.glob("eval_*.json")) and (run_dir / "notes.txt").read_text() == "mine"
    log = (run_dir / "train.log").read_text()
    assert "seed 2" in log and "seed 1" not in log


def test_every_sweep_job_refuses_a_directory_holding_a_run(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    command = ("train", "-m", *TINY, "seed=1,2", f"hydra.sweep.dir={sweep}")
    assert run_main(capsys, *command).returncode == 0
    before = files_of(sweep / "0"), files_of(sweep / "1")
    again = run_main(capsys, *command)
    assert again.returncode == 2
    assert f"job 0: {sweep / '0'} already holds a run (completed, seed 1" in again.stderr, again.stderr
    assert f"job 1: {sweep / '1'} already holds a run (completed, seed 2" in again.stderr
    assert (files_of(sweep / "0"), files_of(sweep / "1")) == before


def test_a_trial_or_an_unfinished_run_is_refused_too(tmp_path, capsys):
    trial = tmp_path / "trial"
    (trial / "seed_0").mkdir(parents=True)
    (trial / "trial.json").write_text(json.dumps({"seeds": [0, 1], "statuses": ["completed", "completed"]}))
    result = run_main(capsys, "train", *TINY, "trial_seeds=2", f"hydra.run.dir={trial}")
    assert result.returncode == 2 and "already holds a run (a trial of seeds 0, 1: completed, completed): " \
        "resume each of its seed_<s> directories" in result.stderr, result.stderr
    killed = tmp_path / "killed"
    (killed / ".hydra").mkdir(parents=True)
    (killed / ".hydra" / "config.yaml").write_text("seed: 5\n")
    (killed / "metrics.csv").write_text("step\n100\n")
    result = run_main(capsys, "train", *TINY, f"hydra.run.dir={killed}")
    assert result.returncode == 2 and "already holds a run (unfinished: no summary.json, seed 5): it has no " \
        "checkpoint to resume from" in result.stderr, result.stderr
    assert (killed / ".hydra" / "config.yaml").read_text() == "seed: 5\n"
