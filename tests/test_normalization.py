"""Normalization statistics inside the policy: the running moments, the observations the policy acts
on in the rollout and in evaluation, saved and resumed with the weights, frozen in evaluation,
folded into exported policies; learning-rate schedules."""

import shutil

import numpy as np
import pytest
import torch

from conftest import SMOKE, compose_config, learning_rows, run_main, summary_of
from rlgrad import checkpoint
from rlgrad.artifacts import load_trained_policy
from rlgrad.build import build_agent
from rlgrad.commands.export import export_run, exportable, random_observations, run_exported
from rlgrad.config.validate import load_config
from rlgrad.envs import make_vec_env
from rlgrad.evaluation import Evaluator
from rlgrad.normalization import RunningNorm, merge, moments
from rlgrad.optim import lr_schedule
from rlgrad.run import train
from rlgrad.trainer import build_trainer

NORMALIZED = ("model.normalize_obs=true", "algo.normalize_reward=true", "algo.reward_scale=1.0")


def test_running_moments_equal_numpy_over_any_split():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, size=(500, 4))
    norm = RunningNorm(4, clip=10.0)
    for chunk in np.array_split(data, [7, 100, 101, 350]):  # uneven batches, one of a single row
        norm.add(moments(torch.as_tensor(chunk)))
    assert float(norm.count) == 500
    np.testing.assert_allclose(norm.mean.numpy(), data.mean(0), rtol=1e-5)
    np.testing.assert_allclose(norm.var.numpy(), data.var(0), rtol=1e-4)
    # Two ranks' moments summed are one batch of both: what a sync run's replicas each add.
    a, b = torch.as_tensor(data[:200]), torch.as_tensor(data[200:])
    _, mean, var = merge(0.0, torch.zeros(4), torch.ones(4), moments(a) + moments(b))
    np.testing.assert_allclose(mean.numpy(), data.mean(0), rtol=1e-9)
    np.testing.assert_allclose(var.numpy(), data.var(0), rtol=1e-9)


def test_normalize_standardizes_and_clips_and_scale_keeps_the_sign():
    norm = RunningNorm(1, clip=2.0)
    norm.add(moments(torch.tensor([[1.0], [3.0]])))  # mean 2, var 1
    assert norm.normalize(torch.tensor([[3.0], [100.0]])).squeeze(1).tolist() == pytest.approx([1.0, 2.0])
    assert norm.scale(torch.tensor([[-1.5]])).item() == pytest.approx(-1.5)  # divided by std 1, not centred


class Watched:
    """A policy as the evaluator sees it, keeping every observation it acted on and the actions it took."""

    def __init__(self, policy):
        self.policy, self.obs, self.actions = policy, [], []

    def act(self, obs, *args, **kwargs):
        actions = self.policy.act(obs, *args, **kwargs)
        self.obs.append(obs.clone())
        self.actions.append(actions.clone())
        return actions

    def __getattr__(self, name):
        if name == "policy":  # not set yet (copy, pickle)
            raise AttributeError(name)
        return getattr(self.policy, name)


# A Gaussian policy with a negligible std (e^-20): a sampled action is its distribution's mean to
# about 1e-8, so the actions the collector and the evaluator took show the distribution they used.
ACTING = ("env=pendulum", "env.vectorization=sync", "env.num_envs=2", "env.max_episode_steps=4", "algo=a2c",
          "algo.n_steps=6", "model.normalize_obs=true", "model.sde=false", "model.init=default",
          "model.log_std_init=-20")
OBS_MEAN, OBS_VAR = [0.5, -0.5, 2.0], [0.09, 0.25, 4.0]  # Pendulum's (cos, sin, angular velocity)


