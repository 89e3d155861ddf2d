"""Training runs end to end: every algorithm on each kind of env, determinism, the CLI's run directory."""

import json
import re

import pytest
import torch

from conftest import compose_config, learning_rows, read_csv, run_cli, run_main
from rlgrad.train import train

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
    assert list(read_csv(run_dir / "eval.csv")[0]) == ["step", "return_mean", "return_std", "episodes"]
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
    job = run_cli("train", "algo=reinforce", "--cfg", "job")
    assert job.returncode == 0 and "name: reinforce" in job.stdout
