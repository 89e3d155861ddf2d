"""``rlgrad train [OVERRIDES]``: a thin wrapper over ``@hydra.main``.

So ``-m``, ``--cfg job``, ``--help`` and every override work. The Hydra task validates the
composed config, trains, prints the outcome and returns the sweep objective. User mistakes and
failed runs end in one line and their exit code (:func:`rlgrad.errors.exit_code`).
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from rlgrad import rundir
from rlgrad.analysis.runs import aggregate_trial
from rlgrad.atomic import atomic_write
from rlgrad.config.compose import group_options
from rlgrad.config.schema import CONFIG_DIR
from rlgrad.config.validate import suggest_key, validate
from rlgrad.envs.spec import env_spec
from rlgrad.errors import (
    ConfigError,
    RunDirError,
    RunInterrupted,
    TrainingFailed,
    UserError,
    describe,
    exit_code,
    fail,
)
from rlgrad.parallel import torchrun
from rlgrad.sinks import SINK_NAMES

HYDRA_FLAGS = {"-h", "--help", "--hydra-help", "--version", "-c", "--cfg", "--resolve", "-p", "--package",
               "-r", "--run", "-m", "--multirun", "-sc", "--shell-completion", "-cp", "--config-path",
               "-cn", "--config-name", "-cd", "--config-dir", "--experimental-rerun", "-i", "--info"}
EXCLUSIVE_FLAGS = {"-m": "-m", "--multirun": "-m", "-c": "--cfg", "--cfg": "--cfg", "-i": "--info",
                   "--info": "--info", "-r": "--run", "--run": "--run", "-sc": "--shell-completion",
                   "--shell-completion": "--shell-completion"}


def train_command(args: list[str], debug: bool) -> None:
    import hydra
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    # Hydra would print composition errors itself and exit 1; with this set it raises them to us.
    # Errors inside a job are reported by hydra_task itself.
    entry = hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")(hydra_task)
    _check_flags(args)
    # torchrun ranks > 0 are Hydra jobs too: they must not make a run directory of their own.
    sys.argv = ["rlgrad train", *_resume_args(args), *torchrun.prepare_rank()]
    previous = os.environ.get("HYDRA_FULL_ERROR")
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        entry()
    except RunInterrupted as exc:
        report_interrupted(exc)  # said already by the job, unless it ended outside one
        sys.exit(exc.exit_code)
    except (HydraException, OmegaConfBaseException) as exc:
        if debug:
            raise
        fail(_hydra_message(exc, args))
    except (UserError, TrainingFailed) as exc:  # the first failed job of a sweep, raised after the sweep
        if debug:
            raise
        fail(describe(exc), code=exit_code(exc))
    except OSError as exc:  # Hydra could not create the run directory: nothing has run yet
        if debug:
            raise
        fail(f"cannot write the run directory ({exc.filename}): {exc.strerror or exc}; "
             "free space or pick another hydra.run.dir (hydra.sweep.dir for -m)", code=exit_code(RunDirError()))
    finally:
        if previous is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = previous


def report_interrupted(exc: RunInterrupted) -> None:
    """Where an interrupted run is and the command that continues it, as its checkpoint allows:
    with ``resume_new_episodes=true`` where the envs could not be saved, and why. Said once."""
    if exc.reported:
        return
    exc.reported = True
    if exc.run_dir is None:
        print(f"rlgrad: {exc}; checkpoint and summary saved", file=sys.stderr, flush=True)
        return
    from rlgrad import checkpoint
    from rlgrad.errors import CheckpointError

    where = shown_path(Path(exc.run_dir))
    try:
        payload = checkpoint.load(rundir.checkpoint_path(exc.run_dir))
    except CheckpointError:  # none was written (stopped at once before the first): resume= will say so
        payload = None
    unsaved = checkpoint.unsaved_envs(payload) if payload else None
    why = f"  # its envs ({unsaved}) could not be saved: the run goes on with new episodes" if unsaved else ""
    print(f"rlgrad: {exc}; checkpoint and summary saved in {where}\n"
          f"rlgrad: continue with: {checkpoint.continue_command(where, payload)}{why}", file=sys.stderr, flush=True)


def _hydra_message(exc: BaseException, args: Sequence[str] = ()) -> str:
    """One line for Hydra's and OmegaConf's composition errors."""
    from hydra.errors import MissingConfigException, OverrideParseException

    missing = getattr(exc, "missing_cfg_file", None) or ""
    group, _, choice = missing.rpartition("/")
    # Hydra lists the options of a single choice, not of a list (logger=[csv,...]): the files do.
    options = (getattr(exc, "options", None) or (group_options(group) if group else None)) if missing else None
    if isinstance(exc, MissingConfigException) and options:
        message = f"unknown {group or 'config'} '{choice}': choose one of {', '.join(sorted(options))}"
        if group == "env":
            with contextlib.suppress(ConfigError):
                env_spec(choice)  # a gymnasium id given as the group's option
                message = f"unknown env '{choice}': it is a gymnasium id, use env.id={choice} (env options: " \
                          f"{', '.join(sorted(options))})"
        return message
    unknown = re.match(r"Could not override '([^']+)'", str(exc))
    if unknown:
        key = unknown.group(1)
        value = next((a.split("=", 1)[1] for a in args if a.lstrip("+~").split("=", 1)[0] == key and "=" in a), None)
        others = [a for a in args if "=" in a and not a.startswith(("-", "hydra.", "hydra/"))
                  and a.lstrip("+~").split("=", 1)[0] != key]
        return f"unknown config key '{key}': {suggest_key(key, value, others)}"
    full_key = getattr(exc.__cause__, "full_key", None)  # OmegaConf's errors name the key
    if str(exc).startswith("Error merging override") and full_key:
        first = str(exc.__cause__).strip().splitlines()[0]
        value = next((a.split("=", 1)[1] for a in args if a.lstrip("+~").split("=", 1)[0] == full_key and "=" in a),
                     None)
        if "is not a ListConfig" in first and value is not None:  # one value where a list goes
            first = f"{first.rstrip('.')}; give a list, for example {full_key}=[{value}]"
        return f"wrong type for {full_key}: {first}"
    if isinstance(exc, OverrideParseException):
        return f"cannot parse override '{exc.override}': write key=value, for example algo.lr=3e-4"
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    message = lines[0] if lines else type(exc).__name__
    if exc.__cause__ is not None and str(exc.__cause__).strip():
        cause = str(exc.__cause__).strip().splitlines()[0]
        if cause not in message:
            message = f"{message} ({cause})"
    return message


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


class SweepDirectory(Callback):
    """Says where a sweep's runs are once it has ended (every launcher, every sweeper)."""

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        print(f"sweep directory: {shown_path(Path(config.hydra.sweep.dir))}", flush=True)


