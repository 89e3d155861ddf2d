"""Process topology of a run. ``LocalWorld`` is the single-process case; distributed worlds
(torch.distributed) implement the same five operations."""

from __future__ import annotations


class LocalWorld:
    rank = 0
    size = 1
    is_main = True

    def sync_gradients(self, model) -> None:
        """Average gradients across processes (nothing to do alone)."""

    def gather_episodes(self, steps: int, returns: list, lengths: list):
        """Total env steps and every process's finished episodes."""
        return steps, returns, lengths

    def broadcast_flag(self, flag: bool) -> bool:
        """Rank 0's decision (for example "solved"), for every process."""
        return flag

    def any(self, flag: bool) -> bool:
        """True on every process if it is true on any (for example a received signal)."""
        return flag
