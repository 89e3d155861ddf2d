"""``rlgrad report PATH... [out=DIR plot=true|false baseline=GROUP curve=eval|train x=steps|episodes]``: compare runs.

Every directory under each PATH that holds ``.hydra/config.yaml`` is a run (a trial directory,
holding ``trial.json``, is looked into: its ``seed_<s>/`` sub-runs are the runs). Runs are split by
environment (``env.id``): each env is a section of its own, with its own table and plot panel.
Within an env, runs whose configs are equal except for ``seed`` (and keys that do not change an
experiment: ``resume``, ``progress``, ``trial_seeds``, ``overwrite``) form a group, named by the
overrides that differ between the env's groups (``algo=a2c algo.lr=0.001``). Per group, over the runs that
finished (``summary.json`` status ``completed`` or ``solved``):

- final and best evaluation return: mean ± sample std over seeds, and the IQM (interquartile
  mean: the mean of the middle 50 %, robust to one lucky or unlucky seed), and the final
  evaluation's mean episode length (a final return far below the best often comes with episodes
  that all run to the time limit);
- how many of the runs that had a ``stop_return`` solved, the median env steps (``x=episodes``:
  training episodes) and wall seconds to do so;
- mean steps per second.

``baseline=GROUP`` compares every other group of an env with that env's baseline group on final
evaluation return: the probability of improvement (rliable's ``P(X > Y)`` over seeds) with a
95 % bootstrap CI, and a 95 % bootstrap CI of the IQM difference.

Failed, interrupted and unfinished runs (no ``summary.json``: still running, or killed) are
counted and listed apart, never averaged in. Outputs: the tables on stdout, ``report.md``,
``report.csv`` (full precision, one row per group, with its env) and ``learning_curves.png`` (one
panel per env: return vs env steps, or with ``x=episodes`` vs training episodes, the mean over
seeds with a 95 % bootstrap confidence band; the evaluation return, or with ``curve=train`` the
training episodes' return) in ``out=DIR`` (default: the first PATH).

The statistics are pure functions of plain numbers (:func:`iqm`, :func:`mean_std`,
:func:`bootstrap_band`, :func:`probability_of_improvement`, :func:`bootstrap_difference_ci`,
:func:`compare`, :func:`group_stats`, :func:`interpolate_curve`, :func:`training_curve`),
testable without files.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np

from rlgrad.commands import CommandSpec, Key, parse_key_values
from rlgrad.errors import UserError
from rlgrad.rundir import CONFIG as RUN_CONFIG
from rlgrad.rundir import EPISODES, EVAL, FINISHED, HYDRA_CONFIG, OVERRIDES, SUMMARY, TRIAL, TRIAL_RUN_PREFIX

CURVES = ("eval", "train")
AXES = ("steps", "episodes")  # x=: env steps, or training episodes (eval.csv's and episodes.csv's episode)
SPEC = CommandSpec(
    name="report", usage="PATH... [key=value ...]",
    summary="Compare runs and sweeps under PATH...: per env a table (stdout, report.md, report.csv) and a "
            "panel of learning_curves.png.",
    keys={
        "out": Key(str, "the first PATH", "where report.md, report.csv and learning_curves.png go"),
        "plot": Key(bool, "true", "write learning_curves.png"),
        "baseline": Key(str, "none", "a group name (algo=reinforce): P(improvement) and IQM-difference CIs vs it"),
        "curve": Key(str, "eval", "eval (evaluation returns) | train (training episodes' returns)"),
        "x": Key(str, "steps", "steps | episodes: the plot's x axis, and what the table's to-solve column counts"),
    },
    examples=["outputs/multirun/2026-01-01_12-00-00-000000",
              "outputs/multirun/A outputs/multirun/B out=reports/a_vs_b",
              "outputs/multirun/2026-01-01_12-00-00-000000 baseline=algo=reinforce curve=train",
              "outputs/reinforce-cartpole x=episodes curve=train"],
    positional=-1,
)
UNFINISHED = "unfinished"  # no summary.json: still running, or killed before it could write one
# Keys that never make two runs different experiments: grouping and group names ignore them.
IGNORED_KEYS = ("seed", "resume", "progress", "trial_seeds", "overwrite")
# The env is the section a group is listed in, so it is never part of a group's name.
SECTION_KEYS = ("env", "env.id", "env.name")
CONFIDENCE = 0.95
RESAMPLES = 2000
GRID_POINTS = 100
MIN_SEEDS = 3  # below this many finished runs per group a comparison is noise
TRAIN_WINDOW = 10  # curve=train: each run's episode returns smoothed over this many episodes
COMPARISON_COLUMNS = [
    "baseline", "prob_improvement", "prob_improvement_low", "prob_improvement_high",
    "iqm_difference", "iqm_difference_low", "iqm_difference_high",
]
CSV_COLUMNS = [
    "env", "group", "runs", "finished", "failed", "interrupted", "unfinished", "seeds",
    "final_return_mean", "final_return_std", "final_return_iqm",
    "best_return_mean", "best_return_std", "best_return_iqm",
    "solved", "stop_return_runs", "solve_steps_median", "solve_seconds_median", "sps_mean",
    *COMPARISON_COLUMNS, "final_length_mean", "solve_episodes_median",
]


# ---- pure statistics ---------------------------------------------------------------------------
def _values(values) -> np.ndarray:
    """The numbers of ``values`` as a float array, None and NaN left out."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    return x[~np.isnan(x)]