def test_the_policy_acts_on_the_observations_normalized_as_in_the_update_and_the_export():
    config = load_config(compose_config(*ACTING))
    agent = build_agent(config)
    policy = agent.policy
    with torch.no_grad():
        policy.obs_norm.mean.copy_(torch.tensor(OBS_MEAN))
        policy.obs_norm.var.copy_(torch.tensor(OBS_VAR))
        policy.obs_norm.count.fill_(1000.0)

    def normalized_mean(obs):  # the action distribution's mean, on the observations standardized by hand
        z = ((obs - torch.tensor(OBS_MEAN)) / torch.sqrt(torch.tensor(OBS_VAR) + 1e-8)).clamp(-10.0, 10.0)
        with torch.no_grad():
            return policy.actor(policy.trunk(z)).mean

    try:
        batch = agent.collector.collect(6)
    finally:
        agent.close()
    obs, actions = batch.obs[:6].flatten(0, 1), batch.actions.flatten(0, 1)
    expected = normalized_mean(obs)
    with torch.no_grad():
        raw = policy.actor(policy.trunk(obs)).mean
    assert (raw - expected).abs().max() > 0.05  # the statistics are far from the identity: raw input acts otherwise
    close = dict(atol=1e-6, rtol=0.0)
    torch.testing.assert_close(actions, expected, **close)  # the rollout's actions
    with torch.no_grad():
        update, _ = policy.evaluate_rollout(batch.obs.flatten(0, 1), obs.shape[0])
        exported = exportable(policy, agent.envs.single_action_space)(obs)[0]
    torch.testing.assert_close(update.mean, expected, **close)  # the distribution the update learns
    torch.testing.assert_close(exported, expected, **close)  # and the export's action (within the bounds)

    evaluator = Evaluator(config.env, episodes=2, device=torch.device("cpu"))
    envs = make_vec_env(config.env, 2)
    try:
        first, _ = envs.reset(seed=3)
        for deterministic in (True, False):
            watched = Watched(policy)
            evaluator.evaluate(watched, deterministic, seed=3)
            assert len(watched.obs) == 4  # one episode of 4 steps in each of 2 envs
            assert np.array_equal(watched.obs[0].numpy(), first)  # the policy is given raw observations
            seen = torch.cat(watched.obs)
            torch.testing.assert_close(torch.cat(watched.actions), normalized_mean(seen), **close)
    finally:
        evaluator.close()
        envs.close()


def test_learning_rate_schedule():
    linear = lr_schedule("linear", 8e-4, 1000)
    assert [linear(s) for s in (0, 500, 1000, 1200)] == pytest.approx([8e-4, 4e-4, 0.0, 0.0])
    assert lr_schedule("constant", 8e-4, 1000)(999) == 8e-4


def test_the_statistics_learn_in_training_and_stay_frozen_in_evaluation(tmp_path):
    config = load_config(compose_config("env=acrobot", "env.vectorization=sync", *SMOKE, *NORMALIZED,
                                        "total_steps=300", "eval.episodes=2"))
    trainer = build_trainer(config, tmp_path)
    policy = trainer.learner.policy
    try:
        trainer.run()
        assert float(policy.obs_norm.count) >= 300 and float(policy.return_norm.count) >= 300
        before = {k: v.clone() for k, v in policy.state_dict().items()}
        trainer.evaluate()
        after = policy.state_dict()
        assert all(torch.equal(before[k], after[k]) for k in before)  # weights and buffers alike
    finally:
        trainer.learner.close()
    # They are buffers of the policy: every checkpoint carries them.
    saved = checkpoint.load(tmp_path / "checkpoints" / "last.pt")["model"]
    assert {"obs_norm.mean", "obs_norm.var", "obs_norm.count", "return_norm.var"} <= set(saved)


