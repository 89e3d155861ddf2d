"""Run directories: found, loaded, grouped into experiments and named.

Every directory under a path that holds ``.hydra/config.yaml`` is a run (a trial directory,
holding ``trial.json``, is looked into: its ``seed_<s>/`` sub-runs are the runs). Runs whose
configs are equal except for ``seed`` (and keys that do not change an experiment) form a group,
per env, named by the overrides that differ between the env's groups (``algo=a2c algo.lr=0.001``).
The curve readers (:func:`read_eval_curve`, :func:`read_episodes`) and a trial's aggregate over
its seeds (:func:`aggregate_trial`) serve ``rlgrad train`` and the benchmarks too.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rlgrad.analysis.stats import TRAIN_WINDOW, iqm, training_curve
from rlgrad.errors import UserError
from rlgrad.rundir import CONFIG as RUN_CONFIG
from rlgrad.rundir import EPISODES, EVAL, FINISHED, HYDRA_CONFIG, OVERRIDES, SUMMARY, TRIAL, TRIAL_RUN_PREFIX

UNFINISHED = "unfinished"  # no summary.json: still running, or killed before it could write one
# Keys that never make two runs different experiments: grouping and group names ignore them.
IGNORED_KEYS = ("seed", "resume", "progress", "trial_seeds", "overwrite")
# The env is the section a group is listed in, so it is never part of a group's name.
SECTION_KEYS = ("env", "env.id", "env.name")
# trial_seeds=N: the trial's value from its seeds' values (config trial_aggregate)
TRIAL_AGGREGATES = {"mean": lambda v: float(np.mean(v)), "min": lambda v: float(np.min(v)), "iqm": iqm}


def aggregate_trial(values: list[float], aggregate: str) -> float:
    """A trial's value: the ``aggregate`` (mean | min | iqm) of its seeds' values."""
    return TRIAL_AGGREGATES[aggregate](values)


@dataclass
class Run:
    path: Path
    config: dict  # the resolved config of .hydra/config.yaml
    overrides: list[str]  # .hydra/overrides.yaml: what the command line changed
    choices: dict  # config group -> option (.hydra/hydra.yaml runtime.choices)
    summary: dict | None
    status: str  # completed | solved | failed | interrupted | unfinished | unreadable | ...
    steps: np.ndarray = field(default_factory=lambda: np.zeros(0))  # eval.csv
    returns: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # eval.csv's episode (training episodes at each evaluation); empty in a file from before the column
    episodes: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # curve=train: the smoothed training_curve of episodes.csv, on the x axis it was loaded for
    # (load_training_curves); None when the run has no episodes.csv
    train: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def finished(self) -> bool:
        return self.status in FINISHED

    @property
    def seed(self):
        return self.config.get("seed")

    @property
    def env(self) -> str:
        env = self.config.get("env") if isinstance(self.config, dict) else None
        env_id = env.get("id") if isinstance(env, dict) else None
        return str(env_id or (self.summary or {}).get("env") or "?")

    def curve(self, kind: str, x: str = "steps") -> tuple[np.ndarray, np.ndarray] | None:
        """``(x, returns)`` of the eval or train curve, ``x`` env steps or training episodes; None
        when the run has none (for ``x=episodes``: an eval.csv without its episode column)."""
        if kind == "train":
            return self.train
        xs = self.steps if x == "steps" else self.episodes
        return (xs, self.returns) if xs.size else None


@dataclass
class Group:
    name: str
    runs: list[Run]
    env: str = "?"

    @property
    def finished(self) -> list[Run]:
        return [r for r in self.runs if r.finished]

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.runs)



# ---- finding and loading runs ------------------------------------------------------------------
def _natural_key(path: Path) -> list:
    """Sort ``sweep/10`` after ``sweep/9``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", str(path))]


def find_run_dirs(paths: Sequence[str | Path]) -> list[Path]:
    """Run directories in or under ``paths`` (a run directory contains ``.hydra/config.yaml``).

    A trial directory (it holds ``trial.json`` beside Hydra's ``.hydra/``) is not a run: its
    ``seed_<s>/`` sub-directories are. In the order of ``paths``, each path's runs sorted
    naturally (``sweep/2`` before ``sweep/10``); a run reached twice is listed once.
    """
    found: dict[Path, None] = {}
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise UserError(f"'{path}' does not exist: give run or sweep directories, for example outputs/multirun/<date>_<time>")
        if not path.is_dir():
            raise UserError(f"'{path}' is not a directory: give run or sweep directories")
        here = []
        for root, dirs, _files in os.walk(path):
            if (Path(root) / TRIAL).is_file():
                dirs[:] = [d for d in dirs if d.startswith(TRIAL_RUN_PREFIX)]
            elif (Path(root) / RUN_CONFIG).is_file():
                here.append(Path(root).resolve())
                dirs.clear()  # runs do not nest
            else:
                dirs[:] = [d for d in dirs if not d.startswith(".")]  # .submitit, .git ...
        for run_dir in sorted(here, key=_natural_key):
            found.setdefault(run_dir, None)
    return list(found)


