"""Learning checks: each algorithm actually improves, and truncation bootstraps like an infinite horizon."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from conftest import compose_config
from rlgrad.config.validate import load_config
from rlgrad.run import train
from rlgrad.trainer import build_trainer


class ConstantRewardEnv(gym.Env):
    """Reward 1 forever; only a time limit ends an episode. V(s) = 1 / (1 - gamma) exactly."""

    observation_space = gym.spaces.Box(0.0, 1.0, (1,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.ones(1, dtype=np.float32), {}

    def step(self, action):
        return np.ones(1, dtype=np.float32), 1.0, False, False, {}


if "tests/ConstantReward-v0" not in gym.registry:
    gym.register("tests/ConstantReward-v0", entry_point=ConstantRewardEnv, max_episode_steps=20)


def test_time_limit_truncation_learns_the_infinite_horizon_value(tmp_path):
    # Stable-Baselines3's infinite-horizon check: if truncation were treated as termination, V would
    # come out near the average of (1 - gamma^k) / (1 - gamma) over the episode, well below 10.
    gamma = 0.9
    config = load_config(compose_config(
        "env.id=tests/ConstantReward-v0", "env.vectorization=sync", "env.num_envs=4", "algo.n_steps=5",
        f"algo.gamma={gamma}", "algo.reward_scale=1.0", "algo.lr=3e-3", "algo.optimizer=adam", "total_steps=6000", "eval.every_steps=0",
        "eval.episodes=1", "checkpoint.every_steps=0", "progress=none", "model.hidden=[16]",
    ))
    trainer = build_trainer(config, tmp_path)
    try:
        trainer.run()
        value = trainer.learner.policy.predict_values(torch.ones(1, 1)).item()
    finally:
        trainer.learner.close()
    assert abs(value - 1 / (1 - gamma)) < 0.5, value


@pytest.mark.slow
def test_reinforce_improves_well_above_random(tmp_path):
    # The random policy averages ~22 on CartPole-v1; the book's REINFORCE gets far past it quickly.
    summary = train(compose_config("algo=reinforce", "total_steps=40000", "eval.every_steps=10000",
                                   "eval.episodes=10", "progress=none", "seed=0"), tmp_path)
    assert summary["best_eval_return"] > 100, summary


@pytest.mark.slow
@pytest.mark.parametrize("overrides", [("algo=a2c",), ("algo=nstep", "algo.n_steps=10")])
def test_actor_critic_solves_cartpole(tmp_path, overrides):
    summary = train(compose_config(*overrides, "stop_return=475", "total_steps=150000", "progress=none",
                                   "seed=1"), tmp_path)
    assert summary["status"] == "solved", summary


@pytest.mark.slow
def test_a2c_gaussian_policy_improves_on_pendulum(tmp_path):
    # Random actions score about -1,200 on Pendulum-v1. experiment=a2c_pendulum's own 200k steps,
    # with the preset's gSDE: best evaluations -119, -131 and -98 on seeds 0-2 when written (the
    # plain Gaussian with gamma 0.9 before it: final -518, -381 and -650).
    summary = train(compose_config("experiment=a2c_pendulum", "eval.every_steps=50000",
                                   "eval.episodes=5", "progress=none", "seed=0"), tmp_path)
    assert summary["best_eval_return"] > -400, summary


@pytest.mark.slow
def test_recurrent_ppo_learns_cartpole_without_velocities(tmp_path):
    # env=cartpole_novel hides both velocities: the preset's MLP control (model.recurrent=none,
    # the same settings) stays below 60 over its whole 100k steps; the LSTM policy passes 150 in
    # its first 30k (seed 100 here: 35 at 5k, 220 at 10k; this budget decays the rates faster than
    # the preset's 100k). Stopped as soon as it is past 150.
    summary = train(compose_config("algo=ppo", "env=cartpole_novel", "total_steps=30000", "stop_return=150",
                                   "eval.every_steps=5000", "eval.episodes=10", "progress=none", "seed=100"), tmp_path)
    assert summary["best_eval_return"] > 150, summary
