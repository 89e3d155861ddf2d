"""Algorithms differ in how they collect (whole episodes vs n steps), which returns they use and
how many gradient steps they take from one batch.

Each exposes ``collect() -> batch`` (no gradients), ``minibatches(batch)`` (the batches of its
gradient steps: the batch itself for one step) and ``losses(minibatch) -> dict of named terms``;
the learner owns the rest (backward, exchange, clip, optimizer step), the trainer logging,
evaluation and checkpoints. Importing this package registers every algorithm (``registry``).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, Protocol

from rlgrad.algos import a2c, ppo, reinforce  # noqa: F401  (each registers itself)
from rlgrad.algos.registry import ALGORITHMS, AlgorithmSpec, register
from rlgrad.errors import ConfigError

__all__ = ["ALGORITHMS", "Algorithm", "AlgorithmSpec", "make_algorithm", "register"]


class Algorithm(Protocol):
    """What a learner drives: ``collect() -> batch``, its ``minibatches``, their ``losses`` (or
    ``analytic_losses``, which write their gradients themselves), the
    batch's normalization ``statistics``, and the state a checkpoint keeps."""

    shared_terms: tuple[str, ...]  # loss terms averaged over the world before keep_going sees them
    statistics_first: tuple[str, ...]  # normalization statistics this batch joins before its update, not after

    def collect(self, max_episodes: int | None = None) -> Any: ...

    def minibatches(self, batch: Any, at_step: int, world: Any) -> Iterator[Any]: ...

    def losses(self, batch: Any) -> dict[str, Any]: ...

    def analytic_losses(self, batch: Any) -> dict[str, Any] | None: ...  # gradients already in .grad, or None

    def keep_going(self, shared: dict[str, float]) -> bool: ...

    def update_terms(self) -> dict[str, float]: ...

    def statistics(self, batch: Any) -> dict[str, Any]: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict | None, env_restored: bool) -> None: ...  # None: a checkpoint without it


def make_algorithm(cfg, policy, collector, run=None) -> Algorithm:
    """``cfg``: the algorithm's config; ``run``: the whole run's (PPO reads its seed and total_steps)."""
    spec = ALGORITHMS.get(cfg.name)
    if spec is None:
        raise ConfigError(f"unknown algo '{cfg.name}': choose one of {', '.join(sorted(ALGORITHMS))}")
    if spec.critic and not policy.has_critic:
        raise ConfigError(f"algo={cfg.name} needs a critic: use model=actor_critic (or model.critic=true)")
    if not spec.critic and policy.has_critic:
        raise ConfigError(f"algo={cfg.name} trains a policy-only network: use model=mlp (or model.critic=false)")
    return spec.make(cfg, policy, collector, run)
