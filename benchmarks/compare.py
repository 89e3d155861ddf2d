"""rlgrad's default A2C against Stable-Baselines3's A2C with rl-baselines3-zoo's settings, side by
side on this machine (``make bench-compare``).

1. Time to solve CartPole-v1, whole process: the wall time from starting the process until it
   exits (Python start-up, imports, env and model creation, training, evaluations, and whatever the
   side writes), median and worst over ``--seeds`` seeds, and the env steps to solve. Both sides
   evaluate the same way: a deterministic 20-episode evaluation every 5,000 env steps on separate
   envs (20 envs, one episode each), stopping at the first mean >= 475.
   rlgrad: ``rlgrad train stop_return=475 seed=S`` (its defaults: 500k-step budget, the CSV and
   TensorBoard logs, checkpoints). SB3: ``benchmarks/sb3_a2c.py solve`` (rl-zoo's 8 envs and
   5e5-step budget, ``EvalCallback`` + ``StopTrainingOnRewardThreshold``, nothing written but its
   result). A run that does not solve counts at its full time and steps, and is marked.
2. Training steps/s, no evaluation, each side at its default for the env: rlgrad's ``train_sps``
   from ``summary.json`` (env steps / training seconds, evaluation excluded); SB3's env steps /
   seconds of ``model.learn()`` alone. Median of ``--repeats`` runs.

Every measured run is a fresh process; rlgrad and SB3 alternate run by run so that the machine's
noise hits both alike. Writes ``benchmarks/results/compare.md`` (the table) and ``compare.json``
(every run's numbers).

    python benchmarks/compare.py                          # everything (several minutes on 2 cores)
    python benchmarks/compare.py --only time --seeds 3
    python benchmarks/compare.py --seeds 2 --repeats 1 --budget 20000 --sps-steps 5000   # a quick check
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SB3_SCRIPT = ROOT / "benchmarks" / "sb3_a2c.py"
RESULTS = ROOT / "benchmarks" / "results"

STOP_RETURN = 475
EVAL_EVERY = 5000
EVAL_EPISODES = 20
RLGRAD_BUDGET = 500_000  # rlgrad's default total_steps
SB3_BUDGET = 500_000  # rl-zoo's n_timesteps for CartPole-v1
# env: (rlgrad preset override, SB3 env id, default training steps for the steps/s part)
SPS_ENVS = {
    "cartpole": ([], "CartPole-v1", 200_000),
    "acrobot": (["env=acrobot"], "Acrobot-v1", 100_000),
    "lunarlander": (["env=lunarlander"], "LunarLander-v3", 100_000),
}
NO_EVAL = ["eval.every_steps=0", "eval.episodes=1", "checkpoint.every_steps=0"]


def versions() -> dict:
    out = {}
    for name in ("rlgrad", "torch", "stable-baselines3", "gymnasium", "numpy"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


class Runner:
    """Runs the measured processes in a scratch directory, each with its output in a log file."""

    def __init__(self, scratch: Path, sb3_threads: int):
        self.scratch = scratch
        self.sb3_threads = sb3_threads
        self.env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
        self.count = 0

    def timed(self, command: list[str], name: str) -> float:
        """Wall seconds from starting ``command`` until it has exited."""
        log = self.scratch / f"{name}.log"
        with log.open("wb") as out:
            start = time.perf_counter()
            proc = subprocess.run(command, cwd=self.scratch, env=self.env, stdout=out, stderr=subprocess.STDOUT)
            seconds = time.perf_counter() - start
        if proc.returncode != 0:
            tail = log.read_text(errors="replace").strip().splitlines()[-15:]
            sys.exit(f"compare.py: {name} failed (exit {proc.returncode}): {' '.join(command[1:])}\n" + "\n".join(tail))
        return seconds

    def rlgrad(self, name: str, overrides: list[str]) -> tuple[float, dict]:
        run_dir = f"{name}-run"
        seconds = self.timed([sys.executable, "-m", "rlgrad", "train", *overrides, f"hydra.run.dir={run_dir}"], name)
        return seconds, json.loads((self.scratch / run_dir / "summary.json").read_text())

    def sb3(self, name: str, args: list[str]) -> tuple[float, dict]:
        out = self.scratch / f"{name}.json"
        seconds = self.timed([sys.executable, str(SB3_SCRIPT), *args, "--threads", str(self.sb3_threads),
                              "--out", str(out)], name)
        return seconds, json.loads(out.read_text())


# ---- the two parts ---------------------------------------------------------------------------

def time_to_solve(runner: Runner, seeds: list[int], budget: int | None) -> dict:
    rlgrad_budget = budget or RLGRAD_BUDGET
    sb3_budget = budget or SB3_BUDGET
    runs: dict[str, list[dict]] = {"rlgrad": [], "sb3": []}
    for seed in seeds:  # alternating: rlgrad, SB3, rlgrad, SB3, ...
        overrides = [f"stop_return={STOP_RETURN}", f"seed={seed}"] + ([f"total_steps={budget}"] if budget else [])
        seconds, s = runner.rlgrad(f"time-rlgrad-{seed}", overrides)
        solved = s["solved_at_step"] is not None
        runs["rlgrad"].append({"seed": seed, "seconds": seconds, "solved": solved, "budget": rlgrad_budget,
                               "steps": s["solved_at_step"] if solved else s["env_steps"],
                               "in_run_seconds": s["wall_seconds"], "train_sps": s["train_sps"]})
        report("rlgrad", seed, runs["rlgrad"][-1])

        seconds, r = runner.sb3(f"time-sb3-{seed}", ["solve", "--env", "CartPole-v1", "--seed", str(seed),
                                                     "--budget", str(sb3_budget), "--stop-return", str(STOP_RETURN),
                                                     "--eval-every", str(EVAL_EVERY),
                                                     "--eval-episodes", str(EVAL_EPISODES)])
        runs["sb3"].append({"seed": seed, "seconds": seconds, "solved": r["solved"], "budget": sb3_budget,
                            "steps": r["solved_at_step"] if r["solved"] else r["env_steps"],
                            "in_run_seconds": r["learn_seconds"], "torch_threads": r["torch_threads"]})
        report("SB3", seed, runs["sb3"][-1])
    return runs


def report(side: str, seed: int, run: dict) -> None:
    print(f"time to solve  seed {seed:<3d} {side:6s} {'solved    ' if run['solved'] else 'NOT solved'} "
          f"steps {run['steps']:>8,}  process {run['seconds']:7.2f} s  (in-run {run['in_run_seconds']:.2f} s)",
          flush=True)


def steps_per_second(runner: Runner, envs: list[str], repeats: int, steps: int | None, first_seed: int) -> dict:
    results = {}
    for env in envs:
        overrides, env_id, default_steps = SPS_ENVS[env]
        n = steps or default_steps
        runs: dict[str, list[float]] = {"rlgrad": [], "sb3": []}
        for i in range(repeats):  # alternating, as above
            seed = first_seed + i
            _, s = runner.rlgrad(f"sps-rlgrad-{env}-{i}", [*overrides, f"total_steps={n}", *NO_EVAL, f"seed={seed}"])
            runs["rlgrad"].append(s["train_sps"])
            _, r = runner.sb3(f"sps-sb3-{env}-{i}", ["sps", "--env", env_id, "--steps", str(n), "--seed", str(seed)])
            runs["sb3"].append(r["sps"])
            print(f"steps/s  {env_id:15s} repeat {i}: rlgrad {s['train_sps']:>9,.0f}  SB3 {r['sps']:>9,.0f}", flush=True)
        results[env] = {"env_id": env_id, "steps": n, **runs}
    return results


# ---- the table -------------------------------------------------------------------------------

def verdict(ratio: float, better_low: bool, words: tuple[str, str]) -> str:
    """``rlgrad 2.10x faster``: ``ratio`` is rlgrad / SB3."""
    if ratio <= 0:
        return "-"
    if round(ratio, 2) == 1:
        return "the same"
    good = ratio < 1 if better_low else ratio > 1
    factor = 1 / ratio if (ratio < 1) else ratio
    return f"rlgrad {factor:.2f}x {words[0] if good else words[1]}"


def time_rows(runs: dict) -> list[list[str]]:
    def cells(key: str, fn, fmt: str) -> tuple[list[str], list[float]]:
        out, values = [], []
        for side in ("rlgrad", "sb3"):
            side_runs = runs[side]
            value = fn(r[key] for r in side_runs)
            mark = "†" if any(not r["solved"] for r in side_runs) else ""
            out.append(format(value, fmt) + mark)
            values.append(value)
        return out, values

    rows = []
    for label, key, fn, fmt, better_low, words in (
        ("CartPole-v1 time to solve, whole process, median (s)", "seconds", statistics.median, ".2f", True, ("faster", "slower")),
        ("CartPole-v1 time to solve, whole process, worst (s)", "seconds", max, ".2f", True, ("faster", "slower")),
        ("CartPole-v1 env steps to solve, median", "steps", statistics.median, ",.0f", True, ("fewer", "more")),
        ("CartPole-v1 env steps to solve, worst", "steps", max, ",.0f", True, ("fewer", "more")),
    ):
        (a, b), (va, vb) = cells(key, fn, fmt)
        ratio = va / vb if vb else 0.0
        rows.append([label, a, b, f"{ratio:.2f}", verdict(ratio, better_low, words)])
    solved = [f"{sum(r['solved'] for r in runs[side])}/{len(runs[side])}" for side in ("rlgrad", "sb3")]
    rows.append(["CartPole-v1 seeds solved within the budget", *solved, "", ""])
    return rows


def sps_rows(results: dict) -> list[list[str]]:
    rows = []
    for res in results.values():
        a, b = statistics.median(res["rlgrad"]), statistics.median(res["sb3"])
        ratio = a / b if b else 0.0
        rows.append([f"{res['env_id']} training steps/s, {res['steps']:,} steps, median", f"{a:,.0f}", f"{b:,.0f}",
                     f"{ratio:.2f}", verdict(ratio, False, ("faster", "slower"))])
    return rows


def markdown(rows: list[list[str]]) -> str:
    header = ["measure", "rlgrad (default A2C)", "SB3 A2C (rl-zoo settings)", "rlgrad / SB3", "rlgrad is"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", choices=("time", "sps"), default=None, help="run one part (default: both)")
    parser.add_argument("--seeds", type=int, default=10, help="time to solve: seeds (default 10)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--budget", type=int, default=None,
                        help="time to solve: env steps at most, both sides (default: rlgrad 500k, SB3 the zoo's 5e5)")
    parser.add_argument("--repeats", type=int, default=3, help="steps/s: runs per side and env (default 3)")
    parser.add_argument("--sps-envs", default=",".join(SPS_ENVS), help=f"steps/s: envs (default {','.join(SPS_ENVS)})")
    parser.add_argument("--sps-steps", type=int, default=None,
                        help="steps/s: training steps of every env (default: CartPole 200k, Acrobot and LunarLander 100k)")
    parser.add_argument("--sb3-threads", type=int, default=1,
                        help="SB3's torch threads (default 1, as rlgrad's torch_threads; 0: torch's default)")
    parser.add_argument("--no-warmup", action="store_true", help="skip the untimed first run of each side")
    parser.add_argument("--out-dir", type=Path, default=RESULTS)
    args = parser.parse_args()

    if importlib.util.find_spec("stable_baselines3") is None:
        sys.exit("compare.py: stable-baselines3 is not installed: run `make bench-compare`, "
                 "or pip install 'rlgrad[bench]' into this environment")
    envs = [e for e in args.sps_envs.split(",") if e]
    unknown = [e for e in envs if e not in SPS_ENVS]
    if unknown:
        sys.exit(f"compare.py: unknown --sps-envs {','.join(unknown)}: choose from {','.join(SPS_ENVS)}")

    machine = {"cpus": os.cpu_count(), "platform": platform.platform(), "processor": platform.processor() or None,
               "python": platform.python_version()}
    vers = versions()
    load_before = load()
    print(f"machine: {machine['cpus']} CPUs, {machine['platform']}, Python {machine['python']}")
    print("versions: " + ", ".join(f"{k} {v}" for k, v in vers.items()))
    print(f"load average before: {' '.join(map(str, load_before))}", flush=True)

    started = time.perf_counter()
    result: dict = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "machine": machine,
                    "versions": vers, "settings": vars(args) | {"out_dir": None}}
    rows: list[list[str]] = []
    with tempfile.TemporaryDirectory(prefix="rlgrad-compare-") as tmp:
        runner = Runner(Path(tmp), args.sb3_threads)
        if not args.no_warmup:  # the first process after a while reads its imports from disk: pay it untimed
            runner.rlgrad("warmup-rlgrad", ["total_steps=80", *NO_EVAL])
            runner.sb3("warmup-sb3", ["sps", "--steps", "80"])
        if args.only in (None, "time"):
            seeds = list(range(args.first_seed, args.first_seed + args.seeds))
            result["time_to_solve"] = time_to_solve(runner, seeds, args.budget)
            rows += time_rows(result["time_to_solve"])
        if args.only in (None, "sps"):
            result["steps_per_second"] = steps_per_second(runner, envs, args.repeats, args.sps_steps, args.first_seed)
            rows += sps_rows(result["steps_per_second"])
    load_after = load()
    result |= {"load_before": load_before, "load_after": load_after, "seconds": time.perf_counter() - started,
               "table": rows}

    budgets = (f"budget {args.budget:,} steps both sides" if args.budget else
               f"budgets rlgrad {RLGRAD_BUDGET:,}, SB3 {SB3_BUDGET:,} steps")
    notes = [
        f"Machine: {machine['cpus']} CPUs, {machine['platform']}, Python {machine['python']}; "
        + ", ".join(f"{k} {v}" for k, v in vers.items()) + "; SB3 torch threads: "
        + (str(args.sb3_threads) if args.sb3_threads > 0 else "torch's default") + ", rlgrad's: its default (1).",
        f"Load average before {' '.join(map(str, load_before))}, after {' '.join(map(str, load_after))}.",
    ]
    if "time_to_solve" in result:
        notes.append(f"Time to solve: {args.seeds} seeds from {args.first_seed}, {budgets}; deterministic "
                     f"{EVAL_EPISODES}-episode evaluation every {EVAL_EVERY:,} env steps, solved at mean >= {STOP_RETURN}; "
                     "† includes runs that did not solve, counted at their full time and steps.")
    if "steps_per_second" in result:
        notes.append(f"Steps/s: median of {args.repeats} run(s) per side, no evaluation; rlgrad's train_sps, "
                     "SB3's env steps / seconds of model.learn().")
    table = markdown(rows)
    print()
    print(table)
    print()
    for note in notes:
        print(note)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "compare.md").write_text(
        "# rlgrad vs Stable-Baselines3 A2C (benchmarks/compare.py)\n\n" + table + "\n\n" + "\n\n".join(notes) + "\n")
    (args.out_dir / "compare.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nwritten: {args.out_dir / 'compare.md'}, {args.out_dir / 'compare.json'}")


if __name__ == "__main__":
    main()
