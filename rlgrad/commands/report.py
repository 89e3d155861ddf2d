"""``rlgrad report PATH... [out=DIR plot=true|false]``: compare runs and sweeps.

Every directory under each PATH that holds ``.hydra/config.yaml`` is a run. Runs whose configs are
equal except for ``seed`` (and keys that do not change an experiment: ``resume``, ``progress``)
form a group, named by the overrides that differ between groups (``algo=a2c algo.lr=0.001``).
Per group, over the runs that finished (``summary.json`` status ``completed`` or ``solved``):

- final and best evaluation return: mean ± sample std over seeds, and the IQM (interquartile
  mean: the mean of the middle 50 %, robust to one lucky or unlucky seed);
- how many runs solved (reached ``stop_return``), the median env steps and wall seconds to do so;
- mean steps per second.

Failed, interrupted and unfinished runs (no ``summary.json``: still running, or killed) are
counted and listed apart, never averaged in. Outputs: the table on stdout, ``report.md``,
``report.csv`` (full precision) and ``learning_curves.png`` (evaluation return vs env steps, the
mean over seeds with a 95 % bootstrap confidence band) in ``out=DIR`` (default: the first PATH).

The statistics are pure functions of plain numbers (:func:`iqm`, :func:`mean_std`,
:func:`bootstrap_band`, :func:`group_stats`, :func:`interpolate_curve`), testable without files.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rlgrad.commands import parse_key_values
from rlgrad.errors import UserError
from rlgrad.rundir import CONFIG as RUN_CONFIG
from rlgrad.rundir import EVAL, FINISHED, OVERRIDES, SUMMARY

ALLOWED = {"out": str, "plot": bool}
UNFINISHED = "unfinished"  # no summary.json: still running, or killed before it could write one
# Keys that never make two runs different experiments: grouping and group names ignore them.
IGNORED_KEYS = ("seed", "resume", "progress")
CONFIDENCE = 0.95
RESAMPLES = 2000
GRID_POINTS = 100
CSV_COLUMNS = [
    "group", "runs", "finished", "failed", "interrupted", "unfinished", "seeds",
    "final_return_mean", "final_return_std", "final_return_iqm",
    "best_return_mean", "best_return_std", "best_return_iqm",
    "solved", "solve_steps_median", "solve_seconds_median", "sps_mean",
]


# ---- pure statistics ---------------------------------------------------------------------------
def mean_std(values) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1) over seeds; std is NaN for a single value.

    >>> mean_std([1.0, 2.0, 3.0])
    (2.0, 1.0)
    """
    x = np.asarray([v for v in values if v is not None], dtype=float)
    if x.size == 0:
        return math.nan, math.nan
    return float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else math.nan


def iqm(values) -> float:
    """Interquartile mean: the mean of the middle 50 % (``floor(n/4)`` values cut from each end).

    The same as ``scipy.stats.trim_mean(values, 0.25)`` (and rliable's IQM); below 4 values
    nothing is cut and it is the plain mean.

    >>> iqm([0.0, 1.0, 2.0, 100.0])
    1.5
    """
    x = np.sort(np.asarray([v for v in values if v is not None], dtype=float))
    if x.size == 0:
        return math.nan
    cut = int(0.25 * x.size)
    return float(x[cut:x.size - cut].mean())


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


def group_stats(summaries: list[dict]) -> dict:
    """The table's numbers for one group, from the ``summary.json`` dicts of its finished runs."""
    final = [s.get("final_eval_return") for s in summaries]
    best = [s.get("best_eval_return") for s in summaries]
    solved = [s for s in summaries if s.get("solved_at_step") is not None]
    final_mean, final_std = mean_std(final)
    best_mean, best_std = mean_std(best)
    return {
        "final_return_mean": final_mean, "final_return_std": final_std, "final_return_iqm": iqm(final),
        "best_return_mean": best_mean, "best_return_std": best_std, "best_return_iqm": iqm(best),
        "solved": len(solved),
        "solve_steps_median": median([s["solved_at_step"] for s in solved]),
        "solve_seconds_median": median([s.get("solved_at_seconds") for s in solved]),
        "sps_mean": mean_std([s.get("sps") for s in summaries])[0],
    }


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

    @property
    def finished(self) -> bool:
        return self.status in FINISHED

    @property
    def seed(self):
        return self.config.get("seed")


