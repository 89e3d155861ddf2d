"""Algorithms differ only in how they collect (whole episodes vs n steps) and which returns they use.

Each exposes ``collect() -> batch`` (no gradients) and ``losses(batch) -> dict of named terms``;
the trainer owns the rest (optimizer step, logging, evaluation, checkpoints).
"""

from __future__ import annotations

from typing import Any, Protocol

import torch

from rlgrad.algos.actor_critic import ActorCritic
from rlgrad.algos.reinforce import Reinforce
from rlgrad.config import ActorCriticConfig, ReinforceConfig
from rlgrad.errors import ConfigError


class Algorithm(Protocol):
    """What a learner drives: ``collect() -> batch``, the batch's ``losses`` and its normalization
    ``statistics``, and the state a checkpoint keeps."""

    def collect(self, max_episodes: int | None = None) -> Any: ...

    def losses(self, batch: Any) -> dict[str, torch.Tensor]: ...

    def statistics(self, batch: Any) -> dict[str, torch.Tensor]: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict | None, env_restored: bool) -> None: ...  # None: a checkpoint without it


def make_algorithm(cfg, policy, collector) -> Algorithm:
    if isinstance(cfg, ReinforceConfig):
        if policy.has_critic:
            raise ConfigError("algo=reinforce trains a policy-only network: use model=mlp (or model.critic=false)")
        return Reinforce(cfg, policy, collector)
    if isinstance(cfg, ActorCriticConfig):
        if not policy.has_critic:
            raise ConfigError(f"algo={cfg.name} needs a critic: use model=actor_critic (or model.critic=true)")
        return ActorCritic(cfg, policy, collector)
    raise ConfigError(f"unknown algorithm config {type(cfg).__name__}")
