"""Exact resume, signals, SIGKILL during checkpoint writes, NaN detection, safe loading, full disks."""

import os
import pickle
import shlex
import shutil
import signal
from pathlib import Path

import gymnasium as gym
import pytest
import torch

from conftest import compose_config, learning_rows, run_cli, run_main, start_cli, summary_of, wait_for
from rlgrad import checkpoint
from rlgrad.atomic import PAUSE_ENV
from rlgrad.config.validate import load_config
from rlgrad.errors import CheckpointError, Diverged
from rlgrad.learner import Learner
from rlgrad.run import train
from rlgrad.trainer import build_trainer

RESUME_RUN = ("experiment=smoke", "progress=none", "total_steps=3000", "checkpoint.every_steps=1000",
              "checkpoint.keep=5", "seed=7")


@pytest.mark.parametrize("vectorization, extra", [
    ("vector", ()),
    ("sync", ()),
    # gSDE's noise weights are drawn at each rollout from the restored generator, so need no saving.
    ("sync", ("env=pendulum", "model.sde=true", "model.log_std_init=-2")),
    # PPO: the minibatch order's generator is in the checkpoint; the clip range follows the global step.
    ("sync", ("algo=ppo", "algo.n_steps=32", "algo.batch_size=16", "algo.n_epochs=2", "algo.clip_range_schedule=linear",
              "model.normalize_obs=true", "algo.normalize_reward=true")),
    # A recurrent policy stopped mid-episode: each env's state is the collector's, in the checkpoint.
    ("sync", ("algo=ppo", "env=cartpole_novel", "algo.n_epochs=2", "algo.batch_size=64",
              "model.recurrent_hidden=16")),
    ("sync", ("env=cartpole_novel", "model.recurrent=lstm", "model.recurrent_hidden=16")),
], ids=["vector", "sync", "sync-sde", "sync-ppo", "sync-ppo-lstm", "sync-a2c-lstm"])
def test_resume_from_a_checkpoint_matches_the_uninterrupted_run(tmp_path, vectorization, extra, capsys):
    full = tmp_path / "full"
    train(compose_config(*RESUME_RUN, f"env.vectorization={vectorization}", *extra), full)
    periodic = sorted((full / "checkpoints").glob("step_*.pt"), key=lambda p: int(p.stem[5:]))
    assert len(periodic) >= 2
    collector = checkpoint.load(periodic[0])["collector"]
    if collector["state"] is not None:  # mid-episode: the envs' states are not the initial one
        assert (collector["episode_length"] > 0).all() and (collector["state"] != 0).any(dim=1).all()
    # The same run, as if it had stopped right after its first periodic checkpoint.
    stopped = tmp_path / "stopped"
    shutil.copytree(full, stopped)
    shutil.copy(periodic[0], stopped / "checkpoints" / "last.pt")
    saved_config = (stopped / ".hydra" / "config.yaml").read_text()
    # One case resumes in a fresh process (nothing carried over in memory), the other in this one.
    args = ("train", f"resume={stopped}")
    result = run_cli(*args) if vectorization == "vector" else run_main(capsys, *args)
    assert result.returncode == 0, result.stderr
    assert "was not restored" not in result.stdout + result.stderr  # the env state was restored
    assert learning_rows(stopped / "metrics.csv") == learning_rows(full / "metrics.csv")
    assert learning_rows(stopped / "eval.csv") == learning_rows(full / "eval.csv")
    assert summary_of(stopped)["env_steps"] == summary_of(full)["env_steps"]
    assert (stopped / ".hydra" / "config.yaml").read_text() == saved_config  # the run's config is untouched
    # TensorBoard continues at the checkpoint's step: the same points as the run left alone.
    assert tensorboard_points(stopped, "losses/policy_loss") == tensorboard_points(full, "losses/policy_loss")


