"""TensorBoard event files under ``tb/``: the metrics.csv columns as tags, evaluations, and the
hyperparameters with the final metrics (the HParams tab, under ``tb/hparams``).

The writer is made at the first value it gets: its import and event file cost start-up time that
a short run should not pay before its first step. On resume, events past the checkpoint's step
are purged, as the CSV rows are.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

from rlgrad.rundir import TENSORBOARD
from rlgrad.sinks import eval_tags, scalar_tags


def hparams_of(config) -> dict:
    """``algo``, ``env``, ``seed``, ``total_steps``, ``total_episodes``, ``env.num_envs`` and every ``algo.*``
    and ``model.*`` value."""
    return {"algo": config.algo.name, "env": config.env.id, "seed": config.seed, "total_steps": config.total_steps,
            "total_episodes": config.total_episodes,
            "env.num_envs": config.env.num_envs,
            **{f"algo.{k}": v for k, v in asdict(config.algo).items() if k != "name"},
            **{f"model.{k}": v for k, v in asdict(config.model).items() if k != "name"}}


def wait_for_a_later_event_file_name(directory: Path) -> None:
    """Return once a new event file's name sorts after every one in ``directory``.

    TensorBoard reads a directory's event files in name order, and a resumed run's purge of the
    points past its checkpoint only drops points it has already read. The names are
    ``events.out.tfevents.<unix seconds>.<host>.<pid>.<writer count>``: a file made in the same
    second as the newest one can sort before it (pid or count 10 before 9), and then the old
    points would stay. Waiting for the next second (only a resume within a second of the last
    writer's start, as in tests) makes the new file's 10-digit time the larger."""
    newest = 0
    for path in directory.glob("events.out.tfevents.*"):
        try:
            newest = max(newest, int(path.name.split(".")[3]))
        except (IndexError, ValueError):
            continue
    while int(time.time()) <= newest:
        time.sleep(0.02)


class TensorBoardSink:
    name = "tensorboard"

    def __init__(self, run_dir: Path, resume_step: int | None = None):
        self.directory = Path(run_dir) / TENSORBOARD
        self.purge_step = None if resume_step is None else resume_step + 1
        self._writer = None

    @property
    def writer(self):
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            if self.purge_step is not None:
                wait_for_a_later_event_file_name(self.directory)
            self._writer = SummaryWriter(str(self.directory), purge_step=self.purge_step)
        return self._writer

    def log_row(self, row: dict) -> None:
        step = int(row["step"])
        for tag, value in scalar_tags(row).items():
            self.writer.add_scalar(tag, value, step)

    def log_eval(self, row: dict) -> None:
        for tag, value in eval_tags(row).items():
            self.writer.add_scalar(tag, value, int(row["step"]))

    def log_episodes(self, rows: list[dict]) -> None:
        """Per-episode returns are in episodes.csv; TensorBoard keeps the per-row means."""

    def finish(self, config, summary: dict) -> None:
        # TensorBoard takes numbers, strings and bools: lists become "[64, 64]", None "null".
        clean = {k: v if isinstance(v, (int, float, str, bool)) else "null" if v is None else str(v)
                 for k, v in hparams_of(config).items()}
        finals = {f"hparam/{k}": float(summary[k]) for k in ("best_eval_return", "final_eval_return")
                  if isinstance(summary.get(k), (int, float))}
        self.writer.add_hparams(clean, finals, run_name="hparams")

    def close(self) -> None:
        if self._writer is not None:
            self._writer.flush()
            self._writer.close()
            self._writer = None