@pytest.mark.parametrize("first", [False, True])
def test_reward_stats_first_scales_each_rollout_by_statistics_that_include_its_returns(tmp_path, first):
    """algo.reward_stats_first: a rollout's rewards are divided by the std of every discounted
    return so far, its own included (the first rollout: its own); by default, by those before it
    (the first rollout: not at all). Both end the update with the same statistics."""
    config = load_config(compose_config("env=pendulum", "env.vectorization=sync", "env.num_envs=2", "algo=a2c",
                                        "algo.n_steps=6", "algo.gamma=0.9", "algo.normalize_reward=true",
                                        "algo.reward_scale=1.0", "total_steps=24", f"algo.reward_stats_first={first}"))
    trainer = build_trainer(config, tmp_path)
    learner, algorithm = trainer.learner, trainer.learner.agent.algorithm
    seen = []  # (batch, the rewards its update learned)
    scaled_by_algorithm = algorithm.learning_rewards

    def recorded(batch):
        scaled = scaled_by_algorithm(batch)
        seen.append((batch, scaled))
        return scaled

    algorithm.learning_rewards = recorded
    try:
        for _ in range(2):
            learner.update()
    finally:
        learner.close()
    returns_so_far = []  # R_t = 0.9 R_(t-1) + r_t per env, restarted after an episode's end
    carry = np.zeros(2)
    for index, (batch, scaled) in enumerate(seen):
        rewards, done, valid = batch.rewards.numpy(), batch.done.numpy(), batch.valid.numpy()
        for t in range(rewards.shape[0]):
            carry = np.where(valid[t], 0.9 * carry + rewards[t], carry)
            returns_so_far += list(carry[valid[t]])
            carry = np.where(done[t], 0.0, carry)
        before = np.array(returns_so_far[:-int(valid.sum())])
        counted = np.array(returns_so_far) if first else before
        std = np.sqrt(counted.var() + 1e-8) if counted.size else 1.0  # no returns yet: not scaled
        np.testing.assert_allclose(scaled.numpy(), np.clip(rewards / std, -10, 10), rtol=1e-5)
        assert (index > 0 or first) == (std != 1.0)
    assert float(learner.policy.return_norm.count) == len(returns_so_far)
    np.testing.assert_allclose(float(learner.policy.return_norm.var), np.var(returns_so_far), rtol=1e-5)


@pytest.mark.parametrize("fmt", ["torchscript", "onnx"])
def test_an_exported_policy_takes_raw_observations(tmp_path, fmt):
    run = tmp_path / "run"
    train(compose_config("env=acrobot", "env.vectorization=sync", *SMOKE, *NORMALIZED, "total_steps=600"), run)
    trained = load_trained_policy(run, "last")
    norm = trained.policy.obs_norm
    assert float(norm.count) > 0 and not torch.allclose(norm.var, torch.ones_like(norm.var))  # non-trivial
    path = export_run(run, format=fmt, checkpoint="last", out=tmp_path / ("policy.pt" if fmt == "torchscript" else "p.onnx"))
    obs = random_observations(trained.observation_space, 200, seed=5)  # raw, as the env gives them
    exported = run_exported(path, fmt, obs)
    with torch.inference_mode():
        dist, _ = trained.policy(obs)
    assert np.array_equal(exported[0], dist.mode().numpy())  # the same actions as the checkpoint
    np.testing.assert_allclose(exported[1], dist.probs.numpy(), atol=1e-5)


def test_a_resumed_run_with_normalization_is_bit_identical(tmp_path, capsys):
    overrides = (*SMOKE, *NORMALIZED, "algo.lr_schedule=linear", "total_steps=3000", "checkpoint.every_steps=1000",
                 "checkpoint.keep=5", "seed=2")
    full = tmp_path / "full"
    train(compose_config(*overrides), full)
    periodic = sorted((full / "checkpoints").glob("step_*.pt"), key=lambda p: int(p.stem[5:]))
    stopped = tmp_path / "stopped"
    shutil.copytree(full, stopped)
    shutil.copy(periodic[0], stopped / "checkpoints" / "last.pt")
    result = run_main(capsys, "train", f"resume={stopped}")
    assert result.returncode == 0, result.stderr
    assert learning_rows(stopped / "metrics.csv") == learning_rows(full / "metrics.csv")  # lr column included
    assert learning_rows(stopped / "eval.csv") == learning_rows(full / "eval.csv")
    assert summary_of(stopped)["env_steps"] == summary_of(full)["env_steps"]
    ends = [checkpoint.load(run / "checkpoints" / "last.pt")["model"] for run in (stopped, full)]
    assert all(torch.equal(ends[0][k], ends[1][k]) for k in ends[1])  # weights and statistics
