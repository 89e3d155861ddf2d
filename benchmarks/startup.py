"""Start-up overhead: the process wall time of a one-update ``rlgrad train`` minus ``python -c "import torch"``.

A one-update run is everything a sweep job or a CI smoke run pays before and around its learning:
Hydra's composition, the run directory, the envs, the policy, one A2C update (16 envs x 5 steps),
the final 20-episode evaluation, the metric files, TensorBoard, the checkpoint and the summary.
Both commands run alternately, ``--repeats`` times each (default 10); the medians are compared.

    python benchmarks/startup.py
    python benchmarks/startup.py --repeats 20 algo=reinforce
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ONE_UPDATE = ["total_steps=80", "progress=none"]  # A2C's default update: 16 envs x 5 steps


def wall(command: list[str], cwd: Path) -> float:
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    start = time.perf_counter()
    subprocess.run(command, cwd=cwd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides for the run")
    args = parser.parse_args()
    torch_times, run_times = [], []
    with tempfile.TemporaryDirectory() as scratch:
        cwd = Path(scratch)
        for i in range(args.repeats):
            torch_times.append(wall([sys.executable, "-c", "import torch"], cwd))
            run_times.append(wall([sys.executable, "-m", "rlgrad", "train", *ONE_UPDATE, *args.overrides,
                                   f"hydra.run.dir=run{i}"], cwd))
    overheads = [r - t for r, t in zip(run_times, torch_times, strict=True)]
    print(f"python -c 'import torch': median {statistics.median(torch_times):.3f} s "
          f"(min {min(torch_times):.3f}, max {max(torch_times):.3f})")
    print(f"rlgrad train {' '.join(ONE_UPDATE + args.overrides)}: median {statistics.median(run_times):.3f} s "
          f"(min {min(run_times):.3f}, max {max(run_times):.3f})")
    print(f"start-up overhead beyond import torch: median {statistics.median(run_times) - statistics.median(torch_times):.3f} s "
          f"(pairwise: median {statistics.median(overheads):.3f}, worst {max(overheads):.3f}; {args.repeats} runs each, "
          f"{os.cpu_count()} CPUs)")


if __name__ == "__main__":
    main()
