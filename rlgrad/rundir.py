"""The run directory: every file name in one place, and ``summary.json`` read and written.

``outputs/<algo>-<env>/<date>_<time>/`` (a sweep: ``outputs/multirun/<date>_<time>/<n>/``) holds
the resolved config, the metric files, TensorBoard events, checkpoints and the summary.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TextIO

from rlgrad.atomic import atomic_write
from rlgrad.errors import RunDirError

CONFIG = Path(".hydra") / "config.yaml"
OVERRIDES = Path(".hydra") / "overrides.yaml"
HYDRA_CONFIG = Path(".hydra") / "hydra.yaml"
METRICS = "metrics.csv"
EVAL = "eval.csv"
EPISODES = "episodes.csv"
TENSORBOARD = "tb"
CHECKPOINTS = "checkpoints"
LAST = "last.pt"
BEST = "best.pt"
SUMMARY = "summary.json"
TRAIN_LOG = "train.log"
LOCK = ".lock"
# A sweep job of trial_seeds=N: its .hydra/ is Hydra's, its runs are the seed_<s>/ directories in it.
TRIAL = "trial.json"
TRIAL_RUN_PREFIX = "seed_"

FINISHED = ("completed", "solved")
# What a run writes once it has started: a directory holding any of them holds a run.
RUN_FILES = (SUMMARY, TRIAL, CHECKPOINTS, METRICS, EVAL, EPISODES, TENSORBOARD)
# Besides RUN_FILES, what a run and the commands on it write into its directory (W&B's offline
# files, rlgrad eval's and export's): removed with the run by overwrite=true, which leaves the
# user's own files there alone.
RUN_EXTRAS = ("videos", "export", "wandb")
RUN_EXTRA_PATTERNS = ("eval_*.json", f"{TRIAL_RUN_PREFIX}*")
HYDRA_FILES = (CONFIG, HYDRA_CONFIG, OVERRIDES)


class RunLock:
    """One process trains into a run directory at a time: an exclusive ``flock`` on ``.lock``,
    held while the run lives. The kernel drops the lock of a process that dies (even by SIGKILL),
    so a lock left by a killed run is free again and the next run takes it over; the file keeps
    the holder's pid for the message."""

    def __init__(self, run_dir: str | Path):
        self.path = Path(run_dir) / LOCK
        self.file: TextIO | None = None

    def acquire(self) -> None:
        import fcntl
        import os
        import socket

        self.path.parent.mkdir(parents=True, exist_ok=True)
        file = self.path.open("a+")
        try:
            fcntl.flock(file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            file.seek(0)
            holder = file.read().split()
            file.close()
            who = f"pid {holder[0]}" + (f" on {holder[1]}" if len(holder) > 1 else "") if holder else "another process"
            raise RunDirError(f"run directory {self.path.parent} is in use by {who}: wait for that run to end "
                              "or stop it (Ctrl-C saves it), then run this again") from None
        file.seek(0)
        file.truncate()
        file.write(f"{os.getpid()} {socket.gethostname()}\n")
        file.flush()
        self.file = file

    def release(self) -> None:
        if self.file is not None:
            self.file.close()  # closing drops the flock; the file stays (the lock is the flock, not the file)
            self.file = None

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


class RunLog:
    """``train.log``: the run's own account, line by line (start, every metrics row, evaluations,
    checkpoints, the end), written by rank 0 whether the run came from the CLI or from Python.
    Its lines go to the file only (the console has the progress output); rlgrad's warnings go
    there too."""

    def __init__(self, run_dir: str | Path):
        import logging

        self.handler = logging.FileHandler(Path(run_dir) / TRAIN_LOG, mode="a", encoding="utf-8")
        self.handler.setFormatter(logging.Formatter("[%(asctime)s][%(levelname)s] - %(message)s"))
        self.log = logging.getLogger("rlgrad.run")
        self.log.setLevel(logging.INFO)
        self.log.propagate = False
        self.log.addHandler(self.handler)
        self.warnings = logging.getLogger("rlgrad")
        if not any(isinstance(h, logging.FileHandler) and h.baseFilename == self.handler.baseFilename
                   for h in logging.getLogger().handlers):  # Hydra's job log already writes this file
            self.warnings.addHandler(self.handler)

    def info(self, message: str, *args) -> None:
        self.log.info(message, *args)

    def close(self) -> None:
        self.log.removeHandler(self.handler)
        self.warnings.removeHandler(self.handler)
        self.handler.close()


def is_run_dir(path: str | Path) -> bool:
    return (Path(path) / CONFIG).is_file()


def holds_run(path: str | Path) -> bool:
    """Whether a directory holds a run that started (or a trial of ``trial_seeds``): what a new
    run must not silently replace. One that failed before it started left nothing behind."""
    return any((Path(path) / name).exists() for name in RUN_FILES)


def describe_run(path: str | Path) -> str:
    """``completed, seed 1, 2,048 steps``: what a directory's run is, for messages."""
    path = Path(path)
    trial = _read_json(path / TRIAL)
    if trial is not None:
        seeds = trial.get("seeds") or []
        statuses = ", ".join(trial.get("statuses") or []) or "unfinished"
        return f"a trial of seeds {', '.join(map(str, seeds))}: {statuses}"
    summary = read_summary(path)
    if summary is not None:
        steps = summary.get("env_steps")
        return f"{summary.get('status')}, seed {summary.get('seed')}" + (f", {steps:,} steps" if steps else "")
    seed = None
    try:
        import yaml

        seed = (yaml.safe_load((path / CONFIG).read_text()) or {}).get("seed")
    except (OSError, ValueError, AttributeError, ImportError):
        pass
    return "unfinished: no summary.json" + (f", seed {seed}" if seed is not None else "")


def claim(run_dir: str | Path, overwrite: bool, keep_hydra: bool = False, shown: str | Path | None = None) -> None:
    """Make ``run_dir`` a new run's directory. One that holds a run is refused (a RunDirError
    naming that run, resume= to continue it and overwrite=true) unless ``overwrite``: then the old
    run's files are removed, and anything else in the directory stays. ``keep_hydra``: Hydra has
    just written this command's ``.hydra/`` files there (they are the new run's). ``shown``: the
    directory as the message names it (default: as given)."""
    import shutil

    path = Path(run_dir)
    if not holds_run(path):
        return
    shown = path if shown is None else shown
    if not overwrite:
        if (path / TRIAL).is_file():
            go_on = "resume each of its seed_<s> directories"
        elif checkpoint_path(path).is_file():
            go_on = f"continue it with resume={shown}" + \
                (" and a larger total_steps" if (read_summary(path) or {}).get("status") in FINISHED else "")
        else:
            go_on = "it has no checkpoint to resume from"
        raise RunDirError(f"{shown} already holds a run ({describe_run(path)}): {go_on}; add overwrite=true to "
                          "replace it, or train into another directory")
    with RunLock(path):  # never under a run that is training right now
        names = [*RUN_FILES, *RUN_EXTRAS, *(() if keep_hydra else HYDRA_FILES)]
        entries = [path / name for name in names] + [p for pattern in RUN_EXTRA_PATTERNS for p in path.glob(pattern)]
        for entry in entries:
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            elif entry.exists() or entry.is_symlink():
                entry.unlink()
        if (path / TRAIN_LOG).is_file():  # emptied, not removed: a log handler may have it open already
            (path / TRAIN_LOG).open("w").close()


def checkpoint_path(run_dir: str | Path, name: str = LAST) -> Path:
    return Path(run_dir) / CHECKPOINTS / name


def write_summary(run_dir: str | Path, summary: dict) -> None:
    text = json.dumps(summary, indent=2) + "\n"
    atomic_write(Path(run_dir) / SUMMARY, lambda f: f.write(text.encode()))


def read_summary(run_dir: str | Path) -> dict | None:
    """The run's summary, or None when it has none (still running, or killed) or it is unreadable."""
    return _read_json(Path(run_dir) / SUMMARY)


def _read_json(path: Path) -> dict | None:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def failed_summary(cfg_like: dict, error: str) -> dict:
    """The summary of a run that failed before its trainer existed (nothing was trained)."""
    return {
        "status": "failed", "algo": (cfg_like.get("algo") or {}).get("name"),
        "env": (cfg_like.get("env") or {}).get("id"), "seed": cfg_like.get("seed"),
        "env_steps": 0, "episodes": 0, "wall_seconds": 0.0, "final_eval_return": None,
        "best_eval_return": None, "solved_at_step": None, "error": error,
    }


NEVER_STARTED = {".hydra", TRAIN_LOG, LOCK}  # all a run directory holds before its run starts


def remove_if_never_started(run_dir: str | Path) -> bool:
    """One rule for every run that fails before it starts (a bad config value, an env that cannot
    be built): it leaves no directory, so nothing in ``outputs/`` looks like a run. A directory
    holding anything the run wrote (metrics, checkpoints) is kept. Returns whether it was removed."""
    import shutil

    path = Path(run_dir)
    if not path.is_dir() or any(entry.name not in NEVER_STARTED for entry in path.iterdir()):
        return False
    shutil.rmtree(path, ignore_errors=True)
    return True


def remove_empty_parents(path: str | Path, root: str | Path) -> None:
    """After a never-started run's directory is gone: the folders above it that are now empty, up
    to ``root`` (not included). Hydra made ``outputs/<algo>-<env>/`` for that run alone, and an
    empty one would look like a group of runs. A folder holding anything (other runs) stays."""
    root = Path(root).resolve()
    for parent in Path(path).resolve().parents:
        if root not in parent.parents:  # reached root, or the run was never under it
            return
        try:
            parent.rmdir()  # only ever removes an empty folder
        except OSError:
            return


def save_config(run_dir: Path, config) -> None:
    """``.hydra/config.yaml``: the run's validated config with every derived value resolved (the
    env's name and solved return, the backend ``auto`` picked), over what Hydra wrote as composed."""
    import dataclasses

    from omegaconf import OmegaConf

    text = OmegaConf.to_yaml(OmegaConf.create(dataclasses.asdict(config)))
    atomic_write(Path(run_dir) / CONFIG, lambda f: f.write(text.encode()))