def hydra_task(cfg: DictConfig):
    """The ``@hydra.main`` task: validate, train, print the outcome, return the sweep objective.

    User mistakes and failed runs end here in one line and their exit code: raised as SystemExit,
    they pass through Hydra's job runner, which would otherwise print its own report.
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from rlgrad.errors import debugging

    try:
        return _run_job(cfg)
    except RunInterrupted as exc:
        report_interrupted(exc)  # in this job's own output: a SLURM job's log says how to continue it
        raise
    except (UserError, TrainingFailed, OSError) as exc:
        if debugging():
            raise
        if HydraConfig.get().mode == RunMode.MULTIRUN:
            # One job of a sweep: report it and let Hydra mark it failed, so the others still run
            # (and Optuna records a failed trial); the CLI reports the first failure at the end.
            print(f"rlgrad: error: job {HydraConfig.get().job.num}: {describe(exc)}", file=sys.stderr, flush=True)
            raise
        fail(describe(exc), code=exit_code(exc))


def _run_job(cfg: DictConfig):
    from hydra.core.hydra_config import HydraConfig

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        return _train_job(cfg, run_dir)
    except UserError:
        if not run_dir.exists():  # removed as never started: so are the folders Hydra made for it alone
            rundir.remove_empty_parents(run_dir, launch_dir())
        raise


def _train_job(cfg: DictConfig, run_dir: Path):
    from hydra.core.hydra_config import HydraConfig

    hydra_cfg = HydraConfig.get()
    payload = None
    if cfg.get("resume"):
        # Nothing is written on failure here: the directory holds the run being resumed.
        from rlgrad.resume import prepare_resume

        config, payload, run_dir = prepare_resume(cfg, list(hydra_cfg.overrides.task))
        print(f"resuming {shown_path(run_dir)} from step {payload['counters']['env_steps']:,}", flush=True)
    else:
        try:
            config = validate(cfg)
        except ConfigError:
            rundir.remove_if_never_started(run_dir)  # a run that never started leaves no directory
            raise
        # A directory holding a run (or a trial) is refused; Hydra left its files as they were
        # (rlgrad.output_subdir). With overwrite=true, Hydra has written this job's .hydra/ there.
        rundir.claim(run_dir, config.overwrite, keep_hydra=hydra_cfg.output_subdir is not None,
                     shown=shown_path(run_dir))
    from rlgrad.run import train  # torch and the rest: only once a run is about to start

    if config.trial_seeds > 1:
        return run_trial(config, run_dir)
    summary = train(config, run_dir, resume_payload=payload)
    print_outcome(summary, run_dir, config)
    return summary if config.optimized_metric is None else objective(summary, config)


def objective(summary: dict, config) -> float:
    """What a sweeper optimizes: the summary's ``optimized_metric`` (an unsolved run's
    ``solved_at_step`` counts as the whole budget)."""
    value = summary[config.optimized_metric]
    if value is None and config.optimized_metric == "solved_at_step":
        value = config.total_steps
    return float(value) if value is not None else float("nan")


def run_trial(config, trial_dir: Path):
    """``trial_seeds=N``: seeds ``seed .. seed+N-1``, each a complete run in ``seed_<s>/``; the
    trial's value is their ``trial_aggregate`` of ``optimized_metric``, written to ``trial.json``.

    Every seed runs even if an earlier one fails (diverges, say); the trial then fails with the
    first seed's error, as a one-seed job would, and ``trial.json`` records every seed's status.
    It is there from the start, so ``rlgrad report`` sees a trial directory, not a run, at any time.
    """
    from rlgrad.run import train

    seeds = list(range(config.seed, config.seed + config.trial_seeds))
    write_trial_record(trial_dir, {"seeds": seeds, "statuses": []})
    summaries, failures = {}, []
    for seed in seeds:
        seed_config = copy.deepcopy(config)
        seed_config.seed, seed_config.trial_seeds = seed, 1
        seed_dir = trial_dir / f"{rundir.TRIAL_RUN_PREFIX}{seed}"
        try:
            summaries[seed] = train(seed_config, seed_dir)
        except TrainingFailed as exc:  # the seed's summary says how it failed; the others still run
            failures.append(exc)
            summaries[seed] = rundir.read_summary(seed_dir) or {"status": "failed"}
            continue
        print_outcome(summaries[seed], seed_dir, seed_config)
    record: dict[str, Any] = {"seeds": seeds, "statuses": [s["status"] for s in summaries.values()]}
    if config.optimized_metric is not None and not failures:
        values = [objective(s, config) for s in summaries.values()]
        value = aggregate_trial(values, config.trial_aggregate)
        record |= {"metric": config.optimized_metric, "aggregate": config.trial_aggregate, "values": values,
                   "value": value}
        print(f"trial {shown_path(trial_dir)}: {config.trial_aggregate} {config.optimized_metric} over "
              f"{len(values)} seeds = {value:.4g} ({', '.join(f'{v:.4g}' for v in values)})", flush=True)
    write_trial_record(trial_dir, record)
    if failures:
        raise failures[0]
    return record.get("value", record)


def write_trial_record(trial_dir: Path, record: dict) -> None:
    trial_dir.mkdir(parents=True, exist_ok=True)
    text = json.dumps(record, indent=2) + "\n"
    atomic_write(trial_dir / rundir.TRIAL, lambda f: f.write(text.encode()))


def launch_dir() -> Path:
    """The directory the command was started in: the working directory, unless Hydra has moved
    the job into its run directory (``hydra.job.chdir=true``): then Hydra's ``runtime.cwd``."""
    from hydra.core.hydra_config import HydraConfig

    cwd = Path.cwd().resolve()
    if HydraConfig.initialized():
        runtime = HydraConfig.get().runtime
        if runtime.output_dir and Path(runtime.output_dir).resolve() == cwd:
            return Path(runtime.cwd)
    return cwd


