"""Action distributions against torch.distributions, and the space -> distribution factory."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch.distributions import Independent, Normal

from rlgrad.distributions import (
    Categorical,
    CategoricalHead,
    DiagGaussian,
    GaussianHead,
    StateDependentGaussian,
    StateDependentGaussianHead,
    make_action_head,
)
from rlgrad.errors import ConfigError


def test_categorical_matches_torch():
    logits = torch.randn(5, 3)
    ours, ref = Categorical(logits), torch.distributions.Categorical(logits=logits)
    actions = torch.tensor([0, 1, 2, 1, 0])
    torch.testing.assert_close(ours.log_prob(actions), ref.log_prob(actions))
    torch.testing.assert_close(ours.entropy(), ref.entropy())
    torch.testing.assert_close(ours.mode(), logits.argmax(-1))


def test_categorical_normalizes_over_actions_not_batch():
    # The book's nn.Softmax(dim=0) normalized a (T, 2) batch over time; each row must sum to 1.
    probs = Categorical(torch.randn(7, 2)).probs
    torch.testing.assert_close(probs.sum(-1), torch.ones(7))


def test_categorical_zero_probability_is_finite():
    dist = Categorical(torch.tensor([[0.0, -1e4]]))
    assert torch.isfinite(dist.log_prob(torch.tensor([1]))).all()
    assert torch.isfinite(dist.entropy()).all()


def test_categorical_sample_frequencies():
    torch.manual_seed(0)
    probs = torch.tensor([0.2, 0.5, 0.3])
    dist = Categorical(probs.log().expand(40_000, 3))
    freq = torch.bincount(dist.sample(), minlength=3).float() / 40_000
    torch.testing.assert_close(freq, probs, atol=0.01, rtol=0)


def diagonal_gaussian():
    mean, log_std = torch.randn(4, 2), torch.randn(2)
    return DiagGaussian(mean, log_std), Normal(mean, log_std.exp().expand_as(mean)), mean


def state_dependent_gaussian():
    # gSDE: given features f, the action is N(mean, f^2 @ std^2 + floor) per action dimension.
    mean, features, log_std = torch.randn(4, 2), torch.randn(4, 3), torch.randn(3, 2)
    std = ((features**2) @ (log_std.exp() ** 2) + StateDependentGaussian.VARIANCE_FLOOR).sqrt()
    return StateDependentGaussian(mean, features, log_std), Normal(mean, std), mean


@pytest.mark.parametrize("make", [diagonal_gaussian, state_dependent_gaussian], ids=["diagonal", "state-dependent"])
def test_gaussians_match_torch(make):
    ours, normal, mean = make()
    ref = Independent(normal, 1)
    actions = torch.randn(4, 2)
    torch.testing.assert_close(ours.log_prob(actions), ref.log_prob(actions))
    torch.testing.assert_close(ours.entropy(), ref.entropy())
    torch.testing.assert_close(ours.mode(), mean)


def test_gaussian_sample_statistics():
    torch.manual_seed(0)
    dist = DiagGaussian(torch.full((50_000, 1), 2.0), torch.tensor([np.log(0.5)], dtype=torch.float32))
    samples = dist.sample()
    assert abs(samples.mean().item() - 2.0) < 0.01 and abs(samples.std().item() - 0.5) < 0.01


def test_held_noise_is_the_features_times_one_weight_matrix_per_env():
    torch.manual_seed(0)
    head = StateDependentGaussianHead(3, 2, log_std_init=np.log(0.5))
    features = torch.randn(5, 3)
    dist = head(features)
    weights = head.exploration_noise(5)
    assert weights.shape == (5, 3, 2)
    for i in range(5):  # env i's action noise is its row of features times its own matrix
        torch.testing.assert_close(dist.perturb(weights)[i] - dist.mean[i], features[i] @ weights[i])
    # Over many draws of the weights, the held noise has the distribution log_prob assumes.
    one_state = features[:1].expand(50_000, 3)
    samples = head(one_state).perturb(head.exploration_noise(50_000)) - dist.mean[:1]
    torch.testing.assert_close(samples.std(0), dist.log_std[0].exp(), atol=0.01, rtol=0.01)
    torch.testing.assert_close(samples.mean(0), torch.zeros(2), atol=0.01, rtol=0)


def test_the_state_dependent_log_std_trains_but_the_features_do_not_through_it():
    features = torch.randn(6, 3, requires_grad=True)
    head = StateDependentGaussianHead(3, 1, log_std_init=-1.0)
    dist = head(features)
    dist.entropy().sum().backward()  # the entropy depends on the noise scale alone
    assert head.log_std.grad is not None and head.log_std.grad.abs().sum() > 0
    assert features.grad is None or features.grad.abs().sum() == 0


def test_factory_maps_spaces():
    assert isinstance(make_action_head(gym.spaces.Discrete(3), 8), CategoricalHead)
    head = make_action_head(gym.spaces.Box(-1, 1, (2,)), 8, log_std_init=-0.5)
    assert isinstance(head, GaussianHead)
    torch.testing.assert_close(head.log_std.data, torch.full((2,), -0.5))


def test_factory_gives_the_state_dependent_head_for_sde_and_refuses_it_for_discrete_actions():
    head = make_action_head(gym.spaces.Box(-1, 1, (2,)), 8, log_std_init=-2.0, sde=True)
    assert isinstance(head, StateDependentGaussianHead)
    torch.testing.assert_close(head.log_std.data, torch.full((8, 2), -2.0))  # one per noise weight
    with pytest.raises(ConfigError, match=r"model.sde=true needs a continuous \(Box\) action space.*drop model.sde"):
        make_action_head(gym.spaces.Discrete(3), 8, sde=True)


@pytest.mark.parametrize("space", [
    gym.spaces.MultiDiscrete([2, 3]),
    gym.spaces.Dict({"a": gym.spaces.Discrete(2)}),
    gym.spaces.Box(-1, 1, (2, 2)),
])
def test_factory_refuses_other_spaces(space):
    with pytest.raises(ConfigError, match="unsupported action space"):
        make_action_head(space, 8)
