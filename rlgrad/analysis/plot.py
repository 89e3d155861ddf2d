"""The learning-curve figure: one panel per env, a line per group (the mean over its seeds) with
its bootstrap band. matplotlib is imported by the functions that draw, so that importing this
module costs nothing and ``rlgrad report plot=false`` never loads it.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np

from rlgrad.analysis.runs import Group, sections
from rlgrad.analysis.stats import CONFIDENCE, TRAIN_WINDOW, bootstrap_band, common_grid, interpolate_curve
from rlgrad.errors import UserError

LEGEND_INSIDE = 5  # entries that fit inside a panel; more go below it, in two columns
LEGEND_WIDTH = 38  # characters per legend line: a longer group name is wrapped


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



def draw_mean_band(ax, grid: np.ndarray, samples: np.ndarray, color, label: str, band_label: str | None = None,
                   linewidth: float = 1.8, alpha: float = 0.2) -> None:
    """The mean over runs of ``samples`` (``[runs, len(grid)]``, NaN where a run has no value)
    and its bootstrap band, drawn only where every run has a value: where a run's curve has not
    started or has already ended, the mean over the others would jump."""
    covered = (~np.isnan(samples)).all(axis=0)
    mean = np.where(covered, samples.mean(axis=0), np.nan)
    low, high = bootstrap_band(np.where(covered, samples, np.nan))
    ax.fill_between(grid, low, high, color=color, alpha=alpha, linewidth=0,
                    **({"label": band_label} if band_label else {}))
    ax.plot(grid, mean, color=color, linewidth=linewidth, label=label, marker="o" if grid.size == 1 else None)


def _draw_panel(ax, env: str, groups: list[Group], kind: str, color_of: dict, x: str = "steps") -> None:
    from matplotlib.ticker import FuncFormatter

    curves = [c for g in groups for r in g.finished if (c := r.curve(kind, x)) is not None and c[0].size]
    grid = common_grid(curves)
    for group in groups:
        samples = group_curves(group, grid, kind, x)
        if samples.shape[0] == 0:
            continue
        label = textwrap.fill(f"{group.name} (n={samples.shape[0]})", LEGEND_WIDTH)
        draw_mean_band(ax, grid, samples, color_of[group.name], label)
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

