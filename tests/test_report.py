"""Multirun sweeps and ``rlgrad report``: layout, table values recomputed from the run files, the plot,
runs that did not finish, and the statistics as pure functions."""

import json
import math
import shutil
import statistics
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import read_csv, run_cli
from rlgrad.errors import UserError
from rlgrad.commands.report import (
    Run,
    bootstrap_band,
    bootstrap_ci,
    build_report,
    common_grid,
    group_stats,
    interpolate_curve,
    iqm,
    mean_std,
    name_groups,
    report_command,
)

SWEEP = ("experiment=smoke", "algo=a2c,nstep", "seed=0,1", "progress=none")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    """One 2x2 multirun (algo x seed) of smoke runs, shared by the tests of this module."""
    directory = tmp_path_factory.mktemp("sweep") / "multirun"
    result = run_cli("train", "-m", *SWEEP, f"hydra.sweep.dir={directory}", timeout=240)
    assert result.returncode == 0, result.stderr[-2000:]
    return directory


@pytest.fixture(scope="module")
def reported(sweep) -> Path:
    """``rlgrad report SWEEP`` through the CLI; returns where it wrote (the sweep directory)."""
    result = run_cli("report", str(sweep), timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    (sweep / "stdout.txt").write_text(result.stdout)
    return sweep


def read_summaries(sweep: Path) -> dict[str, list[dict]]:
    """algo -> summaries of its runs, read straight from the run directories."""
    groups: dict[str, list[dict]] = {}
    for run in sorted(p for p in sweep.iterdir() if (p / ".hydra").is_dir()):
        overrides = yaml.safe_load((run / ".hydra" / "overrides.yaml").read_text())
        algo = next(o.split("=", 1)[1] for o in overrides if o.startswith("algo="))
        groups.setdefault(algo, []).append(json.loads((run / "summary.json").read_text()))
    return groups


def test_multirun_writes_every_combination_as_a_complete_run_directory(sweep):
    runs = sorted(p.name for p in sweep.iterdir() if p.is_dir())
    assert runs == ["0", "1", "2", "3"]
    assert (sweep / "multirun.yaml").is_file()
    combos = set()
    for name in runs:
        run = sweep / name
        for file in (".hydra/config.yaml", ".hydra/overrides.yaml", "metrics.csv", "eval.csv", "summary.json",
                     "checkpoints/best.pt", "checkpoints/last.pt"):
            assert (run / file).is_file(), f"{run}/{file} is missing"
        assert list((run / "tb").rglob("events.out.tfevents.*"))
        config = yaml.safe_load((run / ".hydra" / "config.yaml").read_text())
        summary = json.loads((run / "summary.json").read_text())
        assert summary["status"] == "completed" and summary["env_steps"] >= 1500
        assert (summary["algo"], summary["seed"]) == (config["algo"]["name"], config["seed"])
        combos.add((config["algo"]["name"], config["seed"]))
    assert combos == {("a2c", 0), ("a2c", 1), ("nstep", 0), ("nstep", 1)}


def test_report_table_matches_the_run_files(reported):
    rows = {row["group"]: row for row in read_csv(reported / "report.csv")}
    assert list(rows) == ["algo=a2c", "algo=nstep"]
    for algo, summaries in read_summaries(reported).items():
        row = rows[f"algo={algo}"]
        assert (int(row["runs"]), int(row["finished"]), int(row["failed"])) == (2, 2, 0)
        assert row["seeds"] == "0 1"
        for key, column in (("final_eval_return", "final_return"), ("best_eval_return", "best_return")):
            values = [s[key] for s in summaries]
            assert float(row[f"{column}_mean"]) == pytest.approx(statistics.mean(values))
            assert float(row[f"{column}_std"]) == pytest.approx(statistics.stdev(values))
            assert float(row[f"{column}_iqm"]) == pytest.approx(statistics.mean(values))  # 2 seeds: nothing trimmed
        assert float(row["sps_mean"]) == pytest.approx(statistics.mean(s["sps"] for s in summaries))
        assert int(row["solved"]) == sum(s["solved_at_step"] is not None for s in summaries)
    stdout = (reported / "stdout.txt").read_text()
    markdown = (reported / "report.md").read_text()
    for text in (stdout, markdown):
        assert "algo=a2c" in text and "algo=nstep" in text and "final IQM" in text
    a2c = read_summaries(reported)["a2c"]
    assert f"{statistics.mean(s['final_eval_return'] for s in a2c):.1f} ± " in stdout
    assert "![learning curves](learning_curves.png)" in markdown


def test_learning_curves_png_is_a_sensible_image(reported):
    import matplotlib.image

    path = reported / "learning_curves.png"
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(path)
    height, width = image.shape[:2]
    assert 400 <= height <= 1200 and 600 <= width <= 1600
    rgb = image[..., :3]
    assert rgb.std() > 0.05  # not blank
    colored = (rgb.max(axis=-1) - rgb.min(axis=-1)) > 0.3
    assert colored.mean() > 0.002  # the group lines and bands are drawn in color


def test_report_lists_failed_interrupted_and_unfinished_runs_apart(sweep, tmp_path, capsys):
    mixed = tmp_path / "mixed"
    for name in ("0", "1", "2", "3"):
        shutil.copytree(sweep / name, mixed / name)

    def edit(name, **changes):
        path = mixed / name / "summary.json"
        summary = json.loads(path.read_text())
        summary.update(changes)
        path.write_text(json.dumps(summary))

    edit("1", status="failed", error="TrainingDiverged: losses/loss became nan at step 700")
    edit("3", status="interrupted")
    (mixed / "2" / "summary.json").unlink()  # still running, or killed

    result = report_command([str(mixed), f"out={tmp_path / 'out'}"], debug=False)
    out = capsys.readouterr().out
    rows = {row["group"]: row for row in result["rows"]}
    a2c, nstep = rows["algo=a2c"], rows["algo=nstep"]
    assert (a2c["runs"], a2c["finished"], a2c["failed"]) == (2, 1, 1)
    assert (nstep["runs"], nstep["finished"], nstep["interrupted"], nstep["unfinished"]) == (2, 0, 1, 1)
    # Only the finished run is averaged in; a group with none has no statistics.
    only = json.loads((mixed / "0" / "summary.json").read_text())
    assert a2c["final_return_mean"] == pytest.approx(only["final_eval_return"]) and math.isnan(a2c["final_return_std"])
    assert math.isnan(nstep["final_return_mean"])
    assert "1 failed" in out and "1 interrupted, 1 unfinished" in out
    assert "1 [algo=a2c, seed 1]: failed" in out and "losses/loss became nan" in out
    assert "3 [algo=nstep, seed 1]: interrupted" in out
    assert "2 [algo=nstep, seed 0]: unfinished (no summary.json" in out
    assert "failed" in (tmp_path / "out" / "report.md").read_text()
    assert (tmp_path / "out" / "learning_curves.png").is_file()


def test_report_on_a_directory_without_runs_is_a_one_line_error(tmp_path):
    result = run_cli("report", str(tmp_path), timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0
    assert result.stderr.startswith(f"rlgrad: error: no runs under {tmp_path}")
    with pytest.raises(UserError, match="does not exist"):
        build_report([tmp_path / "missing"])


# ---- pure functions ----------------------------------------------------------------------------
def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm([1, 2, 3, 4, 5, 6, 7, 8]) == pytest.approx(4.5)  # mean of 3..6
    assert iqm([0.0, 1.0, 2.0, 1000.0]) == pytest.approx(1.5)  # an outlier seed is cut
    assert iqm([3.0, 5.0]) == pytest.approx(4.0)  # below 4 values: the mean
    rng = np.random.default_rng(0)
    x = rng.normal(size=101)
    cut = int(0.25 * 101)
    assert iqm(x) == pytest.approx(np.sort(x)[cut:101 - cut].mean())
    assert math.isnan(iqm([]))


def test_mean_std_uses_the_sample_std_over_seeds():
    assert mean_std([1.0, 2.0, 3.0, None]) == (2.0, 1.0)
    mean, std = mean_std([5.0])
    assert mean == 5.0 and math.isnan(std)


def test_bootstrap_ci_covers_the_mean_and_narrows_with_more_seeds():
    rng = np.random.default_rng(1)
    few, many = rng.normal(10, 2, size=5), rng.normal(10, 2, size=200)
    low, high = bootstrap_ci(few)
    assert low < few.mean() < high
    assert bootstrap_ci(few) == (low, high)  # deterministic
    low_many, high_many = bootstrap_ci(many)
    assert high_many - low_many < high - low
    assert 9.0 < low_many < 10.0 < high_many < 11.0
    assert bootstrap_ci([7.0]) == (7.0, 7.0)


def test_bootstrap_band_uses_the_runs_that_cover_each_point():
    samples = np.array([[1.0, 2.0, np.nan], [3.0, 4.0, 5.0]])
    low, high = bootstrap_band(samples)
    assert np.all(low[:2] >= [1.0, 2.0]) and np.all(high[:2] <= [3.0, 4.0])
    assert low[2] == high[2] == 5.0  # only the second run reaches the last point
    empty_low, _ = bootstrap_band(np.full((2, 2), np.nan))
    assert np.isnan(empty_low).all()


def test_interpolate_curve_onto_a_common_grid():
    grid = common_grid([(np.array([100.0, 300.0]), np.zeros(2)), (np.array([200.0, 500.0]), np.zeros(2))], points=5)
    assert grid.tolist() == [100.0, 200.0, 300.0, 400.0, 500.0]
    curve = interpolate_curve([100, 300], [0.0, 10.0], grid)
    assert curve[:3].tolist() == [0.0, 5.0, 10.0] and np.isnan(curve[3:]).all()
    held = interpolate_curve([100, 300], [0.0, 10.0], grid, hold_last=True)  # a solved run stays solved
    assert held[3:].tolist() == [10.0, 10.0]
    late = interpolate_curve([300, 200], [30.0, 20.0], grid)  # unsorted steps; NaN before the first
    assert np.isnan(late[0]) and late[1:3].tolist() == [20.0, 30.0]


def test_group_stats_solve_medians_count_only_solved_runs():
    summaries = [
        {"final_eval_return": 500.0, "best_eval_return": 500.0, "solved_at_step": 1000, "solved_at_seconds": 2.0, "sps": 10},
        {"final_eval_return": 480.0, "best_eval_return": 490.0, "solved_at_step": 3000, "solved_at_seconds": 6.0, "sps": 20},
        {"final_eval_return": 100.0, "best_eval_return": 200.0, "solved_at_step": None, "solved_at_seconds": None, "sps": 30},
    ]
    stats = group_stats(summaries)
    assert stats["solved"] == 2
    assert stats["solve_steps_median"] == 2000 and stats["solve_seconds_median"] == 4.0
    assert stats["final_return_mean"] == pytest.approx(360.0) and stats["sps_mean"] == pytest.approx(20.0)
    assert stats["best_return_std"] == pytest.approx(statistics.stdev([500.0, 490.0, 200.0]))


def _run(overrides, lr=0.001, algo="a2c", seed=0):
    config = {"algo": {"name": algo, "lr": lr}, "env": {"id": "CartPole-v1"}, "seed": seed}
    return Run(Path(f"/runs/{algo}-{lr}-{seed}"), config, overrides, {"algo": algo}, None, "completed")


def test_groups_are_named_by_the_overrides_that_differ():
    a2c = [_run(["experiment=smoke", "algo=a2c", "seed=0"])]
    nstep = [_run(["experiment=smoke", "algo=nstep", "seed=0"], algo="nstep")]
    assert name_groups([a2c, nstep]) == ["algo=a2c", "algo=nstep"]
    # A group that did not override a key the other did shows its configured value.
    default_lr = [_run(["algo=a2c"])]
    low_lr = [_run(["algo=a2c", "algo.lr=3e-4"], lr=3e-4)]
    assert name_groups([default_lr, low_lr]) == ["algo.lr=0.001", "algo.lr=0.0003"]
    # Same overrides, different configs (a config file changed between runs): the config tells them apart.
    assert name_groups([[_run([], lr=0.001)], [_run([], lr=0.002)]]) == ["algo.lr=0.001", "algo.lr=0.002"]
    assert name_groups([a2c]) == ["experiment=smoke algo=a2c"]
