"""Every user mistake: one line naming the value and the fix, exit code 2, no traceback, no fake run."""

from pathlib import Path

import pytest

from conftest import compose_config, run_cli, run_main
from rlgrad.run import train

BAD_TRAIN_ARGS = [
    (["algo=trpo"], "unknown algo 'trpo': choose one of a2c"),
    (["algo=ppo", "algo.batch_size=1000"], "algo.batch_size=1000 is invalid: it must divide the rollout of 64 rows "
     "(algo.n_steps x env.num_envs x workers) (for example algo.batch_size=16)"),
    (["algo=ppo", "algo.batch_size=100"], "algo.batch_size=100 is invalid: it must divide the rollout of 64 rows"),
    (["algo=ppo", "algo.n_epochs=0"], "algo.n_epochs=0 is invalid: it must be >= 1"),
    (["algo=ppo", "algo.clip_range=0"], "algo.clip_range=0.0 is invalid: it must be > 0"),
    (["algo=ppo", "algo.target_kl=-0.01"], "algo.target_kl=-0.01 is invalid: it must be > 0, or null"),
    (["algo=ppo", "algo.clip_range_vf=0"], "algo.clip_range_vf=0.0 is invalid: it must be > 0, or null"),
    (["algo=ppo", "parallel=async"], "algo=ppo with parallel=async: PPO's clipped ratio compares the policy with "
     "the one that collected the rollout"),
    (["algo=ppo", "algo.clip_range_schedule=cosine"], "algo.clip_range_schedule='cosine' is not allowed: choose one "
     "of constant, linear"),
    (["env=mars"], "unknown env 'mars': choose one of acrobot"),
    (["model=transformer"], "unknown model 'transformer': choose one of actor_critic"),
    (["algo.lrr=0.1"], "unknown config key 'algo.lrr': did you mean algo.lr?"),
    (["+algo.lrr=0.1"], "unknown config key 'algo.lrr': did you mean 'algo.lr'"),
    (["total_step=10"], "unknown config key 'total_step': did you mean total_steps"),
    (["algo.lr=fast"], "wrong type for algo.lr"),
    (["seed=abc"], "wrong type for seed"),
    (["env.num_envs=many"], "wrong type for env.num_envs"),
    (["model.hidden=wide"], "wrong type for model.hidden"),
    (["algo.lr=0"], "algo.lr=0.0 is invalid: it must be > 0"),
    (["algo.lr=-1e-3"], "algo.lr=-0.001 is invalid"),
    (["algo.gamma=0"], "algo.gamma=0.0 is invalid: it must be in (0, 1]"),
    (["algo.gamma=1.5"], "algo.gamma=1.5 is invalid"),
    (["algo.n_steps=0"], "algo.n_steps=0 is invalid: it must be >= 1"),
    (["env.num_envs=0"], "env.num_envs=0 is invalid: it must be >= 1"),
    (["total_steps=-100"], "total_steps=-100 is invalid"),
    (["algo.gae_lambda=2"], "algo.gae_lambda=2.0 is invalid: it must be in [0, 1]"),
    (["algo.optimizer=sgd"], "algo.optimizer='sgd' is not allowed: choose one of adam, rmsprop"),
    (["algo=reinforce", "algo.returns=mc"], "algo.returns='mc' is not allowed"),
    (["env.id=CartPol-v1"], "unknown env.id 'CartPol-v1': did you mean CartPole-v1"),
    (["env.id=nosuchns26/Corridor-v0"], "unknown env.id 'nosuchns26/Corridor-v0': nothing registers the namespace "
     "'nosuchns26': name the package that registers it in env.imports=[<package>], or write "
     "env.id=<package>:nosuchns26/Corridor-v0"),
    (["env.imports=[no_such_module_26]"], "env.imports: no module named 'no_such_module_26': install the package "
     "that has it, or add the folder holding it to PYTHONPATH"),
    (["env.imports=no_such_module_26"], "give a list, for example env.imports=[no_such_module_26]"),
    (["env.id=no_such_module_26:Corridor-v0"], "env.id=no_such_module_26:Corridor-v0: no module named "
     "'no_such_module_26'"),
    (["env.imports=[json]", "env.id=nosuchns26/Corridor-v0"], "json imported, and none of them registers it"),
    (["env.kwarg.continuous=true"], "unknown config key 'env.kwarg.continuous': did you mean env.kwargs?"),
    (["env.id=FrozenLake-v1", "env.vectorization=sync"], "unsupported observation space Discrete(16)"),
    (["env.id=Pendulum-v1", "env.vectorization=vector"], "no numpy-vectorized implementation"),
    (["model.sde=true"], "model.sde=true needs a continuous (Box) action space, and this env's is Discrete(2)"),
    (["stop_return=high"], "stop_return='high' is invalid: give a number, 'solved' or null"),
    (["env.id=CliffWalking-v1", "stop_return=solved"], "env.id=CliffWalking-v1 has no known solved return"),
    (["experiment=smok"], "unknown experiment 'smok': choose one of"),
    (["trial_seeds=0"], "trial_seeds=0 is invalid: it must be >= 1"),
    (["trial_aggregate=median"], "trial_aggregate='median' is not allowed: choose one of mean, iqm, min"),
    (["env.wrappers=[FlatenObservation]"], "unknown env.wrappers entry 'FlatenObservation'"),
    (["algo.lr_schedule=cosine"], "algo.lr_schedule='cosine' is not allowed: choose one of constant, linear"),
    (["hparams_search=a2c"], "unknown hparams_search 'a2c': choose one of a2c_cartpole, ppo_cartpole"),
    (["parallel=mpi"], "unknown parallel 'mpi': choose one of async, none, sync"),
    (["parallel=async", "parallel.lr_scaling=sqrt"],
     "parallel.lr_scaling=sqrt scales the rate of averaged gradients (parallel=sync); async workers each apply "
     "their own: drop it or use parallel.lr_scaling=none"),
    (["algo=da2c", "parallel.start_method=fork", "torch_threads=2"],
     "parallel.start_method=fork is not safe with torch_threads=2 (OpenMP's threads do not survive a fork): "
     "use parallel.start_method=spawn"),
    (["logger=[csv,mlflw]"], "unknown logger 'mlflw': choose one of"),
    (["env=MountainCar-v0"], "it is a gymnasium id, use env.id=MountainCar-v0"),
    (["alg=a2c"], "did you mean the config group algo=a2c?"),
    (["algo.episodes_per_update=4"], "algo.episodes_per_update is a key of algo=reinforce, not of algo=a2c"),
    (["algo=reinforce", "model=actor_critic"], "algo=reinforce trains a policy-only network: use model=mlp"),
    (["algo=a2c", "model=mlp"], "algo=a2c needs a critic: use model=actor_critic"),
    (["model.recurrent=rnn"], "model.recurrent='rnn' is not allowed: choose one of none, lstm, gru"),
    (["model.recurrent=lstm", "model.recurrent_hidden=0"],
     "model.recurrent_hidden=0 is invalid: it must be >= 1 (for example model.recurrent_hidden=64)"),
    (["model.recurrent=gru", "model.recurrent_hidden=-8"], "model.recurrent_hidden=-8 is invalid: it must be >= 1"),
    (["algo=reinforce", "model.recurrent=lstm"], "model.recurrent=lstm needs an algorithm that replays n-step rollouts "
     "as sequences, and algo=reinforce does not: use algo=a2c"),
    (["algo=ppo", "model.recurrent=lstm", "algo.n_steps=32", "algo.batch_size=48"],
     "algo.batch_size=48 is invalid with model.recurrent: a minibatch holds whole sequences of 32 rows "
     "(algo.sequence_length, else algo.n_steps), so it must be a multiple of 32"),
    (["algo=ppo", "model.recurrent=lstm", "algo.n_steps=32", "algo.sequence_length=12"],
     "algo.sequence_length=12 is invalid: it must divide algo.n_steps=32 (for example algo.sequence_length=16, or "
     "null)"),
    (["algo=ppo", "model.recurrent=gru", "algo.n_steps=32", "algo.sequence_length=8", "algo.batch_size=12"],
     "algo.batch_size=12 is invalid with model.recurrent: a minibatch holds whole sequences of 8 rows"),
    (["algo=ppo", "algo.sequence_length=8"], "algo.sequence_length=8 is for recurrent policies: set "
     "model.recurrent=lstm|gru, or drop algo.sequence_length"),
    (["algo.reward_stats_first=true"], "algo.reward_stats_first=true orders the statistics of "
     "algo.normalize_reward, which is off: set algo.normalize_reward=true too"),
    (["resume=/definitely/not/here"], "resume=/definitely/not/here: no such directory"),
    (["algo.lr=="], "cannot parse override 'algo.lr=='"),
    (["--flag"], None),
    (["device=tpu"], "device='tpu' is not allowed"),
]


