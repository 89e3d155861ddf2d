"""What an algorithm that takes one gradient step per batch leaves to its defaults."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any


class OneGradientStep:
    """One gradient step per collected batch, stopped by nothing (REINFORCE, A2C, n-step)."""

    shared_terms: tuple[str, ...] = ()
    statistics_first: tuple[str, ...] = ()  # statistics added before the update's first step, not after its last

    def minibatches(self, batch: Any, at_step: int = 0, world: Any = None) -> Iterator[Any]:
        yield batch

    def analytic_losses(self, batch: Any) -> dict[str, Any] | None:
        """The losses with their gradients already in the parameters' ``.grad``, or None:
        autograd backpropagates ``losses(batch)["loss"]`` (PPO's covered policies: rlgrad.analytic)."""
        return None

    def keep_going(self, shared: dict[str, float]) -> bool:
        return True

    def update_terms(self) -> dict[str, float]:
        """Terms the update logs beyond each step's losses (PPO: its epochs)."""
        return {}
