"""A Weights & Biases run (``logger=[...,wandb]``, the ``wandb`` extra): the metrics.csv columns
under the TensorBoard tags at W&B step = env step, evaluations, the resolved config as the run's
config and the summary's values in the run summary. Its name says what ran
(``CartPole-v1__a2c__3__<time>``); its group, unless ``wandb.group`` names one, is the run's
experiment variant, so the seeds of one setting (a trial, ``-m seed=0,1,2``) are one group.

Settings: each ``wandb.*`` key left null is W&B's to decide (``WANDB_MODE``, ``WANDB_PROJECT``,
``WANDB_ENTITY``, ``WANDB_DIR``); rlgrad's fallbacks are the project ``rlgrad`` and the run
directory for W&B's files (``<run_dir>/wandb/``). A value in rlgrad's config wins. train.log
says what was resolved.

Resume: the run id is saved in every checkpoint and a resumed run continues that W&B run
(online: ``resume="allow"``). W&B drops, with a warning, a step lower than one it has, and the
points past the checkpoint that the interrupted process logged are already there: the sink starts
after the last step the run has. Online the server says (``starting_step``); offline, where there
is no server to ask, the sink's own record does: every step it sends offline is appended to
``wandb-steps.txt`` in the run directory (one line per step, so a killed process leaves whole lines).
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from rlgrad.sinks import eval_tags, first_line, run_name, scalar_tags, tracked_config, variant_name

if TYPE_CHECKING:
    from wandb import Run

log = logging.getLogger("rlgrad")
run_log = logging.getLogger("rlgrad.run")  # train.log only: what the tracker resolved

INIT_TIMEOUT = 30.0  # W&B waits 90 s for an unreachable server by default; WANDB_INIT_TIMEOUT wins
DEFAULT_PROJECT = "rlgrad"  # when neither wandb.project nor WANDB_PROJECT says
STEPS_FILE = "wandb-steps.txt"  # the steps sent to an offline W&B run, one per line
LEGACY_MODES = {"dryrun": "offline", "run": "online"}  # WANDB_MODE's older names


def settings(wandb):
    """Quiet (no banner, no sync hint: a failure reaches the user as the sink's one warning line)
    and no console capture: the run's log is train.log, and W&B's stdout wrapper would sit
    between rlgrad's pipe-safe stdout and the progress bar."""
    timeout = float(os.environ.get("WANDB_INIT_TIMEOUT", INIT_TIMEOUT))
    return wandb.Settings(silent=True, console="off", init_timeout=timeout)


def resolved_options(options, run_dir: Path) -> dict:
    """wandb.init's project, entity, mode and dir: rlgrad's value, else W&B's variable, else the fallback."""
    return {
        "project": options.project or os.environ.get("WANDB_PROJECT") or DEFAULT_PROJECT,
        "entity": options.entity or os.environ.get("WANDB_ENTITY") or None,
        # Read here at every start: W&B's settings singleton keeps the variable of its first run in a process.
        "mode": options.mode or LEGACY_MODES.get(os.environ.get("WANDB_MODE", ""), os.environ.get("WANDB_MODE"))
        or "online",
        "dir": options.dir or os.environ.get("WANDB_DIR") or str(run_dir),
    }


def last_sent_step(run_dir: Path) -> int:
    """The highest step in ``wandb-steps.txt``; -1: none. A torn last line (a killed process) is skipped."""
    path = Path(run_dir) / STEPS_FILE
    if not path.exists():
        return -1
    steps = [int(line) for line in path.read_text().splitlines() if line.strip().isdigit()]
    return max(steps, default=-1)


class WandbSink:
    name = "wandb"
    tracker = True
    run: Run | None  # None once closed

    def __init__(self, config, run_dir: Path, resume_step: int | None = None, saved: dict | None = None):
        import wandb

        quiet = settings(wandb)
        wandb.setup(settings=quiet)  # before init: its log-in line is printed before init's settings apply
        options = config.wandb
        resolved = resolved_options(options, Path(run_dir))
        offline = resolved["mode"] == "offline"
        run_id = (saved or {}).get("run_id")
        self.display_name = (saved or {}).get("name") or run_name(config)  # a resumed run keeps its name
        resume: Literal["allow"] | None = None
        if run_id and resolved["mode"] == "online":
            resume = "allow"  # "must" would fail a run whose first start never reached the server
        values = tracked_config(config)
        Path(resolved["dir"]).mkdir(parents=True, exist_ok=True)
        # The group is the experiment variant unless wandb.group says.
        self.run = wandb.init(project=resolved["project"], entity=resolved["entity"],
                              group=options.group or variant_name(config), tags=list(options.tags) or None,
                              name=self.display_name, dir=resolved["dir"],
                              mode=resolved["mode"], id=run_id, resume=resume,
                              config=None if run_id else values, settings=quiet)
        self.first_step = 0  # steps below it are the run's already
        self.steps_file = Path(run_dir) / STEPS_FILE if offline else None
        try:
            if run_id:
                # A raised budget (total_steps) changes a value the run has: W&B wants that said.
                self.run.config.update(values, allow_val_change=True)
                if offline:  # W&B ignores resume offline: a new offline file, same id
                    self.first_step = last_sent_step(Path(run_dir)) + 1
                elif resolved["mode"] == "online":
                    self.first_step = int(self.run.starting_step or 0)
        except Exception:
            self.run.finish(exit_code=1)  # the sink is left out: its run must not stay open
            raise
        self.run_id = self.run.id
        self.exit_code = 0
        run_log.info("wandb: run %s, mode %s, project %s, entity %s, files in %s", self.run_id, self.run.settings.mode,
                 self.run.project, resolved["entity"] or "(your default)", Path(resolved["dir"]) / "wandb")

    def _log(self, values: dict[str, float], step: int) -> None:
        if values and step >= self.first_step:
            assert self.run is not None  # open until close()
            self.run.log(values, step=step)
            if self.steps_file is not None:
                with self.steps_file.open("a") as record:
                    record.write(f"{step}\n")

    def log_row(self, row: dict, at: float | None = None) -> None:
        """``at`` (when a row that waited for the start was logged) is not W&B's to take: its
        public API stamps a point when it is sent."""
        self._log(scalar_tags(row), int(row["step"]))

    def log_eval(self, row: dict, at: float | None = None) -> None:
        self._log(eval_tags(row), int(row["step"]))

    def log_episodes(self, rows: list[dict]) -> None:
        """Not sent: W&B keeps one history row per step, and thousands of episodes would be
        thousands of rows; episodes.csv has them and charts/episodic_return their mean per row."""

    def finish(self, config, summary: dict) -> None:
        finals = {k: v for k, v in summary.items()
                  if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)}
        assert self.run is not None  # open until close()
        self.run.summary.update({**finals, "status": summary.get("status")})
        self.exit_code = 0 if summary.get("status") in ("completed", "solved") else 1

    def state(self) -> dict:
        return {"run_id": self.run_id, "name": self.display_name}

    def close(self) -> None:
        """Ends the W&B run; a failure here (uploads that cannot finish) is a warning: the run is over."""
        if self.run is not None:
            run, self.run = self.run, None
            try:
                run.finish(exit_code=self.exit_code)
            except Exception as exc:  # noqa: BLE001
                log.warning("logger wandb could not finish its run (%s)", first_line(exc))
