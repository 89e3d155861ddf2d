"""The processes of a run, as the learner and the trainer see them: a *world* of ``size`` ranks.

Four operations cross processes: :meth:`exchange` (once per gradient step: average the gradients, total
the env steps, gather the finished episodes, agree on a stop, add up normalization moments),
:meth:`broadcast_flag` (rank 0's decision after an evaluation), :meth:`gather` (every rank's
own state for rank 0's checkpoint) and :meth:`all_sum` (a tensor summed over the ranks). :class:`LocalWorld` is one
process; the world of sync runs (``rlgrad.parallel.sync_world.SyncWorld``) packs an exchange into one
sum over the ranks (torch.distributed's, or shared memory's on one machine).
"""

from __future__ import annotations

from typing import Protocol

import torch

from rlgrad.stats import UpdateStats


class World(Protocol):
    rank: int
    size: int
    is_main: bool

    def exchange(self, grad: torch.Tensor, local: UpdateStats,
                 summed: torch.Tensor | None = None) -> tuple[UpdateStats, torch.Tensor | None]:
        """Average the flat gradient ``grad`` in place; return ``local`` with the world's total steps,
        every rank's episodes and ``stop`` true if any rank asked to stop (the loss terms stay
        this rank's), and ``summed`` (float64) summed over the ranks (normalization moments)."""

    def broadcast_flag(self, flag: bool) -> bool:
        """Rank 0's ``flag``, on every rank."""

    def all_sum(self, tensor: torch.Tensor) -> torch.Tensor:
        """``tensor`` (float64) summed over the ranks, on every rank (PPO: every rank's rows of the
        rollout, each rank writing its own range)."""

    def gather(self, state: object) -> list | None:
        """Every rank's ``state`` (picklable), in rank order, on rank 0; None on the other ranks."""


class LocalWorld:
    rank = 0
    size = 1
    is_main = True

    def exchange(self, grad: torch.Tensor, local: UpdateStats,
                 summed: torch.Tensor | None = None) -> tuple[UpdateStats, torch.Tensor | None]:
        return local, summed

    def broadcast_flag(self, flag: bool) -> bool:
        return flag

    def all_sum(self, tensor: torch.Tensor) -> torch.Tensor:
        return tensor

    def gather(self, state: object) -> list | None:
        return [state]
