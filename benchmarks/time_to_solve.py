"""Time-to-solve on CartPole-v1: env steps and wall seconds until the deterministic 20-episode
evaluation mean reaches 475 (evaluation every 5,000 steps, its time counted), plus training
steps per second; median and worst over seeds.

    python benchmarks/time_to_solve.py                      # every algorithm, 10 seeds
    python benchmarks/time_to_solve.py --algos a2c --seeds 3 algo.lr=2e-3 env.num_envs=32

Runs go through the real config composition and ``train()``, in this process, one at a time, into
a temporary directory. Extra arguments are Hydra overrides applied to every run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rlgrad.config.compose import compose_config  # noqa: E402
from rlgrad.run import train  # noqa: E402

BENCH_OVERRIDES = [
    "env=cartpole",
    "stop_return=475",
    "eval.every_steps=5000",
    "eval.episodes=20",
    "eval.deterministic=true",
    "checkpoint.every_steps=0",
    "progress=none",
]
BUDGETS = {"reinforce": 1_500_000, "a2c": 1_000_000, "nstep": 1_000_000}


def run_one(algo: str, seed: int, extra: list[str], out: Path) -> dict:
    overrides = [f"algo={algo}", f"seed={seed}", f"total_steps={BUDGETS.get(algo, 1_000_000)}", *BENCH_OVERRIDES, *extra]
    cfg = compose_config(*overrides)
    start = time.perf_counter()
    summary = train(cfg, run_dir=out / f"{algo}-{seed}")
    summary["process_seconds"] = time.perf_counter() - start
    return summary


def describe(values: list[float], fmt: str) -> str:
    if not values:
        return "-"
    return f"{format(statistics.median(values), fmt)} / {format(max(values), fmt)}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", default="reinforce,a2c,nstep")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for algo in args.algos.split(","):
            results = []
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                s = run_one(algo, seed, args.overrides, Path(tmp))
                results.append(s)
                solved = s["solved_at_step"] is not None
                print(f"{algo:9s} seed {seed}: {'solved' if solved else 'NOT solved'} "
                      f"steps {s['solved_at_step'] or s['env_steps']:>9,}  "
                      f"seconds {s['solved_at_seconds'] or s['wall_seconds']:7.2f}  "
                      f"episodes {s['solved_at_episode'] or s['episodes']:>6,}  train sps {s['train_sps']:>9,.0f}", flush=True)
            solved = [r for r in results if r["solved_at_step"] is not None]
            rows.append((
                algo, f"{len(solved)}/{len(results)}",
                describe([r["solved_at_step"] for r in solved], ",.0f"),
                describe([r["solved_at_seconds"] for r in solved], ".2f"),
                describe([r["solved_at_episode"] for r in solved], ",.0f"),
                f"{statistics.median(r['train_sps'] for r in results):,.0f}",
            ))
    print()
    print("CartPole-v1, deterministic 20-episode evaluation every 5,000 steps, solved at mean >= 475")
    if args.overrides:
        print("overrides: " + " ".join(args.overrides))
    header = ("algo", "solved", "steps to solve (median / worst)", "seconds to solve (median / worst)",
              "episodes to solve (median / worst)", "training steps/s (median)")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in rows:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