def shown_path(path: Path) -> Path:
    """A path as a user should see it: relative to the directory the command was started in when
    inside it (a path the user can paste where they typed the command), as given otherwise."""
    with contextlib.suppress(ValueError, OSError):
        return Path(path).resolve().relative_to(launch_dir().resolve())
    return Path(path)


def print_outcome(summary: dict, run_dir: Path, config) -> None:
    """The run's last lines: where it is, how it ended, and only the files it wrote."""
    ret, std = summary["final_eval_return"], summary["final_eval_std"]
    shown = shown_path(run_dir)
    outcome = f"{summary['status']}"
    if summary["solved_at_step"] is not None:
        outcome += f" at step {summary['solved_at_step']:,} ({summary['solved_at_seconds']:.1f} s)"
    print(f"run directory: {shown}")
    if ret is not None:
        # A return far below the best often means episodes run to the time limit: say how long they were.
        length = summary.get("final_eval_length")
        print(f"final evaluation return: {ret:.2f} ± {std:.2f}"
              + (f", mean episode length {length:.1f}" if length is not None else "")
              + f"  [{outcome}; {summary['env_steps']:,} steps, {summary['episodes']:,} episodes, "
              f"{summary['wall_seconds']:.1f} s]")
        best = summary.get("best_eval_return")
        if best is not None and best > ret:
            print(f"best evaluation return: {best:.2f} (checkpoints/best.pt, what rlgrad eval loads)")
    if (Path(run_dir) / rundir.TENSORBOARD).is_dir():
        print(f"tensorboard --logdir {shown / rundir.TENSORBOARD}")
    if not config.logger.csv:
        chosen = [name for name in SINK_NAMES if getattr(config.logger, name)]
        print(f"no {rundir.METRICS}, {rundir.EVAL} or {rundir.EPISODES}: logger=[{','.join(chosen)}] leaves out csv, "
              f"so rlgrad report has no learning curves of this run; keep them with "
              f"logger=[{','.join(['csv', *chosen])}]")
