"""PPO's gradients by hand (rlgrad.analytic) against autograd's, for every policy shape they cover."""

import gymnasium as gym
import pytest
import torch
from test_ppo import learner_for, params, rollout

from conftest import SMOKE, compose_config
from rlgrad import losses
from rlgrad.analytic import AnalyticPPO
from rlgrad.build import build_optimizer, build_policy, seed_everything
from rlgrad.config.validate import load_config

DISCRETE = (gym.spaces.Box(-1.0, 1.0, (4,)), gym.spaces.Discrete(3))
CONTINUOUS = (gym.spaces.Box(-1.0, 1.0, (5,)), gym.spaces.Box(-1.0, 1.0, (2,)))

COVERED = [  # (spaces, overrides): the PPO default and the other shapes the analytic path takes
    (DISCRETE, ()),  # separate 64-64 tanh networks, linear heads
    (DISCRETE, ("model.activation=relu", "model.hidden=[32,16]")),
    (DISCRETE, ("model.shared=true", "model.critic_hidden=[16]")),  # one trunk, the critic's own layer
    (DISCRETE, ("model.shared=true", "model.critic_hidden=[]", "model.detach_critic=true")),
    (CONTINUOUS, ("model.normalize_obs=true", "model.log_std_init=-0.5")),
    (CONTINUOUS, ("model.shared=true", "model.activation=relu")),
    ((gym.spaces.Box(0, 255, (12,), dtype="uint8"), gym.spaces.Discrete(3)), ()),  # flattened frames, as bytes
]


def policy_for(spaces, *overrides):
    config = load_config(compose_config(*SMOKE, "algo=ppo", *overrides))
    seed_everything(0)
    policy = build_policy(config.model, *spaces, config.algo)
    return policy, build_optimizer(config.algo, policy.parameters())


def minibatch(policy, obs_space, rows=48):
    """Rows whose ratios fall on both sides of the clip range, some weights 0 (autoreset rows)."""
    g = torch.Generator().manual_seed(1)
    if obs_space.dtype == "uint8":  # the policy scales them to [0, 1] itself
        obs = torch.randint(0, 256, (rows, obs_space.shape[0]), generator=g, dtype=torch.uint8)
    else:
        obs = torch.randn(rows, obs_space.shape[0], generator=g) * 2
    if policy.obs_norm is not None:  # statistics away from 0 and 1
        policy.obs_norm.mean.fill_(0.3)
        policy.obs_norm.var.fill_(2.0)
    with torch.no_grad():
        dist, values = policy(obs)
        actions = dist.sample(g)
        old_log_probs = dist.log_prob(actions) + 0.4 * torch.randn(rows, generator=g)
    weights = torch.rand(rows, generator=g)
    weights[::7] = 0.0
    return dict(obs=obs, actions=actions, old_log_probs=old_log_probs,
                old_values=values + 0.3 * torch.randn(rows, generator=g), targets=torch.randn(rows, generator=g),
                advantages=torch.randn(rows, generator=g), weights=weights / weights.sum())


def autograd_terms(policy, optimizer, b, clip_vf, entropy_coef):
    optimizer.zero_grad()
    dist, values = policy(b["obs"])
    terms = losses.ppo_loss(dist.log_prob(b["actions"]), b["old_log_probs"], dist.entropy(), values, b["old_values"],
                            b["targets"], b["advantages"], b["weights"], 0.2, clip_vf, 0.5, entropy_coef)
    terms["loss"].backward()
    return {k: v.detach() for k, v in terms.items()}, optimizer.grad.clone()


@pytest.mark.parametrize("spaces,overrides", COVERED)
@pytest.mark.parametrize("clip_vf,entropy_coef", [(None, 0.05), (0.1, 0.05), (None, 0.0)])  # 0.0: its own branch
def test_the_hand_written_gradient_is_autograds(spaces, overrides, clip_vf, entropy_coef):
    policy, optimizer = policy_for(spaces, *overrides)
    analytic = AnalyticPPO.for_policy(policy)
    assert analytic is not None
    b = minibatch(policy, spaces[0])
    expected, expected_grad = autograd_terms(policy, optimizer, b, clip_vf, entropy_coef)
    assert 0.0 < float(expected["clip_fraction"]) < 1.0  # both branches of the surrogate are exercised
    optimizer.grad.fill_(123.0)  # overwritten, not added to
    got = analytic(b["obs"], b["actions"], b["old_log_probs"], b["old_values"], b["targets"], b["advantages"],
                   b["weights"], 0.2, clip_vf, 0.5, entropy_coef)
    for name, value in expected.items():  # the same forward, the same terms
        torch.testing.assert_close(torch.tensor(got[name]), value, rtol=1e-6, atol=1e-7, msg=name)
    assert expected_grad.abs().min() < expected_grad.abs().max()  # a real gradient
    torch.testing.assert_close(optimizer.grad, expected_grad, rtol=1e-5, atol=1e-7)
    for p in policy.parameters():  # still the optimizer's views: the step reads what was written
        assert p.grad.data_ptr() >= optimizer.grad.data_ptr()


@pytest.mark.parametrize("spaces,overrides", [
    (CONTINUOUS, ("model.sde=true",)),  # gSDE's state-dependent noise
    (DISCRETE, ("model.recurrent=gru", "model.hidden=[]")),
    (DISCRETE, ("model.activation=elu",)),
    (DISCRETE, ("model.critic_activation=tanh", "model.shared=true")),
    ((gym.spaces.Box(0, 255, (10, 10, 3), dtype="uint8"), gym.spaces.Discrete(3)), ()),  # a CNN
])
def test_other_policies_are_left_to_autograd(spaces, overrides):
    policy, _ = policy_for(spaces, *overrides)
    assert AnalyticPPO.for_policy(policy) is None


def test_a_ppo_update_by_hand_takes_autograds_steps():
    # Three epochs of minibatches through the learner (clipping, value clipping, advantage
    # normalization, global gradient clipping, Adam): the same parameters up to rounding.
    batch = rollout()
    common = ("algo=ppo", "algo.n_steps=8", "env.num_envs=4", "algo.batch_size=8", "algo.n_epochs=3", "algo.lr=0.01",
              "algo.clip_range_vf=0.2", "algo.entropy_coef=0.01", "algo.max_grad_norm=0.5")
    by_hand, hand_policy = learner_for(*common, batch=batch)
    by_autograd, autograd_policy = learner_for(*common, "algo.analytic_gradients=false", batch=batch)
    assert by_hand.agent.algorithm.analytic is not None and by_autograd.agent.algorithm.analytic is None
    start = params(hand_policy)
    hand_terms, autograd_terms = by_hand.update().terms, by_autograd.update().terms
    assert (params(hand_policy) - start).abs().max() > 1e-3 and hand_terms["gradient_steps"] == 12
    torch.testing.assert_close(params(hand_policy), params(autograd_policy), atol=1e-5, rtol=0)
    for name in ("loss", "value_loss", "clip_fraction", "approx_kl", "grad_norm"):
        assert hand_terms[name] == pytest.approx(autograd_terms[name], rel=1e-4, abs=1e-6), name
