"""Advantage actor-critic (A2C) and n-step actor-critic: one algorithm, ``algo.n_steps`` apart.

Collect ``n_steps`` from each of ``env.num_envs`` envs, evaluate the whole rollout in one batched
forward, bootstrap from the critic where an episode did not terminate (truncations bootstrap from
the real final observation), GAE(lambda) advantages, then the combined actor + critic loss.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from rlgrad.algos.base import OneGradientStep
from rlgrad.algos.registry import AlgorithmSpec, register
from rlgrad.config.schema import AlgoConfig, key, need
from rlgrad.errors import ConfigError
from rlgrad.lazy import lazy_import

if TYPE_CHECKING:
    import torch

    from rlgrad import losses, returns
    from rlgrad.rollout import Collector, Rollout
else:  # composing a config imports this module: torch comes with the first update
    torch, losses, returns = lazy_import("torch"), lazy_import("rlgrad.losses"), lazy_import("rlgrad.returns")


@dataclass
class ActorCriticConfig(AlgoConfig):
    """A2C's keys (n-step and PPO share them); the defaults are tuned for time-to-solve on CartPole-v1."""

    n_steps: int = key(5, "steps per env between updates (1: fully online)", example="algo.n_steps=20")
    gae_lambda: float = key(0.95, "GAE(lambda): 1 gives plain n-step returns, 0 one-step TD",
                            example="algo.gae_lambda=1.0")
    value_coef: float = key(0.5, "weight of the critic's loss", example="algo.value_coef=0.25")
    entropy_coef: float = key(0.0, "weight of the entropy bonus", example="algo.entropy_coef=0.01")
    normalize_advantages: bool = key(False, "standardize the advantages over the update's valid rows",
                                     example="algo.normalize_advantages=true")
    reward_scale: float = key(0.1, "rewards are multiplied by it for learning (logged returns stay raw)",
                              example="algo.reward_scale=1.0")
    normalize_reward: bool = key(False, "divide rewards (for learning) by the running std of the discounted return, "
                                 "clipped to +-reward_clip: SB3's VecNormalize(norm_reward=True)",
                                 example="algo.normalize_reward=true algo.reward_scale=1.0")
    reward_clip: float = key(10.0, "the clip of normalize_reward's scaled rewards",
                             example="algo.normalize_reward=true algo.reward_clip=5")
    reward_stats_first: bool = key(False, "normalize_reward: add each rollout's discounted returns to the statistics "
                                   "before its rewards are scaled (VecNormalize's order: the first rollout is scaled "
                                   "by its own returns instead of not at all); false: after its update",
                                   example="algo.normalize_reward=true algo.reward_stats_first=true")

    def check(self, config) -> None:
        super().check(config)
        need(self.n_steps >= 1, "algo.n_steps", self.n_steps, ">= 1 (1 is fully online)")
        need(0 <= self.gae_lambda <= 1, "algo.gae_lambda", self.gae_lambda, "in [0, 1]")
        need(self.value_coef >= 0, "algo.value_coef", self.value_coef, ">= 0")
        need(self.entropy_coef >= 0, "algo.entropy_coef", self.entropy_coef, ">= 0")
        need(self.reward_scale > 0, "algo.reward_scale", self.reward_scale, "> 0")
        need(self.reward_clip > 0, "algo.reward_clip", self.reward_clip, "> 0")
        if self.reward_stats_first and not self.normalize_reward:
            raise ConfigError("algo.reward_stats_first=true orders the statistics of algo.normalize_reward, which is "
                              "off: set algo.normalize_reward=true too, or drop algo.reward_stats_first")

    def reward_normalization(self) -> float | None:
        return self.reward_clip if self.normalize_reward else None


