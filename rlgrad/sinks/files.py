"""``metrics.csv``, ``eval.csv`` and ``episodes.csv`` in the run directory.

Rows are flushed as they are written, so a crash loses nothing already logged. On resume, rows
past the checkpoint's step are dropped (the resumed run writes them again), so the files end up
as those of the same run never interrupted: no duplicated and no missing rows.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import TextIO

from rlgrad.rundir import EPISODES, EVAL, METRICS

# episodes: how many were evaluated; episode: training episodes finished by then (metrics.csv's episode)
EVAL_COLUMNS = ["step", "return_mean", "return_std", "episodes", "length_mean", "episode"]
EPISODE_COLUMNS = ["step", "episode", "return", "length", "worker"]


def truncate_csv(path: Path, max_step: int) -> list[str] | None:
    """Keep the header and the rows with step <= max_step; returns the header (None: no file)."""
    if not path.exists():
        return None
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return None
    header, body = rows[0], [r for r in rows[1:] if r and _number(r[0]) <= max_step]
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(body)
    tmp.replace(path)
    return header


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:  # a torn last line of a killed run
        return math.inf


def format_value(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


class CsvFile:
    """One CSV file whose header is fixed by its first row (or given); kept open, flushed per write."""

    def __init__(self, path: Path, header: list[str] | None, resume_step: int | None):
        self.path = path
        if resume_step is not None:
            header = truncate_csv(path, resume_step) or header
        else:
            path.unlink(missing_ok=True)
        self.header = header
        self.file: TextIO | None = None

    def write(self, rows: list[dict]) -> None:
        if self.file is None:
            new = not self.path.exists()
            self.file = self.path.open("a", newline="")
            self.writer = csv.writer(self.file)
            if self.header is None:
                self.header = list(rows[0])
            if new:
                self.writer.writerow(self.header)
        assert self.header is not None  # fixed by the first write
        self.writer.writerows([format_value(row.get(k)) for k in self.header] for row in rows)
        self.file.flush()

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None


class CsvSink:
    name = "csv"

    def __init__(self, run_dir: Path, resume_step: int | None = None):
        run_dir = Path(run_dir)
        self.metrics = CsvFile(run_dir / METRICS, None, resume_step)
        self.eval = CsvFile(run_dir / EVAL, EVAL_COLUMNS, resume_step)
        self.episodes = CsvFile(run_dir / EPISODES, EPISODE_COLUMNS, resume_step)

    def log_row(self, row: dict) -> None:
        self.metrics.write([row])

    def log_eval(self, row: dict) -> None:
        self.eval.write([row])

    def log_episodes(self, rows: list[dict]) -> None:
        self.episodes.write(rows)

    def finish(self, config, summary: dict) -> None:
        """Nothing more: summary.json is the run's own file."""

    def close(self) -> None:
        for file in (self.metrics, self.eval, self.episodes):
            file.close()
