"""Returns and advantages as pure functions of tensors: no env, no model, no state.

Conventions for rollouts of shape ``[T, N]`` (T steps of N envs):

- ``terminated[t]``: the episode truly ended after step t, so the next state's value is 0.
- ``done[t]``: the episode ended for any reason (terminated or truncated by a time limit); it stops
  the recursion, so nothing is learned across an episode boundary.
- ``next_values[t]``: V of the state reached by step t. For a truncated step this must be the value
  of the real final observation (not of the reset observation), so time limits bootstrap.
"""

from __future__ import annotations

import torch
from torch import Tensor


def reward_to_go(rewards: Tensor, gamma: float) -> Tensor:
    """Monte Carlo return of one episode, ``G_t = sum_k gamma^k r_{t+k}``.

    >>> reward_to_go(torch.tensor([1.0, 1.0, 1.0]), 0.9)
    tensor([2.7100, 1.9000, 1.0000])
    """
    if rewards.dim() != 1:
        raise ValueError(f"reward_to_go takes one episode, a 1-D tensor; got shape {tuple(rewards.shape)}")
    returns = torch.empty_like(rewards)
    running = torch.zeros((), dtype=rewards.dtype)
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = rewards[t] + gamma * running
        returns[t] = running
    return returns


def book_returns(rewards: Tensor, gamma: float) -> Tensor:
    """The book's ``discount_rewards`` for REINFORCE, reproduced.

    The book's CartPole listing feeds ``discount_rewards`` the flipped time-step counter
    ``[T, T-1, ..., 1]``, which for +1-per-step rewards is the undiscounted reward-to-go, multiplies
    it by ``gamma**t`` and divides by the maximum. We take the undiscounted reward-to-go of the real
    rewards (identical on CartPole) so the mode works on any env; we divide by the largest absolute
    value (identical when returns are positive) so negative rewards cannot flip the sign.

    >>> book_returns(torch.tensor([1.0, 1.0, 1.0]), 0.9)
    tensor([1.0000, 0.6000, 0.2700])
    """
    if rewards.dim() != 1:
        raise ValueError(f"book_returns takes one episode, a 1-D tensor; got shape {tuple(rewards.shape)}")
    undiscounted_to_go = torch.flip(torch.cumsum(torch.flip(rewards, (0,)), 0), (0,))
    discount = gamma ** torch.arange(rewards.shape[0], dtype=rewards.dtype)
    weighted = discount * undiscounted_to_go
    scale = weighted.abs().max().clamp_min(1e-8)
    return weighted / scale


def standardize(x: Tensor, eps: float = 1e-8) -> Tensor:
    """Zero mean, unit standard deviation (a single element is only centred)."""
    if x.numel() < 2:
        return x - x.mean()
    return (x - x.mean()) / (x.std() + eps)


def masked_moments(x: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    """The mean and (population) standard deviation of ``x`` over the rows where ``mask`` holds."""
    weights = mask.to(x.dtype)
    count = weights.sum().clamp_min(1.0)
    mean = (x * weights).sum() / count
    std = (((x - mean) ** 2) * weights).sum().div(count).sqrt()
    return mean, std


def masked_standardize(x: Tensor, mask: Tensor, eps: float = 1e-8) -> Tensor:
    """Zero mean, unit (population) standard deviation over the rows where ``mask`` holds (the
    autoreset rows of a rollout do not count); the other rows are shifted and scaled alike.

    >>> masked_standardize(torch.tensor([1.0, 3.0, 100.0]), torch.tensor([True, True, False]))[:2]
    tensor([-1.,  1.])
    """
    mean, std = masked_moments(x, mask)
    return (x - mean) / (std + eps)


def gae(
    rewards: Tensor,
    values: Tensor,
    next_values: Tensor,
    terminated: Tensor,
    done: Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[Tensor, Tensor]:
    """Generalized advantage estimation over a ``[T, N]`` rollout; returns ``(advantages, returns)``.

    ``delta_t = r_t + gamma * (1 - terminated_t) * next_values_t - values_t`` and
    ``A_t = delta_t + gamma * lambda * (1 - done_t) * A_{t+1}``; ``returns = A + values``.
    ``gae_lambda=1`` gives n-step returns bootstrapped from the last next value (Monte Carlo when
    the episode ends inside the rollout); ``gae_lambda=0`` gives one-step TD targets.

    >>> adv, ret = gae(torch.tensor([[1.0], [1.0]]), torch.zeros(2, 1), torch.tensor([[0.0], [10.0]]),
    ...                torch.zeros(2, 1), torch.zeros(2, 1), gamma=0.5, gae_lambda=1.0)
    >>> ret.squeeze(1)
    tensor([4., 6.])
    """
    shapes = {t.shape for t in (rewards, values, next_values, terminated, done)}
    if len(shapes) != 1 or rewards.dim() != 2:
        raise ValueError(f"gae takes [T, N] tensors of one shape; got {sorted(map(tuple, shapes))}")
    not_terminated = 1.0 - terminated.to(rewards.dtype)
    not_done = 1.0 - done.to(rewards.dtype)
    deltas = rewards + gamma * not_terminated * next_values - values
    decay = gamma * gae_lambda * not_done  # the same products as inside the loop, made at once
    advantages = torch.empty_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = deltas[t] + decay[t] * running
        advantages[t] = running
    return advantages, advantages + values


def running_discounted_returns(rewards: Tensor, done: Tensor, valid: Tensor, carry: Tensor,
                               gamma: float) -> tuple[Tensor, Tensor]:
    """The discounted return accumulated so far in each env, at every step: what
    ``algo.normalize_reward`` takes the standard deviation of (SB3's VecNormalize).

    ``R_t = gamma * R_{t-1} + r_t``, restarted at 0 after an episode ends; ``carry`` is each env's
    ``R`` before this rollout (``[N]``). Autoreset rows (``valid`` false) add nothing. Returns
    ``(R [T, N], the carry for the next rollout)``.

    >>> R, carry = running_discounted_returns(torch.tensor([[1.0], [1.0], [0.0], [2.0]]),
    ...     torch.tensor([[False], [True], [False], [False]]), torch.tensor([[True], [True], [False], [True]]),
    ...     torch.zeros(1), gamma=0.5)
    >>> R.squeeze(1).tolist(), carry.tolist()
    ([1.0, 1.5, 0.0, 2.0], [2.0])
    """
    out = torch.empty_like(rewards)
    running = carry.clone()
    not_done = 1.0 - done.to(rewards.dtype)
    valid = valid.to(rewards.dtype)
    for t in range(rewards.shape[0]):
        running = (gamma * running + rewards[t]) * valid[t] + running * (1.0 - valid[t])
        out[t] = running
        running = running * not_done[t]
    return out, running
