"""rlgrad's presets against rl-baselines3-zoo's published tables, A2C's and PPO's (``make bench-zoo``).

For each env: ``rlgrad train env=<preset>`` (the default algorithm, A2C, with the preset's own
settings), 5 seeds, the zoo's budget, a deterministic 20-episode evaluation every 1/20 of the
budget and at the end. Per env: the final evaluation return's IQM and mean ± std over seeds with
a 95 % bootstrap CI of the mean over seeds, the worst seed, the zoo's published figure, and the
wall time. The two protocols differ and the table says so: the zoo's figure is ONE run, its ± is
over evaluation episodes; ours are over seeds.

A 20-episode evaluation is itself noisy where returns depend on the start state (Pendulum: about
± 100 per episode, so ± 20 on a 20-episode mean). So each run's last policy is also evaluated over
``--long-eval`` (500) more episodes on start states of their own: the table's "long evaluation"
column is the mean of those over seeds, the policies' quality with the evaluation noise averaged
out (the zoo's own figure is a long evaluation of its one run).

Writes ``benchmarks/results/zoo.md`` (the table), ``zoo.json`` (every run's numbers) and one
``zoo_<env>.png`` per env (the evaluation return over env steps, mean over seeds with a 95 %
bootstrap band, every seed as a thin line).

    python benchmarks/zoo.py                          # every env, 5 seeds (about 12 minutes on 2 cores)
    python benchmarks/zoo.py --envs lunarlander --seeds 3 algo.lr=1e-3   # extra Hydra overrides
    python benchmarks/zoo.py --replot                 # table and plots again from results/zoo.json
    python benchmarks/zoo.py --first-seed 10 --out /tmp/zoo10   # independent seeds, results elsewhere
    python benchmarks/zoo.py --algo ppo --envs cartpole pendulum   # the PPO presets vs the zoo's PPO table
    python benchmarks/zoo.py --algo ppo_lstm          # recurrent PPO on the masked envs, and the MLP control

``--envs`` a subset replaces those envs' rows in an existing ``zoo.json`` / ``zoo.md`` and keeps
the others'. ``--add-seeds`` keeps those envs' saved runs on other seeds too, so a long row can be
built a few seeds at a time:

    python benchmarks/zoo.py --algo ppo --envs lunarlander --first-seed 5 --seeds 5 --add-seeds
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lock import results_lock  # noqa: E402  (benchmarks/lock.py, beside this script)

from rlgrad.analysis.plot import draw_mean_band  # noqa: E402
from rlgrad.analysis.runs import read_eval_curve  # noqa: E402
from rlgrad.analysis.stats import bootstrap_ci, common_grid, interpolate_curve, iqm, mean_rows  # noqa: E402
from rlgrad.commands.eval import evaluate_run  # noqa: E402
from rlgrad.config.compose import compose_config  # noqa: E402
from rlgrad.run import train  # noqa: E402
from rlgrad.rundir import EVAL  # noqa: E402

# rl-baselines3-zoo benchmark.md (one run each; the ± is over evaluation episodes), per algorithm.
A2C_ZOO = {
    "cartpole": {"id": "CartPole-v1", "budget": 500_000, "zoo": (500.0, 0.0), "zoo_env": "CartPole-v1"},
    "acrobot": {"id": "Acrobot-v1", "budget": 500_000, "zoo": (-83.4, 17.2), "zoo_env": "Acrobot-v1"},
    "lunarlander": {"id": "LunarLander-v3", "budget": 200_000, "zoo": (155.8, 80.4), "zoo_env": "LunarLander-v2"},
    "mountaincar": {"id": "MountainCar-v0", "budget": 1_000_000, "zoo": (-111.3, 24.1), "zoo_env": "MountainCar-v0"},
    "pendulum": {"id": "Pendulum-v1", "budget": 1_000_000, "zoo": (-163.0, 103.2), "zoo_env": "Pendulum-v1"},
}
PPO_ZOO = {
    "cartpole": {"id": "CartPole-v1", "budget": 100_000, "zoo": (500.0, 0.0), "zoo_env": "CartPole-v1"},
    "acrobot": {"id": "Acrobot-v1", "budget": 1_000_000, "zoo": (-73.5, 18.2), "zoo_env": "Acrobot-v1"},
    "lunarlander": {"id": "LunarLander-v3", "budget": 1_000_000, "zoo": (242.1, 31.8), "zoo_env": "LunarLander-v2"},
    "mountaincar": {"id": "MountainCar-v0", "budget": 1_000_000, "zoo": (-110.4, 19.5), "zoo_env": "MountainCar-v0"},
    "pendulum": {"id": "Pendulum-v1", "budget": 100_000, "zoo": (-172.2, 104.2), "zoo_env": "Pendulum-v1"},
    "mountaincar_continuous": {"id": "MountainCarContinuous-v0", "budget": 20_000, "zoo": (88.3, 2.6),
                               "zoo_env": "MountainCarContinuous-v0"},
    # MuJoCo: the zoo's benchmark.md has no -v5 figure, so these rows name CleanRL's ppo_continuous_action
    # (v4, mean of 3 seeds, no ±) as the reference the targets start from.
    "halfcheetah": {"id": "HalfCheetah-v5", "budget": 1_000_000, "zoo": (1442.6, None),
                    "zoo_env": "CleanRL, HalfCheetah-v4, 3 seeds"},
    "hopper": {"id": "Hopper-v5", "budget": 1_000_000, "zoo": (2382.9, None), "zoo_env": "CleanRL, Hopper-v4, 3 seeds"},
}
# hyperparams/ppo_lstm.yml's agents (sb3-contrib's RecurrentPPO) on the NoVel envs, velocities masked;
# rlgrad: algo=ppo with the env's recurrent preset, and the same settings without the recurrent
# layer as the control (the rows' "overrides"; "preset" names the env option where the row's key does not).
# The zoo's figures as the issue quotes them, without their ± (None).
PPO_LSTM_ZOO = {
    "cartpole_novel": {"id": "CartPole-v1, velocities masked", "budget": 100_000, "zoo": (500.0, None),
                       "zoo_env": "CartPoleNoVel-v1"},
    "cartpole_novel_mlp": {"id": "CartPole-v1, velocities masked: the MLP control", "budget": 100_000,
                           "zoo": (500.0, None), "zoo_env": "CartPoleNoVel-v1", "preset": "cartpole_novel",
                           "overrides": ["model.recurrent=none"]},
    "pendulum_novel": {"id": "Pendulum-v1, velocity masked", "budget": 100_000, "zoo": (-217.9, None),
                       "zoo_env": "PendulumNoVel-v1"},
}
TABLES = {"a2c": A2C_ZOO, "ppo": PPO_ZOO, "ppo_lstm": PPO_LSTM_ZOO}
TRAINS = {"ppo_lstm": "ppo"}  # a table's algo=... where its name is not one
ALGO = "a2c"  # the table in use (--algo); its results are zoo.* for A2C, zoo_<algo>.* otherwise
ZOO = TABLES[ALGO]


def stem() -> str:
    return "zoo" if ALGO == "a2c" else f"zoo_{ALGO}"
SEEDS = 5
EVALS = 20  # evaluations per run (the curves); the last one, at the budget, is the table's
EVAL_EPISODES = 20
LONG_EVAL_EPISODES = 500
LONG_EVAL_SEEDS = 1_000_000  # the long evaluation's env seeds start here: no start state of training's evaluations


def run_env(env: str, seeds: list[int], extra: list[str], scratch: Path, long_episodes: int) -> list[dict]:
    row = ZOO[env]
    budget = row["budget"]
    runs = []
    for seed in seeds:
        overrides = [f"algo={TRAINS.get(ALGO, ALGO)}", f"env={row.get('preset', env)}", f"seed={seed}",
                     f"total_steps={budget}", f"eval.every_steps={budget // EVALS}",
                     f"eval.episodes={EVAL_EPISODES}", "eval.deterministic=true", "stop_return=null",
                     "checkpoint.every_steps=0", "progress=none", *row.get("overrides", []), *extra]
        run_dir = scratch / f"{env}-{seed}"
        start = time.perf_counter()
        summary = train(compose_config(*overrides), run_dir)
        seconds = time.perf_counter() - start
        steps, returns = read_eval_curve(run_dir / EVAL)
        long = None
        if long_episodes:
            with contextlib.redirect_stdout(io.StringIO()):  # evaluate_run prints its own report
                long = evaluate_run(run_dir, checkpoint="last", episodes=long_episodes,
                                    seed=LONG_EVAL_SEEDS + seed)["return_mean"]
        runs.append({"env": env, "seed": seed, "final": summary["final_eval_return"], "best": summary["best_eval_return"],
                     "long_eval": long, "long_eval_episodes": long_episodes,
                     "seconds": seconds, "sps": summary["train_sps"], "steps": [int(x) for x in steps],
                     "returns": returns.tolist(),
                     "overrides": overrides})
        shown = "" if long is None else f", {long_episodes}-episode evaluation {long:.1f}"
        print(f"{env} seed {seed}: final {summary['final_eval_return']:.1f} (best {summary['best_eval_return']:.1f})"
              f"{shown} in {seconds:.0f} s, {summary['train_sps']:,.0f} steps/s", flush=True)
    return runs


def env_row(env: str, runs: list[dict]) -> dict:
    finals = [r["final"] for r in runs]
    low, high = bootstrap_ci(mean_rows, finals)
    zoo_mean, zoo_std = ZOO[env]["zoo"]
    longs = [r["long_eval"] for r in runs if r.get("long_eval") is not None]
    every_run_long = bool(longs) and len(longs) == len(runs)  # else no long-evaluation column (--long-eval 0)
    return {"env": env, "id": ZOO[env]["id"], "budget": ZOO[env]["budget"], "seeds": len(runs),
            "long_mean": statistics.mean(longs) if every_run_long else None,
            "long_worst": min(longs) if every_run_long else None,
            "long_episodes": runs[0].get("long_eval_episodes"),
            "mean": statistics.mean(finals), "std": statistics.stdev(finals) if len(finals) > 1 else float("nan"),
            "iqm": iqm(finals), "ci_low": low, "ci_high": high, "worst": min(finals),
            "worst_seed": min(runs, key=lambda r: r["final"])["seed"], "zoo_mean": zoo_mean, "zoo_std": zoo_std,
            "zoo_env": ZOO[env]["zoo_env"], "beats_zoo": statistics.mean(finals) >= zoo_mean,
            "seconds": sum(r["seconds"] for r in runs), "sps": statistics.median(r["sps"] for r in runs)}


def reference_label(env: str) -> str:
    """The plot's name for a row's reference figure: the zoo's, or another source's where the
    row names one (CleanRL's MuJoCo figures).

    >>> ZOO["cartpole"]["zoo_env"], reference_label("cartpole").startswith("zoo ")
    ('CartPole-v1', True)
    """
    source = ZOO[env]["zoo_env"]
    if source.startswith("CleanRL"):
        return f"{ALGO.upper()} reference ({source})"
    return f"zoo {ALGO.upper()} ({source})"


def plot(env: str, runs: list[dict], path: Path) -> None:
    from matplotlib.figure import Figure

    curves = [(np.asarray(r["steps"], float), np.asarray(r["returns"], float)) for r in runs]
    if len({len(s) for s, _ in curves}) == 1:
        # Every run evaluated at the same nominal steps (a few autoreset steps apart): align them
        # by evaluation, so the last point is exactly the table's final evaluation of every seed.
        grid = np.median(np.stack([s for s, _ in curves]), axis=0)
        samples = np.stack([v for _, v in curves])
    else:
        grid = common_grid(curves)
        samples = np.stack([interpolate_curve(s, v, grid, hold_last=True) for s, v in curves])
    fig = Figure(figsize=(7, 4.2), dpi=110)
    ax = fig.subplots()
    for steps, values in curves:
        ax.plot(steps, values, color="tab:blue", alpha=0.25, linewidth=0.8)
    draw_mean_band(ax, grid, samples, "tab:blue", f"rlgrad {ALGO.upper()}, mean of {len(runs)} seeds",
                   band_label="95% bootstrap CI", linewidth=2, alpha=0.25)
    zoo_mean = ZOO[env]["zoo"][0]
    ax.axhline(zoo_mean, color="tab:red", linestyle="--", linewidth=1, label=f"{reference_label(env)}: {zoo_mean}")
    ax.set_title(f"{ZOO[env]['id']}: deterministic evaluation, {EVAL_EPISODES} episodes")
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation return")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)


def markdown(rows: list[dict], machine: str) -> str:
    lines = [
        f"# rlgrad {ALGO.upper()} presets vs rl-baselines3-zoo {ALGO.upper()}", "",
        f"`python benchmarks/zoo.py --algo {ALGO}` ({machine}). rlgrad: `rlgrad train algo={TRAINS.get(ALGO, ALGO)} "
        f"env=<env>` (the env's preset, tuned/{TRAINS.get(ALGO, ALGO)}_<env>.yaml), each row's seeds (how many: in "
        "brackets), the zoo's budget, final deterministic evaluation over "
        f"{EVAL_EPISODES} episodes; mean ± sample std and IQM over seeds, 95 % bootstrap CI of the mean over seeds. "
        "zoo: its benchmark.md, one run, ± over evaluation episodes (another protocol).", "",
        "Long evaluation: each run's last policy over more episodes, on start states of their own; the mean over "
        "seeds (worst seed), the policies' quality without the 20-episode evaluation's noise.", "",
        f"| env | budget | rlgrad mean ± std (seeds) | IQM | 95% CI of mean | worst seed | long evaluation | zoo {ALGO.upper()} "
        "| >= zoo | wall s | steps/s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        long = ("-" if r.get("long_mean") is None else
                f"{r['long_mean']:.1f} ({r['long_worst']:.1f}), {r['long_episodes']} episodes")
        zoo = f"{r['zoo_mean']}" + ("" if r["zoo_std"] is None else f" ± {r['zoo_std']}")
        lines.append(f"| {r['id']} | {r['budget']:,} | {r['mean']:.1f} ± {r['std']:.1f} ({r['seeds']}) | {r['iqm']:.1f} | "
                     f"{r['ci_low']:.1f} to {r['ci_high']:.1f} | {r['worst']:.1f} (seed {r['worst_seed']}) | {long} | "
                     f"{zoo} ({r['zoo_env']}) | {'yes' if r['beats_zoo'] else 'no'} | "
                     f"{r['seconds']:.0f} | {r['sps']:,.0f} |")
    lines += ["", *(f"![{r['id']}]({stem()}_{r['env']}.png)" for r in rows), ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=list(TABLES), default="a2c", help="the zoo table to compare with")
    parser.add_argument("--envs", nargs="+", choices=sorted({e for table in TABLES.values() for e in table}),
                        help="default: every env of the algorithm's table")
    parser.add_argument("--seeds", type=int, default=SEEDS)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    parser.add_argument("--long-eval", type=int, default=LONG_EVAL_EPISODES, metavar="EPISODES",
                        help="episodes of the extra evaluation of each run's last policy (0: none)")
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides for every run")
    parser.add_argument("--replot", action="store_true", help="rewrite zoo.md and the plots from zoo.json, no training")
    parser.add_argument("--add-seeds", action="store_true",
                        help="keep the saved runs of these envs on other seeds: the rows cover both (a long row "
                             "built a few seeds at a time)")
    args = parser.parse_args()
    global ALGO, ZOO
    ALGO, ZOO = args.algo, TABLES[args.algo]
    args.envs = args.envs or list(ZOO)
    unknown = [e for e in args.envs if e not in ZOO]
    if unknown:
        parser.error(f"no zoo {ALGO} figure for {', '.join(unknown)}: choose from {', '.join(ZOO)}")
    if args.replot:
        saved = json.loads((args.out / f"{stem()}.json").read_text())
        for row in saved["rows"]:
            plot(row["env"], [r for r in saved["runs"] if r["env"] == row["env"]], args.out / f"{stem()}_{row['env']}.png")
        (args.out / f"{stem()}.md").write_text(markdown(saved["rows"], saved["machine"]))
        print(markdown(saved["rows"], saved["machine"]))
        return
    import os
    import platform

    machine = f"{os.cpu_count()} CPUs, {platform.machine()}, no GPU used, Python {platform.python_version()}"
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    args.out.mkdir(parents=True, exist_ok=True)
    fresh: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory() as scratch:
        for env in args.envs:
            fresh[env] = run_env(env, seeds, args.overrides, Path(scratch), args.long_eval)
    everything, rows = [], []
    path = args.out / f"{stem()}.json"
    with results_lock(args.out):  # another invocation may be merging its envs or seeds right now
        for env, runs in fresh.items():
            if args.add_seeds:
                runs = sorted(saved_runs_on_other_seeds(path, env, seeds) + runs, key=lambda r: r["seed"])
            everything += runs
            rows.append(env_row(env, runs))
            plot(env, runs, args.out / f"{stem()}_{env}.png")
            print(f"{env}: mean {rows[-1]['mean']:.1f} ± {rows[-1]['std']:.1f}, IQM {rows[-1]['iqm']:.1f}, worst "
                  f"{rows[-1]['worst']:.1f}; zoo {rows[-1]['zoo_mean']}", flush=True)
        rows, everything = merge_saved(path, rows, everything)
        path.write_text(json.dumps({"machine": machine, "algo": ALGO, "rows": rows, "runs": everything}, indent=1))
        (args.out / f"{stem()}.md").write_text(markdown(rows, machine))
    print(markdown(rows, machine))


def saved_runs_on_other_seeds(path: Path, env: str, seeds: list[int]) -> list[dict]:
    """The saved runs of ``env`` on seeds other than ``seeds`` (``--add-seeds``)."""
    if not path.is_file():
        return []
    saved = json.loads(path.read_text())["runs"]
    return sorted((r for r in saved if r["env"] == env and r["seed"] not in seeds), key=lambda r: r["seed"])


def merge_saved(path: Path, rows: list[dict], runs: list[dict]) -> tuple[list[dict], list[dict]]:
    """The saved results of the envs not run this time (``--envs`` a subset), with this run's
    rows and runs in place of theirs; envs in the table's order."""
    if not path.is_file():
        return rows, runs
    saved = json.loads(path.read_text())
    fresh = {r["env"] for r in rows}
    rows = [*rows, *(r for r in saved["rows"] if r["env"] not in fresh)]
    runs = [*runs, *(r for r in saved["runs"] if r["env"] not in fresh)]
    order = list(ZOO)
    return sorted(rows, key=lambda r: order.index(r["env"])), sorted(runs, key=lambda r: order.index(r["env"]))


if __name__ == "__main__":
    main()
