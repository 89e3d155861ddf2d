"""The errors a run can end in, and the one mapping from an error to its exit code and its line.

- :class:`UserError` (exit 2): a bad config value, env id, path or flag; the message names the
  value and the fix. :class:`ConfigError`, :class:`CheckpointError` and :class:`RunDirError` are
  the kinds of it.
- :class:`TrainingFailed` (exit 1): the run started and could not go on: :class:`Diverged` (a loss
  or gradient became NaN / infinite), :class:`WorkerFailed` (a worker of a parallel run raised or
  died), :class:`PeerLost` (a collective failed because another worker stopped: a consequence,
  never reported as the cause). An ``OSError`` during a run (a full disk) is reported the same way.
- :class:`RunInterrupted` (exit 130 / 143 / 140): SIGINT, SIGTERM or SIGUSR2; the run saved a checkpoint.
"""

from __future__ import annotations

import os
import signal
import sys

EXIT_FAILED = 1
EXIT_USER_ERROR = 2
# The signals that stop a run after its current update, with a checkpoint, and their exit codes
# (128 + the signal's number). SIGUSR2 is what a submitit SLURM job gets 90 s before its time limit
# (and when preempted): caught, it ends the run as interrupted instead of submitit's handler
# failing it or requeueing it to start over.
STOP_SIGNALS = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGUSR2", None)) if s is not None)
SIGNAL_EXIT_CODES: dict[int, int] = {signum: 128 + int(signum) for signum in STOP_SIGNALS}


class UserError(Exception):
    """A mistake that is the user's to fix: exit code 2."""


class ConfigError(UserError):
    """A config key or value that fails validation."""


class CheckpointError(UserError):
    """A checkpoint that is missing, corrupt, unsafe or does not fit the run."""


class RunDirError(UserError):
    """A run directory that cannot be created, or is not a run."""


class TrainingFailed(Exception):
    """A run that started and could not go on: exit code 1, ``status: failed``."""


class Diverged(TrainingFailed):
    """A loss term or the gradient became NaN or infinite."""


class WorkerFailed(TrainingFailed):
    """A worker of a parallel run raised, exited or was killed; the run was stopped."""


class PeerLost(TrainingFailed):
    """A collective failed: another worker stopped or became unreachable."""


class RunInterrupted(BaseException):
    """SIGINT / SIGTERM / SIGUSR2: the run saved a checkpoint and its summary.

    A BaseException so that Hydra's launchers do not swallow it and go on with the next job.
    """

    def __init__(self, signum: int, run_dir=None, step: int | None = None):
        at = f" at step {step:,}" if step is not None else ""
        super().__init__(f"interrupted by {signal.Signals(signum).name}{at}")
        self.signum = signum
        self.run_dir = run_dir  # where the checkpoint is: what resume= takes
        self.step = step
        self.exit_code = SIGNAL_EXIT_CODES.get(signum, EXIT_FAILED)
        self.reported = False  # the lines saying where the run is and how to continue it were printed


def exit_code(exc: BaseException) -> int:
    """The exit code of the error that ended a command."""
    if isinstance(exc, RunInterrupted):
        return exc.exit_code
    if isinstance(exc, KeyboardInterrupt):
        return SIGNAL_EXIT_CODES[signal.SIGINT]
    return EXIT_USER_ERROR if isinstance(exc, UserError) else EXIT_FAILED


def describe(exc: BaseException) -> str:
    """The one line a user sees for the error that ended a command."""
    if isinstance(exc, TrainingFailed):
        return f"training failed: {exc}"
    if isinstance(exc, OSError) and not isinstance(exc, UserError):  # a full disk, an unwritable directory
        where = f" ({exc.filename})" if exc.filename else ""
        return (f"cannot write the run directory{where}: {exc.strerror or exc}; "
                "free space or pick another hydra.run.dir; checkpoints already written are intact")
    return str(exc)


def debugging() -> bool:
    """``--debug`` (which sets RLGRAD_DEBUG) or HYDRA_FULL_ERROR=1: show tracebacks."""
    return os.environ.get("RLGRAD_DEBUG") == "1"


def fail(message: str, code: int = EXIT_USER_ERROR):
    """Print the one-line error and exit: the single place that formats errors for users."""
    print(f"rlgrad: error: {message}", file=sys.stderr, flush=True)
    raise SystemExit(code)
