"""PPO: the clipped objective on hand-worked numbers, the A2C equivalence, target_kl, and its presets."""

import math

import gymnasium as gym
import pytest
import torch

from conftest import SMOKE, FixedBatch, compose_config, learning_rows, read_csv
from rlgrad import losses
from rlgrad.algos import make_algorithm
from rlgrad.algos.ppo import global_rows
from rlgrad.build import Agent, build_optimizer, build_policy, seed_everything
from rlgrad.config.validate import load_config
from rlgrad.learner import Learner
from rlgrad.rollout import EpisodeStats, Rollout
from rlgrad.run import train

OBS_SPACE = gym.spaces.Box(-1.0, 1.0, (4,))
ACTION_SPACE = gym.spaces.Discrete(2)


def rollout(T: int = 8, N: int = 4, seed: int = 0) -> Rollout:
    """A known rollout with a termination, a truncation and their autoreset rows."""
    g = torch.Generator().manual_seed(seed)
    terminated = torch.zeros(T, N, dtype=torch.bool)
    done = torch.zeros(T, N, dtype=torch.bool)
    valid = torch.ones(T, N, dtype=torch.bool)
    terminated[2, 0] = done[2, 0] = True
    valid[3, 0] = False
    done[4, 1] = True
    valid[5, 1] = False
    return Rollout(obs=torch.randn(T + 1, N, 4, generator=g), actions=torch.randint(0, 2, (T, N), generator=g),
                   rewards=torch.rand(T, N, generator=g), terminated=terminated, done=done, valid=valid,
                   steps=int(valid.sum()), episodes=EpisodeStats())


def learner_for(*overrides: str, batch: Rollout):
    config = load_config(compose_config(*SMOKE, *overrides))
    seed_everything(config.seed)
    policy = build_policy(config.model, OBS_SPACE, ACTION_SPACE, config.algo)
    algorithm = make_algorithm(config.algo, policy, None, config)
    agent = Agent(envs=None, policy=policy, collector=None, algorithm=FixedBatch(algorithm, batch))
    return Learner(agent, build_optimizer(config.algo, policy.parameters()), config.algo.max_grad_norm), policy


def params(policy) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in policy.parameters()])


# ---- the loss on hand-worked numbers ---------------------------------------------------------------
def test_the_clipped_surrogate_takes_the_pessimistic_term():
    # Two rows, ratio 2 and 0.5, advantages +1 and -1, clip 0.2: the first is clipped to 1.2
    # (-1 * 1.2 beats -1 * 2 as the max of the negatives); the second, A < 0 and ratio below
    # 1 - eps, is clipped to 0.8 (max(0.5, 0.8) = 0.8). Mean: (-1.2 + 0.8) / 2 = -0.2.
    new = torch.log(torch.tensor([0.5, 0.1]))
    old = torch.log(torch.tensor([0.25, 0.2]))
    one = torch.ones(2)
    terms = losses.ppo_loss(new, old, one, one, one, one, torch.tensor([1.0, -1.0]), one / 2, 0.2, None, 0.5, 0.0)
    assert float(terms["policy_loss"]) == pytest.approx(-0.2)
    assert float(terms["clip_fraction"]) == 1.0
    # approx_kl = mean((r - 1) - log r): ((1 - ln 2) + (-0.5 + ln 2)) / 2 = 0.25
    assert float(terms["approx_kl"]) == pytest.approx(0.25, rel=1e-6)


def test_clip_range_vf_clips_the_value_prediction_and_stops_its_gradient():
    values = torch.tensor([3.0, 1.05], requires_grad=True)
    old = torch.tensor([1.0, 1.0])
    targets = torch.tensor([0.0, 0.0])
    weights = torch.tensor([0.5, 0.5])
    zero = torch.zeros(2)
    terms = losses.ppo_loss(zero, zero, zero, values, old, targets, zero, weights, 0.2, 0.1, 1.0, 0.0)
    # row 0's prediction is clipped to 1.1; row 1's move (0.05) is inside the range
    assert float(terms["value_loss"]) == pytest.approx((1.1 ** 2 + 1.05 ** 2) / 2)
    terms["loss"].backward()
    assert values.grad[0] == 0.0 and values.grad[1] == pytest.approx(1.05)
    unclipped = losses.ppo_loss(zero, zero, zero, values, old, targets, zero, weights, 0.2, None, 1.0, 0.0)
    assert float(unclipped["value_loss"]) == pytest.approx((9.0 + 1.05 ** 2) / 2)


def test_global_rows_order_the_ranks_rows_as_one_process_over_all_envs():
    # 3 steps, 2 ranks of 2 envs: rank 1's env 0 at step 2 is one process's env 2 at step 2.
    assert global_rows(3, 4, 0, 2).tolist() == [0, 1, 4, 5, 8, 9]
    assert global_rows(3, 4, 1, 2).tolist() == [2, 3, 6, 7, 10, 11]
    together = torch.cat([global_rows(3, 4, 0, 2), global_rows(3, 4, 1, 2)]).sort().values
    assert together.tolist() == list(range(12))


