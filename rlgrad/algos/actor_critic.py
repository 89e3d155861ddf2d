"""Advantage actor-critic (A2C) and n-step actor-critic: one algorithm, ``algo.n_steps`` apart.

Collect ``n_steps`` from each of ``env.num_envs`` envs, evaluate the whole rollout in one batched
forward, bootstrap from the critic where an episode did not terminate (truncations bootstrap from
the real final observation), GAE(lambda) advantages, then the combined actor + critic loss.
"""

from __future__ import annotations

import torch

from rlgrad import losses, returns
from rlgrad.config import ActorCriticConfig
from rlgrad.rollout import Collector, Rollout


class ActorCritic:
    def __init__(self, cfg: ActorCriticConfig, policy, collector: Collector):
        self.cfg = cfg
        self.policy = policy
        self.collector = collector
        # algo.normalize_reward: each env's discounted return so far (carried across rollouts).
        self.return_carry = torch.zeros(collector.num_envs) if collector is not None else None

    def collect(self, max_episodes: int | None = None) -> Rollout:
        """``n_steps`` steps of every env. An episode budget (``max_episodes``) cannot cut a
        rollout: episodes end anywhere in it, several at once, so the run stops after the update
        that reaches the budget, with the episodes that ended in that update's rollout."""
        return self.collector.collect(self.cfg.n_steps)

    def learning_rewards(self, batch: Rollout) -> torch.Tensor:
        """The rewards the critic learns: scaled by ``algo.reward_scale`` and, with
        ``algo.normalize_reward``, divided by the return's running std (logged returns stay raw)."""
        rewards = batch.rewards
        if self.policy.return_norm is not None:
            rewards = self.policy.return_norm.scale(rewards)
        return rewards * self.cfg.reward_scale

    def statistics(self, batch: Rollout) -> dict[str, torch.Tensor]:
        """The data this batch adds to the policy's normalization statistics (after the update)."""
        out = {}
        if self.policy.obs_norm is not None:
            out["obs_norm"] = batch.new_observations()
        if self.policy.return_norm is not None:
            running, self.return_carry = returns.running_discounted_returns(
                batch.rewards, batch.done, batch.valid, self.return_carry.to(batch.rewards), self.cfg.gamma)
            out["return_norm"] = running[batch.valid]
        return out

    def state_dict(self) -> dict:
        return {"return_carry": None if self.return_carry is None else self.return_carry.clone()}

    def load_state_dict(self, state: dict | None, env_restored: bool) -> None:
        """The carried returns belong to the episodes in progress: kept only if those go on."""
        carry = (state or {}).get("return_carry")
        if env_restored and carry is not None:
            self.return_carry = carry.clone()
        elif self.return_carry is not None:
            self.return_carry.zero_()

    def losses(self, batch: Rollout) -> dict[str, torch.Tensor]:
        T, N = batch.rewards.shape
        # One forward over obs[0..T]: the policy of the T acting rows, V of all T + 1 (V(obs[T]) bootstraps).
        dist, all_values = self.policy.evaluate_rollout(batch.obs.flatten(0, 1), T * N)
        all_values = all_values.view(T + 1, N)
        values = all_values[:T]
        log_probs = dist.log_prob(batch.actions.flatten(0, 1)).view(T, N)
        entropy = dist.entropy().view(T, N)
        next_values = all_values[1:].detach()
        advantages, targets = returns.gae(
            self.learning_rewards(batch), values.detach(), next_values, batch.terminated, batch.done,
            self.cfg.gamma, self.cfg.gae_lambda,
        )
        if self.cfg.normalize_advantages:
            mask = batch.valid
            mean = losses.masked_mean(advantages, mask)
            std = losses.masked_mean((advantages - mean) ** 2, mask).sqrt()
            advantages = (advantages - mean) / (std + 1e-8)
        return losses.actor_critic_loss(
            log_probs, entropy, values, targets, advantages,
            self.cfg.value_coef, self.cfg.entropy_coef, mask=batch.valid,
        )
