"""The ``rlgrad`` command: ``train | eval | report | export``, all in Hydra's ``key=value`` style.

``train`` is a thin wrapper over ``@hydra.main`` (:mod:`rlgrad.commands.train`); the others parse
``key=value`` arguments themselves (:func:`rlgrad.commands.parse_key_values`). Whatever ends a command, the line a
user sees and the exit code come from :mod:`rlgrad.errors` (``describe``, ``exit_code``); ``--debug``
(or ``HYDRA_FULL_ERROR=1``) shows the traceback instead.
"""

from __future__ import annotations

import importlib
import os
import sys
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


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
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