def tensorboard_points(run_dir: Path, tag: str) -> list[tuple[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tb"))
    events.Reload()
    return [(e.step, round(e.value, 5)) for e in events.Scalars(tag)]


def test_resume_refuses_experiment_changes_and_allows_budget(tmp_path, capsys):
    run_dir = tmp_path / "run"
    train(compose_config("experiment=smoke", "progress=none", "total_steps=600"), run_dir)
    for override in ("env=acrobot", "algo.lr=0.1", "model.hidden=[8]", "seed=5"):
        result = run_main(capsys, "train", f"resume={run_dir}", override)
        assert result.returncode == 2, (override, result.stderr)
        assert "would change the experiment" in result.stderr and "Traceback" not in result.stderr
    result = run_main(capsys, "train", f"resume={run_dir}")
    assert result.returncode == 2 and "raise the budget" in result.stderr
    result = run_main(capsys, "train", f"resume={run_dir}", "total_steps=1200")
    assert result.returncode == 0, result.stderr
    summary = summary_of(run_dir)
    assert summary["status"] == "completed" and summary["env_steps"] >= 1200
    steps = [int(r["step"]) for r in learning_rows(run_dir / "metrics.csv")]
    assert steps == sorted(set(steps))  # no duplicated rows, in order
    assert len(list(tmp_path.iterdir())) == 1  # no second run directory was made


# REINFORCE on 2 envs (rounds of 2 episodes) with an odd episode budget: its last update keeps 1 of 2.
EPISODE_RUN = ("algo=reinforce", "experiment=smoke", "progress=none", "total_steps=1000000", "total_episodes=41",
               "checkpoint.every_steps=200", "checkpoint.keep=10", "log_every_steps=100", "eval.every_steps=300",
               "seed=5")


def test_an_episode_budget_resumes_exactly(tmp_path, capsys):
    full = tmp_path / "full"
    summary = train(compose_config(*EPISODE_RUN), full)
    assert summary["episodes"] == 41
    periodic = sorted((full / "checkpoints").glob("step_*.pt"), key=lambda p: int(p.stem[5:]))
    assert len(periodic) >= 2
    stopped = tmp_path / "stopped"  # the same run, as if stopped at its first periodic checkpoint
    shutil.copytree(full, stopped)
    shutil.copy(periodic[0], stopped / "checkpoints" / "last.pt")
    assert checkpoint.load(stopped / "checkpoints" / "last.pt")["counters"]["episodes"] < 41
    result = run_main(capsys, "train", f"resume={stopped}")
    assert result.returncode == 0, result.stderr
    for name in ("metrics.csv", "episodes.csv", "eval.csv"):
        assert learning_rows(stopped / name) == learning_rows(full / name), name
    assert summary_of(stopped)["episodes"] == 41 and summary_of(stopped)["env_steps"] == summary["env_steps"]


def test_a_raised_episode_budget_continues_as_the_longer_run(tmp_path, capsys):
    common = [o for o in EPISODE_RUN if not o.startswith("total_episodes=")]
    run_dir, reference = tmp_path / "run", tmp_path / "reference"
    train(compose_config(*common, "total_episodes=20"), run_dir)
    refused = run_main(capsys, "train", f"resume={run_dir}")
    assert refused.returncode == 2
    assert ("the run already has 20 of total_episodes=20; raise the budget, for example total_episodes=40"
            in refused.stderr)
    result = run_main(capsys, "train", f"resume={run_dir}", "total_episodes=30")
    assert result.returncode == 0, result.stderr
    train(compose_config(*common, "total_episodes=30"), reference)
    assert summary_of(run_dir)["episodes"] == 30
    # Every training episode as in the run that had 30 from the start (20 is whole rounds: the first
    # run's last update was a full one). Its end added an evaluation and a metrics row of its own.
    assert learning_rows(run_dir / "episodes.csv") == learning_rows(reference / "episodes.csv")


def test_resume_of_a_run_whose_envs_were_not_saved_is_refused_or_says_so(tmp_path, capsys):
    pytest.importorskip("envpool")
    run_dir = tmp_path / "run"
    train(compose_config("env=acrobot", "env.vectorization=envpool", "experiment=smoke", "progress=none",
                         "total_steps=600"), run_dir)
    assert checkpoint.load(run_dir / "checkpoints" / "last.pt")["env_state"] is None  # C++ state: not saved
    refused = run_main(capsys, "train", f"resume={run_dir}", "total_steps=1200")
    assert refused.returncode == 2 and "cannot continue exactly; add resume_new_episodes=true" in refused.stderr
    assert summary_of(run_dir)["env_steps"] < 1200  # nothing was touched
    resumed = run_main(capsys, "train", f"resume={run_dir}", "total_steps=1200", "resume_new_episodes=true")
    assert resumed.returncode == 0, resumed.stderr
    assert "the training envs start new episodes" in resumed.stdout + resumed.stderr
    assert summary_of(run_dir)["env_steps"] >= 1200


def test_one_process_per_run_directory_and_a_killed_holder_frees_it(tmp_path, capsys):
    run_dir = tmp_path / "run"
    holder = start_run(run_dir, "total_steps=100000000", "checkpoint.every_steps=500", "eval.every_steps=0")
    try:
        wait_for((run_dir / "checkpoints" / "last.pt").exists, what="the first checkpoint")
        second = run_main(capsys, "train", f"resume={run_dir}", "total_steps=200000000")
        assert second.returncode == 2, second.stderr
        assert f"run directory {run_dir} is in use by pid {holder.pid}" in second.stderr
        assert len(second.stderr.strip().splitlines()) == 1
        holder.kill()  # SIGKILL: no summary, no cleanup; the kernel drops its lock
        holder.wait(timeout=10)
    finally:
        holder.kill()
    saved_at = checkpoint.load(run_dir / "checkpoints" / "last.pt")["counters"]["env_steps"]
    resumed = run_main(capsys, "train", f"resume={run_dir}", f"total_steps={saved_at + 500}")
    assert resumed.returncode == 0, resumed.stderr  # the stale lock was taken over
    assert summary_of(run_dir)["status"] == "completed" and summary_of(run_dir)["env_steps"] >= saved_at + 500


def test_resume_refuses_a_checkpoint_from_another_run(tmp_path, capsys):
    cartpole, acrobot = tmp_path / "cartpole", tmp_path / "acrobot"
    train(compose_config("experiment=smoke", "progress=none", "total_steps=600"), cartpole)
    train(compose_config("experiment=smoke", "progress=none", "total_steps=600", "env=acrobot"), acrobot)
    shutil.copy(acrobot / "checkpoints" / "last.pt", cartpole / "checkpoints" / "last.pt")
    result = run_main(capsys, "train", f"resume={cartpole}", "total_steps=2000")
    assert result.returncode == 2 and "from another run" in result.stderr and "env.id" in result.stderr


def start_run(run_dir: Path, *overrides: str, env: dict | None = None):
    return start_cli("train", f"hydra.run.dir={run_dir}", "progress=none", *overrides, env=env)


def metric_rows(run_dir: Path) -> int:
    path = run_dir / "metrics.csv"
    return len(path.read_text().splitlines()) - 1 if path.exists() else 0


# A constant learning rate: the reference run below has the resumed run's final total_steps from
# the start, and a linear schedule follows total_steps (its resume: tests/test_normalization.py).
LONG_RUN = ("total_steps=400000", "log_every_steps=500", "eval.every_steps=20000", "eval.episodes=2",
            "checkpoint.every_steps=0", "seed=11", "algo.lr_schedule=constant")


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_saves_and_resume_continues_exactly(tmp_path, signum, code, capsys):
    run_dir = tmp_path / "run"
    proc = start_run(run_dir, *LONG_RUN)
    wait_for(lambda: metric_rows(run_dir) >= 3)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == code, err
    summary = summary_of(run_dir)
    assert summary["status"] == "interrupted"
    stopped_at = summary["env_steps"]
    payload = checkpoint.load(run_dir / "checkpoints" / "last.pt")
    assert payload["counters"]["env_steps"] == stopped_at
    # Where the run is, and the exact command that continues it (its envs were saved: nothing more).
    assert f"at step {stopped_at:,}; checkpoint and summary saved in {run_dir}" in err
    assert printed_command(err) == ["train", f"resume={run_dir}"]

    # Finish the run 2,000 steps later, and compare with the same run never interrupted.
    target = stopped_at + 2000
    result = run_main(capsys, "train", f"resume={run_dir}", f"total_steps={target}")
    assert result.returncode == 0, result.stderr
    assert f"resuming {run_dir} from step {stopped_at:,}" in result.stdout
    reference = tmp_path / "reference"
    train(compose_config(*LONG_RUN, "progress=none", f"total_steps={target}"), reference)
    assert learning_rows(run_dir / "metrics.csv") == learning_rows(reference / "metrics.csv")
    assert summary_of(run_dir)["status"] == "completed"


def signal_at_update(monkeypatch, n: int, signum: int = signal.SIGTERM) -> None:
    """This process gets ``signum`` during its ``n``-th update, as from SLURM or ``kill``."""
    update, calls = Learner.update, {"n": 0}

    def update_then_signal(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == n:
            os.kill(os.getpid(), signum)
        return update(self, *args, **kwargs)

    monkeypatch.setattr(Learner, "update", update_then_signal)


def printed_command(stderr: str) -> list[str]:
    """The arguments of the command an interrupted run printed, after ``rlgrad``."""
    lines = [line for line in stderr.splitlines() if "continue with: " in line]
    assert len(lines) == 1, stderr
    command = shlex.split(lines[0].split("continue with: ", 1)[1], comments=True)
    assert command[:2] == ["rlgrad", "train"], lines[0]
    return command[1:]


# A run on envpool, whose C++ envs cannot be saved: the command must say how to go on anyway (named:
# the smoke experiment's 2 envs are too few for env.vectorization=auto to pick it).
ENVPOOL_RUN = ("env=acrobot", "env.vectorization=envpool", "experiment=smoke", "progress=none", "total_steps=400",
               "eval.every_steps=0", "eval.episodes=1", "checkpoint.every_steps=0", "log_every_steps=100")


def test_the_command_printed_after_sigterm_of_an_envpool_run_works_as_printed(tmp_path, capsys, monkeypatch):
    pytest.importorskip("envpool")
    run_dir = tmp_path / "run"
    signal_at_update(monkeypatch, 3)
    stopped = run_main(capsys, "train", *ENVPOOL_RUN, f"hydra.run.dir={run_dir}")
    monkeypatch.undo()
    assert stopped.returncode == 143, stopped.stderr
    payload = checkpoint.load(run_dir / "checkpoints" / "last.pt")
    assert payload["config"]["env"]["vectorization"] == "envpool" and payload["env_state"] is None
    line = next(line for line in stopped.stderr.splitlines() if "continue with: " in line)
    assert "resume_new_episodes=true" in line and "Acrobot-v1" in line and "envpool" in line  # and says why
    command = printed_command(stopped.stderr)
    assert command == ["train", f"resume={run_dir}", "resume_new_episodes=true"]
    assert summary_of(run_dir)["continue_with"] == shlex.join(["rlgrad", *command])  # for scripts (SLURM)
    resumed = run_main(capsys, *command)
    assert resumed.returncode == 0, resumed.stderr
    assert "the training envs start new episodes" in resumed.stdout + resumed.stderr
    summary = summary_of(run_dir)
    assert summary["status"] == "completed" and summary["env_steps"] >= 400 and summary["continue_with"] is None


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGUSR2], ids=["SIGTERM", "SIGUSR2"])
def test_an_interrupted_sweep_job_says_how_to_continue_and_its_summary_holds_the_command(tmp_path, capsys,
                                                                                        monkeypatch, signum):
    """What a SLURM job leaves when SLURM stops it (SIGTERM) or submitit warns of its time limit
    (SIGUSR2): the command in its log and in summary.json, which the requeue loop of docs/sweeps.md runs."""
    pytest.importorskip("envpool")
    sweep = tmp_path / "sweep"
    signal_at_update(monkeypatch, 3, signum)
    previous = signal.signal(signum, lambda *_: None)  # a signal the run did not catch must not end pytest
    try:
        stopped = run_main(capsys, "train", "-m", *ENVPOOL_RUN, f"hydra.sweep.dir={sweep}")
    finally:
        signal.signal(signum, previous)
        monkeypatch.undo()
    assert stopped.returncode == 128 + signum, stopped.stderr
    assert f"interrupted by {signal.Signals(signum).name}" in stopped.stderr
    run_dir = sweep / "0"
    assert printed_command(stopped.stderr) == ["train", f"resume={run_dir}", "resume_new_episodes=true"]
    summary = summary_of(run_dir)
    assert summary["status"] == "interrupted"
    command = shlex.split(summary["continue_with"])
    assert command == ["rlgrad", "train", f"resume={run_dir}", "resume_new_episodes=true"]
    resumed = run_main(capsys, *command[1:])
    assert resumed.returncode == 0, resumed.stderr
    assert summary_of(run_dir)["status"] == "completed"


# Two sync workers (8 envs each), a constant learning rate (see LONG_RUN below) and evaluations.
SYNC_RUN = ("algo=da2c", "total_steps=400000", "log_every_steps=250", "eval.every_steps=1000", "eval.episodes=2",
            "checkpoint.every_steps=0", "seed=5", "algo.lr_schedule=constant", "env.max_episode_steps=200")


def test_a_sync_run_of_two_workers_stopped_by_sigterm_resumes_exactly(tmp_path, capsys):
    run_dir = tmp_path / "run"
    proc = start_run(run_dir, *SYNC_RUN)
    wait_for(lambda: metric_rows(run_dir) >= 2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    stopped_at = summary_of(run_dir)["env_steps"]
    payload = checkpoint.load(run_dir / "checkpoints" / "last.pt")
    assert payload["counters"]["env_steps"] == stopped_at
    assert payload["env_state"] is not None and payload["rank_states"][0]["env_state"] is not None  # every rank's
    command = printed_command(err)
    assert command == ["train", f"resume={run_dir}"]
    # A checkpoint without the other rank's state (as written before it was saved) is not exact: refused.
    partial = tmp_path / "partial"
    shutil.copytree(run_dir, partial)
    checkpoint.save(partial / "checkpoints" / "last.pt", {k: v for k, v in payload.items() if k != "rank_states"})
    refused = run_main(capsys, "train", f"resume={partial}")
    backend = payload["config"]["env"]["vectorization"]
    assert refused.returncode == 2 and f"(CartPole-v1, env.vectorization={backend}, of worker 1)" in refused.stderr
    assert "add resume_new_episodes=true" in refused.stderr

    target = stopped_at + 1500  # an evaluation and a few rows past the stop
    resumed = run_main(capsys, *command, f"total_steps={target}")
    assert resumed.returncode == 0, resumed.stderr
    assert "was not restored" not in resumed.stdout + resumed.stderr
    reference = tmp_path / "reference"
    train(compose_config(*SYNC_RUN, "progress=none", f"total_steps={target}"), reference)
    for name in ("metrics.csv", "eval.csv", "episodes.csv"):
        assert learning_rows(run_dir / name) == learning_rows(reference / name), name
    final = [checkpoint.load(d / "checkpoints" / "last.pt")["model"] for d in (run_dir, reference)]
    assert final[0].keys() == final[1].keys()
    assert all(torch.equal(final[0][k], final[1][k]) for k in final[0])


@pytest.mark.parametrize("keep", [0, 2])
def test_sigkill_inside_a_checkpoint_write_leaves_the_previous_checkpoint(tmp_path, keep, capsys):
    # A test-only pause between writing a checkpoint's temporary file and renaming it: the kill
    # lands inside the write every time. keep=0 overwrites last.pt; keep=2 writes step_<n>.pt and
    # then moves last.pt's hard link.
    run_dir, pause = tmp_path / "run", tmp_path / "pause"
    pause.mkdir()
    proc = start_run(run_dir, "total_steps=10000000", "checkpoint.every_steps=200", f"checkpoint.keep={keep}",
                     "eval.every_steps=0", "log_every_steps=200", env={PAUSE_ENV: str(pause)})
    last = run_dir / "checkpoints" / "last.pt"
    try:
        wait_for(last.exists, what="the first checkpoint")
        (pause / "pause").touch()
        wait_for(lambda: list(pause.glob("*.paused")), what="a write to pause in")
        before = checkpoint.load(last)["counters"]["env_steps"]
        proc.kill()
        proc.wait(timeout=10)
    finally:
        proc.kill()
    assert list((run_dir / "checkpoints").glob(".*.tmp")), "the kill did not land inside a write"
    after = checkpoint.load(last)  # the previous checkpoint, whole
    assert after["counters"]["env_steps"] == before > 0
    assert all(torch.isfinite(v).all() for v in after["model"].values())
    # A resumed run clears the torn temporary file and goes on from that checkpoint.
    result = run_main(capsys, "train", f"resume={run_dir}", f"total_steps={before + 400}", "checkpoint.every_steps=0")
    assert result.returncode == 0, result.stderr
    assert not list((run_dir / "checkpoints").glob(".*.tmp"))
    assert summary_of(run_dir)["env_steps"] >= before + 400


class NaNRewardAfter(gym.Wrapper):
    """Rewards turn NaN after a number of steps: a stand-in for a diverging run."""

    def __init__(self, env, after: int = 700):
        super().__init__(env)
        self.after, self.count = after, 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.count += 1
        return obs, float("nan") if self.count > self.after else reward, terminated, truncated, info


def test_nan_loss_fails_the_run_naming_step_and_term(tmp_path):
    if "tests/NaNCartPole-v0" not in gym.registry:
        gym.register("tests/NaNCartPole-v0", entry_point=lambda **kw: NaNRewardAfter(gym.make("CartPole-v1", **kw)),
                     max_episode_steps=500)
    cfg = compose_config("experiment=smoke", "progress=none", "env.id=tests/NaNCartPole-v0",
                         "env.vectorization=sync", "env.num_envs=1", "checkpoint.every_steps=300")
    with pytest.raises(Diverged, match=r"losses/\w+ became nan at step \d+"):
        train(cfg, tmp_path)
    summary = summary_of(tmp_path)
    assert summary["status"] == "failed" and "losses/" in summary["error"]
    good = checkpoint.load(tmp_path / "checkpoints" / "last.pt")  # the last good checkpoint
    assert all(torch.isfinite(v).all() for v in good["model"].values())
    assert good["counters"]["env_steps"] <= 700


class Boom:
    def __init__(self, target: Path):
        self.target = target

    def __reduce__(self):
        return (os.system, (f"touch {self.target}",))


def test_malicious_checkpoint_is_refused_without_running_it(tmp_path):
    target = tmp_path / "pwned"
    path = tmp_path / "evil.pt"
    torch.save({"format": 1, "model": Boom(target)}, path)
    with pytest.raises(CheckpointError, match="refused by the safe loader"):
        checkpoint.load(path)
    assert not target.exists()
    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps(Boom(target)))
    with pytest.raises(CheckpointError):
        checkpoint.load(plain)
    assert not target.exists()
    # The payload is real: an unsafe load runs it.
    torch.load(path, weights_only=False)
    assert target.exists()


def test_truncated_and_random_files_give_one_line_errors(tmp_path, capsys):
    run_dir = tmp_path / "run"
    train(compose_config("experiment=smoke", "progress=none", "total_steps=600"), run_dir)
    good = (run_dir / "checkpoints" / "last.pt").read_bytes()
    for name, data in (("truncated.pt", good[: len(good) // 2]), ("random.pt", os.urandom(4096)), ("empty.pt", b"")):
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(CheckpointError) as info:
            checkpoint.load(path)
        assert "\n" not in str(info.value) and name in str(info.value)
    (run_dir / "checkpoints" / "last.pt").write_bytes(good[:1000])
    result = run_main(capsys, "train", f"resume={run_dir}", "total_steps=5000")
    assert result.returncode == 2 and "corrupt or truncated" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_full_disk_fails_cleanly_and_keeps_written_checkpoints(tmp_path, monkeypatch):
    real_save = torch.save
    calls = {"n": 0}

    def flaky_save(obj, f, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 2:
            raise OSError(28, "No space left on device")
        return real_save(obj, f, *args, **kwargs)

    monkeypatch.setattr(checkpoint.torch, "save", flaky_save)
    with pytest.raises(OSError, match="No space left"):
        train(compose_config("experiment=smoke", "progress=none", "total_steps=3000"), tmp_path)
    monkeypatch.setattr(checkpoint.torch, "save", real_save)
    assert checkpoint.load(tmp_path / "checkpoints" / "last.pt")["counters"]["env_steps"] > 0
    assert not list((tmp_path / "checkpoints").glob(".*.tmp"))  # no temp files left behind
    assert summary_of(tmp_path)["status"] == "failed"


def test_second_sigint_stops_at_once(tmp_path, monkeypatch):
    trainer = build_trainer(load_config(compose_config("experiment=smoke", "progress=none", "total_steps=100000")),
                            tmp_path)
    algorithm = trainer.learner.agent.algorithm
    collect, calls = algorithm.collect, {"n": 0}

    def collect_then_ctrl_c_twice(max_episodes=None):
        calls["n"] += 1
        if calls["n"] == 50:
            os.kill(os.getpid(), signal.SIGINT)  # the first: finish the update, then save
            os.kill(os.getpid(), signal.SIGINT)  # the second, before the update ends: stop now
        return collect(max_episodes)

    monkeypatch.setattr(algorithm, "collect", collect_then_ctrl_c_twice)
    handler = signal.getsignal(signal.SIGINT)  # default_int_handler, or SIG_IGN under a background shell job
    try:
        with pytest.raises(KeyboardInterrupt):
            trainer.run()
    finally:
        trainer.learner.close()
    summary = summary_of(tmp_path)
    assert summary["status"] == "interrupted" and "second SIGINT" in summary["error"]
    assert calls["n"] == 50  # no further update ran
    assert signal.getsignal(signal.SIGINT) is handler  # handlers restored
