"""The report's table: one row of numbers per group of runs, over the runs that finished
(``summary.json`` status ``completed`` or ``solved``), with ``baseline=`` its comparison with the
env's baseline group on final evaluation return. :func:`build_report` finds, loads and groups
the runs and makes the rows; :mod:`rlgrad.analysis.render` says them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import cast

from rlgrad.analysis.runs import Group, find_run_dirs, group_runs, load_run, sections
from rlgrad.analysis.stats import compare, iqm, mean_std, median
from rlgrad.errors import UserError
from rlgrad.rundir import CONFIG as RUN_CONFIG

COMPARISON_COLUMNS = [
    "baseline", "prob_improvement", "prob_improvement_low", "prob_improvement_high",
    "iqm_difference", "iqm_difference_low", "iqm_difference_high",
]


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