@pytest.mark.parametrize("args, expected", BAD_TRAIN_ARGS, ids=[" ".join(a) for a, _ in BAD_TRAIN_ARGS])
def test_bad_train_input(args, expected, tmp_path, capsys):
    run_dir = tmp_path / "run"
    smoke = [] if any(a.startswith("experiment=") for a in args) else ["experiment=smoke"]
    result = run_main(capsys, "train", *args, *smoke, f"hydra.run.dir={run_dir}")
    err = result.stderr
    assert result.returncode == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rlgrad: error: "), err
    assert "Traceback" not in err
    if expected is not None:
        assert expected in lines[0], lines[0]
    # One rule for every run that never started: it leaves no directory `rlgrad report` could count.
    assert not run_dir.exists(), sorted(p.name for p in run_dir.iterdir())


@pytest.mark.parametrize("bad", ["algo.lr=-1", "model.sde=true"])  # refused by validation / by the build
def test_a_run_that_never_started_leaves_no_empty_folders_under_outputs(bad, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # Hydra's default run directory: outputs/<algo>-<env>/<time>/
    result = run_main(capsys, "train", bad, "experiment=smoke")
    assert result.returncode == 2 and not (tmp_path / "outputs").exists(), result.stderr
    other_run = tmp_path / "outputs" / "a2c-cartpole" / "earlier"
    other_run.mkdir(parents=True)
    result = run_main(capsys, "train", bad, "experiment=smoke")
    assert result.returncode == 2 and sorted(p.name for p in other_run.parent.iterdir()) == ["earlier"]


def test_an_env_package_that_fails_on_import_is_one_line(tmp_path, capsys, monkeypatch):
    (tmp_path / "brokenenvs26").mkdir()
    (tmp_path / "brokenenvs26" / "__init__.py").write_text("raise RuntimeError('no licence file')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    run_dir = tmp_path / "run"
    result = run_main(capsys, "train", "experiment=smoke", "env.id=brokenenvs26:brokenenvs26/Corridor-v0",
                      f"hydra.run.dir={run_dir}")
    assert result.returncode == 2 and result.stderr.strip() == "rlgrad: error: env.id=brokenenvs26:brokenenvs26/" \
        "Corridor-v0: importing 'brokenenvs26' failed: RuntimeError: no licence file", result.stderr
    assert not run_dir.exists()


def test_resume_of_a_directory_that_is_not_a_run(tmp_path, capsys):
    result = run_main(capsys, "train", f"resume={tmp_path}")
    assert result.returncode == 2 and "is not a run directory (no .hydra/config.yaml)" in result.stderr


def test_unknown_subcommand(capsys):
    result = run_main(capsys, "fit")
    assert result.returncode == 2 and "unknown command 'fit'" in result.stderr


def test_unwritable_run_directory(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    result = run_main(capsys, "train", "experiment=smoke", f"hydra.run.dir={blocker / 'run'}")
    assert result.returncode == 2 and "cannot write the run directory" in result.stderr
    assert "Traceback" not in result.stderr


def test_debug_flag_shows_the_traceback(tmp_path):
    result = run_cli("train", "algo.lr=-1", "--debug", f"hydra.run.dir={tmp_path / 'run'}")
    assert result.returncode != 0 and "Traceback" in result.stderr and "ConfigError" in result.stderr


def test_multirun_with_a_bad_value_reports_one_line(tmp_path: Path):
    result = run_cli("train", "-m", "algo.lr=0.001,-1", "experiment=smoke", f"hydra.sweep.dir={tmp_path}")
    assert result.returncode == 2 and "algo.lr=-1.0 is invalid" in result.stderr and "Traceback" not in result.stderr


def test_python_api_raises_the_same_errors(tmp_path):
    from rlgrad.errors import ConfigError

    with pytest.raises(ConfigError, match="algo.n_steps=0 is invalid"):
        train(compose_config("algo.n_steps=0"), tmp_path)
