"""Rollout collection: next-step autoreset, masks, final observations, episode statistics, actions."""

import gymnasium as gym
import numpy as np
import torch

from conftest import CountingEnv, compose_config
from rlgrad.config.schema import ModelConfig
from rlgrad.envs.actions import EnvActions
from rlgrad.policies import PolicyNetwork
from rlgrad.rollout import Collector
from rlgrad.run import train


def collector_for(env_fn, num_envs=1):
    envs = gym.vector.SyncVectorEnv([env_fn] * num_envs)
    policy = PolicyNetwork(envs.single_observation_space, envs.single_action_space, ModelConfig(hidden=[4]))
    return Collector(envs, policy, seed=0, device=torch.device("cpu"))


def test_sde_holds_each_envs_noise_weights_through_a_rollout_and_redraws_them_for_the_next():
    torch.manual_seed(0)
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("Pendulum-v1")] * 2)
    policy = PolicyNetwork(envs.single_observation_space, envs.single_action_space,
                           ModelConfig(hidden=[3], sde=True, log_std_init=-1.0))
    collector = Collector(envs, policy, seed=0, device=torch.device("cpu"))

    def noise_weights(rollout):
        """Per env, the least-squares W of noise = features @ W, and the fit's largest residual."""
        with torch.inference_mode():
            features = torch.tanh(policy.trunk[0](rollout.obs[:-1]))  # [T, N, 3]
            noise = rollout.actions - policy.actor.mean(features)  # [T, N, 1]
        fits = [torch.linalg.lstsq(features[:, i], noise[:, i]) for i in range(2)]
        residual = max((features[:, i] @ fit.solution - noise[:, i]).abs().max().item() for i, fit in enumerate(fits))
        return [fit.solution for fit in fits], residual

    first, residual = noise_weights(collector.collect(12))
    assert residual < 1e-5  # 12 actions per env, 3 unknowns each: one matrix explains them all
    second, residual = noise_weights(collector.collect(12))
    assert residual < 1e-5
    assert not torch.allclose(first[0], first[1])  # each env has its own
    assert not torch.allclose(first[0], second[0])  # and a new one each rollout
    envs.close()


def test_autoreset_step_is_masked_and_final_observation_kept():
    rollout = collector_for(CountingEnv).collect(8)
    obs = rollout.obs.squeeze(-1).squeeze(-1).tolist()
    # Episode 0: 0 -> 1 -> 2 -> 3 (final, terminated); the reset step goes 3 -> 10; episode 1 ...
    assert obs == [0, 1, 2, 3, 10, 11, 12, 13, 20]
    assert rollout.valid.squeeze(1).tolist() == [True, True, True, False, True, True, True, False]
    assert rollout.terminated.squeeze(1).tolist() == [False, False, True, False, False, False, True, False]
    assert rollout.done.squeeze(1).tolist() == rollout.terminated.squeeze(1).tolist()
    assert rollout.rewards.squeeze(1).tolist() == [1, 2, 3, 0, 1, 2, 3, 0]
    assert rollout.steps == 6  # the reset steps are not env steps
    assert rollout.episodes.returns == [6.0, 6.0] and rollout.episodes.lengths == [3, 3]


def test_truncation_keeps_the_final_observation_for_the_bootstrap():
    rollout = collector_for(lambda: gym.wrappers.TimeLimit(CountingEnv(length=100), max_episode_steps=2)).collect(4)
    assert rollout.obs.squeeze(-1).squeeze(-1).tolist() == [0, 1, 2, 10, 11]
    assert rollout.done.squeeze(1).tolist() == [False, True, False, False]
    assert rollout.terminated.squeeze(1).tolist() == [False, False, False, False]
    assert rollout.valid.squeeze(1).tolist() == [True, True, False, True]


def test_episodes_continue_across_rollouts():
    collector = collector_for(CountingEnv)
    first, second = collector.collect(2), collector.collect(2)
    assert first.episodes.returns == [] and second.episodes.returns == [6.0]
    assert second.obs.squeeze(-1).squeeze(-1).tolist() == [2, 3, 10]


def test_episode_mode_collects_whole_episodes_from_fresh_resets():
    collector = collector_for(CountingEnv, num_envs=2)
    batch = collector.collect_episodes(3)  # rounds of 2 episodes: 4 in all
    assert len(batch.rewards) == 4 and batch.steps == 12
    assert [r.tolist() for r in batch.rewards] == [[1, 2, 3]] * 4
    assert batch.episodes.lengths == [3, 3, 3, 3] and batch.episodes.returns == [6.0] * 4
    assert batch.obs[2].squeeze(-1).tolist() == [10, 11, 12]  # the second round starts from a reset


def test_gaussian_actions_are_clipped_for_the_env_only():
    adapter = EnvActions(gym.spaces.Box(-2.0, 2.0, (1,), dtype=np.float32))
    raw = torch.tensor([[-5.0], [0.5], [3.0]])
    np.testing.assert_allclose(adapter(raw), [[-2.0], [0.5], [2.0]])
    assert raw.tolist() == [[-5.0], [0.5], [3.0]]  # the stored sample is untouched


def learning_rows(run_dir):
    # Everything but the wall-clock columns (sps, wall_seconds) at the end of each row.
    return [row.rsplit(",", 2)[0] for row in (run_dir / "metrics.csv").read_text().splitlines()]


def test_sync_and_async_vectorization_learn_identically(tmp_path):
    for mode in ("sync", "async"):
        summary = train(compose_config("experiment=smoke", "progress=none", f"env.vectorization={mode}"), tmp_path / mode)
        assert summary["status"] == "completed" and summary["episodes"] > 0
    assert learning_rows(tmp_path / "sync") == learning_rows(tmp_path / "async")


def test_numpy_vectorized_cartpole_trains(tmp_path):
    summary = train(compose_config("experiment=smoke", "progress=none", "env.vectorization=vector"), tmp_path)
    assert summary["status"] == "completed" and summary["episodes"] > 0
