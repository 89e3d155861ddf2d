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

This module parses the command line; :mod:`rlgrad.analysis` does the work.
"""

from __future__ import annotations

from pathlib import Path

from rlgrad.analysis.render import PLOT_FILE, Report
from rlgrad.analysis.runs import load_training_curves
from rlgrad.analysis.table import build_report
from rlgrad.commands import CommandSpec, Key, parse_key_values
from rlgrad.errors import UserError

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

    report = Report(groups, rows, baseline, kind, x)
    files = {"markdown": out / "report.md", "csv": out / "report.csv", "plot": out / PLOT_FILE}
    report.write_csv(files["csv"])
    if options.get("plot", True):
        from rlgrad.analysis.plot import plot_learning_curves  # matplotlib: only for a plot

        if kind == "train":
            load_training_curves([r for g in groups for r in g.runs], x=x)
        report.plotted = plot_learning_curves(groups, files["plot"], kind, x)
    if not report.plotted:
        files.pop("plot")
    print(report.text())
    files["markdown"].write_text(report.markdown())
    print("\nwrote " + ", ".join(str(p) for p in files.values()))
    return {"groups": groups, "rows": rows, "files": files}
