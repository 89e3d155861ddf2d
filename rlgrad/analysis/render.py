"""The report: one object, :class:`Report`, rendered to stdout, ``report.md`` and ``report.csv``.

Per env the table of its groups (:mod:`rlgrad.analysis.table`), with ``baseline=`` the
comparisons in words; then the runs left out of the statistics and of the plot.
:meth:`Report.blocks` says all of it once, as headings, paragraphs, tables and lists;
:func:`to_text` and :func:`to_markdown` only lay them out, so that stdout and report.md cannot
say different things. ``report.csv`` has the table's numbers at full precision, one row per group.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path

from rlgrad.analysis.runs import UNFINISHED, Group, Run, sections
from rlgrad.analysis.stats import CONFIDENCE, MIN_SEEDS, RESAMPLES, TRAIN_WINDOW
from rlgrad.analysis.table import COMPARISON_COLUMNS
from rlgrad.rundir import EPISODES, EVAL

PLOT_FILE = "learning_curves.png"
CSV_COLUMNS = [
    "env", "group", "runs", "finished", "failed", "interrupted", "unfinished", "seeds",
    "final_return_mean", "final_return_std", "final_return_iqm",
    "best_return_mean", "best_return_std", "best_return_iqm",
    "solved", "stop_return_runs", "solve_steps_median", "solve_seconds_median", "sps_mean",
    *COMPARISON_COLUMNS, "final_length_mean", "solve_episodes_median",
]


# ---- the words --------------------------------------------------------------------------------
def comparison_sentence(name: str, baseline: str, c: dict) -> str:
    """One comparison in words (stdout and report.md)."""
    if not c["meaningful"]:
        return (f"{name} vs {baseline}: not meaningful with {c['runs']} and {c['baseline_runs']} finished runs "
                f"(needs at least {MIN_SEEDS} in each)")
    return (f"{name} beats {baseline} on final return with probability {c['prob_improvement']:.2f} "
            f"({CONFIDENCE:.0%} CI {c['prob_improvement_low']:.2f}-{c['prob_improvement_high']:.2f}); "
            f"IQM difference {c['iqm_difference']:+.1f} "
            f"({CONFIDENCE:.0%} CI {c['iqm_difference_low']:+.1f} to {c['iqm_difference_high']:+.1f})")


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


# ---- the document: said once, laid out for stdout and for report.md -----------------------------
TEXT, MARKDOWN = "text", "markdown"


@dataclass(kw_only=True)
class Block:
    only: str | None = None  # TEXT or MARKDOWN: a block for one of them (report.md's notes); None: both


@dataclass
class Heading(Block):
    text: str
    level: int = 2


@dataclass
class Paragraph(Block):
    text: str  # `code` spans: report.md keeps the backticks, stdout drops them


@dataclass
class Table(Block):
    header: list[str]
    cells: list[list[str]]


@dataclass
class Items(Block):
    caption: str  # lower case, as stdout says it; report.md capitalizes it
    lines: list[str]
    code: bool = False  # report.md shows each line as code (paths, errors)


@dataclass
class Image(Block):  # report.md only: stdout names the file it wrote
    alt: str
    path: str


def _plain(text: str) -> str:
    return text.replace("`", "")


def to_text(blocks: list[Block]) -> str:
    """stdout: a blank line between blocks, none under a heading (its table follows it)."""
    shown = [b for b in blocks if b.only in (None, TEXT) and not isinstance(b, Image)]
    out: list[str] = []
    for i, block in enumerate(shown):
        if i and not isinstance(shown[i - 1], Heading):
            out.append("")
        if isinstance(block, Heading | Paragraph):
            out.append(_plain(block.text))
        elif isinstance(block, Table):
            out.append(text_table(block.header, block.cells))
        elif isinstance(block, Items):
            out += [f"{_plain(block.caption)}:", *(f"  {line}" for line in block.lines)]
    return "\n".join(out)


def to_markdown(blocks: list[Block]) -> str:
    out = []
    for block in (b for b in blocks if b.only in (None, MARKDOWN)):
        if isinstance(block, Heading):
            out.append(f"{'#' * block.level} {block.text}\n")
        elif isinstance(block, Paragraph):
            out.append(f"{block.text}\n")
        elif isinstance(block, Table):
            out.append(markdown_table(block.header, block.cells) + "\n")
        elif isinstance(block, Items):
            items = (f"- `{line}`" if block.code else f"- {line}" for line in block.lines)
            out.append(f"{block.caption[:1].upper()}{block.caption[1:]}:\n\n" + "\n".join(items) + "\n")
        elif isinstance(block, Image):
            out.append(f"![{block.alt}]({block.path})\n")
    return "\n".join(out)


@dataclass
class Report:
    """What ``rlgrad report`` says: the groups and their rows
    (:func:`~rlgrad.analysis.table.build_report`), rendered by :meth:`text`, :meth:`markdown` and
    :meth:`write_csv`. ``plotted``: None without a plot, else whether the plot had a curve to
    draw (``curve=train`` needs the runs' training curves loaded first)."""

    groups: list[Group]
    rows: list[dict]
    baseline: str | None = None
    kind: str = "eval"  # the plot's curve: eval | train
    x: str = "steps"  # steps | episodes
    plotted: bool | None = None

    @property
    def root(self) -> Path | None:
        """The directory above every run, that the report's run paths are relative to."""
        runs = [r.path for g in self.groups for r in g.runs]
        return Path(os.path.commonpath(runs)) if len(runs) > 1 else None

    def blocks(self) -> list[Block]:
        """Everything the report says, in order: the counts, per env its table (and comparisons),
        report.md's notes on the columns, the runs not included, the plot and what it left out."""
        groups, rows, root = self.groups, self.rows, self.root
        envs = sections(groups)
        counts = (f"{_plural(sum(len(g.runs) for g in groups), 'run')} in {_plural(len(groups), 'group')}"
                  + (f" on {_plural(len(envs), 'env')}" if len(envs) > 1 else "")
                  + f", {sum(r['finished'] for r in rows)} finished")
        doc: list[Block] = [Heading("rlgrad report", level=1, only=MARKDOWN),
                            Paragraph(counts + (f" (under `{root}`)" if root else ""))]
        for env, members in envs:
            env_rows = [r for g, r in zip(groups, rows, strict=True) if g.env == env]
            env_runs = sum(len(g.runs) for g in members)
            doc += [Heading(f"{env}: {_plural(env_runs, 'run')} in {_plural(len(members), 'group')}"),
                    Table(*display_rows(env_rows, self.x))]
            if self.baseline is not None:
                doc.append(Items("final evaluation return vs the baseline",
                                 comparison_lines(env_rows, env, self.baseline)))
        doc.append(Paragraph(
            "Returns: mean ± sample std over seeds and IQM (interquartile mean) of the finished runs' "
            "final and best evaluation returns; *final length*: the mean episode length of the final evaluation "
            "(a final return far below the best, with every episode at the env's time limit, is a policy that "
            "stalls: a lander hovering instead of landing); *solved*: of the runs that had a `stop_return`, those "
            f"that reached it (`-`: no run had one), with the median "
            f"{'env steps' if self.x == 'steps' else 'training episodes'} and wall seconds they needed.", only=MARKDOWN))
        if self.baseline is not None:
            doc.append(Paragraph(
                f"Comparisons with the baseline: the probability that a random seed of the group beats a random "
                f"seed of the baseline on final evaluation return (`P(X > Y)`, ties counting 1/2, as in rliable) "
                f"and the difference of their IQMs, each with a {CONFIDENCE:.0%} percentile-bootstrap confidence "
                f"interval ({RESAMPLES} resamples of the seeds within each group); only with at least "
                f"{MIN_SEEDS} finished runs in both groups.", only=MARKDOWN))
        excluded = excluded_lines(groups, root)
        if excluded:
            doc.append(Items("not included in the statistics", excluded, code=True))
        return doc + self._plot_blocks()

    def _plot_blocks(self) -> list[Block]:
        if self.plotted is None:
            return []
        train = self.kind == "train"
        doc: list[Block] = []
        if self.plotted:
            what = f"training return, rolling mean over {TRAIN_WINDOW} episodes per run" if train else "evaluation return"
            against = "training episodes" if self.x == "episodes" else "env steps"
            doc += [Heading(f"Learning curves ({what}, against {against})", only=MARKDOWN),
                    Image("learning curves", PLOT_FILE)]
        left_out = no_curve_lines(self.groups, self.root, self.kind, self.x) if train or self.x == "episodes" else []
        if left_out:
            why = f"no `{EPISODES}`" if train else f"no episode column in `{EVAL}`"
            doc.append(Items(f"left out of the {'training' if train else 'evaluation'}-return plot ({why})",
                             left_out, code=True))
        if not self.plotted:
            doc.append(Paragraph(f"no learning curves: no finished run has an `{EPISODES if train else EVAL}`"))
        return doc

    def text(self) -> str:
        return to_text(self.blocks())

    def markdown(self) -> str:
        return to_markdown(self.blocks())

    def write_csv(self, path: Path) -> None:
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
            writer.writeheader()
            for row in self.rows:
                writer.writerow({k: "" if isinstance(row[k], float) and math.isnan(row[k]) else row[k]
                                 for k in CSV_COLUMNS})
