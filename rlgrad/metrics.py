"""The metric sink: ``metrics.csv``, ``eval.csv`` and TensorBoard (same tags), plus progress output.

Only one process of a run (rank 0) creates a sink. CSV rows are flushed as they are written so a
crash loses nothing already logged; on resume, rows past the checkpoint's step are dropped (the
resumed run writes them again) and TensorBoard purges its events past that step.
"""

from __future__ import annotations

import csv
import logging
import math
import sys
import time
from pathlib import Path

from rlgrad.rundir import EVAL, METRICS, TENSORBOARD

log = logging.getLogger("rlgrad")

# metrics.csv column -> TensorBoard tag (CleanRL's namespaced tags).
TAGS = {
    "episode_return": "charts/episodic_return",
    "episode_length": "charts/episodic_length",
    "sps": "charts/sps",
    "episode": "charts/episodes",
}
EVAL_COLUMNS = ["step", "return_mean", "return_std", "episodes"]
WALL_COLUMNS = ("sps", "wall_seconds")  # the only columns that differ between identical runs


def tag_for(column: str) -> str:
    return TAGS.get(column, f"losses/{column}")


def _truncate_csv(path: Path, max_step: int) -> list[str] | None:
    """Keep the header and rows with step <= max_step; returns the header (None: no file)."""
    if not path.exists():
        return None
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return None
    header, body = rows[0], [r for r in rows[1:] if r and float(r[0]) <= max_step]
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(body)
    tmp.replace(path)
    return header


class MetricSink:
    """The run's metric files. The TensorBoard writer is made at the first value it gets (its
    import and event file cost start-up time a short run should not pay before its first step)."""

    def __init__(self, run_dir: Path, resume_step: int | None = None, tensorboard: bool = True):
        self.run_dir = Path(run_dir)
        self.metrics_path = self.run_dir / METRICS
        self.eval_path = self.run_dir / EVAL
        self.header: list[str] | None = None
        self.eval_header: list[str] | None = None
        if resume_step is not None:
            self.header = _truncate_csv(self.metrics_path, resume_step)
            self.eval_header = _truncate_csv(self.eval_path, resume_step)
        else:
            for path in (self.metrics_path, self.eval_path):
                path.unlink(missing_ok=True)
        self.tensorboard = tensorboard
        # Events logged after the checkpoint (step > resume_step) are dropped, as the CSV rows are.
        self.purge_step = None if resume_step is None else resume_step + 1
        self._writer = None

    @property
    def writer(self):
        if self._writer is None and self.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(self.run_dir / TENSORBOARD), purge_step=self.purge_step)
        return self._writer

    def _append(self, path: Path, header: list[str], row: dict) -> None:
        new = not path.exists()
        with path.open("a", newline="") as f:
            writer = csv.writer(f)
            if new:
                writer.writerow(header)
            writer.writerow([_format(row.get(k)) for k in header])

    def log(self, row: dict) -> None:
        """One metrics.csv row (``step`` first); the header is fixed by the first row."""
        if self.header is None:
            self.header = list(row)
        self._append(self.metrics_path, self.header, row)
        if self.writer is not None:
            step = int(row["step"])
            for key, value in row.items():
                if key not in ("step", "wall_seconds", "update") and _finite(value):
                    self.writer.add_scalar(tag_for(key), value, step)

    def log_eval(self, step: int, return_mean: float, return_std: float, episodes: int) -> None:
        row = {"step": step, "return_mean": return_mean, "return_std": return_std, "episodes": episodes}
        self._append(self.eval_path, self.eval_header or EVAL_COLUMNS, row)
        if self.writer is not None:
            self.writer.add_scalar("eval/return_mean", return_mean, step)
            self.writer.add_scalar("eval/return_std", return_std, step)

    def log_hparams(self, config, summary: dict) -> None:
        """The run's hyperparameters with its final metrics, for TensorBoard's HParams tab."""
        if self.writer is None:
            return
        hparams = hparams_of(config)
        metrics = {k: summary[k] for k in ("best_eval_return", "final_eval_return") if summary.get(k) is not None}
        # TensorBoard takes numbers, strings and bools: lists become "[64, 64]", None "null".
        clean = {k: v if isinstance(v, (int, float, str, bool)) else "null" if v is None else str(v)
                 for k, v in hparams.items()}
        finals = {f"hparam/{k}": float(v) for k, v in metrics.items() if _finite(v)}
        self.writer.add_hparams(clean, finals, run_name="hparams")

    def close(self) -> None:
        if self._writer is not None:
            self._writer.flush()
            self._writer.close()
            self._writer = None
        self.tensorboard = False


def hparams_of(config) -> dict:
    """``algo``, ``env``, ``seed``, ``total_steps``, ``env.num_envs`` and every ``algo.*`` and ``model.*`` value."""
    from dataclasses import asdict

    return {"algo": config.algo.name, "env": config.env.id, "seed": config.seed, "total_steps": config.total_steps,
            "env.num_envs": config.env.num_envs,
            **{f"algo.{k}": v for k, v in asdict(config.algo).items() if k != "name"},
            **{f"model.{k}": v for k, v in asdict(config.model).items() if k != "name"}}


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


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