# ---- one update -----------------------------------------------------------------------------------
@pytest.mark.parametrize("normalize", [False, True])
def test_one_ppo_epoch_on_one_whole_minibatch_is_the_a2c_update(normalize):
    # The 37 details' sanity check: ratio 1 at the first step, nothing clipped, one minibatch holding
    # the rollout and the same advantage treatment leave A2C's gradient and so A2C's step.
    batch = rollout()
    same = ("algo.optimizer=adam", "algo.optimizer_eps=1e-5", "algo.lr=0.01", "algo.gamma=0.99", "algo.gae_lambda=0.9",
            "algo.value_coef=0.5", "algo.entropy_coef=0.01", "algo.reward_scale=1.0", "algo.max_grad_norm=0.5",
            f"algo.normalize_advantages={str(normalize).lower()}", "algo.n_steps=8", "env.num_envs=4",
            "model.shared=false", "model.critic_hidden=[]")
    a2c, a2c_policy = learner_for("algo=a2c", *same, batch=batch)
    ppo, ppo_policy = learner_for("algo=ppo", *same, "algo.n_epochs=1", "algo.batch_size=32", batch=batch)
    start = params(a2c_policy)
    assert torch.equal(start, params(ppo_policy))
    a2c_terms, ppo_terms = a2c.update().terms, ppo.update().terms
    assert (params(a2c_policy) - start).abs().max() > 1e-3  # a real step
    # Up to rounding: the two losses sum in other orders, and Adam's first step, lr * g / (|g| + eps),
    # magnifies a gradient's last bits where g is near eps (a 1.2e-6 difference seen with torch's
    # threads set otherwise by an earlier test in the same process).
    torch.testing.assert_close(params(ppo_policy), params(a2c_policy), atol=1e-5, rtol=0)
    assert ppo_terms["gradient_steps"] == 1 and ppo_terms["clip_fraction"] == 0.0
    # (the policy losses' values differ, -A log pi against -A pi / pi_old; their gradients do not)
    for name in ("value_loss", "entropy", "grad_norm"):
        assert ppo_terms[name] == pytest.approx(a2c_terms[name], rel=1e-5, abs=1e-6), name


def test_target_kl_stops_the_epochs_and_says_so():
    batch = rollout()
    common = ("algo=ppo", "algo.n_steps=8", "env.num_envs=4", "algo.batch_size=8", "algo.n_epochs=5", "algo.lr=0.05")
    free, _ = learner_for(*common, batch=batch)
    terms = free.update().terms
    assert terms["gradient_steps"] == 20 and terms["epochs"] == 5  # 5 epochs x 4 minibatches
    assert terms["approx_kl"] > 0
    stopped, policy = learner_for(*common, "algo.target_kl=0.001", batch=batch)
    terms = stopped.update().terms
    # The first step's KL is 0 (the collecting policy); a later minibatch passes 1.5 x 0.001 and ends it.
    assert 1 <= terms["gradient_steps"] < 20 and terms["epochs"] <= 5
    assert math.isfinite(terms["approx_kl"])


def test_every_registered_algorithm_composes_validates_and_is_in_the_help():
    from rlgrad.algos import ALGORITHMS
    from rlgrad.config.compose import config_groups_help, group_options

    assert {"reinforce", "a2c", "nstep", "da2c", "ppo"} <= set(ALGORITHMS)
    helped = config_groups_help()
    for name, spec in ALGORITHMS.items():
        assert name in group_options("algo"), f"configs/algo/{name}.yaml is missing"
        config = load_config(compose_config(f"algo={name}"))
        assert type(config.algo) is spec.config and config.algo.name == name
        assert f"  {name} " in helped and spec.summary in helped


# ---- whole runs -----------------------------------------------------------------------------------
def test_a_ppo_run_logs_its_terms_and_learns_with_normalization(tmp_path):
    summary = train(compose_config(*SMOKE, "algo=ppo", "model.normalize_obs=true", "algo.normalize_reward=true",
                                   "algo.target_kl=0.05", "total_steps=1200", "log_every_steps=200"), tmp_path)
    assert summary["status"] == "completed"
    rows = read_csv(tmp_path / "metrics.csv")
    for column in ("approx_kl", "clip_fraction", "explained_variance", "gradient_steps", "epochs", "clip_range"):
        assert column in rows[0], column
    assert all(float(r["gradient_steps"]) >= 1 for r in rows)
    assert learning_rows(tmp_path / "metrics.csv")


@pytest.mark.slow
def test_the_ppo_cartpole_preset_solves_cartpole(tmp_path):
    # The zoo's CartPole settings (tuned/ppo_cartpole.yaml): 500 is reached well inside its 100k steps.
    summary = train(compose_config("algo=ppo", "stop_return=475", "progress=none", "seed=11",
                                   "eval.every_steps=10000", "eval.episodes=10"), tmp_path)
    assert summary["status"] == "solved", summary
