"""The ``rlgrad`` command: ``train | eval | report | export``, all in Hydra's ``key=value`` style.

``train`` is a thin wrapper over ``@hydra.main`` (:mod:`rlgrad.commands.train`); the others parse
``key=value`` arguments themselves (:func:`rlgrad.commands.parse_key_values`). Whatever ends a command, the line a
user sees and the exit code come from :mod:`rlgrad.errors` (``describe``, ``exit_code``); ``--debug``
(or ``HYDRA_FULL_ERROR=1``) shows the traceback instead.
"""

from __future__ import annotations

import atexit
import importlib
import os
import sys
import threading
import warnings

from rlgrad.errors import UserError, debugging, describe, exit_code, fail

USAGE = """usage: rlgrad COMMAND [key=value ...]

commands:
  train [OVERRIDES]          train a policy (Hydra overrides, -m for sweeps, --help for config groups)
  eval RUN_DIR [key=value]   evaluate a trained policy: episodes=N deterministic=true|false video=true
  report PATH... [key=value] compare runs and sweeps: table (stdout, report.md, report.csv) and plots
  export RUN_DIR [key=value] write a self-contained policy: format=torchscript|onnx

examples:
  rlgrad train algo=a2c env=cartpole stop_return=solved
  rlgrad train -m algo=a2c,nstep seed=0,1,2
  rlgrad eval outputs/a2c-cartpole/2026-01-01_12-00-00-000000 episodes=10
  rlgrad report outputs/multirun/2026-01-01_12-00-00-000000

--debug shows the full traceback of an error.
"""

COMMANDS = {
    "train": "rlgrad.commands.train:train_command",
    "eval": "rlgrad.commands.eval:eval_command",
    "report": "rlgrad.commands.report:report_command",
    "export": "rlgrad.commands.export:export_command",
}


class PipeSafeStdout:
    """stdout that outlives its reader: once a pipe's reader is gone (``rlgrad report | head -1``),
    further output is dropped, like a Unix tool's. A closed stdout is no error of the command's:
    a run goes on, and its exit code is the run's."""

    def __init__(self, stream):
        self.stream = stream
        self.closed_pipe = False

    def write(self, text: str) -> int:
        if not self.closed_pipe:
            try:
                return self.stream.write(text)
            except BrokenPipeError:
                self._drop()
        return len(text)

    def flush(self) -> None:
        if not self.closed_pipe:
            try:
                self.stream.flush()
            except BrokenPipeError:
                self._drop()

    def _drop(self) -> None:
        self.closed_pipe = True
        # Python flushes the real stdout once more at exit: point it at /dev/null first.
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, self.stream.fileno())
        except (OSError, ValueError):
            pass
        finally:
            os.close(devnull)

    def isatty(self) -> bool:
        return not self.closed_pipe and self.stream.isatty()

    def __getattr__(self, name):
        return getattr(self.stream, name)


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not isinstance(sys.stdout, PipeSafeStdout):
        sys.stdout = PipeSafeStdout(sys.stdout)
    if not sys.stderr.isatty():  # colour codes only for a terminal (Optuna's log lines honour NO_COLOR)
        os.environ.setdefault("NO_COLOR", "1")
    # optuna 2.10's storage on SQLAlchemy 1.4 (pinned by the sweep extra) warns about 2.0: not the user's to fix.
    os.environ.setdefault("SQLALCHEMY_SILENCE_UBER_WARNING", "1")
    debug = "--debug" in argv or os.environ.get("HYDRA_FULL_ERROR") == "1"
    os.environ["RLGRAD_DEBUG"] = "1" if debug else "0"
    argv = [a for a in argv if a != "--debug"]
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(USAGE, end="")
        return
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        fail(f"unknown command '{command}': choose one of {', '.join(COMMANDS)} (rlgrad --help)")
    module_name, _, function_name = COMMANDS[command].partition(":")
    warnings.filterwarnings("ignore", message=".*pkg_resources.*")
    function = getattr(importlib.import_module(module_name), function_name)
    try:
        function(rest, debugging())
    except (UserError, KeyboardInterrupt) as exc:
        if debugging():
            raise
        if isinstance(exc, KeyboardInterrupt):
            print("rlgrad: interrupted", file=sys.stderr)
            sys.exit(exit_code(exc))
        fail(describe(exc), code=exit_code(exc))


def entry() -> None:
    """The console script (``rlgrad``, ``python -m rlgrad``): :func:`main`, then a quick exit.

    Once the command has closed its files and its workers, the process skips the interpreter's
    teardown, which frees every object of torch and the rest one by one (about 0.3 s here: every
    sweep job and CI smoke run would pay it). Exit handlers still run; a process with threads of
    its own left (some tracker client) exits the normal way.
    """
    try:
        main()
        code = 0
    except SystemExit as exc:
        if exc.code is None or isinstance(exc.code, int):
            code = exc.code or 0
        else:  # a message
            print(exc.code, file=sys.stderr)
            code = 1
    others = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    if others:
        sys.exit(code)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can reach it
            pass
    atexit._run_exitfuncs()
    os._exit(code)
