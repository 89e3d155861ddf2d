"""Action distributions against torch.distributions, and the space -> distribution factory."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch.distributions import Independent, Normal

from rlgrad.distributions import Categorical, CategoricalHead, DiagGaussian, GaussianHead, make_action_head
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


def test_gaussian_matches_torch():
    mean, log_std = torch.randn(4, 2), torch.randn(2)
    ours = DiagGaussian(mean, log_std)
    ref = Independent(Normal(mean, log_std.exp().expand_as(mean)), 1)
    actions = torch.randn(4, 2)
    torch.testing.assert_close(ours.log_prob(actions), ref.log_prob(actions))
    torch.testing.assert_close(ours.entropy(), ref.entropy())
    torch.testing.assert_close(ours.mode(), mean)


def test_gaussian_sample_statistics():
    torch.manual_seed(0)
    dist = DiagGaussian(torch.full((50_000, 1), 2.0), torch.tensor([np.log(0.5)], dtype=torch.float32))
    samples = dist.sample()
    assert abs(samples.mean().item() - 2.0) < 0.01 and abs(samples.std().item() - 0.5) < 0.01


def test_factory_maps_spaces():
    assert isinstance(make_action_head(gym.spaces.Discrete(3), 8), CategoricalHead)
    head = make_action_head(gym.spaces.Box(-1, 1, (2,)), 8, log_std_init=-0.5)
    assert isinstance(head, GaussianHead)
    torch.testing.assert_close(head.log_std.data, torch.full((2,), -0.5))


@pytest.mark.parametrize("space", [
    gym.spaces.MultiDiscrete([2, 3]),
    gym.spaces.Dict({"a": gym.spaces.Discrete(2)}),
    gym.spaces.Box(-1, 1, (2, 2)),
])
def test_factory_refuses_other_spaces(space):
    with pytest.raises(ConfigError, match="unsupported action space"):
        make_action_head(space, 8)
