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
from scipy.stats import mannwhitneyu, trim_mean

from conftest import read_csv, run_cli, run_main
from rlgrad.analysis.render import display_rows
from rlgrad.analysis.runs import Run, experiment_key, find_run_dirs, name_groups
from rlgrad.analysis.stats import (
    bootstrap_band,
    bootstrap_ci,
    common_grid,
    compare,
    interpolate_curve,
    iqm,
    iqm_difference_rows,
    iqm_rows,
    mean_rows,
    mean_std,
    probability_of_improvement,
    probability_rows,
    rolling_mean,
    training_curve,
)
from rlgrad.analysis.table import build_report, group_stats, match_names
from rlgrad.commands.report import report_command
from rlgrad.errors import UserError
from rlgrad.rundir import EPISODES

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
        # Smoke runs have no stop_return: they could not be solved, so there is no count.
        assert all(s["stop_return"] is None for s in summaries)
        assert (row["solved"], row["stop_return_runs"], row["env"]) == ("", "0", "CartPole-v1")
    stdout = (reported / "stdout.txt").read_text()
    markdown = (reported / "report.md").read_text()
    for text in (stdout, markdown):
        assert "algo=a2c" in text and "algo=nstep" in text and "final IQM" in text
        assert "0/2" not in text
    assert "CartPole-v1: 4 runs in 2 groups" in stdout and "## CartPole-v1" in markdown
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


def test_report_on_a_directory_without_runs_is_a_one_line_error(tmp_path, capsys):
    result = run_main(capsys, "report", str(tmp_path))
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


# Ten seeds' returns, powers of two in no order: each subset of them has a mean of its own, so any
# other trimming rule (rounding the cut up or to nearest, interpolated quartiles) gives another IQM.
SEED_RETURNS = [256.0, 1.0, 32.0, 4.0, 512.0, 2.0, 64.0, 8.0, 128.0, 16.0]
# By hand, floor(n / 4) cut from each end of the sorted first n:
#   3: nothing cut, (1 + 32 + 256) / 3;  4: 1 | 4 32 | 256;  5: 1 | 4 32 256 | 512;
#   7: 1 | 2 4 32 64 256 | 512;  10: 1 2 | 4 8 16 32 64 128 | 256 512
HAND_IQM = {3: 289 / 3, 4: 18.0, 5: 292 / 3, 7: 71.6, 10: 42.0}


@pytest.mark.parametrize("n", sorted(HAND_IQM))
def test_the_iqm_of_n_runs_is_scipys_trimmed_mean(n):
    x = SEED_RETURNS[:n]
    assert trim_mean(x, 0.25) == pytest.approx(HAND_IQM[n], rel=1e-12)  # the hand count is scipy's
    assert iqm(x) == pytest.approx(HAND_IQM[n], rel=1e-12)
    # the IQM of each resampled row, as the bootstrap of the IQM difference takes it
    rows = np.array([x, x[::-1], [v + 1.0 for v in x]])
    np.testing.assert_allclose(iqm_rows(rows), trim_mean(rows, 0.25, axis=1), rtol=1e-12)
    # the report's columns
    summaries = [{"final_eval_return": v, "best_eval_return": 2 * v} for v in x]
    row = group_stats(summaries)
    assert row["final_return_iqm"] == pytest.approx(HAND_IQM[n], rel=1e-12)
    assert row["best_return_iqm"] == pytest.approx(2 * HAND_IQM[n], rel=1e-12)


def test_mean_std_uses_the_sample_std_over_seeds():
    assert mean_std([1.0, 2.0, 3.0, None]) == (2.0, 1.0)
    mean, std = mean_std([5.0])
    assert mean == 5.0 and math.isnan(std)


def test_bootstrap_ci_covers_the_mean_and_narrows_with_more_seeds():
    rng = np.random.default_rng(1)
    few, many = rng.normal(10, 2, size=5), rng.normal(10, 2, size=200)
    low, high = bootstrap_ci(mean_rows, few)
    assert low < few.mean() < high
    assert bootstrap_ci(mean_rows, few) == (low, high)  # deterministic
    low_many, high_many = bootstrap_ci(mean_rows, many)
    assert high_many - low_many < high - low
    assert 9.0 < low_many < 10.0 < high_many < 11.0
    assert bootstrap_ci(mean_rows, [7.0]) == (7.0, 7.0)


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