def mean_std(values) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1) over seeds; std is NaN for a single value.

    >>> mean_std([1.0, 2.0, 3.0])
    (2.0, 1.0)
    """
    x = np.asarray([v for v in values if v is not None], dtype=float)
    if x.size == 0:
        return math.nan, math.nan
    return float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else math.nan


def iqm_rows(samples) -> np.ndarray:
    """The IQM of every row of ``samples`` (``[rows, n]``, no NaN): see :func:`iqm`."""
    x = np.sort(np.asarray(samples, dtype=float), axis=-1)
    n = x.shape[-1]
    cut = int(0.25 * n)
    return x[..., cut:n - cut].mean(axis=-1)


def iqm(values) -> float:
    """Interquartile mean: the mean of the middle 50 % (``floor(n/4)`` values cut from each end).

    The same as ``scipy.stats.trim_mean(values, 0.25)`` (and rliable's IQM); below 4 values
    nothing is cut and it is the plain mean.

    >>> iqm([0.0, 1.0, 2.0, 100.0])
    1.5
    """
    x = np.asarray([v for v in values if v is not None], dtype=float)
    return float(iqm_rows(x[None])[0]) if x.size else math.nan


def median(values) -> float:
    x = [v for v in values if v is not None]
    return float(np.median(x)) if x else math.nan


def bootstrap_band(samples, confidence: float = CONFIDENCE, resamples: int = RESAMPLES,
                   seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Percentile-bootstrap confidence interval of the mean over rows, for every column.

    ``samples`` is ``[runs, points]``; NaN marks a point a run does not cover, and each point's
    interval is computed from the runs that cover it. Columns with the same coverage share their
    resampled run indices, so a band is smooth along a curve. Deterministic for a given ``seed``.
    With one run the interval is that run's value.
    """
    samples = np.asarray(samples, dtype=float)
    if samples.ndim == 1:
        samples = samples[:, None]
    runs, points = samples.shape
    low, high = np.full(points, np.nan), np.full(points, np.nan)
    if runs == 0:
        return low, high
    rng = np.random.default_rng(seed)
    alpha = (1.0 - confidence) / 2
    covered = ~np.isnan(samples)
    patterns, which = np.unique(covered.T, axis=0, return_inverse=True)
    for p, pattern in enumerate(patterns):
        rows = np.flatnonzero(pattern)
        if rows.size == 0:
            continue
        cols = np.flatnonzero(which.reshape(-1) == p)
        data = samples[np.ix_(rows, cols)]  # [k, c], no NaN
        index = rng.integers(0, rows.size, size=(resamples, rows.size))
        means = data[index].mean(axis=1)  # [resamples, c]
        low[cols], high[cols] = np.quantile(means, [alpha, 1.0 - alpha], axis=0)
    return low, high


def bootstrap_ci(values, confidence: float = CONFIDENCE, resamples: int = RESAMPLES, seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap confidence interval of the mean of ``values`` (1-D)."""
    low, high = bootstrap_band(np.asarray(values, dtype=float)[:, None], confidence, resamples, seed)
    return float(low[0]), float(high[0])


def _probability_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) (ties 1/2) for every row pair of ``x`` ``[r, n]`` and ``y`` ``[r, m]``."""
    out = np.empty(x.shape[0])
    chunk = max(1, 4_000_000 // (x.shape[1] * y.shape[1]))  # bounds the [chunk, n, m] comparison
    for start in range(0, x.shape[0], chunk):
        diff = x[start:start + chunk, :, None] - y[start:start + chunk, None, :]
        out[start:start + chunk] = ((diff > 0) + 0.5 * (diff == 0)).mean(axis=(1, 2))
    return out


def probability_of_improvement(x, y) -> float:
    """P(X > Y): the chance that a random seed of ``x`` beats a random seed of ``y``, ties 1/2.

    The Mann-Whitney U statistic of ``x`` over ``y`` divided by ``n * m``, as rliable's
    probability of improvement (None and NaN values are left out; NaN if either side is empty).

    >>> probability_of_improvement([1, 2, 3], [0, 0, 0])
    1.0
    >>> probability_of_improvement([1, 2], [1, 3])  # pairs 1v1, 1v3, 2v1, 2v3: (0.5 + 0 + 1 + 0) / 4
    0.375
    """
    x, y = _values(x), _values(y)
    if x.size == 0 or y.size == 0:
        return math.nan
    return float(_probability_rows(x[None], y[None])[0])


def _bootstrap_pairs(x: np.ndarray, y: np.ndarray, resamples: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``resamples`` resamplings of the seeds of each group, within the group: ``[r, n]``, ``[r, m]``."""
    rng = np.random.default_rng(seed)
    return (x[rng.integers(0, x.size, size=(resamples, x.size))],
            y[rng.integers(0, y.size, size=(resamples, y.size))])


def _percentiles(values: np.ndarray, confidence: float) -> tuple[float, float]:
    alpha = (1.0 - confidence) / 2
    low, high = np.quantile(values, [alpha, 1.0 - alpha])
    return float(low), float(high)


def bootstrap_probability_ci(x, y, confidence: float = CONFIDENCE, resamples: int = RESAMPLES,
                             seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap CI of :func:`probability_of_improvement`, seeds resampled per group.

    >>> bootstrap_probability_ci([1, 2, 3], [0, 0, 0])
    (1.0, 1.0)
    """
    x, y = _values(x), _values(y)
    if x.size == 0 or y.size == 0:
        return math.nan, math.nan
    xs, ys = _bootstrap_pairs(x, y, resamples, seed)
    return _percentiles(_probability_rows(xs, ys), confidence)


def bootstrap_difference_ci(x, y, statistic=iqm_rows, confidence: float = CONFIDENCE,
                            resamples: int = RESAMPLES, seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap CI of ``statistic(x) - statistic(y)``, seeds resampled per group.

    ``statistic`` maps ``[resamples, n]`` to ``[resamples]`` (default: :func:`iqm_rows`).

    >>> bootstrap_difference_ci([5, 5, 5], [2, 2, 2, 2])
    (3.0, 3.0)
    """
    x, y = _values(x), _values(y)
    if x.size == 0 or y.size == 0:
        return math.nan, math.nan
    xs, ys = _bootstrap_pairs(x, y, resamples, seed)
    return _percentiles(statistic(xs) - statistic(ys), confidence)


def compare(x, y, min_seeds: int = MIN_SEEDS, seed: int = 0) -> dict:
    """A group's values ``x`` against the baseline's ``y``: the numbers of one comparison.

    ``runs``/``baseline_runs`` count the values; below ``min_seeds`` on either side the
    statistics are NaN (``meaningful`` is False): a bootstrap over one or two seeds says nothing.
    """
    x, y = _values(x), _values(y)
    out = {"runs": int(x.size), "baseline_runs": int(y.size), "meaningful": min(x.size, y.size) >= min_seeds,
           "prob_improvement": math.nan, "prob_improvement_low": math.nan, "prob_improvement_high": math.nan,
           "iqm_difference": math.nan, "iqm_difference_low": math.nan, "iqm_difference_high": math.nan}
    if out["meaningful"]:
        out["prob_improvement"] = probability_of_improvement(x, y)
        out["prob_improvement_low"], out["prob_improvement_high"] = bootstrap_probability_ci(x, y, seed=seed)
        out["iqm_difference"] = iqm(x) - iqm(y)
        out["iqm_difference_low"], out["iqm_difference_high"] = bootstrap_difference_ci(x, y, seed=seed)
    return out


def comparison_sentence(name: str, baseline: str, c: dict) -> str:
    """One comparison in words (stdout and report.md)."""
    if not c["meaningful"]:
        return (f"{name} vs {baseline}: not meaningful with {c['runs']} and {c['baseline_runs']} finished runs "
                f"(needs at least {MIN_SEEDS} in each)")
    return (f"{name} beats {baseline} on final return with probability {c['prob_improvement']:.2f} "
            f"({CONFIDENCE:.0%} CI {c['prob_improvement_low']:.2f}-{c['prob_improvement_high']:.2f}); "
            f"IQM difference {c['iqm_difference']:+.1f} "
            f"({CONFIDENCE:.0%} CI {c['iqm_difference_low']:+.1f} to {c['iqm_difference_high']:+.1f})")


def interpolate_curve(steps, values, grid, hold_last: bool = False) -> np.ndarray:
    """``values`` at ``steps`` linearly interpolated onto ``grid``; NaN outside the run's steps.

    ``hold_last`` carries the last value to the right: for runs that stopped early because they
    were solved, whose policy would have stayed at that level.
    """
    steps, values, grid = (np.asarray(a, dtype=float) for a in (steps, values, grid))
    out = np.full(grid.shape, np.nan)
    if steps.size == 0:
        return out
    order = np.argsort(steps, kind="stable")
    steps, values = steps[order], values[order]
    inside = (grid >= steps[0]) & (grid <= steps[-1])
    out[inside] = np.interp(grid[inside], steps, values)
    if hold_last:
        out[grid > steps[-1]] = values[-1]
    return out


def common_grid(curves: list[tuple[np.ndarray, np.ndarray]], points: int = GRID_POINTS) -> np.ndarray:
    """Evenly spaced steps from the earliest to the latest evaluation of any run."""
    firsts = [s.min() for s, _ in curves if len(s)]
    lasts = [s.max() for s, _ in curves if len(s)]
    if not firsts:
        return np.zeros(0)
    start, stop = min(firsts), max(lasts)
    return np.array([start]) if stop <= start else np.linspace(start, stop, points)


def rolling_mean(values, window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` values (over the values so far at the start).

    >>> rolling_mean([1, 2, 3, 4], 2).tolist()
    [1.0, 1.5, 2.5, 3.5]
    """
    x = np.asarray(values, dtype=float)
    total = np.concatenate([[0.0], np.cumsum(x)])
    count = np.arange(1, x.size + 1)
    return (total[1:] - total[np.maximum(count - window, 0)]) / np.minimum(count, window)


def training_curve(steps, returns, window: int = TRAIN_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """Per-episode training returns -> one point per step at which episodes ended.

    Episodes in step order (file order within a step), smoothed by :func:`rolling_mean`; several
    episodes end at the same step (one update, several envs or workers), and the point there is the
    mean of the last ``window`` episodes finished by then. Given episode numbers for ``steps``
    (``x=episodes``), every episode is a point.

    >>> [a.tolist() for a in training_curve([10, 10, 20], [1.0, 3.0, 5.0], window=2)]
    [[10.0, 20.0], [2.0, 4.0]]
    """
    steps, returns = np.asarray(steps, dtype=float), np.asarray(returns, dtype=float)
    if steps.size == 0:
        return steps, returns
    order = np.argsort(steps, kind="stable")
    steps, smoothed = steps[order], rolling_mean(returns[order], window)
    last = np.append(steps[1:] != steps[:-1], True)  # the last episode of every step
    return steps[last], smoothed[last]


def group_stats(summaries: list[dict]) -> dict:
    """The table's numbers for one group, from the ``summary.json`` dicts of its finished runs.

    ``solved`` counts only the runs that had a ``stop_return`` (``stop_return_runs``): a run
    without one could not be solved, and ``solved`` is None when no run had one.
    """
    final = [s.get("final_eval_return") for s in summaries]
    best = [s.get("best_eval_return") for s in summaries]
    # None in the summaries of runs from before it was recorded: left out of the mean
    final_length = [s.get("final_eval_length") for s in summaries]
    solved = [s for s in summaries if s.get("solved_at_step") is not None]
    attempted = [s for s in summaries if s.get("stop_return") is not None or s.get("solved_at_step") is not None]
    final_mean, final_std = mean_std(final)
    best_mean, best_std = mean_std(best)
    return {
        "final_return_mean": final_mean, "final_return_std": final_std, "final_return_iqm": iqm(final),
        "best_return_mean": best_mean, "best_return_std": best_std, "best_return_iqm": iqm(best),
        "final_length_mean": mean_std(final_length)[0],
        "solved": len(solved) if attempted else None,
        "stop_return_runs": len(attempted),
        "solve_steps_median": median([s["solved_at_step"] for s in solved]),
        "solve_episodes_median": median([s.get("solved_at_episode") for s in solved]),
        "solve_seconds_median": median([s.get("solved_at_seconds") for s in solved]),
        "sps_mean": mean_std([s.get("sps") for s in summaries])[0],
    }


def match_names(value: str, names: list[str]) -> list[str]:
    """The names ``value`` picks: the one equal to it, else every one that contains it.

    >>> match_names("algo=a2c", ["algo=a2c", "algo=a2c algo.lr=0.001"])
    ['algo=a2c']
    >>> match_names("reinforce", ["algo=a2c", "algo=reinforce"])
    ['algo=reinforce']
    """
    if value in names:
        return [value]
    return [name for name in names if value in name]


# ---- run directories ---------------------------------------------------------------------------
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


def pick_baselines(value: str, groups: list[Group]) -> dict[str, list[Group]]:
    """env -> its groups that ``baseline=value`` names (:func:`match_names`); one is its baseline.

    An env where it names none or several has no baseline; a value that gives no env one is a
    one-line error listing the names to choose from.
    """
    picked = {env: [g for g in members if g.name in match_names(value, [m.name for m in members])]
              for env, members in sections(groups)}
    if not any(len(matches) == 1 for matches in picked.values()):
        several = next((matches for matches in picked.values() if len(matches) > 1), None)
        if several:
            raise UserError(f"baseline={value} matches {len(several)} groups on {several[0].env}: "
                            f"{', '.join(g.name for g in several)}; give one name in full")
        every = list(dict.fromkeys(g.name for g in groups))
        raise UserError(f"baseline={value} matches no group: give one of {', '.join(every)}")
    return picked


def final_returns(group: Group) -> list:
    """The final evaluation returns of a group's finished runs: what comparisons compare."""
    return [(r.summary or {}).get("final_eval_return") for r in group.finished]


# ---- the table ---------------------------------------------------------------------------------
def group_row(group: Group, comparison: dict | None = None, baseline: str = "") -> dict:
    """One row of report.csv: counts, seeds, :func:`group_stats` and the comparison, if any."""
    finished = group.finished
    seeds = sorted({r.seed for r in finished if r.seed is not None})
    comparison = comparison or {}
    return {
        "env": group.env,
        "group": group.name,
        "runs": len(group.runs),
        "finished": len(finished),
        "failed": group.count("failed"),
        "interrupted": group.count("interrupted"),
        "unfinished": len(group.runs) - len(finished) - group.count("failed") - group.count("interrupted"),
        "seeds": " ".join(str(s) for s in seeds),
        **group_stats(cast("list[dict]", [r.summary for r in finished])),  # finished: its status came from its summary
        **{k: comparison.get(k, math.nan) for k in COMPARISON_COLUMNS},
        "baseline": comparison.get("baseline", baseline),
        "comparison": comparison or None,  # for the sentences; report.csv has its numbers
    }


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _num(x: float, spec: str = ".1f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _pm(mean: float, std: float) -> str:
    if math.isnan(mean):
        return "-"
    return _num(mean) if math.isnan(std) else f"{_num(mean)} ± {_num(std)}"


def display_rows(rows: list[dict], x: str = "steps") -> tuple[list[str], list[list[str]]]:
    """The human table (stdout and report.md): header and formatted cells. ``final length`` is
    the final evaluation's mean episode length, beside its return; ``x=episodes`` counts the
    training episodes to solve instead of the env steps."""
    header = ["group", "runs", "final return", "final length", "final IQM", "best return", "best IQM", "solved",
              f"{x} to solve", "s to solve", "steps/s", "not included"]
    to_solve = "solve_steps_median" if x == "steps" else "solve_episodes_median"
    cells = []
    for r in rows:
        others = [f"{r[k]} {k}" for k in ("failed", "interrupted", "unfinished") if r[k]]
        cells.append([
            r["group"], f"{r['finished']}/{r['runs']}",
            _pm(r["final_return_mean"], r["final_return_std"]), _num(r.get("final_length_mean", math.nan)),
            _num(r["final_return_iqm"]),
            _pm(r["best_return_mean"], r["best_return_std"]), _num(r["best_return_iqm"]),
            "-" if r["solved"] is None else f"{r['solved']}/{r['stop_return_runs']}",
            _num(r.get(to_solve, math.nan), ",.0f"), _num(r["solve_seconds_median"]),
            _num(r["sps_mean"], ",.0f"), ", ".join(others) or "-",
        ])
    return header, cells


def text_table(header: list[str], cells: list[list[str]]) -> str:
    widths = [max(len(h), *(len(row[i]) for row in cells)) if cells else len(h) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)).rstrip(),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip() for row in cells]
    return "\n".join(lines)


def markdown_table(header: list[str], cells: list[list[str]]) -> str:
    def line(values):
        return "| " + " | ".join(v.replace("|", "\\|") for v in values) + " |"

    return "\n".join([line(header), "|" + "|".join("---" for _ in header) + "|", *(line(row) for row in cells)])


def _relative(path: Path, root: Path | None) -> str:
    if root is not None:
        try:
            return str(path.relative_to(root)) or "."
        except ValueError:
            pass
    return str(path)


def _label(group: Group, several_envs: bool) -> str:
    return f"{group.env} {group.name}" if several_envs else group.name


def excluded_lines(groups: list[Group], root: Path | None) -> list[str]:
    """One line per run left out of the statistics, with its status and why."""
    several_envs = len(sections(groups)) > 1
    lines = []
    for group in groups:
        for run in group.runs:
            if run.finished:
                continue
            steps = (run.summary or {}).get("env_steps")
            if steps is None and run.steps.size:
                steps = int(run.steps.max())
            detail = {UNFINISHED: "no summary.json: still running, or killed",
                      "unreadable": "summary.json is not valid JSON"}.get(run.status, "")
            error = (run.summary or {}).get("error")
            parts = [p for p in (detail, f"at step {steps:,}" if steps else "", str(error).splitlines()[0][:160] if error else "") if p]
            lines.append(f"{_relative(run.path, root)} [{_label(group, several_envs)}, seed {run.seed}]: {run.status}"
                         + (f" ({'; '.join(parts)})" if parts else ""))
    return lines


def no_curve_lines(groups: list[Group], root: Path | None, kind: str = "train", x: str = "steps") -> list[str]:
    """The finished runs left out of the plot for want of its data: curve=train, a run without
    episodes.csv; x=episodes, a run whose eval.csv has no episode column (from an older rlgrad)."""
    several_envs = len(sections(groups)) > 1
    if kind == "train":
        why = f"no {EPISODES}"

        def missing(run: Run) -> bool:
            return run.train is None
    else:
        why = f"no episode column in {EVAL} (written before rlgrad recorded it): plot it with x=steps"

        def missing(run: Run) -> bool:
            return bool(run.steps.size) and run.curve(kind, x) is None
    return [f"{_relative(run.path, root)} [{_label(group, several_envs)}, seed {run.seed}]: {why}"
            for group in groups for run in group.finished if missing(run)]


def write_csv(rows: list[dict], path: Path) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: "" if isinstance(row[k], float) and math.isnan(row[k]) else row[k] for k in CSV_COLUMNS})


# ---- the plot ----------------------------------------------------------------------------------
def group_curves(group: Group, grid: np.ndarray, kind: str = "eval", x: str = "steps") -> np.ndarray:
    """``[finished runs with a curve, len(grid)]`` returns of the ``kind`` curve on ``grid`` (of ``x``)."""
    rows = [interpolate_curve(*curve, grid, hold_last=r.status == "solved")
            for r in group.finished if (curve := r.curve(kind, x)) is not None and curve[0].size]
    return np.vstack(rows) if rows else np.zeros((0, grid.size))


def steps_formatter(largest: float):
    """Tick labels for env steps in one unit for the whole axis: 500 ... 2000, or 20k, or 1.5M."""
    scale, unit = next(((s, u) for s, u in ((1e6, "M"), (1e4, "k")) if largest >= s), (1.0, ""))
    if unit == "k":
        scale = 1e3

    def label(x: float, _pos=None) -> str:
        return f"{x / scale:g}{unit}" if x else "0"

    return label


def panel_layout(panels: int) -> tuple[int, int]:
    """``(rows, columns)`` of the plot's grid: one panel per env, at most 3 side by side."""
    columns = 1 if panels == 1 else 2 if panels <= 4 else 3
    return math.ceil(panels / columns), columns


LEGEND_INSIDE = 5  # entries that fit inside a panel; more go below it, in two columns
LEGEND_WIDTH = 38  # characters per legend line: a longer group name is wrapped


def _draw_panel(ax, env: str, groups: list[Group], kind: str, color_of: dict, x: str = "steps") -> None:
    from matplotlib.ticker import FuncFormatter

    curves = [c for g in groups for r in g.finished if (c := r.curve(kind, x)) is not None and c[0].size]
    grid = common_grid(curves)
    for group in groups:
        samples = group_curves(group, grid, kind, x)
        if samples.shape[0] == 0:
            continue
        color = color_of[group.name]
        # Draw only where every run of the group has a value: where a run's curve has not started
        # or has already ended, the mean over the others would jump.
        covered = (~np.isnan(samples)).all(axis=0)
        mean = np.where(covered, samples.mean(axis=0), np.nan)
        low, high = bootstrap_band(np.where(covered, samples, np.nan))
        label = textwrap.fill(f"{group.name} (n={samples.shape[0]})", LEGEND_WIDTH)
        ax.plot(grid, mean, color=color, linewidth=1.8, label=label, marker="o" if grid.size == 1 else None)
        ax.fill_between(grid, low, high, color=color, alpha=0.2, linewidth=0)
    stops = {(r.summary or {}).get("stop_return") for g in groups for r in g.finished}
    if len(stops) == 1 and None not in stops:
        stop = stops.pop()
        ax.axhline(stop, color="gray", linestyle="--", linewidth=1, label=f"stop_return = {stop:g}")
    ax.set_title(env, fontsize=11)
    ax.set_xlabel("environment steps" if x == "steps" else "training episodes")
    ax.set_ylabel("evaluation return (mean over episodes)" if kind == "eval"
                  else f"training return (rolling mean of {TRAIN_WINDOW} episodes)")
    ax.grid(True, alpha=0.3)
    ax.xaxis.set_major_formatter(FuncFormatter(steps_formatter(float(grid.max()))))
    if not _legend_lines(groups):
        ax.legend(fontsize=8, loc="best")
    else:  # below the panel, where constrained layout makes room for it
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncols=2, frameon=False)


def _legend_lines(groups: list[Group]) -> int:
    """Lines a panel's legend takes below it; 0: few short entries, that fit inside the panel."""
    lines = [len(textwrap.wrap(f"{g.name} (n=00)", LEGEND_WIDTH)) for g in groups] + [1]  # + stop_return
    if len(lines) <= LEGEND_INSIDE and max(lines) == 1:
        return 0
    return sum(sorted(lines, reverse=True)[: math.ceil(len(lines) / 2)])  # two columns, at most


def plot_learning_curves(groups: list[Group], path: Path, kind: str = "eval", x: str = "steps") -> bool:
    """Write the learning-curve PNG, one panel per env, against ``x`` (env steps or training
    episodes); False when there is no curve to draw."""
    try:
        import matplotlib
    except ImportError:
        raise UserError("the learning-curve plot needs matplotlib: pip install 'rlgrad[report]', or give plot=false") from None

    matplotlib.use("Agg")  # no display needed; also keeps pyplot out of any GUI loop
    from matplotlib.figure import Figure

    panels = [(env, members) for env, members in sections(groups)
              if any((curve := r.curve(kind, x)) is not None and curve[0].size for g in members for r in g.finished)]
    if not panels:
        return False
    rows, columns = panel_layout(len(panels))
    legend = max(_legend_lines(members) for _, members in panels)
    width, height = (9.0, 5.5) if len(panels) == 1 else (6.0 * columns, 4.4 * rows)
    height += rows * (0.16 * legend + 0.3) if legend else 0  # room for the legends below the panels
    fig = Figure(figsize=(width, height), dpi=110, layout="constrained")
    # With few names in all, one color per name in every panel (algo=a2c the same color on every
    # env); else colors by position in each panel, so that neighbours differ.
    names = list(dict.fromkeys(g.name for _, members in panels for g in members))
    for i, (env, members) in enumerate(panels):
        order = names if len(names) <= 10 else [g.name for g in members]
        colors = matplotlib.colormaps["tab10" if len(order) <= 10 else "tab20"]
        color_of = {name: colors(j % colors.N) for j, name in enumerate(order)}
        _draw_panel(fig.add_subplot(rows, columns, i + 1), env, members, kind, color_of, x)
    what = ("Evaluation return" if kind == "eval"
            else f"Training return (each run: rolling mean over {TRAIN_WINDOW} episodes)")
    fig.suptitle(f"{what}: mean over seeds, shaded: {CONFIDENCE:.0%} bootstrap CI of the mean", fontsize=11)
    fig.savefig(path, bbox_inches="tight")  # the canvas grows if a legend below a panel would be cut
    return True


# ---- the command -------------------------------------------------------------------------------
def build_report(paths: Sequence[str | Path], baseline: str | None = None) -> tuple[list[Group], list[dict]]:
    """Find, load and group the runs under ``paths``; the groups and their table rows.

    With ``baseline`` (a group name, or a unique part of one) every other group of an env is
    compared with that env's baseline group, in its row's comparison columns.
    """
    run_dirs = find_run_dirs(paths)
    if not run_dirs:
        shown = " ".join(str(p) for p in paths)
        raise UserError(f"no runs under {shown}: a run directory contains {RUN_CONFIG} (rlgrad train writes one)")
    groups = group_runs([load_run(d) for d in run_dirs])
    matches = pick_baselines(baseline, groups) if baseline is not None else {}
    rows = []
    for group in groups:
        base = matches[group.env][0] if len(matches.get(group.env, [])) == 1 else None
        comparison = None
        if base is not None and base is not group:
            comparison = {"baseline": base.name, **compare(final_returns(group), final_returns(base))}
        rows.append({**group_row(group, comparison, base.name if base is not None else ""),
                     "baseline_matches": [g.name for g in matches.get(group.env, [])]})
    return groups, rows


def comparison_lines(env_rows: list[dict], env: str, baseline: str) -> list[str]:
    """The comparisons of one env's rows in words; a line saying why where there are none."""
    base = next((r["group"] for r in env_rows if r["baseline"] == r["group"]), None)
    if base is None:
        several = env_rows[0]["baseline_matches"] if env_rows else []
        if several:
            return [f"baseline={baseline} matches {len(several)} groups on {env} ({', '.join(several)}): nothing compared"]
        return [f"no group matches baseline={baseline} on {env}: nothing to compare"]
    lines = [comparison_sentence(r["group"], base, r["comparison"]) for r in env_rows if r["group"] != base]
    return lines or [f"{base} is the only group on {env}: nothing to compare"]


def report_command(args: list[str], debug: bool) -> dict:
    """Parse ``args``, build the report, print it and write its files; returns their paths and rows."""
    paths, options = parse_key_values(args, SPEC)
    if not paths:
        raise UserError("rlgrad report needs a path: rlgrad report outputs/multirun/<date>_<time> [out=DIR]")
    kind = options.get("curve", "eval")
    if kind not in CURVES:
        raise UserError(f"curve={kind} is not a curve: choose {' or '.join(CURVES)}")
    x = options.get("x", "steps")
    if x not in AXES:
        raise UserError(f"x={x} is not an axis: choose {' or '.join(AXES)} (for example x=episodes)")
    baseline = options.get("baseline")
    groups, rows = build_report(paths, baseline)
    out = Path(options["out"]) if "out" in options else Path(paths[0])
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create out={out}: {exc.strerror or exc}") from None

    runs = [r.path for g in groups for r in g.runs]
    root = Path(os.path.commonpath(runs)) if len(runs) > 1 else None
    envs = sections(groups)
    excluded = excluded_lines(groups, root)
    finished = sum(r["finished"] for r in rows)
    counts = (f"{_plural(len(runs), 'run')} in {_plural(len(groups), 'group')}"
              + (f" on {_plural(len(envs), 'env')}" if len(envs) > 1 else "") + f", {finished} finished")
    files = {"markdown": out / "report.md", "csv": out / "report.csv", "plot": out / "learning_curves.png"}

    print(counts + (f" (under {root})" if root else ""))
    md = [f"# rlgrad report\n\n{counts}" + (f" (under `{root}`)" if root else "") + ".\n"]
    for env, members in envs:
        env_rows = [r for g, r in zip(groups, rows, strict=True) if g.env == env]
        header, cells = display_rows(env_rows, x)
        env_runs = sum(len(g.runs) for g in members)
        title = f"{env}: {_plural(env_runs, 'run')} in {_plural(len(members), 'group')}"
        print(f"\n{title}")
        print(text_table(header, cells))
        md += [f"## {env}\n", f"{_plural(env_runs, 'run')} in {_plural(len(members), 'group')}, "
               f"{sum(r['finished'] for r in env_rows)} finished.\n", markdown_table(header, cells), ""]
        if baseline is not None:
            lines = comparison_lines(env_rows, env, baseline)
            print("\nfinal evaluation return vs the baseline:")
            print("\n".join(f"  {line}" for line in lines))
            md += ["Final evaluation return vs the baseline:\n", *(f"- {line}" for line in lines), ""]
    if excluded:
        print("\nnot included in the statistics:")
        print("\n".join(f"  {line}" for line in excluded))

    write_csv(rows, files["csv"])
    left_out = []
    if options.get("plot", True) and kind == "train":
        load_training_curves([r for g in groups for r in g.runs], x=x)
    if options.get("plot", True) and (kind == "train" or x == "episodes"):
        left_out = no_curve_lines(groups, root, kind, x)
        if left_out:
            what = f"no {EPISODES}" if kind == "train" else f"no episode column in {EVAL}"
            print(f"\nleft out of the {'training' if kind == 'train' else 'evaluation'}-return plot ({what}):")
            print("\n".join(f"  {line}" for line in left_out))
    plotted = options.get("plot", True) and plot_learning_curves(groups, files["plot"], kind, x)
    if not plotted:
        files.pop("plot")
        if options.get("plot", True):
            print(f"\nno learning curves: no finished run has an {EVAL if kind == 'eval' else EPISODES}")
    md += ["Returns: mean ± sample std over seeds and IQM (interquartile mean) of the finished runs' "
           "final and best evaluation returns; *final length*: the mean episode length of the final evaluation "
           "(a final return far below the best, with every episode at the env's time limit, is a policy that "
           "stalls: a lander hovering instead of landing); *solved*: of the runs that had a `stop_return`, those "
           f"that reached it (`-`: no run had one), with the median {'env steps' if x == 'steps' else 'training episodes'} "
           "and wall seconds they needed.\n"]
    if baseline is not None:
        md += [f"Comparisons with the baseline: the probability that a random seed of the group beats a random "
               f"seed of the baseline on final evaluation return (`P(X > Y)`, ties counting 1/2, as in rliable) "
               f"and the difference of their IQMs, each with a {CONFIDENCE:.0%} percentile-bootstrap confidence "
               f"interval ({RESAMPLES} resamples of the seeds within each group); only with at least "
               f"{MIN_SEEDS} finished runs in both groups.\n"]
    if excluded:
        md += ["## Not included in the statistics\n", *(f"- `{line}`" for line in excluded), ""]
    if plotted:
        what = ("evaluation return" if kind == "eval"
                else f"training return, rolling mean over {TRAIN_WINDOW} episodes per run")
        against = "training episodes" if x == "episodes" else "env steps"
        md += [f"## Learning curves ({what}, against {against})\n", "![learning curves](learning_curves.png)\n"]
        if left_out:
            what = f"no `{EPISODES}`" if kind == "train" else f"no episode column in `{EVAL}`"
            md += [f"Left out ({what}):\n", *(f"- `{line}`" for line in left_out), ""]
    files["markdown"].write_text("\n".join(md))
    print("\nwrote " + ", ".join(str(p) for p in files.values()))
    return {"groups": groups, "rows": rows, "files": files}
