"""The progress bar fits the terminal by dropping whole fields, and shows the latest evaluation."""

import re

import pytest

from conftest import compose_config
from rlgrad.progress import DROP_ORDER, fit_line, progress_fields
from rlgrad.run import train

BIG = progress_fields(step=312_345, total=10_000_000, episodes=123_456, recent_return=-123.4, sps=23_456.7,
                      eval_return=-98.7, elapsed=3725.0)


@pytest.mark.parametrize("width", [40, 60, 80, 100, 160])
def test_the_bar_fits_and_never_cuts_a_number(width):
    line = fit_line(BIG, 312_345 / 10_000_000, width)
    assert len(line) <= width
    assert "…" not in line
    kept = [name for name, text in BIG.items() if text in line]
    assert "steps" in kept and BIG["steps"] in line  # the step count always stays, whole
    dropped = [name for name in DROP_ORDER if name not in kept]
    assert dropped == list(DROP_ORDER[:len(dropped)])  # dropped in the fixed order, least useful first
    if width >= 160:
        assert not dropped and "[" in line


def test_at_80_columns_the_numbers_that_matter_are_whole():
    line = fit_line(BIG, 0.03, 80)
    for text in (BIG["steps"], BIG["eval"], BIG["return"]):
        assert text in line


def test_the_bar_shows_the_latest_evaluation(tmp_path, capsys):
    summary = train(compose_config("experiment=smoke", "progress=bar", "total_steps=600", "eval.every_steps=300"),
                    tmp_path)
    out = capsys.readouterr().out
    frames = [f for f in out.split("\r") if f.strip()]
    evals = [float(m.group(1)) for f in frames if (m := re.search(r"eval (-?[\d.]+)", f))]
    assert evals and evals[-1] == pytest.approx(round(summary["final_eval_return"], 1))
    assert all(len(f.rstrip("\n")) <= 200 for f in frames)


def test_with_an_episode_budget_the_bar_counts_episodes_against_it():
    from rlgrad.progress import Progress

    fields = progress_fields(step=1_000, total=500_000, episodes=100, recent_return=20.0, sps=1000.0,
                             eval_return=None, elapsed=10.0, total_episodes=500, episodes_per_second=10.0)
    assert fields["episodes"] == "ep 100/500"
    assert fields["remaining"] == "ETA 0:00:40"  # 400 episodes at 10/s, before 499,000 steps at 1,000/s
    progress = Progress(500_000, mode="none", total_episodes=500)
    assert progress.fraction(1_000, 250) == 0.5 and Progress(500_000, mode="none").fraction(1_000, 250) == 0.002