def test_single_group_without_overrides_is_named_by_its_algorithm():
    assert name_groups([[_run([])]]) == ["algo=a2c"]
    # The env is the section: never part of a name.
    assert name_groups([[_run(["env=cartpole", "env.id=CartPole-v1", "algo=a2c"])]]) == ["algo=a2c"]


def test_group_names_leave_out_keys_a_group_does_not_have():
    # One group chose experiment=smoke, the other no experiment at all (Hydra's choice: null).
    smoke = _run(["experiment=smoke", "algo=a2c"])
    smoke.choices = {"algo": "a2c", "experiment": "smoke"}
    plain = _run(["algo=a2c", "total_steps=1000"])
    plain.choices = {"algo": "a2c", "experiment": None}
    plain.config = {**plain.config, "total_steps": 1000}
    smoke.config = {**smoke.config, "total_steps": 1500}
    assert name_groups([[smoke], [plain]]) == ["experiment=smoke total_steps=1500", "total_steps=1000"]


# ---- comparisons with a baseline: the statistics -----------------------------------------------
def _brute_force_probability(x, y) -> float:
    return sum(1.0 if a > b else 0.5 if a == b else 0.0 for a in x for b in y) / (len(x) * len(y))


def test_probability_of_improvement_is_the_normalized_mann_whitney_u():
    assert probability_of_improvement([1, 2, 3], [0, 0, 0]) == 1.0
    assert probability_of_improvement([0, 0, 0], [1, 2, 3]) == 0.0
    assert probability_of_improvement([4, 5, 6], [4, 5, 6]) == 0.5  # identical samples
    # By hand, with ties: x=[1, 2, 2], y=[2, 3]: 1v2 0, 1v3 0, 2v2 1/2, 2v3 0, 2v2 1/2, 2v3 0 -> 1/6.
    assert probability_of_improvement([1, 2, 2], [2, 3]) == pytest.approx(1 / 6)
    assert probability_of_improvement([1, None, 2], [1, 3]) == 0.375  # None: a run without a final eval
    assert math.isnan(probability_of_improvement([], [1.0]))
    rng = np.random.default_rng(3)
    x, y = rng.integers(0, 5, size=7).tolist(), rng.integers(0, 5, size=9).tolist()  # many ties
    assert probability_of_improvement(x, y) == pytest.approx(_brute_force_probability(x, y))
    u = mannwhitneyu(x, y, alternative="two-sided").statistic
    assert probability_of_improvement(x, y) == pytest.approx(u / (len(x) * len(y)))


def test_bootstrap_cis_of_the_comparison_are_deterministic_and_cover_the_estimate():
    assert bootstrap_ci(probability_rows, [1, 2, 3], [0, 0, 0]) == (1.0, 1.0)  # every resample: 1.0
    assert bootstrap_ci(iqm_difference_rows, [5.0, 5.0, 5.0], [2.0, 2.0, 2.0, 2.0]) == (3.0, 3.0)
    x, y = [480.0, 500.0, 350.0, 500.0, 420.0], [200.0, 150.0, 380.0, 90.0, 260.0]
    low, high = bootstrap_ci(probability_rows, x, y)
    assert low <= probability_of_improvement(x, y) <= high <= 1.0 and low > 0.5
    assert bootstrap_ci(probability_rows, x, y) == (low, high)
    low, high = bootstrap_ci(iqm_difference_rows, x, y)
    assert low < iqm(x) - iqm(y) < high
    assert bootstrap_ci(iqm_difference_rows, x, y) == (low, high)
    # The difference of means as the statistic: resampling within each group, so the CI of
    # a group against itself shifted by 10 is exactly 10.
    shifted = bootstrap_ci(lambda a, b: a.mean(axis=1) - b.mean(axis=1), [v + 10 for v in y], y)
    assert shifted[0] <= 10.0 + 1e-9 and shifted[1] >= 10.0 - 1e-9