def _read_yaml(path: Path):
    from omegaconf import OmegaConf

    node = OmegaConf.load(path)
    try:
        return OmegaConf.to_container(node, resolve=True)
    except Exception:  # an interpolation that only Hydra could resolve: keep it as written
        return OmegaConf.to_container(node, resolve=False)


def read_eval_curve(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, return_mean)`` from a run's eval.csv; empty arrays when there is none."""
    return _read_columns(path, "step", "return_mean")


def read_eval_episodes(path: Path) -> np.ndarray:
    """The training episodes at each evaluation of a run's eval.csv (its ``episode`` column);
    empty when the file has no such column (written before rlgrad recorded it) or no file."""
    steps, episodes = _read_columns(path, "step", "episode")
    return episodes if steps.size == read_eval_curve(path)[0].size else np.zeros(0)


def read_episodes(path: Path, x: str = "steps") -> tuple[np.ndarray, np.ndarray] | None:
    """``(step, return)`` of every training episode in a run's episodes.csv (``x=episodes``:
    ``(episode, return)``); None when there is none."""
    return _read_columns(path, "step" if x == "steps" else "episode", "return") if path.is_file() else None


def _read_columns(path: Path, x: str, y: str) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    if path.is_file():
        with path.open(newline="") as f:
            for row in csv.DictReader(f):
                try:
                    x_value, y_value = float(row[x]), float(row[y])
                except (KeyError, TypeError, ValueError):
                    continue  # a torn last line of a killed run, or a column the file does not have
                xs.append(x_value)
                ys.append(y_value)
    return np.asarray(xs), np.asarray(ys)


def _hydra_file(path: Path, name: Path) -> Path:
    """A run's Hydra file; a trial's seed run without its own gets the trial's (same command)."""
    own = path / name
    if not own.is_file() and (path.parent / TRIAL).is_file():
        return path.parent / name
    return own


def load_run(path: Path) -> Run:
    path = Path(path)
    try:
        config = _read_yaml(path / RUN_CONFIG) or {}
    except Exception as exc:
        raise UserError(f"cannot read {path / RUN_CONFIG}: {str(exc).splitlines()[0] if str(exc) else exc}") from None
    overrides_path = _hydra_file(path, OVERRIDES)
    overrides = [str(o) for o in (_read_yaml(overrides_path) or [])] if overrides_path.is_file() else []
    choices = {}
    hydra_path = _hydra_file(path, HYDRA_CONFIG)
    if hydra_path.is_file():
        try:
            hydra_cfg = _read_yaml(hydra_path) or {}
            choices = dict(((hydra_cfg.get("hydra") or {}).get("runtime") or {}).get("choices") or {})
        except Exception:
            choices = {}
    summary, status = None, UNFINISHED
    summary_path = path / SUMMARY
    if summary_path.is_file():
        try:
            summary = json.loads(summary_path.read_text())
            status = str(summary.get("status", "unreadable"))
        except (json.JSONDecodeError, OSError, AttributeError):
            summary, status = None, "unreadable"
    steps, returns = read_eval_curve(path / EVAL)
    return Run(path, config, overrides, choices, summary, status, steps, returns, read_eval_episodes(path / EVAL))


def load_training_curves(runs: list[Run], window: int = TRAIN_WINDOW, x: str = "steps") -> None:
    """Read and smooth the episodes.csv of every finished run (only curve=train needs them),
    against env steps or (``x=episodes``) training episodes."""
    for run in runs:
        if run.finished:
            episodes = read_episodes(run.path / EPISODES, x)
            run.train = None if episodes is None else training_curve(*episodes, window=window)



