"""Progress output: a live bar on a terminal, plain log lines (at most one per few seconds) elsewhere.

The bar is one line that fits the terminal's width: when it does not, fields are dropped in a fixed
order (:data:`DROP_ORDER`), and the bar itself shrinks, never a number cut short. It is redrawn at
most ten times a second, and after every evaluation (so its ``eval`` field is the latest one).
"""

from __future__ import annotations

import math
import shutil
import sys
import time

# Least useful first: what goes when the terminal is narrow. The step count always stays.
DROP_ORDER = ("elapsed", "episodes", "sps", "remaining", "return", "eval")
MIN_BAR = 10
REDRAW_EVERY = 0.1


def _clock(seconds: float) -> str:
    seconds = int(max(seconds, 0))
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


def progress_fields(step: int, total: int, episodes: int, recent_return: float | None, sps: float,
                    eval_return: float | None, elapsed: float, total_episodes: int | None = None,
                    episodes_per_second: float = 0.0) -> dict[str, str]:
    """The bar's fields, by name (see :data:`DROP_ORDER`); with ``total_episodes`` the episode
    count is shown against it, and the time left is that of whichever budget ends first."""
    ret = "-" if recent_return is None or math.isnan(recent_return) else f"{recent_return:.1f}"
    remaining = (total - step) / sps if sps > 0 and step < total else 0.0
    episode_field = f"ep {episodes:,}"
    if total_episodes is not None:
        episode_field += f"/{total_episodes:,}"
        if episodes_per_second > 0:
            remaining = min(remaining, max(total_episodes - episodes, 0) / episodes_per_second)
    fields = {"steps": f"{min(step, total):,}/{total:,}", "episodes": episode_field,
              "return": f"return(100) {ret}", "eval": f"eval {eval_return:.1f}" if eval_return is not None else "",
              "sps": f"{sps:,.0f} steps/s", "elapsed": _clock(elapsed), "remaining": f"ETA {_clock(remaining)}"}
    return {k: v for k, v in fields.items() if v}


def fit_line(fields: dict[str, str], fraction: float, width: int) -> str:
    """``train [####....] 1,234/5,000  ep 12  ...`` in at most ``width`` columns: fields dropped in
    :data:`DROP_ORDER`, then the bar narrowed or left out; a field is whole or absent.

    >>> fit_line({"steps": "50/100", "eval": "eval 9.5"}, 0.5, 40)
    'train [#######........] 50/100  eval 9.5'
    >>> fit_line({"steps": "50/100", "eval": "eval 9.5"}, 0.5, 20)
    'train 50/100'
    """
    shown = dict(fields)
    order = [name for name in DROP_ORDER if name in shown]
    while True:
        text = "  ".join(shown.values())
        room = width - len("train ") - len(text) - 3  # "[" "]" and a space
        if room >= MIN_BAR or not order:
            break
        shown.pop(order.pop(0))
    if room >= MIN_BAR:
        filled = int(room * min(max(fraction, 0.0), 1.0))
        return f"train [{'#' * filled}{'.' * (room - filled)}] {text}"
    return f"train {text}"


class Progress:
    """A live bar on a terminal; plain log lines (at most one per ``every_seconds``) elsewhere."""

    def __init__(self, total_steps: int, mode: str = "auto", every_seconds: float = 5.0,
                 stream=None, total_episodes: int | None = None):
        self.stream = stream or sys.stdout
        if mode == "auto":
            mode = "bar" if self.stream.isatty() else "log"
        self.mode = mode
        self.total = total_steps
        self.total_episodes = total_episodes
        self.start_episodes: int | None = None  # the count at the first update shown (a resumed run's is not 0)
        self.every_seconds = every_seconds
        self.started = time.monotonic()
        self.last_draw = 0.0
        self.last_line = 0.0
        self.drawn = False

    def update(self, step: int, episodes: int, recent_return: float, sps: float, eval_return: float | None,
               force: bool = False) -> None:
        """Show the run's state; ``force``: now (after an evaluation), not at the next redraw."""
        now = time.monotonic()
        if self.start_episodes is None:
            self.start_episodes = episodes
        if self.mode == "bar":
            if not force and now - self.last_draw < REDRAW_EVERY:
                return
            self.last_draw = now
            fields = self.fields(step, episodes, recent_return, sps, eval_return, now)
            width = max(shutil.get_terminal_size((80, 24)).columns - 1, 20)  # the last column would wrap
            line = fit_line(fields, self.fraction(step, episodes), width)
            self.stream.write("\r" + line.ljust(width))
            self.stream.flush()
            self.drawn = True
        elif self.mode == "log" and (force or now - self.last_line >= self.every_seconds):
            self.last_line = now
            fields = self.fields(step, episodes, recent_return, sps, eval_return, now)
            fields["steps"] = f"step {step}/{self.total}"
            print("  ".join(v for k, v in fields.items() if k not in ("elapsed", "remaining")), file=self.stream,
                  flush=True)

    def fields(self, step: int, episodes: int, recent_return: float, sps: float, eval_return: float | None,
               now: float) -> dict[str, str]:
        elapsed = now - self.started
        rate = (episodes - (self.start_episodes or 0)) / elapsed if elapsed > 0 else 0.0
        return progress_fields(step, self.total, episodes, recent_return, sps, eval_return, elapsed,
                               self.total_episodes, rate)

    def fraction(self, step: int, episodes: int) -> float:
        """How much of the budget is spent: of the steps, or of the episodes where that is more."""
        done = step / self.total if self.total else 1.0
        if self.total_episodes:
            done = max(done, episodes / self.total_episodes)
        return done

    def close(self) -> None:
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = False
