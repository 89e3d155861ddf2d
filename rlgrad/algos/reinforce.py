"""REINFORCE: Monte Carlo policy gradient over whole episodes, ``-sum_t G_t * log pi(a_t|s_t)``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from rlgrad.algos.base import OneGradientStep
from rlgrad.algos.registry import AlgorithmSpec, register
from rlgrad.config.schema import AlgoConfig, key, need
from rlgrad.lazy import lazy_import

if TYPE_CHECKING:
    import torch

    from rlgrad import losses, returns
    from rlgrad.rollout import Collector, EpisodeBatch
else:  # composing a config imports this module: torch comes with the first update
    torch, losses, returns = lazy_import("torch"), lazy_import("rlgrad.losses"), lazy_import("rlgrad.returns")


@dataclass
class ReinforceConfig(AlgoConfig):
    """The book's CartPole settings."""

    lr: float = key(0.0009, "learning rate (> 0)", example="algo.lr=0.002")
    optimizer: str = key("adam", "adam | rmsprop", choices=("adam", "rmsprop"), example="algo.optimizer=rmsprop")
    max_grad_norm: float | None = key(None, "clip the global gradient norm to this; null: no clipping",
                                      example="algo.max_grad_norm=1.0")
    episodes_per_update: int = key(1, "whole episodes per update (rounded up to whole rounds of env.num_envs)",
                                   example="algo.episodes_per_update=4")
    returns: str = key("reward_to_go", "reward_to_go (discounted G_t from step t) | book (the book's "
                       "discount_rewards: gamma^t x the undiscounted reward-to-go, scaled to max 1)",
                       choices=("reward_to_go", "book"), example="algo.returns=book")
    normalize_returns: bool = key(False, "standardize G_t over the update's batch",
                                  example="algo.normalize_returns=true")

    def check(self, config) -> None:
        super().check(config)
        need(self.episodes_per_update >= 1, "algo.episodes_per_update", self.episodes_per_update, ">= 1")


class Reinforce(OneGradientStep):
    def __init__(self, cfg: ReinforceConfig, policy, collector: Collector, run=None):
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


register(AlgorithmSpec("reinforce", ReinforceConfig, Reinforce, critic=False,
                       summary="Monte Carlo policy gradient over whole episodes: -sum_t G_t log pi(a_t|s_t)"))
