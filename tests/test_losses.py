"""Loss terms for fixed tiny batches, worked by hand."""

import math

import torch

from rlgrad.losses import actor_critic_loss, explained_variance, reinforce_loss

LOG_PROBS = torch.log(torch.tensor([0.5, 0.25]))


def test_reinforce_loss_one_episode():
    # -(2 * ln .5 + 1 * ln .25) = 2 ln 2 + 2 ln 2 = 4 ln 2
    terms = reinforce_loss(LOG_PROBS, torch.tensor([2.0, 1.0]), num_episodes=1)
    assert math.isclose(terms["loss"].item(), 4 * math.log(2), rel_tol=1e-6)


def test_reinforce_loss_averages_over_episodes():
    terms = reinforce_loss(LOG_PROBS, torch.tensor([2.0, 1.0]), num_episodes=2)
    assert math.isclose(terms["loss"].item(), 2 * math.log(2), rel_tol=1e-6)


def test_reinforce_loss_gradient_does_not_flow_into_returns():
    returns = torch.tensor([2.0, 1.0], requires_grad=True)
    log_probs = LOG_PROBS.clone().requires_grad_(True)
    reinforce_loss(log_probs, returns, 1)["loss"].backward()
    assert returns.grad is None
    torch.testing.assert_close(log_probs.grad, torch.tensor([-2.0, -1.0]))


def actor_critic_terms(mask=None):
    return actor_critic_loss(
        log_probs=LOG_PROBS, entropy=torch.tensor([0.6, 0.4]), values=torch.tensor([1.0, 2.0]),
        returns=torch.tensor([2.0, 1.0]), advantages=torch.tensor([1.0, -1.0]),
        value_coef=0.5, entropy_coef=0.01, mask=mask,
    )


def test_actor_critic_loss_terms():
    terms = actor_critic_terms()
    # policy: mean(-ln .5 * 1, -ln .25 * -1) = (0.6931 - 1.3863) / 2
    assert math.isclose(terms["policy_loss"].item(), -math.log(2) / 2, rel_tol=1e-6)
    assert math.isclose(terms["value_loss"].item(), 1.0, rel_tol=1e-6)  # mean(1^2, 1^2)
    assert math.isclose(terms["entropy"].item(), 0.5, rel_tol=1e-6)
    assert math.isclose(terms["loss"].item(), -math.log(2) / 2 + 0.5 - 0.005, rel_tol=1e-6)


def test_actor_critic_loss_mask_drops_reset_steps():
    terms = actor_critic_terms(mask=torch.tensor([True, False]))
    assert math.isclose(terms["loss"].item(), math.log(2) + 0.5 - 0.006, rel_tol=1e-6)


def test_actor_critic_advantage_is_detached():
    advantages = torch.tensor([1.0, -1.0], requires_grad=True)
    values = torch.tensor([1.0, 2.0], requires_grad=True)
    terms = actor_critic_loss(LOG_PROBS, torch.zeros(2), values, torch.tensor([2.0, 1.0]), advantages, 0.5, 0.0)
    terms["loss"].backward()
    assert advantages.grad is None
    # d/dV of 0.5 * mean((G - V)^2) = -(G - V) / 2
    torch.testing.assert_close(values.grad, torch.tensor([-0.5, 0.5]))


def test_explained_variance():
    returns = torch.tensor([1.0, 2.0, 3.0, 4.0])
    assert explained_variance(returns, returns).item() == 1.0
    assert math.isclose(explained_variance(torch.full((4,), 2.5), returns).item(), 0.0, abs_tol=1e-6)
    assert math.isnan(explained_variance(torch.zeros(3), torch.ones(3)).item())
    # constant returns of any count and value: nan, not a huge number from their rounding error
    for n in (1, 3, 7, 50, 199):
        for c in (0.1, 0.7, 3.3, -2.2):
            assert math.isnan(explained_variance(torch.randn(n), torch.full((n,), c)).item()), (n, c)
    mask = torch.tensor([True, True, False])  # and over the valid rows alone
    assert math.isnan(explained_variance(torch.zeros(3), torch.tensor([0.3, 0.3, 9.0]), mask).item())
    assert explained_variance(torch.tensor([1.0, 2.0, 0.0]), torch.tensor([1.0, 2.0, 9.0]), mask).item() == 1.0
