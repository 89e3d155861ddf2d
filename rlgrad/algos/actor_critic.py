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

    def collect(self) -> Rollout:
        return self.collector.collect(self.cfg.n_steps)

    def losses(self, batch: Rollout) -> dict[str, torch.Tensor]:
        T, N = batch.rewards.shape
        dist, values = self.policy(batch.obs[:T].flatten(0, 1))
        values = values.view(T, N)
        log_probs = dist.log_prob(batch.actions.flatten(0, 1)).view(T, N)
        entropy = dist.entropy().view(T, N)
        with torch.no_grad():
            last_values = self.policy.predict_values(batch.obs[T])
        next_values = torch.cat([values[1:].detach(), last_values.unsqueeze(0)])
        advantages, targets = returns.gae(
            batch.rewards * self.cfg.reward_scale, values.detach(), next_values, batch.terminated, batch.done,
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