@dataclass
class DA2CConfig(ActorCriticConfig):
    """``algo=da2c``: A2C with a parallel layout. ``algo.workers`` / ``algo.mode`` are the first
    version's names of ``parallel.workers`` / ``parallel.mode``, kept so its commands still work."""

    workers: int | None = key(None, "alias of parallel.workers", example="algo.workers=4")
    mode: str | None = key(None, "alias of parallel.mode", choices=("none", "sync", "async"), example="algo.mode=async")

    def settle(self, config) -> None:
        """The aliases win over parallel.*, then mirror what the run uses."""
        if self.workers is not None:
            need(self.workers >= 1, "algo.workers", self.workers, ">= 1 (for example algo.workers=2)")
            config.parallel.workers = self.workers
        if self.mode is not None and self.mode != config.parallel.mode:
            config.parallel.mode = self.mode
            if self.mode != "sync":  # the layout's own setting, as parallel=async would have brought it
                config.parallel.lr_scaling = "none"
        self.workers, self.mode = config.parallel.workers, config.parallel.mode


class ActorCritic(OneGradientStep):
    def __init__(self, cfg: ActorCriticConfig, policy, collector: Collector, run=None):
        self.cfg = cfg
        self.policy = policy
        self.collector = collector
        # algo.normalize_reward: each env's discounted return so far (carried across rollouts).
        self.return_carry = torch.zeros(collector.num_envs) if collector is not None else None
        self.statistics_first = ("return_norm",) if cfg.normalize_reward and cfg.reward_stats_first else ()
        self.record_terms = False  # the rollout's log-probs and values kept while acting (PPO sets it)

    def collect(self, max_episodes: int | None = None) -> Rollout:
        """``n_steps`` steps of every env. An episode budget (``max_episodes``) cannot cut a
        rollout: episodes end anywhere in it, several at once, so the run stops after the update
        that reaches the budget, with the episodes that ended in that update's rollout."""
        return self.collector.collect(self.cfg.n_steps, record_terms=self.record_terms)

    def learning_rewards(self, batch: Rollout) -> torch.Tensor:
        """The rewards the critic learns: scaled by ``algo.reward_scale`` and, with
        ``algo.normalize_reward``, divided by the return's running std (logged returns stay raw)."""
        rewards = batch.rewards
        if self.policy.return_norm is not None:
            rewards = self.policy.return_norm.scale(rewards)
        return rewards * self.cfg.reward_scale

    def statistics(self, batch: Rollout) -> dict[str, torch.Tensor]:
        """The data this batch adds to the policy's normalization statistics (after the update, or
        before it for the names in ``statistics_first``)."""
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

    def evaluate(self, batch: Rollout):
        """One forward over obs[0..T]: the policy of the T x N acting rows and V of all (T + 1) x N
        rows (V(obs[T]) bootstraps); a recurrent policy replays each env's sequence from the state
        the rollout started with."""
        T, N = batch.rewards.shape
        if self.policy.recurrent:
            return self.policy.evaluate_sequences(batch.obs, batch.starts, batch.initial_state, T)
        return self.policy.evaluate_rollout(batch.obs.flatten(0, 1), T * N)

    def losses(self, batch: Rollout) -> dict[str, torch.Tensor]:
        T, N = batch.rewards.shape
        dist, all_values = self.evaluate(batch)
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
            advantages = returns.masked_standardize(advantages, batch.valid)
        return losses.actor_critic_loss(
            log_probs, entropy, values, targets, advantages,
            self.cfg.value_coef, self.cfg.entropy_coef, mask=batch.valid,
        )


register(AlgorithmSpec("a2c", ActorCriticConfig, ActorCritic, critic=True, recurrent=True,
                       summary="advantage actor-critic: n_steps x num_envs rollouts, GAE, actor + critic loss"))
register(AlgorithmSpec("nstep", ActorCriticConfig, ActorCritic, critic=True, recurrent=True,
                       summary="n-step actor-critic: A2C's update every n_steps, plain n-step returns (gae_lambda 1)"))
register(AlgorithmSpec("da2c", DA2CConfig, ActorCritic, critic=True, recurrent=True,
                       summary="distributed A2C: A2C run by parallel.workers processes (parallel=sync by default)"))
