"""What the training loop counts and watches: its counters, the step schedule of its events, the
budget that ends it and the signals that stop it early. Plain state, no I/O beyond a log line."""

from __future__ import annotations

import logging
import signal
from dataclasses import dataclass
from typing import TYPE_CHECKING

from rlgrad.errors import STOP_SIGNALS

if TYPE_CHECKING:
    from rlgrad.config.schema import TrainConfig

log = logging.getLogger("rlgrad")


@dataclass
class Counters:
    env_steps: int = 0
    episodes: int = 0
    updates: int = 0
    evaluations: int = 0
    last_eval_step: int = -1
    wall_seconds: float = 0.0  # spent before this process started (resumed runs)
    eval_seconds: float = 0.0
    best_eval_return: float | None = None
    final_eval_return: float | None = None
    final_eval_std: float | None = None
    final_eval_length: float | None = None  # the mean episode length of the last evaluation
    solved_at_step: int | None = None
    solved_at_episode: int | None = None
    solved_at_seconds: float | None = None


class Schedule:
    """Events every N env steps (log, eval, checkpoint), derived from the step count alone, so a
    resumed run may be given a new schedule and nothing about it is saved."""

    def __init__(self, intervals: dict[str, int], step: int):
        self.intervals = intervals
        self.next = {name: self._after(name, step) for name in intervals}

    def _after(self, name: str, step: int) -> int | None:
        every = self.intervals[name]
        return (step // every + 1) * every if every else None

    def due(self, name: str, step: int) -> bool:
        """Whether ``name`` is due at ``step``; if so it is scheduled again after ``step``."""
        upcoming = self.next[name]
        if upcoming is None or step < upcoming:
            return False
        self.next[name] = self._after(name, step)
        return True


@dataclass(frozen=True)
class Budget:
    """``total_steps`` and ``total_episodes`` (None: no episode budget), counted over all workers:
    whichever is reached first ends the run. The loop stops after the update that reaches it; an
    update collecting whole episodes (REINFORCE) is told how many are left and collects no more."""

    steps: int
    episodes: int | None = None

    @classmethod
    def of(cls, config: TrainConfig) -> Budget:
        return cls(config.total_steps, config.total_episodes)

    def spent(self, steps: int, episodes: int) -> bool:
        return steps >= self.steps or (self.episodes is not None and episodes >= self.episodes)

    def episodes_left(self, episodes: int) -> int | None:
        return None if self.episodes is None else max(self.episodes - episodes, 0)

    def describe(self) -> str:
        """``step 500,000`` or ``step 500,000 or episode 500``: where the run ends, for train.log."""
        return f"step {self.steps:,}" + (f" or episode {self.episodes:,}" if self.episodes is not None else "")


class SignalWatch:
    """While inside: SIGINT / SIGTERM / SIGUSR2 (``STOP_SIGNALS``) are recorded (the loop stops after
    the current update); a second SIGINT raises KeyboardInterrupt at once. Outside the main thread
    it does nothing."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.previous: dict = {}

    def _handler(self, signum, _frame) -> None:
        if self.received is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt  # a second Ctrl-C: stop at once
        self.received = signum
        log.warning("%s received: finishing the current update, then saving", signal.Signals(signum).name)

    def __enter__(self) -> SignalWatch:
        try:
            for signum in STOP_SIGNALS:
                self.previous[signum] = signal.signal(signum, self._handler)
        except ValueError:  # not the main thread (some launchers): keep the default handlers
            pass
        return self

    def __exit__(self, *exc) -> None:
        for signum, old in self.previous.items():
            signal.signal(signum, old)
