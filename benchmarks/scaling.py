"""Parallel scaling on this machine: training steps/s and time-to-solve CartPole-v1 with 1 and 2
workers, in sync and async layouts (``algo=da2c parallel=sync|async``); median of 3 seeds.

    python benchmarks/scaling.py                           # sync and async, 1 and 2 workers, 3 seeds
    python benchmarks/scaling.py --workers 1,2,4 --seeds 5 env.num_envs=16
    python benchmarks/scaling.py --modes sync algo=nstep   # any algorithm runs in any layout

Two runs per (mode, workers, seed), through the real config composition and ``train()`` (which
launches the workers), one at a time:

- throughput: ``--throughput-steps`` env steps with evaluation off; training steps/s is the run's
  env steps (every worker's) over its wall time, worker start-up excluded.
- time-to-solve: until the deterministic 20-episode evaluation mean reaches 475 (evaluation every
  5,000 steps, its time counted), as in benchmarks/time_to_solve.py. Start-up (starting the
  workers and building their envs and policies) is reported apart, and added in the last column:
  the time a user waits for the solve once the config is composed.

``env.num_envs`` is per worker, so 2 workers step twice as many envs per update as 1. workers=1 in
sync mode is plain A2C in this process (nothing to all-reduce). The load average is printed: other
processes on the machine skew every number.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rlgrad.config.compose import compose_config  # noqa: E402
from rlgrad.parallel.workers import available_cores  # noqa: E402
from rlgrad.run import train  # noqa: E402

COMMON = ["algo=da2c", "env=cartpole", "checkpoint.every_steps=0", "progress=none"]
SOLVE = ["stop_return=475", "eval.every_steps=5000", "eval.episodes=20", "eval.deterministic=true",
         "total_steps=1000000"]


def run(overrides: list[str], out: Path) -> dict:
    start = time.perf_counter()
    summary = train(compose_config(*overrides), run_dir=out)
    summary["process_seconds"] = time.perf_counter() - start
    return summary


def median(values: list[float], fmt: str) -> str:
    return format(statistics.median(values), fmt) if values else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--modes", default="sync,async")
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--throughput-steps", type=int, default=100_000)
    parser.add_argument("overrides", nargs="*", help="Hydra overrides applied to every run")
    args = parser.parse_args()

    load_before = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for mode in args.modes.split(","):
            for workers in (int(w) for w in args.workers.split(",")):
                base = [*COMMON, f"parallel={mode}", f"parallel.workers={workers}", *args.overrides]
                sps, solved, steps, seconds, startup, total = [], [], [], [], [], []
                for seed in range(args.seeds):
                    name = f"{mode}-{workers}-{seed}"
                    t = run([*base, f"seed={seed}", f"total_steps={args.throughput_steps}", "eval.every_steps=0",
                             "eval.episodes=1"], Path(tmp) / f"{name}-throughput")
                    sps.append(t["train_sps"])
                    s = run([*base, f"seed={seed}", *SOLVE], Path(tmp) / f"{name}-solve")
                    startup.append(s["process_seconds"] - s["wall_seconds"])
                    ok = s["solved_at_step"] is not None
                    if ok:
                        solved.append(seed)
                        steps.append(s["solved_at_step"])
                        seconds.append(s["solved_at_seconds"])
                        total.append(s["solved_at_seconds"] + startup[-1])
                    print(f"{mode:5s} workers {workers} seed {seed}: {sps[-1]:>8,.0f} steps/s; "
                          f"{'solved' if ok else 'NOT solved'} at step {s['solved_at_step'] or s['env_steps']:>9,} "
                          f"in {s['solved_at_seconds'] or s['wall_seconds']:6.2f} s (+{startup[-1]:.2f} s start-up)",
                          flush=True)
                rows.append((mode, workers, median(sps, ",.0f"), f"{len(solved)}/{args.seeds}",
                             median(steps, ",.0f"), median(seconds, ".2f"), median(startup, ".2f"),
                             median(total, ".2f")))
    load_after = os.getloadavg()

    print()
    extra = f"; overrides: {' '.join(args.overrides)}" if args.overrides else ""
    print(f"CartPole-v1, algo=da2c (A2C), {available_cores()} CPU cores, env.num_envs per worker{extra}; "
          f"median of {args.seeds} seeds; load average {load_before[0]:.2f} before, {load_after[0]:.2f} after")
    print("| mode | workers | training steps/s | solved | steps to solve | seconds to solve | start-up s | "
          "seconds to solve with start-up |")
    print("|---|---|---|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(str(x) for x in row) + " |")


if __name__ == "__main__":
    main()
