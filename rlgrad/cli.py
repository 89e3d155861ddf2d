"""The ``rlgrad`` command: ``train | eval | report | export``, all in Hydra's ``key=value`` style.

``train`` is a thin wrapper over ``@hydra.main`` (so ``-m``, ``--cfg job``, ``--help`` and every
override work); the others parse ``key=value`` arguments themselves. A user mistake ends in one
line on stderr and exit code 2; ``--debug`` (or ``HYDRA_FULL_ERROR=1``) shows the traceback.
"""

from __future__ import annotations

import os
import re
import sys
import warnings
from pathlib import Path

from rlgrad.errors import UserError, debugging, fail

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"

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
    "train": "rlgrad.cli:train_command",
    "eval": "rlgrad.eval_command:eval_command",
    "report": "rlgrad.report:report_command",
    "export": "rlgrad.export:export_command",
}


def _hydra_message(exc: BaseException) -> str:
    """One line for Hydra's and OmegaConf's composition errors."""
    from hydra.errors import MissingConfigException, OverrideParseException

    if isinstance(exc, MissingConfigException) and exc.options:
        missing = exc.missing_cfg_file or ""
        group, _, choice = missing.rpartition("/")
        return f"unknown {group or 'config'} '{choice}': choose one of {', '.join(sorted(exc.options))}"
    unknown = re.match(r"Could not override '([^']+)'", str(exc))
    if unknown:
        from rlgrad.config import suggest_key

        return f"unknown config key '{unknown.group(1)}': {suggest_key(unknown.group(1))}"
    cause = exc.__cause__
    if str(exc).startswith("Error merging override") and getattr(cause, "full_key", None):
        first = str(cause).strip().splitlines()[0]
        return f"wrong type for {cause.full_key}: {first}"
    if isinstance(exc, OverrideParseException):
        return f"cannot parse override '{exc.override}': write key=value, for example algo.lr=3e-4"
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    message = lines[0] if lines else type(exc).__name__
    if exc.__cause__ is not None and str(exc.__cause__).strip():
        cause = str(exc.__cause__).strip().splitlines()[0]
        if cause not in message:
            message = f"{message} ({cause})"
    return message


def train_command(args: list[str], debug: bool) -> None:
    import hydra
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from rlgrad.errors import EXIT_FAILED, TrainingDiverged
    from rlgrad.train import RunInterrupted, hydra_task

    # Hydra would print composition errors itself and exit 1; with this set it raises them to us.
    # Errors inside a job are reported by hydra_task itself (rlgrad.errors.fail).
    entry = hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")(hydra_task)
    _check_flags(args)
    from rlgrad.distributed import prepare_torchrun_rank

    # torchrun ranks > 0 are Hydra jobs too: they must not make a run directory of their own.
    sys.argv = ["rlgrad train", *_resume_args(args), *prepare_torchrun_rank()]
    previous = os.environ.get("HYDRA_FULL_ERROR")
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        entry()
    except RunInterrupted as exc:
        print(f"rlgrad: {exc}; checkpoint and summary saved", file=sys.stderr)
        sys.exit(exc.exit_code)
    except (HydraException, OmegaConfBaseException) as exc:
        if debug:
            raise
        fail(_hydra_message(exc))
    except (UserError, TrainingDiverged) as exc:  # the first failed job of a sweep, raised after the sweep
        if debug:
            raise
        fail(str(exc) if isinstance(exc, UserError) else f"training failed: {exc}",
             code=2 if isinstance(exc, UserError) else EXIT_FAILED)
    except OSError as exc:  # Hydra could not create the run directory
        if debug:
            raise
        fail(f"cannot write the run directory ({exc.filename}): {exc.strerror or exc}; "
             "free space or pick another hydra.run.dir (hydra.sweep.dir for -m)")
    finally:
        if previous is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = previous


HYDRA_FLAGS = {"-h", "--help", "--hydra-help", "--version", "-c", "--cfg", "--resolve", "-p", "--package",
               "-r", "--run", "-m", "--multirun", "-sc", "--shell-completion", "-cp", "--config-path",
               "-cn", "--config-name", "-cd", "--config-dir", "--experimental-rerun", "-i", "--info"}


EXCLUSIVE_FLAGS = {"-m": "-m", "--multirun": "-m", "-c": "--cfg", "--cfg": "--cfg", "-i": "--info",
                   "--info": "--info", "-r": "--run", "--run": "--run", "-sc": "--shell-completion",
                   "--shell-completion": "--shell-completion"}


def _check_flags(args: list[str]) -> None:
    for arg in args:
        if arg.startswith("-") and arg.split("=", 1)[0] not in HYDRA_FLAGS:
            fail(f"unknown flag '{arg}': rlgrad train takes overrides key=value and Hydra's flags "
                 "(-m, --cfg job, --help, --info)")
    modes = sorted({EXCLUSIVE_FLAGS[a.split("=", 1)[0]] for a in args if a.split("=", 1)[0] in EXCLUSIVE_FLAGS})
    if len(modes) > 1:
        fail(f"{' and '.join(modes)} cannot be combined: give one of -m, --cfg, --info, --run")


def _resume_args(args: list[str]) -> list[str]:
    """``resume=RUN_DIR`` continues in RUN_DIR: Hydra must neither make a new directory nor
    overwrite the run's .hydra/config.yaml with this invocation's config."""
    resume = [a.split("=", 1)[1] for a in args if a.startswith("resume=")]
    if not resume or resume[-1] in ("", "null"):
        return args
    if "-m" in args or "--multirun" in args:
        fail("resume= continues one run: drop -m/--multirun and resume each run directory on its own")
    from rlgrad.resume import check_run_dir

    run_dir = check_run_dir(resume[-1])
    return [*args, f"hydra.run.dir='{run_dir}'", "hydra.output_subdir=null"]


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
    import importlib

    warnings.filterwarnings("ignore", message=".*pkg_resources.*")
    function = getattr(importlib.import_module(module_name), function_name)
    try:
        function(rest, debugging())
    except UserError as exc:
        if debugging():
            raise
        fail(str(exc))
    except KeyboardInterrupt:
        print("rlgrad: interrupted", file=sys.stderr)
        sys.exit(130)


def parse_key_values(args: list[str], allowed: dict[str, type], positional: int = 0) -> tuple[list[str], dict]:
    """``key=value`` arguments of the non-Hydra subcommands, typed by ``allowed``.

    The first ``positional`` arguments without ``=`` are returned apart (run directories, paths);
    ``positional=-1`` takes any number.
    """
    paths: list[str] = []
    values: dict = {}
    for arg in args:
        if arg.startswith("-"):
            fail(f"unknown flag '{arg}': rlgrad takes key=value arguments, for example episodes=10")
        if "=" not in arg:
            if positional == -1 or len(paths) < positional:
                paths.append(arg)
                continue
            fail(f"unexpected argument '{arg}': give key=value ({', '.join(allowed)})")
        key, _, raw = arg.partition("=")
        if key not in allowed:
            fail(f"unknown key '{key}': choose from {', '.join(allowed)}")
        kind = allowed[key]
        try:
            if kind is bool:
                if raw.lower() not in ("true", "false"):
                    raise ValueError
                values[key] = raw.lower() == "true"
            else:
                values[key] = kind(raw)
        except ValueError:
            fail(f"{key}={raw!r} is not a valid {kind.__name__}")
    return paths, values