def test_the_comparison_cis_resample_each_group_on_its_own():
    # A group against an identical copy of itself. Resampled with the same indices, each resample would
    # meet itself: P(X > Y) exactly 1/2 and an IQM difference of exactly 0, both intervals points.
    # Resampled each on its own (rliable), 2 runs [0, 1] per group draw (0, 0), (0, 1), (1, 0) or
    # (1, 1), each with probability 1/4; x = (1, 1) against y = (0, 0), probability 1/16 (well above
    # the 2.5 % tail), gives P = 1 and a difference of 1, and the reverse P = 0 and -1: the 95 %
    # intervals are [0, 1] and [-1, 1] exactly.
    assert bootstrap_ci(probability_rows, [0.0, 1.0], [0.0, 1.0]) == (0.0, 1.0)
    assert bootstrap_ci(iqm_difference_rows, [0.0, 1.0], [0.0, 1.0]) == (-1.0, 1.0)
    # What the report compares: five seeds against the same five.
    x = [480.0, 500.0, 350.0, 420.0, 390.0]
    c = compare(x, list(x))
    assert c["prob_improvement"] == 0.5 and c["iqm_difference"] == 0.0
    assert c["prob_improvement_low"] < 0.4 and c["prob_improvement_high"] > 0.6
    assert c["iqm_difference_low"] < -20.0 and c["iqm_difference_high"] > 20.0


def test_the_difference_ci_draws_the_runs_of_each_group_uniformly_and_independently():
    drawn = []

    def mean_of_rows(samples):  # the statistic sees every resample it is given
        drawn.append(samples.copy())
        return samples.mean(axis=1)

    x, y = np.arange(5.0), np.arange(5.0) + 10.0  # a value says its group and which run was drawn
    low, high = bootstrap_ci(lambda a, b: mean_of_rows(a) - mean_of_rows(b), x, y, reps=4000, seed=7)
    assert len(drawn) == 2
    xs, ys = sorted(drawn, key=lambda d: d.max())
    assert xs.shape == ys.shape == (4000, 5) and xs.max() < 10.0 <= ys.min()  # within its own group
    ix, iy = xs.astype(int), (ys - 10.0).astype(int)
    for index in (ix, iy):  # with replacement, each run a fifth of the draws
        np.testing.assert_allclose(np.bincount(index.ravel(), minlength=5) / index.size, 0.2, atol=0.01)
    # Independent draws pick the same run at a place a fifth of the time (shared indices: always),
    # and the same whole resample almost never.
    assert (ix == iy).mean() == pytest.approx(0.2, abs=0.01)
    assert (ix == iy).all(axis=1).mean() < 0.01
    # The interval is the 2.5 and 97.5 percentiles of these resamples' differences.
    assert (low, high) == pytest.approx(tuple(np.quantile(xs.mean(axis=1) - ys.mean(axis=1), [0.025, 0.975])))


def test_compare_needs_three_seeds_on_each_side():
    few = compare([1.0, 2.0], [0.0, 0.0, 0.0])
    assert not few["meaningful"] and (few["runs"], few["baseline_runs"]) == (2, 3)
    assert math.isnan(few["prob_improvement"]) and math.isnan(few["iqm_difference_low"])
    enough = compare([1.0, 2.0, 3.0], [0.0, 0.0, 0.0])
    assert enough["meaningful"] and enough["prob_improvement"] == 1.0
    assert enough["iqm_difference"] == pytest.approx(2.0)


def test_match_names_exact_first_then_substrings():
    names = ["algo=a2c", "algo=a2c algo.lr=0.001", "algo=reinforce"]
    assert match_names("algo=a2c", names) == ["algo=a2c"]
    assert match_names("reinforce", names) == ["algo=reinforce"]
    assert match_names("a2c", names) == ["algo=a2c", "algo=a2c algo.lr=0.001"]
    assert match_names("ppo", names) == []


def test_solved_counts_only_runs_that_had_a_stop_return():
    base = {"final_eval_return": 1.0, "best_eval_return": 1.0, "sps": 1}
    no_target = group_stats([{**base, "stop_return": None, "solved_at_step": None}] * 2)
    assert (no_target["solved"], no_target["stop_return_runs"]) == (None, 0)
    mixed = group_stats([{**base, "stop_return": 475.0, "solved_at_step": 900},
                         {**base, "stop_return": 475.0, "solved_at_step": None},
                         {**base, "stop_return": None, "solved_at_step": None}])
    assert (mixed["solved"], mixed["stop_return_runs"]) == (1, 2)
    rows = [{"group": g, "runs": 2, "finished": 2, "failed": 0, "interrupted": 0, "unfinished": 0, **stats}
            for g, stats in (("a", no_target), ("b", mixed))]
    header, cells = display_rows(rows)
    assert [row[header.index("solved")] for row in cells] == ["-", "1/2"]


