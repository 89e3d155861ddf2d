"""Loss terms as pure functions: tensors in, a dict of named scalar terms out.

Every dict holds ``loss`` (what is minimized) plus the terms it is made of; the trainer logs each
under ``losses/<name>``. ``mask`` marks the samples that are real transitions (gymnasium's
next-step autoreset inserts one reset step per finished episode, which must not be learned from).
"""

from __future__ import annotations

import torch
from torch import Tensor


def masked_mean(x: Tensor, mask: Tensor | None) -> Tensor:
    if mask is None:
        return x.mean()
    mask = mask.to(x.dtype)
    return (x * mask).sum() / mask.sum().clamp_min(1.0)


def reinforce_loss(log_probs: Tensor, returns: Tensor, num_episodes: int) -> dict[str, Tensor]:
    """``-sum_t G_t * log pi(a_t|s_t)`` summed over each episode, averaged over episodes.

    >>> reinforce_loss(torch.log(torch.tensor([0.5, 0.25])), torch.tensor([2.0, 1.0]), 1)["loss"]
    tensor(2.7726)
    """
    policy_loss = -(returns.detach() * log_probs).sum() / max(num_episodes, 1)
    return {"loss": policy_loss, "policy_loss": policy_loss.detach()}


def actor_critic_loss(
    log_probs: Tensor,
    entropy: Tensor,
    values: Tensor,
    returns: Tensor,
    advantages: Tensor,
    value_coef: float,
    entropy_coef: float,
    mask: Tensor | None = None,
) -> dict[str, Tensor]:
    """A2C: actor ``-log pi(a|s) * A`` (A detached), critic ``(G - V(s))^2``, entropy bonus.

    ``loss = policy_loss + value_coef * value_loss - entropy_coef * entropy``.
    """
    weights = mean_weights(mask, log_probs)  # once: every term below is a mean over the same rows
    policy_loss = (-log_probs * advantages.detach() * weights).sum()
    value_loss = ((returns.detach() - values) ** 2 * weights).sum()
    mean_entropy = (entropy * weights).sum()
    loss = policy_loss + value_coef * value_loss - entropy_coef * mean_entropy
    return {
        "loss": loss,
        "policy_loss": policy_loss.detach(),
        "value_loss": value_loss.detach(),
        "entropy": mean_entropy.detach(),
        "explained_variance": explained_variance(values.detach(), returns.detach(), weights=weights),
    }


def mean_weights(mask: Tensor | None, like: Tensor) -> Tensor:
    """Weights whose weighted sum is :func:`masked_mean`: ``mask / count`` (uniform without a mask)."""
    if mask is None:
        return torch.full_like(like, 1.0 / max(like.numel(), 1))
    mask = mask.to(like.dtype)
    return mask / mask.sum().clamp_min(1.0)


def explained_variance(values: Tensor, returns: Tensor, mask: Tensor | None = None,
                       weights: Tensor | None = None) -> Tensor:
    """``1 - Var[G - V] / Var[G]``: 1 is a perfect critic, 0 no better than a constant; over the
    rows of ``mask`` (or with :func:`mean_weights` already made from it).

    >>> explained_variance(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([1.0, 2.0, 3.0]))
    tensor(1.)
    """
    if weights is None:
        weights = mean_weights(mask, returns)

    def variance(x: Tensor) -> Tensor:
        return ((x - (x * weights).sum()) ** 2 * weights).sum()

    var_returns = variance(returns)
    # Constant returns leave rounding error, not zero: below float precision of their magnitude
    # they count as constant (nan), where a tiny divisor would make a huge number.
    if var_returns <= torch.finfo(returns.dtype).eps * (returns ** 2 * weights).sum():
        return returns.new_tensor(float("nan"))
    return 1.0 - variance(returns - values) / var_returns


def ppo_loss(
    log_probs: Tensor,
    old_log_probs: Tensor,
    entropy: Tensor,
    values: Tensor,
    old_values: Tensor,
    returns: Tensor,
    advantages: Tensor,
    weights: Tensor,
    clip_range: float,
    clip_range_vf: float | None,
    value_coef: float,
    entropy_coef: float,
) -> dict[str, Tensor]:
    """PPO's clipped surrogate (Schulman et al. 2017, eq. 7) with A2C's critic and entropy terms.

    ``ratio = pi(a|s) / pi_old(a|s)``; actor ``max(-A * ratio, -A * clip(ratio, 1 - eps, 1 + eps))``;
    critic ``(G - V)^2``, with ``clip_range_vf`` on the prediction ``V_old + clip(V - V_old)``
    (Stable-Baselines3's form); every term is ``sum(term * weights)`` (weights: a mean over the
    minibatch's valid rows). Logged beside them: ``approx_kl``, the low-variance estimator
    ``(ratio - 1) - log ratio`` (Schulman's "Approximating KL divergence"), and ``clip_fraction``.

    With the ratio at 1 and nothing clipped the gradient is A2C's (:func:`actor_critic_loss`).

    >>> one = torch.tensor([1.0])
    >>> terms = ppo_loss(torch.log(one * 0.5), torch.log(one * 0.25), one, one, one, one * 2, one, one,
    ...                  0.2, None, 0.5, 0.0)
    >>> float(terms["policy_loss"]), float(terms["clip_fraction"])  # ratio 2 clipped to 1.2
    (-1.2000000476837158, 1.0)
    """
    log_ratio = log_probs - old_log_probs.detach()
    ratio = log_ratio.exp()
    advantages = advantages.detach()
    unclipped, clipped = -advantages * ratio, -advantages * ratio.clamp(1.0 - clip_range, 1.0 + clip_range)
    surrogate = torch.max(unclipped, clipped)
    policy_loss = (surrogate * weights).sum()
    predicted = values
    if clip_range_vf is not None:
        old = old_values.detach()
        predicted = old + (values - old).clamp(-clip_range_vf, clip_range_vf)
    residual = returns.detach() - predicted
    value_loss = (residual ** 2 * weights).sum()
    mean_entropy = (entropy * weights).sum()
    loss = policy_loss + value_coef * value_loss - entropy_coef * mean_entropy
    with torch.no_grad():
        approx_kl = (((ratio - 1.0) - log_ratio) * weights).sum()
        clip_fraction = (((ratio - 1.0).abs() > clip_range).to(weights.dtype) * weights).sum()
    return {
        "loss": loss,
        "policy_loss": policy_loss.detach(),
        "value_loss": value_loss.detach(),
        "entropy": mean_entropy.detach(),
        "approx_kl": approx_kl,
        "clip_fraction": clip_fraction,
    }
