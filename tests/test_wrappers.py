"""gymnasium wrappers from the config: applied to every env copy, recorded, re-applied by eval,
resumed exactly where their state can be saved, and one-line errors for bad entries."""

import shutil

import pytest

from conftest import SMOKE, compose_config, learning_rows, run_main, summary_of
from rlgrad import checkpoint
from rlgrad.commands.eval import evaluate_run
from rlgrad.config.validate import load_config
from rlgrad.envs import make_env, make_vec_env
from rlgrad.errors import ConfigError
from rlgrad.run import train


def test_frozenlake_trains_and_evaluates_with_flatten_observation(tmp_path):
    run = tmp_path / "run"
    summary = train(compose_config("env.id=FrozenLake-v1", "env.wrappers=[FlattenObservation]", *SMOKE,
                                   "total_steps=600"), run)
    assert summary["status"] == "completed" and summary["episodes"] > 0
    saved = checkpoint.load(run / "checkpoints" / "last.pt")
    assert saved["config"]["env"]["wrappers"] == ["FlattenObservation"]  # recorded with the run
    assert saved["config"]["env"]["vectorization"] == "sync"  # auto: wrappers wrap each env copy
    assert saved["spaces"]["observation"].startswith("Box(0, 1, (16,)")  # the one-hot board
    record = evaluate_run(run, checkpoint="last", episodes=3)  # eval builds the same wrapped env
    assert len(record["returns"]) == 3


def test_wrappers_with_kwargs_apply_to_each_copy_in_order():
    config = load_config(compose_config("env=acrobot", "env.vectorization=sync",
                                        "env.wrappers=[{FrameStackObservation:{stack_size:3}},FlattenObservation,"
                                        "{ClipReward:{min_reward:-0.5,max_reward:0.5}}]"))
    envs = make_vec_env(config.env, 2)
    try:
        assert envs.single_observation_space.shape == (18,)  # 3 stacked frames of 6, flattened
        envs.reset(seed=0)
        _, reward, *_ = envs.step(envs.action_space.sample())
        assert reward.tolist() == [-0.5, -0.5]  # Acrobot's -1 clipped
    finally:
        envs.close()
    single = make_env(config.env)  # the env rlgrad eval records a video from
    assert single.observation_space.shape == (18,)
    single.close()


def test_a_resumed_run_restores_the_wrappers_state(tmp_path, capsys):
    # FrameStackObservation keeps its last frames and TimeAwareObservation its step count: both are
    # saved with the envs, so the resumed run equals the run left alone.
    overrides = ("env=acrobot", "env.vectorization=sync", "env.wrappers=[{FrameStackObservation:{stack_size:2}},"
                 "FlattenObservation,TimeAwareObservation]", *SMOKE, "total_steps=2000", "checkpoint.every_steps=700",
                 "checkpoint.keep=3", "seed=4")
    full = tmp_path / "full"
    train(compose_config(*overrides), full)
    first = sorted((full / "checkpoints").glob("step_*.pt"), key=lambda p: int(p.stem[5:]))[0]
    assert checkpoint.load(first)["env_state"] is not None
    stopped = tmp_path / "stopped"
    shutil.copytree(full, stopped)
    shutil.copy(first, stopped / "checkpoints" / "last.pt")
    result = run_main(capsys, "train", f"resume={stopped}")
    assert result.returncode == 0, result.stderr
    assert learning_rows(stopped / "metrics.csv") == learning_rows(full / "metrics.csv")
    assert summary_of(stopped)["env_steps"] == summary_of(full)["env_steps"]


def test_a_wrapper_whose_state_cannot_be_saved_makes_the_envs_unsavable(tmp_path):
    train(compose_config("env=acrobot", "env.wrappers=[NormalizeObservation]", *SMOKE, "total_steps=300"), tmp_path)
    assert checkpoint.load(tmp_path / "checkpoints" / "last.pt")["env_state"] is None  # resume then refuses


@pytest.mark.parametrize("wrappers, message", [
    ("[FlatenObservation]", "unknown env.wrappers entry 'FlatenObservation': did you mean FlattenObservation"),
    ("[{ClipReward:{max_rewrd:1}}]", "ClipReward(max_rewrd=1) failed on CartPole-v1"),
    ("[{ClipReward:1}]", "env.wrappers entry {'ClipReward': 1} is invalid"),
])
def test_bad_wrapper_entries_are_one_line_errors(wrappers, message):
    with pytest.raises(ConfigError) as info:
        config = load_config(compose_config(f"env.wrappers={wrappers}"))
        make_vec_env(config.env, 1)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_wrappers_need_a_per_env_backend():
    config = load_config(compose_config("env.wrappers=[FlattenObservation]", "env.vectorization=vector"))
    with pytest.raises(ConfigError, match="env.vectorization=vector does not have: use env.vectorization=sync"):
        make_vec_env(config.env, 1)
