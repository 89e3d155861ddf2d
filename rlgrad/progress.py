"""Progress output: a live bar on a terminal, plain log lines (at most one per few seconds) elsewhere."""

from __future__ import annotations

import math
import sys
import time


class Progress:
    """A live bar on a terminal; plain log lines (at most one per ``every_seconds``) elsewhere."""

    def __init__(self, total_steps: int, mode: str = "auto", start_step: int = 0, every_seconds: float = 5.0):
        if mode == "auto":
            mode = "bar" if sys.stdout.isatty() else "log"
        self.mode = mode
        self.total = total_steps
        self.every_seconds = every_seconds
        self.last_line = 0.0
        self.bar = None
        if mode == "bar":
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
            from rich.progress import Progress as RichProgress

            self.bar = RichProgress(
                TextColumn("[bold]train"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[info]}"),
                TimeElapsedColumn(), TimeRemainingColumn(), transient=False,
            )
            self.task = self.bar.add_task("train", total=total_steps, completed=start_step, info="")
            self.bar.start()

    def update(self, step: int, episodes: int, recent_return: float, sps: float, eval_return: float | None) -> None:
        ret = "-" if recent_return is None or math.isnan(recent_return) else f"{recent_return:.1f}"
        info = f"ep {episodes}  return(100) {ret}  {sps:,.0f} steps/s"
        if eval_return is not None:
            info += f"  eval {eval_return:.1f}"
        if self.bar is not None:
            self.bar.update(self.task, completed=min(step, self.total), info=info)
        elif self.mode == "log":
            now = time.monotonic()
            if now - self.last_line >= self.every_seconds:
                self.last_line = now
                print(f"step {step}/{self.total}  {info}", flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None