@dataclass
class Group:
    name: str
    runs: list[Run]

    @property
    def finished(self) -> list[Run]:
        return [r for r in self.runs if r.finished]

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.runs)


def _natural_key(path: Path) -> list:
    """Sort ``sweep/10`` after ``sweep/9``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", str(path))]


def find_run_dirs(paths: list[str | Path]) -> list[Path]:
    """Run directories in or under ``paths`` (a run directory contains ``.hydra/config.yaml``).

    In the order of ``paths``, each path's runs sorted naturally (``sweep/2`` before ``sweep/10``);
    a run reached twice is listed once.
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
            if (Path(root) / RUN_CONFIG).is_file():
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
    steps, returns = [], []
    if path.is_file():
        with path.open(newline="") as f:
            for row in csv.DictReader(f):
                try:
                    steps.append(float(row["step"]))
                    returns.append(float(row["return_mean"]))
                except (KeyError, TypeError, ValueError):
                    continue  # a torn last line of a killed run
    return np.asarray(steps), np.asarray(returns)


def load_run(path: Path) -> Run:
    path = Path(path)
    try:
        config = _read_yaml(path / RUN_CONFIG) or {}
    except Exception as exc:
        raise UserError(f"cannot read {path / RUN_CONFIG}: {str(exc).splitlines()[0] if str(exc) else exc}") from None
    overrides_path = path / OVERRIDES
    overrides = [str(o) for o in (_read_yaml(overrides_path) or [])] if overrides_path.is_file() else []
    choices = {}
    hydra_path = path / ".hydra" / "hydra.yaml"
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
    return Run(path, config, overrides, choices, summary, status, steps, returns)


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
    """What makes two runs the same experiment: the config without seed and the ignored keys."""
    flat = {k: v for k, v in flatten(config).items() if k.split(".")[0] not in IGNORED_KEYS and not k.startswith("hydra.")}
    return json.dumps(flat, sort_keys=True, default=str)


def parse_override(text: str) -> tuple[str, str]:
    """``"+algo.lr=1e-3"`` -> ``("algo.lr", "1e-3")``."""
    key, _, value = text.partition("=")
    return key.lstrip("+"), value


def _ignored_override(key: str) -> bool:
    return key.split(".")[0] in IGNORED_KEYS or key.startswith("hydra") or key.startswith("~")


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
    return format_value(node) if node is not None else "default"


def name_groups(groups: list[list[Run]]) -> list[str]:
    """One readable, unique name per group: ``key=value`` for the overrides that differ.

    Values come from each group's first run's overrides; a group that did not override a key that
    others did gets its value from its config. When overrides do not tell groups apart (runs
    started by different commands, or configs edited between runs), the config keys that differ
    are added; a numbered suffix is the last resort.
    """
    reps = [g[0] for g in groups]
    parsed = [dict(parse_override(o) for o in r.overrides if not _ignored_override(parse_override(o)[0])) for r in reps]
    keys = list(dict.fromkeys(k for p in parsed for k in p))
    if len(groups) == 1:
        name = " ".join(f"{k}={format_value(v)}" for k, v in parsed[0].items())
        cfg = reps[0].config
        return [name or f"{(cfg.get('algo') or {}).get('name', '?')} {(cfg.get('env') or {}).get('id', '?')}"]

    def differing(short: bool) -> tuple[list[str], list[str]]:
        table = [{k: _value_of(r, k, p, short) for k in keys} for r, p in zip(reps, parsed, strict=True)]
        varying = [k for k in keys if len({row[k] for row in table}) > 1]
        return varying, [" ".join(f"{k}={row[k]}" for k in varying) for row in table]

    def clash(names: list[str]) -> bool:
        return len(set(names)) < len(names) or "" in names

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
    """Runs with equal configs (seed and ignored keys aside), in the order they first appear."""
    by_key: dict[str, list[Run]] = {}
    for run in runs:
        by_key.setdefault(experiment_key(run.config), []).append(run)
    members = list(by_key.values())
    return [Group(name, runs) for name, runs in zip(name_groups(members), members, strict=True)]