# ---- synthesized run directories (no training) -------------------------------------------------
def make_run(directory: Path, algo: str, seed: int, final: float, env: str = "CartPole-v1",
             status: str = "completed", stop_return=None, episodes: bool = True, lr: float | None = None,
             eval_episodes: bool = True) -> Path:
    """A run directory with the files the report reads, written by hand (``lr``: an override;
    ``eval_episodes=False``: an eval.csv from before its length_mean and episode columns)."""
    (directory / ".hydra").mkdir(parents=True)
    config = {"algo": {"name": algo, "lr": lr or 0.001}, "env": {"id": env, "name": env.split("-")[0].lower()},
              "seed": seed, "total_steps": 3000, "stop_return": stop_return}
    (directory / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    overrides = [f"algo={algo}", *([f"algo.lr={lr}"] if lr else []), f"seed={seed}"]
    (directory / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    choices = {"algo": algo, "env": config["env"]["name"], "experiment": None}
    (directory / ".hydra" / "hydra.yaml").write_text(yaml.safe_dump({"hydra": {"runtime": {"choices": choices}}}))
    summary = {"status": status, "algo": algo, "env": env, "seed": seed, "env_steps": 3000,
               "final_eval_return": final, "best_eval_return": final, "stop_return": stop_return,
               "solved_at_step": None, "solved_at_seconds": None, "sps": 1000.0, "final_eval_length": final / 2}
    (directory / "summary.json").write_text(json.dumps(summary))
    if eval_episodes:  # 10 training episodes by step 1000, 20 by 2000, 30 by 3000 (episodes.csv's)
        (directory / "eval.csv").write_text("step,return_mean,return_std,episodes,length_mean,episode\n"
                                            f"1000,{final / 3},0,3,1,10\n2000,{final / 2},0,3,1,20\n"
                                            f"3000,{final},0,3,1,30\n")
    else:
        (directory / "eval.csv").write_text("step,return_mean,return_std,episodes\n"
                                            f"1000,{final / 3},0,3\n2000,{final / 2},0,3\n3000,{final},0,3\n")
    if episodes:
        rows = [f"{100 * (i + 1)},{i + 1},{final * i / 30},10,0" for i in range(30)]
        (directory / EPISODES).write_text("step,episode,return,length,worker\n" + "\n".join(rows) + "\n")
    return directory


FINALS = {"a2c": [480.0, 500.0, 350.0, 500.0, 420.0], "reinforce": [200.0, 150.0, 380.0, 90.0], "nstep": [300.0, 310.0]}


@pytest.fixture
def three_algos(tmp_path) -> Path:
    """a2c (5 seeds) and reinforce (4 seeds) on CartPole, nstep with only 2 seeds."""
    root = tmp_path / "sweep"
    job = 0
    for algo, finals in FINALS.items():
        for seed, final in enumerate(finals):
            make_run(root / str(job), algo, seed, final)
            job += 1
    return root


def test_baseline_comparison_in_words_and_in_report_csv(three_algos, tmp_path, capsys):
    out = tmp_path / "out"
    result = report_command([str(three_algos), "baseline=algo=reinforce", f"out={out}", "plot=false"], debug=False)
    stdout = capsys.readouterr().out
    rows = {row["group"]: row for row in read_csv(out / "report.csv")}
    assert list(rows) == ["algo=a2c", "algo=reinforce", "algo=nstep"]
    a2c, reinforce = FINALS["a2c"], FINALS["reinforce"]
    p = _brute_force_probability(a2c, reinforce)
    # IQM by hand: 5 a2c seeds, one cut from each end: mean of 420, 480, 500; reinforce's 4 seeds: of 150, 200.
    difference = statistics.mean([420.0, 480.0, 500.0]) - statistics.mean([150.0, 200.0])
    row = rows["algo=a2c"]
    assert row["baseline"] == "algo=reinforce"
    assert float(row["prob_improvement"]) == pytest.approx(p)
    assert float(row["iqm_difference"]) == pytest.approx(difference)
    assert float(row["prob_improvement_low"]) <= p <= float(row["prob_improvement_high"])
    assert float(row["iqm_difference_low"]) <= difference <= float(row["iqm_difference_high"])
    assert rows["algo=reinforce"]["prob_improvement"] == "" and rows["algo=nstep"]["prob_improvement"] == ""
    sentence = f"algo=a2c beats algo=reinforce on final return with probability {p:.2f} (95% CI "
    assert sentence in stdout and f"IQM difference {difference:+.1f} (95% CI " in stdout
    assert "algo=nstep vs algo=reinforce: not meaningful with 2 and 4 finished runs (needs at least 3 in each)" in stdout
    markdown = (out / "report.md").read_text()
    assert sentence in markdown and "not meaningful" in markdown and "P(X > Y)" in markdown
    # Deterministic: the same numbers on a second report; a unique part of a name picks it too.
    report_command([str(three_algos), "baseline=reinforce", f"out={tmp_path / 'again'}", "plot=false"], debug=False)
    assert read_csv(tmp_path / "again" / "report.csv") == read_csv(out / "report.csv")
    assert result["rows"][0]["comparison"]["meaningful"]


def test_a_baseline_that_names_no_group_or_several_is_a_one_line_error(three_algos, tmp_path):
    out = f"out={tmp_path / 'out'}"
    with pytest.raises(UserError) as none:
        report_command([str(three_algos), "baseline=algo=ppo", out, "plot=false"], debug=False)
    assert str(none.value) == "baseline=algo=ppo matches no group: give one of algo=a2c, algo=reinforce, algo=nstep"
    with pytest.raises(UserError, match="matches 3 groups on CartPole-v1: algo=a2c, algo=reinforce, algo=nstep") as several:
        report_command([str(three_algos), "baseline=algo", out, "plot=false"], debug=False)
    assert "\n" not in str(several.value)
    with pytest.raises(UserError, match="curve=returns is not a curve: choose eval or train"):
        report_command([str(three_algos), "curve=returns", out], debug=False)


def test_a_baseline_that_names_several_groups_of_one_env_compares_only_elsewhere(three_algos, tmp_path, capsys):
    for job, (algo, lr) in enumerate((("a2c", 0.001), ("a2c", 0.0003), ("nstep", 0.001))):
        make_run(three_algos / f"acrobot{job}", algo, 0, -100.0, env="Acrobot-v1", lr=lr)
    groups, rows = build_report([three_algos], baseline="a2c")
    assert [r["baseline"] for r in rows] == ["algo=a2c"] * 3 + [""] * 3
    report_command([str(three_algos), "baseline=a2c", f"out={tmp_path / 'out'}", "plot=false"], debug=False)
    assert ("baseline=a2c matches 2 groups on Acrobot-v1 (algo=a2c algo.lr=0.001, algo=a2c algo.lr=0.0003): "
            "nothing compared") in capsys.readouterr().out
    with pytest.raises(UserError, match="baseline=algo= matches 3 groups on CartPole-v1"):
        build_report([three_algos], baseline="algo=")  # several everywhere


def test_training_return_curves_leave_out_runs_without_episodes_csv(three_algos, tmp_path, capsys):
    (three_algos / "0" / EPISODES).unlink()  # a run from before episodes.csv existed
    out = tmp_path / "out"
    result = report_command([str(three_algos), "curve=train", f"out={out}"], debug=False)
    stdout = capsys.readouterr().out
    assert "left out of the training-return plot (no episodes.csv):" in stdout
    assert "  0 [algo=a2c, seed 0]: no episodes.csv" in stdout
    a2c = result["groups"][0]
    assert a2c.runs[0].train is None and a2c.runs[1].train is not None
    steps, returns = a2c.runs[1].train
    episode_returns = [500.0 * i / 30 for i in range(30)]
    assert steps.tolist() == [100.0 * (i + 1) for i in range(30)]
    assert returns[-1] == pytest.approx(statistics.mean(episode_returns[-10:]))  # rolling mean of 10 episodes
    markdown = (out / "report.md").read_text()
    assert "training return, rolling mean over 10 episodes" in markdown and "- `0 [algo=a2c, seed 0]: no episodes.csv`" in markdown
    assert (out / "learning_curves.png").is_file()


def test_rolling_mean_and_training_curve():
    assert rolling_mean([1.0, 2.0, 3.0, 4.0, 5.0], 3).tolist() == pytest.approx([1.0, 1.5, 2.0, 3.0, 4.0])
    assert rolling_mean([], 3).size == 0
    # Three episodes end in the update at step 20 (unsorted rows: two workers): one point there.
    steps, values = training_curve([10, 20, 20, 20, 5], [1.0, 2.0, 3.0, 4.0, 0.0], window=2)
    assert steps.tolist() == [5.0, 10.0, 20.0] and values.tolist() == [0.0, 0.5, 3.5]


# ---- layouts built from the sweep's runs -------------------------------------------------------
def _edit_yaml(path: Path, change) -> None:
    path.write_text(yaml.safe_dump(change(yaml.safe_load(path.read_text()))))


def _as_env(run: Path, env_id: str, name: str) -> None:
    """Make a copied CartPole run look like a run on another env."""
    def config(cfg):
        cfg["env"].update(id=env_id, name=name)
        return cfg

    def choices(cfg):
        cfg["hydra"]["runtime"]["choices"]["env"] = name
        return cfg

    _edit_yaml(run / ".hydra" / "config.yaml", config)
    _edit_yaml(run / ".hydra" / "overrides.yaml", lambda overrides: [*overrides, f"env={name}"])
    _edit_yaml(run / ".hydra" / "hydra.yaml", choices)
    summary = json.loads((run / "summary.json").read_text())
    (run / "summary.json").write_text(json.dumps({**summary, "env": env_id}))


def test_runs_of_several_envs_get_a_section_and_a_panel_each(sweep, tmp_path):
    mixed = tmp_path / "outputs"
    for name in ("0", "1", "2", "3"):
        shutil.copytree(sweep / name, mixed / "cartpole" / name)
        shutil.copytree(sweep / name, mixed / "acrobot" / name)
        _as_env(mixed / "acrobot" / name, "Acrobot-v1", "acrobot")
    # Another command on CartPole: no experiment, a different budget.
    other = mixed / "a2c-cartpole" / "run"
    shutil.copytree(sweep / "0", other)
    _edit_yaml(other / ".hydra" / "config.yaml", lambda cfg: {**cfg, "total_steps": 1000})
    _edit_yaml(other / ".hydra" / "overrides.yaml", lambda _: ["algo=a2c", "total_steps=1000"])
    _edit_yaml(other / ".hydra" / "hydra.yaml",
               lambda cfg: {**cfg, "hydra": {**cfg["hydra"], "runtime": {**cfg["hydra"]["runtime"],
                            "choices": {**cfg["hydra"]["runtime"]["choices"], "experiment": None}}}})

    result = run_cli("report", str(mixed), f"out={tmp_path / 'out'}", timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stderr == ""  # no matplotlib warnings, nothing else
    rows = read_csv(tmp_path / "out" / "report.csv")
    assert [(r["env"], r["group"]) for r in rows] == [
        ("CartPole-v1", "algo=a2c total_steps=1000"),
        ("CartPole-v1", "algo=a2c total_steps=1500 experiment=smoke"),
        ("CartPole-v1", "algo=nstep total_steps=1500 experiment=smoke"),
        ("Acrobot-v1", "algo=a2c"),
        ("Acrobot-v1", "algo=nstep"),
    ]
    assert [int(r["runs"]) for r in rows] == [1, 2, 2, 2, 2]
    assert result.stdout.startswith("9 runs in 5 groups on 2 envs, 9 finished")
    assert "\nCartPole-v1: 5 runs in 3 groups\n" in result.stdout and "\nAcrobot-v1: 4 runs in 2 groups\n" in result.stdout
    markdown = (tmp_path / "out" / "report.md").read_text()
    assert "## CartPole-v1" in markdown and "## Acrobot-v1" in markdown
    import matplotlib.image

    image = matplotlib.image.imread(tmp_path / "out" / "learning_curves.png")
    height, width = image.shape[:2]
    assert width > 1.5 * height  # two panels side by side


def test_trial_directories_are_looked_into_for_their_seed_runs(sweep, tmp_path):
    trials = tmp_path / "multirun"
    for trial, jobs in (("0", ("0", "1")), ("1", ("2", "3"))):  # a2c seeds 0, 1; nstep seeds 0, 1
        directory = trials / trial
        shutil.copytree(sweep / jobs[0] / ".hydra", directory / ".hydra")  # the sweep job's, Hydra's
        _edit_yaml(directory / ".hydra" / "overrides.yaml", lambda o: [*o, "trial_seeds=2"])
        (directory / "trial.json").write_text(json.dumps({"seeds": [0, 1]}))
        for job in jobs:
            seed = json.loads((sweep / job / "summary.json").read_text())["seed"]
            run = directory / f"seed_{seed}"
            shutil.copytree(sweep / job, run)
            _edit_yaml(run / ".hydra" / "config.yaml", lambda cfg: {**cfg, "trial_seeds": 2})
    # A seed run without Hydra's own files takes the trial's.
    (trials / "1" / "seed_1" / ".hydra" / "overrides.yaml").unlink()
    (trials / "1" / "seed_1" / ".hydra" / "hydra.yaml").unlink()

    assert [p.relative_to(trials.resolve()).as_posix() for p in find_run_dirs([trials])] == [
        "0/seed_0", "0/seed_1", "1/seed_0", "1/seed_1"]
    assert find_run_dirs([trials / "0"]) == find_run_dirs([trials])[:2]
    groups, rows = build_report([trials])
    assert [(r["group"], r["runs"], r["finished"], r["seeds"]) for r in rows] == [
        ("algo=a2c", 2, 2, "0 1"), ("algo=nstep", 2, 2, "0 1")]


def test_x_episodes_plots_against_training_episodes_and_counts_them_to_solve(three_algos, tmp_path, capsys):
    make_run(three_algos / "old", "a2c", 9, 450.0, eval_episodes=False)  # eval.csv from before its episode column
    solved = json.loads((three_algos / "1" / "summary.json").read_text())
    solved |= {"status": "solved", "stop_return": 475.0, "solved_at_step": 2000, "solved_at_episode": 20,
               "solved_at_seconds": 3.0}
    (three_algos / "1" / "summary.json").write_text(json.dumps(solved))
    out = tmp_path / "out"
    result = report_command([str(three_algos), "x=episodes", f"out={out}"], debug=False)
    stdout = capsys.readouterr().out
    assert "episodes to solve" in stdout and "steps to solve" not in stdout
    assert "left out of the evaluation-return plot (no episode column in eval.csv):" in stdout
    assert "  old [algo=a2c, seed 9]: no episode column in eval.csv" in stdout
    a2c = result["groups"][0]
    new, old = a2c.runs[0], next(r for r in a2c.runs if r.path.name == "old")
    assert new.curve("eval", "episodes")[0].tolist() == [10.0, 20.0, 30.0]
    assert new.curve("eval", "steps")[0].tolist() == [1000.0, 2000.0, 3000.0]
    assert old.curve("eval", "episodes") is None and old.curve("eval", "steps") is not None
    row = next(r for r in read_csv(out / "report.csv") if r["group"] == "algo=a2c")
    assert float(row["solve_episodes_median"]) == 20 and float(row["solve_steps_median"]) == 2000
    assert (out / "learning_curves.png").is_file()
    assert "against training episodes" in (out / "report.md").read_text()
    # The training return: one point per episode, at its number.
    result = report_command([str(three_algos), "x=episodes", "curve=train", f"out={out}"], debug=False)
    assert result["groups"][0].runs[0].train[0].tolist() == [float(i) for i in range(1, 31)]


def test_an_unknown_x_axis_is_a_one_line_error(three_algos, capsys):
    result = run_main(capsys, "report", str(three_algos), "x=foo")
    assert result.returncode == 2
    assert result.stderr.strip() == "rlgrad: error: x=foo is not an axis: choose steps or episodes (for example x=episodes)"


def test_the_table_shows_the_final_evaluation_length_beside_its_return(three_algos, tmp_path, capsys):
    make_run(three_algos / "old", "a2c", 9, 450.0)
    old = json.loads((three_algos / "old" / "summary.json").read_text())
    del old["final_eval_length"]  # a run from before the summary had it: left out of the mean
    (three_algos / "old" / "summary.json").write_text(json.dumps(old))
    report_command([str(three_algos), f"out={tmp_path / 'out'}", "plot=false"], debug=False)
    stdout = capsys.readouterr().out
    rows = {r["group"]: r for r in read_csv(tmp_path / "out" / "report.csv")}
    assert float(rows["algo=a2c"]["final_length_mean"]) == pytest.approx(statistics.mean(FINALS["a2c"]) / 2)
    header = next(line for line in stdout.splitlines() if line.startswith("group "))
    assert header.index("final return") < header.index("final length") < header.index("final IQM")
    assert f"{statistics.mean(FINALS['reinforce']) / 2:.1f}" in stdout


def test_a_key_at_null_is_the_same_experiment_as_a_key_a_run_does_not_have():
    before = {"algo": {"name": "a2c"}, "env": {"id": "CartPole-v1"}, "seed": 0, "total_steps": 3000}
    assert experiment_key(before) == experiment_key({**before, "total_episodes": None, "seed": 1})
    assert experiment_key(before) != experiment_key({**before, "total_episodes": 500})
