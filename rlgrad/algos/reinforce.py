"""REINFORCE: Monte Carlo policy gradient over whole episodes, ``-sum_t G_t * log pi(a_t|s_t)``."""

from __future__ import annotations

import torch

from rlgrad import losses, returns
from rlgrad.config import ReinforceConfig
from rlgrad.rollout import Collector, EpisodeBatch


class Reinforce:
    def __init__(self, cfg: ReinforceConfig, policy, collector: Collector):
        self.cfg = cfg
        self.policy = policy
        self.collector = collector

    def collect(self, max_episodes: int | None = None) -> EpisodeBatch:
        """``episodes_per_update`` episodes (rounded up to whole rounds of the envs), at most
        ``max_episodes`` (what an episode budget leaves this process; 0: an empty batch)."""
        wanted = self.cfg.episodes_per_update if max_episodes is None else min(self.cfg.episodes_per_update,
                                                                               max_episodes)
        return self.collector.collect_episodes(wanted, max_episodes)

    def episode_returns(self, batch: EpisodeBatch) -> torch.Tensor:
        """The update's G_t, episode after episode, in the configured mode."""
        fn = returns.book_returns if self.cfg.returns == "book" else returns.reward_to_go
        g = torch.cat([fn(r, self.cfg.gamma) for r in batch.rewards])
        return returns.standardize(g) if self.cfg.normalize_returns else g

    def statistics(self, batch: EpisodeBatch) -> dict[str, torch.Tensor]:
        """The data this batch adds to the policy's normalization statistics (after the update)."""
        return {"obs_norm": batch.new_observations()} if self.policy.obs_norm is not None else {}

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict | None, env_restored: bool) -> None:
        """Nothing carries over between REINFORCE's updates: each holds whole episodes."""

    def losses(self, batch: EpisodeBatch) -> dict[str, torch.Tensor]:
        if not batch.rewards:  # a sync worker left no episode of the budget: it adds a zero gradient
            zero = sum(p.sum() for p in self.policy.parameters()) * 0.0
            return {"loss": zero, "policy_loss": zero.detach()}
        dist, _ = self.policy(torch.cat(batch.obs))
        log_probs = dist.log_prob(torch.cat(batch.actions))
        return losses.reinforce_loss(log_probs, self.episode_returns(batch), len(batch.rewards))