# ---- the table ---------------------------------------------------------------------------------
def group_row(group: Group) -> dict:
    """One row of report.csv: counts, seeds and :func:`group_stats` of the finished runs."""
    finished = group.finished
    seeds = sorted({r.seed for r in finished if r.seed is not None})
    return {
        "group": group.name,
        "runs": len(group.runs),
        "finished": len(finished),
        "failed": group.count("failed"),
        "interrupted": group.count("interrupted"),
        "unfinished": len(group.runs) - len(finished) - group.count("failed") - group.count("interrupted"),
        "seeds": " ".join(str(s) for s in seeds),
        **group_stats([r.summary for r in finished]),
    }


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _num(x: float, spec: str = ".1f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _pm(mean: float, std: float) -> str:
    if math.isnan(mean):
        return "-"
    return _num(mean) if math.isnan(std) else f"{_num(mean)} ± {_num(std)}"


def display_rows(rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    """The human table (stdout and report.md): header and formatted cells."""
    header = ["group", "runs", "final return", "final IQM", "best return", "best IQM", "solved",
              "steps to solve", "s to solve", "steps/s", "not included"]
    cells = []
    for r in rows:
        others = [f"{r[k]} {k}" for k in ("failed", "interrupted", "unfinished") if r[k]]
        cells.append([
            r["group"], f"{r['finished']}/{r['runs']}",
            _pm(r["final_return_mean"], r["final_return_std"]), _num(r["final_return_iqm"]),
            _pm(r["best_return_mean"], r["best_return_std"]), _num(r["best_return_iqm"]),
            f"{r['solved']}/{r['finished']}", _num(r["solve_steps_median"], ",.0f"), _num(r["solve_seconds_median"]),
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


def excluded_lines(groups: list[Group], root: Path | None) -> list[str]:
    """One line per run left out of the statistics, with its status and why."""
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
            lines.append(f"{_relative(run.path, root)} [{group.name}, seed {run.seed}]: {run.status}"
                         + (f" ({'; '.join(parts)})" if parts else ""))
    return lines


def write_csv(rows: list[dict], path: Path) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: "" if isinstance(row[k], float) and math.isnan(row[k]) else row[k] for k in CSV_COLUMNS})


# ---- the plot ----------------------------------------------------------------------------------
def group_curves(group: Group, grid: np.ndarray) -> np.ndarray:
    """``[finished runs with an eval.csv, len(grid)]`` evaluation returns on ``grid``."""
    rows = [interpolate_curve(r.steps, r.returns, grid, hold_last=r.status == "solved")
            for r in group.finished if r.steps.size]
    return np.vstack(rows) if rows else np.zeros((0, grid.size))


def steps_formatter(largest: float):
    """Tick labels for env steps in one unit for the whole axis: 500 ... 2000, or 20k, or 1.5M."""
    scale, unit = next(((s, u) for s, u in ((1e6, "M"), (1e4, "k")) if largest >= s), (1.0, ""))
    if unit == "k":
        scale = 1e3

    def label(x: float, _pos=None) -> str:
        return f"{x / scale:g}{unit}" if x else "0"

    return label


def plot_learning_curves(groups: list[Group], path: Path) -> bool:
    """Write the learning-curve PNG; False when no finished run has an evaluation to draw."""
    try:
        import matplotlib
    except ImportError:
        raise UserError("the learning-curve plot needs matplotlib: pip install 'rlgrad[report]', or give plot=false") from None

    matplotlib.use("Agg")  # no display needed; also keeps pyplot out of any GUI loop
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter

    curves = [(r.steps, r.returns) for g in groups for r in g.finished if r.steps.size]
    grid = common_grid(curves)
    if grid.size == 0:
        return False
    fig = Figure(figsize=(9, 5.5), dpi=110)
    ax = fig.add_subplot()
    colors = matplotlib.colormaps["tab10" if len(groups) <= 10 else "tab20"]
    for i, group in enumerate(groups):
        samples = group_curves(group, grid)
        if samples.shape[0] == 0:
            continue
        color = colors(i % colors.N)
        # Draw only where every run of the group has a value: where a run's curve has not started
        # or has already ended, the mean over the others would jump.
        covered = (~np.isnan(samples)).all(axis=0)
        mean = np.where(covered, samples.mean(axis=0), np.nan)
        low, high = bootstrap_band(np.where(covered, samples, np.nan))
        ax.plot(grid, mean, color=color, linewidth=1.8, label=f"{group.name} (n={samples.shape[0]})",
                marker="o" if grid.size == 1 else None)
        ax.fill_between(grid, low, high, color=color, alpha=0.2, linewidth=0)
    stops = {(r.summary or {}).get("stop_return") for g in groups for r in g.finished}
    if len(stops) == 1 and None not in stops:
        stop = stops.pop()
        ax.axhline(stop, color="gray", linestyle="--", linewidth=1, label=f"stop_return = {stop:g}")
    envs = sorted({str((r.summary or {}).get("env") or (r.config.get("env") or {}).get("id")) for g in groups for r in g.finished})
    ax.set_title(f"Evaluation return on {', '.join(envs)}\nmean over seeds, shaded: {CONFIDENCE:.0%} bootstrap CI of the mean",
                 fontsize=11)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return (mean over episodes)")
    ax.grid(True, alpha=0.3)
    ax.xaxis.set_major_formatter(FuncFormatter(steps_formatter(float(grid.max()))))
    if len(groups) > 8:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    else:
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    return True


# ---- the command -------------------------------------------------------------------------------
def build_report(paths: list[str | Path]) -> tuple[list[Group], list[dict]]:
    """Find, load and group the runs under ``paths``; the groups and their table rows."""
    run_dirs = find_run_dirs(paths)
    if not run_dirs:
        shown = " ".join(str(p) for p in paths)
        raise UserError(f"no runs under {shown}: a run directory contains {RUN_CONFIG} (rlgrad train writes one)")
    groups = group_runs([load_run(d) for d in run_dirs])
    return groups, [group_row(g) for g in groups]


def report_command(args: list[str], debug: bool) -> dict:
    """Parse ``args``, build the report, print it and write its files; returns their paths and rows."""
    paths, options = parse_key_values(args, ALLOWED, positional=-1)
    if not paths:
        raise UserError("rlgrad report needs a path: rlgrad report outputs/multirun/<date>_<time> [out=DIR]")
    groups, rows = build_report(paths)
    out = Path(options["out"]) if "out" in options else Path(paths[0])
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create out={out}: {exc.strerror or exc}") from None

    runs = [r.path for g in groups for r in g.runs]
    root = Path(os.path.commonpath(runs)) if len(runs) > 1 else None
    header, cells = display_rows(rows)
    excluded = excluded_lines(groups, root)
    finished = sum(r["finished"] for r in rows)
    counts = f"{_plural(len(runs), 'run')} in {_plural(len(groups), 'group')}, {finished} finished"
    files = {"markdown": out / "report.md", "csv": out / "report.csv", "plot": out / "learning_curves.png"}

    print(counts + (f" (under {root})" if root else ""))
    print(text_table(header, cells))
    if excluded:
        print("\nnot included in the statistics:")
        print("\n".join(f"  {line}" for line in excluded))

    write_csv(rows, files["csv"])
    plotted = options.get("plot", True) and plot_learning_curves(groups, files["plot"])
    if not plotted:
        files.pop("plot")
        if options.get("plot", True):
            print("\nno learning curves: no finished run has an eval.csv")
    md = [f"# rlgrad report\n\n{counts}" + (f" (under `{root}`)" if root else "") + ".\n",
          markdown_table(header, cells), "",
          "Returns: mean ± sample std over seeds and IQM (interquartile mean) of the finished runs' "
          "final and best evaluation returns; *solved*: runs that reached `stop_return`, with the median "
          "env steps and wall seconds they needed.\n"]
    if excluded:
        md += ["## Not included in the statistics\n", *(f"- `{line}`" for line in excluded), ""]
    if plotted:
        md += ["## Learning curves\n", "![learning curves](learning_curves.png)\n"]
    files["markdown"].write_text("\n".join(md))
    print("\nwrote " + ", ".join(str(p) for p in files.values()))
    return {"groups": groups, "rows": rows, "files": files}
