"""A Weights & Biases run (``logger=[...,wandb]``, the ``wandb`` extra): the metrics.csv columns
under the TensorBoard tags at W&B step = env step, evaluations, the resolved config as the run's
config and the summary's values in the run summary. Its files go under ``<run_dir>/wandb/``
(``wandb.mode=offline``: synced later with ``wandb sync``).

Resume: the run id is saved in every checkpoint and a resumed run continues that W&B run
(online: ``resume="allow"``). W&B drops, with a warning, a step lower than one it has, and the
points past the checkpoint that the interrupted process logged are already there: the sink starts
after the last step the run has (online: the server's ``starting_step``; offline, where there is
no server to ask, the run's earlier offline files), so nothing is logged twice and W&B has no
reason to complain.
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path

from rlgrad.sinks import eval_tags, first_line, run_name, scalar_tags, tracked_config

log = logging.getLogger("rlgrad")

INIT_TIMEOUT = 30.0  # W&B waits 90 s for an unreachable server by default; WANDB_INIT_TIMEOUT wins


def settings(wandb):
    """Quiet (no banner, no sync hint: a failure reaches the user as the sink's one warning line)
    and no console capture: the run's log is train.log, and W&B's stdout wrapper would sit
    between rlgrad's pipe-safe stdout and the progress bar."""
    timeout = float(os.environ.get("WANDB_INIT_TIMEOUT", INIT_TIMEOUT))
    return wandb.Settings(silent=True, console="off", init_timeout=timeout)


def offline_last_step(directory: Path, run_id: str) -> int:
    """The highest step in this run's earlier offline files (``wandb/offline-run-*-<id>``); -1: none.

    A file torn by a killed process counts up to its last whole record."""
    from wandb.proto import wandb_internal_pb2
    from wandb.sdk.internal import datastore

    last = -1
    for path in directory.glob(f"offline-run-*-{run_id}/run-{run_id}.wandb"):
        store = datastore.DataStore()
        try:
            store.open_for_scan(str(path))
            while (data := store.scan_data()) is not None:
                record = wandb_internal_pb2.Record()
                record.ParseFromString(data)
                if record.WhichOneof("record_type") == "history":
                    last = max(last, record.history.step.num)
        except Exception:  # noqa: BLE001 - a torn tail: what was read stands
            pass
        finally:
            store.close()
    return last


class WandbSink:
    name = "wandb"
    tracker = True

    def __init__(self, config, run_dir: Path, resume_step: int | None = None, saved: dict | None = None):
        import wandb

        quiet = settings(wandb)
        wandb.setup(settings=quiet)  # before init: its log-in line is printed before init's settings apply
        options = config.wandb
        run_id = (saved or {}).get("run_id")
        resume = None
        if run_id and options.mode == "online":
            resume = "allow"  # "must" would fail a run whose first start never reached the server
        values = tracked_config(config)
        self.run = wandb.init(project=options.project, entity=options.entity, group=options.group,
                              tags=list(options.tags) or None, name=run_name(run_dir), dir=str(run_dir),
                              mode=options.mode, id=run_id, resume=resume,
                              config=None if run_id else values, settings=quiet)
        self.first_step = 0  # steps below it are the run's already
        try:
            if run_id:
                # A raised budget (total_steps) changes a value the run has: W&B wants that said.
                self.run.config.update(values, allow_val_change=True)
                if options.mode == "offline":  # W&B ignores resume offline: a new offline file, same id
                    self.first_step = offline_last_step(Path(run_dir) / "wandb", run_id) + 1
                elif options.mode == "online":
                    self.first_step = int(self.run.starting_step or 0)
        except Exception:
            self.run.finish(exit_code=1)  # the sink is left out: its run must not stay open
            raise
        self.run_id = self.run.id
        self.exit_code = 0

    def _log(self, values: dict[str, float], step: int) -> None:
        if values and step >= self.first_step:
            self.run.log(values, step=step)

    def log_row(self, row: dict) -> None:
        self._log(scalar_tags(row), int(row["step"]))

    def log_eval(self, row: dict) -> None:
        self._log(eval_tags(row), int(row["step"]))

    def log_episodes(self, rows: list[dict]) -> None:
        """Not sent: W&B keeps one history row per step, and thousands of episodes would be
        thousands of rows; episodes.csv has them and charts/episodic_return their mean per row."""

    def finish(self, config, summary: dict) -> None:
        finals = {k: v for k, v in summary.items()
                  if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)}
        self.run.summary.update({**finals, "status": summary.get("status")})
        self.exit_code = 0 if summary.get("status") in ("completed", "solved") else 1

    def state(self) -> dict:
        return {"run_id": self.run_id}

    def close(self) -> None:
        """Ends the W&B run; a failure here (uploads that cannot finish) is a warning: the run is over."""
        if self.run is not None:
            run, self.run = self.run, None
            try:
                run.finish(exit_code=self.exit_code)
            except Exception as exc:  # noqa: BLE001
                log.warning("logger wandb could not finish its run (%s)", first_line(exc))