# ---- groups and their names --------------------------------------------------------------------
def flatten(node, prefix: str = "") -> dict:
    """Nested dicts -> ``{"algo.lr": 0.001, ...}``; lists stay values."""
    flat = {}
    for key, value in (node or {}).items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            flat.update(flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def experiment_key(config: dict) -> str:
    """What makes two runs the same experiment: the config without seed and the ignored keys.
    A key at null counts as absent: a run from before the key existed (``total_episodes``) is the
    same experiment as a new run that leaves it at null."""
    flat = {k: v for k, v in flatten(config).items()
            if k.split(".")[0] not in IGNORED_KEYS and not k.startswith("hydra.") and v is not None}
    return json.dumps(flat, sort_keys=True, default=str)


def parse_override(text: str) -> tuple[str, str]:
    """``"+algo.lr=1e-3"`` -> ``("algo.lr", "1e-3")``."""
    key, _, value = text.partition("=")
    return key.lstrip("+"), value


def _ignored_override(key: str) -> bool:
    return (key.split(".")[0] in IGNORED_KEYS or key.startswith("hydra") or key.startswith("~")
            or key in SECTION_KEYS)


def format_value(value) -> str:
    """Short, stable spelling of a config value: floats with 4 significant digits (1e-3 -> 0.001)."""
    if isinstance(value, bool) or value is None:
        return str(value).lower() if isinstance(value, bool) else "null"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            return value
        if re.fullmatch(r"[+-]?\d+", value):
            return value
        return f"{number:.4g}" if math.isfinite(number) else value
    if isinstance(value, dict) and "name" in value:
        return str(value["name"])  # a config group (algo, env, model): its option's name
    return json.dumps(value) if isinstance(value, (list, dict)) else str(value)



DEFAULT = "default"  # the value of a key a run does not have: an optional group not chosen


def _value_of(run: Run, key: str, overrides: dict[str, str], short: bool = True) -> str:
    """The value of ``key`` for ``run``: its override, else its group choice, else its config.

    ``short`` rounds floats to 4 significant digits; without it values are spelled in full.
    """
    spell = format_value if short else (lambda v: v if isinstance(v, str) else json.dumps(v, default=str))
    if key in overrides:
        return spell(overrides[key])
    if key in run.choices and run.choices[key] is not None:
        return str(run.choices[key])
    flat = flatten(run.config)
    if key in flat:
        return spell(flat[key])
    node = run.config.get(key) if isinstance(run.config, dict) else None
    return format_value(node) if node is not None else DEFAULT


def name_groups(groups: list[list[Run]]) -> list[str]:
    """One readable, unique name per group: ``key=value`` for the overrides that differ.

    Meant for the groups of one env (its section names the env: ``env``, ``env.id`` and
    ``env.name`` never appear). Values come from each group's first run's overrides; a group that
    did not override a key that others did gets its value from its config, and leaves the key
    out where it has none (``experiment`` not chosen: at its default). Keys equal in every group
    are left out. When overrides do not tell groups apart (runs started by different commands,
    or configs edited between runs), the config keys that differ are added; a numbered suffix is
    the last resort.
    """
    reps = [g[0] for g in groups]
    parsed = [dict(parse_override(o) for o in r.overrides if not _ignored_override(parse_override(o)[0])) for r in reps]
    keys = list(dict.fromkeys(k for p in parsed for k in p))
    if len(groups) == 1:
        name = " ".join(f"{k}={format_value(v)}" for k, v in parsed[0].items())
        return [name or f"algo={(reps[0].config.get('algo') or {}).get('name', '?')}"]

    def differing(short: bool) -> tuple[list[str], list[str]]:
        table = [{k: _value_of(r, k, p, short) for k in keys} for r, p in zip(reps, parsed, strict=True)]
        varying = [k for k in keys if len({row[k] for row in table}) > 1]
        return varying, [" ".join(f"{k}={row[k]}" for k in varying if row[k] != DEFAULT) for row in table]

    def clash(names: list[str]) -> bool:
        return len(set(names)) < len(names)

    varying, names = differing(short=True)
    if clash(names):  # values that differ only past 4 digits (Optuna's floats): spell them in full
        varying, names = differing(short=False)
    if clash(names):
        flats = [flatten(r.config) for r in reps]
        config_keys = list(dict.fromkeys(k for f in flats for k in f if not _ignored_override(k)))
        differ = [k for k in config_keys if k not in varying and len({json.dumps(f.get(k), default=str) for f in flats}) > 1]
        extra = differ[:4]
        names = [" ".join(filter(None, [name, *(f"{k}={format_value(f.get(k))}" for k in extra)])) for name, f in zip(names, flats, strict=True)]
    names = [name or "defaults" for name in names]
    seen: dict[str, int] = {}
    unique = []
    for name in names:
        seen[name] = seen.get(name, 0) + 1
        unique.append(name if names.count(name) == 1 else f"{name} #{seen[name]}")
    return unique


def group_runs(runs: list[Run]) -> list[Group]:
    """Runs with equal configs (seed and ignored keys aside), env by env in the order they appear."""
    by_env: dict[str, dict[str, list[Run]]] = {}
    for run in runs:
        by_env.setdefault(run.env, {}).setdefault(experiment_key(run.config), []).append(run)
    groups = []
    for env, by_key in by_env.items():
        members = list(by_key.values())
        groups += [Group(name, runs, env) for name, runs in zip(name_groups(members), members, strict=True)]
    return groups


def sections(groups: list[Group]) -> list[tuple[str, list[Group]]]:
    """``(env, its groups)`` in the order the envs first appear."""
    by_env: dict[str, list[Group]] = {}
    for group in groups:
        by_env.setdefault(group.env, []).append(group)
    return list(by_env.items())

