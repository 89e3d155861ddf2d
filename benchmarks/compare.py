"""rlgrad against Stable-Baselines3 with rl-baselines3-zoo's settings, side by side on this machine
(``make bench-compare``): ``--algo a2c`` (the default) rlgrad's default A2C against SB3's A2C,
``--algo ppo`` rlgrad's PPO with its presets (``configs/tuned/ppo_<env>.yaml``, the zoo's
``ppo.yml`` settings) against SB3's PPO, ``--algo ppo_lstm`` rlgrad's recurrent PPO on
CartPole without velocities (``env=cartpole_novel``) against sb3-contrib's RecurrentPPO with the
zoo's ``ppo_lstm.yml`` settings (its time to solve and steps/s are on CartPoleNoVel-v1).

1. Time to solve CartPole-v1, whole process: the wall time from starting the process until it
   exits (Python start-up, imports, env and model creation, training, evaluations, and whatever the
   side writes), median and worst over ``--seeds`` seeds, and the env steps to solve. Both sides
   evaluate the same way: a deterministic 20-episode evaluation every 5,000 env steps on separate
   envs (20 envs, one episode each), stopping at the first mean >= 475.
   rlgrad: ``rlgrad train stop_return=475 seed=S`` (its defaults: 500k-step budget, the CSV and
   TensorBoard logs, checkpoints; with ``--algo ppo``: ``algo=ppo``, the preset's 100k steps).
   SB3: ``benchmarks/sb3_side.py solve --algo A`` (rl-zoo's 8 envs and budget, 5e5 steps for A2C,
   1e5 for PPO, ``EvalCallback`` + ``StopTrainingOnRewardThreshold``, nothing written but its
   result). A run that does not solve counts at its full time and steps, and is marked.
2. Training steps/s, no evaluation, each side at its default for the env: rlgrad's ``train_sps``
   from ``summary.json`` (env steps / training seconds, evaluation excluded); SB3's env steps /
   seconds of ``model.learn()`` alone. Median of ``--repeats`` runs. A2C: CartPole, Acrobot,
   LunarLander; PPO: CartPole, LunarLander (the zoo's 16 envs x 1024 steps there: a rollout is
   16,384 steps, so give ``--sps-steps`` two rollouts or more) and HalfCheetah-v5 (1 env x 512 steps).

rlgrad runs in this interpreter, SB3 in ``--sb3-python`` (default ``.venv-bench/bin/python`` where
it exists, else this interpreter): ``make bench-venv`` creates ``.venv-bench``, the lock plus
stable-baselines3, so that ``.venv`` stays exactly the lock. Each side's package versions are
recorded.

Every measured run is a fresh process; rlgrad and SB3 alternate run by run so that the machine's
noise hits both alike. Writes ``benchmarks/results/compare.md`` (the table) and ``compare.json``
(every run's numbers); with ``--algo ppo``, ``compare_ppo.md`` and ``compare_ppo.json`` (``ppo_lstm``:
``compare_ppo_lstm.*``).

    python benchmarks/compare.py                          # everything (several minutes on 2 cores)
    python benchmarks/compare.py --only time --seeds 3
    python benchmarks/compare.py --seeds 2 --repeats 1 --budget 20000 --sps-steps 5000   # a quick check
    python benchmarks/compare.py --algo ppo --seeds 3 --first-seed 100 --repeats 2 --sps-steps 50000
    python benchmarks/compare.py --sb3-python /path/to/venv/bin/python   # SB3 from another environment
    python benchmarks/compare.py --algo ppo --only sps --sps-envs lunarlander --update   # one row again
    python benchmarks/compare.py --algo ppo_lstm --seeds 3 --repeats 3                 # recurrent PPO

``--update`` keeps what this run does not measure (the time to solve, an env's steps/s) from the
existing results JSON, each part with its own date and load in the notes, so that the parts can be
measured at different times in short runs.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SB3_SCRIPT = ROOT / "benchmarks" / "sb3_side.py"
SB3_VENV_PYTHON = ROOT / ".venv-bench" / "bin" / "python"  # make bench-venv
RESULTS = ROOT / "benchmarks" / "results"

STOP_RETURN = 475
EVAL_EVERY = 5000
EVAL_EPISODES = 20
NO_EVAL = ["eval.every_steps=0", "eval.episodes=1", "checkpoint.every_steps=0"]
SHARED_PACKAGES = ("torch", "gymnasium", "numpy")  # both sides have them, each in its own interpreter


@dataclass(frozen=True)
class Setup:
    """What one ``--algo`` compares."""

    overrides: tuple[str, ...]  # rlgrad's overrides that choose the algorithm
    rlgrad_budget: int  # rlgrad's CartPole total_steps: its default or its preset's
    sb3_budget: int  # rl-zoo's n_timesteps for CartPole-v1
    # env: (rlgrad preset override, SB3 env id, default training steps for the steps/s part)
    sps_envs: dict[str, tuple[list[str], str, int]]
    rlgrad_label: str
    sb3_label: str
    stem: str  # benchmarks/results/<stem>.md and .json
    notes: tuple[str, ...] = ()  # the table's notes on this comparison
    solve_env: str = "CartPole-v1"  # the SB3 env id of the time-to-solve part (rlgrad's: in overrides)


SETUPS = {
    "a2c": Setup((), 500_000, 500_000, {
        "cartpole": ([], "CartPole-v1", 200_000),
        "acrobot": (["env=acrobot"], "Acrobot-v1", 100_000),
        "lunarlander": (["env=lunarlander"], "LunarLander-v3", 100_000),
    }, "rlgrad (default A2C)", "SB3 A2C (rl-zoo settings)", "compare"),
    # configs/tuned/ppo_cartpole.yaml and ppo_lunarlander.yaml: the zoo's ppo.yml, 100k and 1M steps.
    "ppo": Setup(("algo=ppo",), 100_000, 100_000, {
        "cartpole": ([], "CartPole-v1", 100_000),
        # 6 rollouts of 16 x 1024 on both sides: rlgrad counts only real transitions (a rollout holds
        # fewer than its 16,384 rows), so 98,304 would take it a 7th.
        "lunarlander": (["env=lunarlander"], "LunarLander-v3", 96_000),
        # 1 env x 512 steps, 160 minibatch steps per rollout: 40 rollouts.
        "halfcheetah": (["env=halfcheetah"], "HalfCheetah-v5", 20_480),
    }, "rlgrad PPO (its presets)", "SB3 PPO (rl-zoo settings)", "compare_ppo", (
        "Settings: both sides run the zoo's ppo.yml (CartPole-v1: 8 envs x 32 steps, one 256-row minibatch, "
        "20 epochs, gamma 0.98, GAE 0.8, lr lin_0.001, clip_range lin_0.2; LunarLander: 16 envs x 1024 steps, "
        "minibatches of 64, 4 epochs, gamma 0.999, GAE 0.98, entropy 0.01; HalfCheetah-v5: the zoo's HalfCheetah-v3 "
        "entry, normalized, 1 env x 512 steps, minibatches of 64, 20 epochs, separate 256-256 ReLU networks with "
        "log-std -2 and torch's initialization), and SB3's PPO defaults elsewhere "
        "(Adam eps 1e-5, vf_coef 0.5, max_grad_norm 0.5, advantages normalized per minibatch), and the same "
        "network: algo=ppo takes SB3's MlpPolicy shape, separate 64-64 tanh actor and critic networks "
        "(HalfCheetah: both sides 256-256 ReLU). rlgrad computes the gradient of its MLP policies by hand "
        "(algo.analytic_gradients, docs/algorithms/ppo.md), SB3 with autograd.",
        "Where the two PPOs still differ: gymnasium's next-step autoreset leaves rlgrad a row after each episode end that is no "
        "transition (masked out of the losses and not counted as an env step), so its rollouts and minibatches "
        "hold slightly fewer transitions than SB3's, whose DummyVecEnv resets within the step; rlgrad sets lr and "
        "clip_range from the env steps before each rollout, SB3 from those after it (one rollout further down the "
        "linear schedules); the per-minibatch advantage standardization divides by the population standard "
        "deviation in rlgrad, the sample one (n - 1) in SB3; rlgrad evaluates after the update that reaches each "
        "multiple of 5,000 steps (so it may count up to one rollout more to solve), SB3's EvalCallback at every "
        "5,000 steps, mid-rollout.",
    )),
    # configs/tuned/ppo_cartpole_novel.yaml against sb3-contrib's RecurrentPPO, both from the zoo's ppo_lstm.yml.
    # The preset deviates from the zoo's in its envs (16), gamma (0.99), reward normalization (on) and
    # advantage standardization (off); the overrides pin the zoo's.
    "ppo_lstm": Setup(("algo=ppo", "env=cartpole_novel", "env.num_envs=8", "algo.gamma=0.98", "model.recurrent=lstm",
                       "algo.normalize_reward=false", "algo.normalize_advantages=true"),
                      100_000, 100_000, {
        "cartpole_novel": ([], "CartPoleNoVel-v1", 20_000),
    }, "rlgrad recurrent PPO (rl-zoo settings)", "sb3-contrib RecurrentPPO (rl-zoo settings)", "compare_ppo_lstm", (
        "Settings: both sides start from the zoo's ppo_lstm.yml CartPoleNoVel-v1 (CartPole-v1 with observation "
        "entries 1 and 3 set to 0; 8 envs x 32 steps, one 256-row minibatch, 20 epochs, gamma 0.98, GAE 0.8, lr "
        "lin_0.001, clip_range lin_0.2, no entropy bonus, observations normalized) with an LSTM of 64 units for "
        "the actor and another for the critic, then a ReLU layer of 64 each, torch's default initialization. rlgrad: "
        "algo=ppo env=cartpole_novel env.num_envs=8 algo.gamma=0.98 model.recurrent=lstm algo.normalize_reward=false "
        "algo.normalize_advantages=true (its preset with the zoo's envs, gamma, LSTM, raw rewards and standardized "
        "advantages).",
    ), solve_env="CartPoleNoVel-v1"),
}


def versions(names=("rlgrad", "torch", "gymnasium", "numpy")) -> dict:
    out = {}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def default_sb3_python(venv_python: Path = SB3_VENV_PYTHON) -> str:
    """``.venv-bench``'s interpreter where it exists, else this one."""
    return str(venv_python) if venv_python.exists() else sys.executable


def shown(python: str, root: Path = ROOT) -> str:
    """An interpreter's path as the results show it: relative to the repository where it lies
    inside, else its last three parts (no machine's own folders in the results).

    >>> shown("/repo/.venv-bench/bin/python", Path("/repo")), shown("/opt/envs/sb3/bin/python", Path("/repo"))
    ('.venv-bench/bin/python', '.../sb3/bin/python')
    """
    path = Path(python).absolute()
    if path.is_relative_to(root):
        return str(path.relative_to(root))
    return ".../" + "/".join(path.parts[-3:])


def versions_note(rlgrad_side: dict, sb3_side: dict) -> str:
    """One sentence on both sides' package versions; the SB3 side's own where they differ.

    >>> versions_note({"rlgrad": "0.1.0", "torch": "2"}, {"stable-baselines3": "2.9", "torch": "2"})
    'rlgrad 0.1.0, torch 2, stable-baselines3 2.9'
    >>> versions_note({"rlgrad": "0.1.0", "torch": "2"}, {"stable-baselines3": "2.9", "torch": "3"})
    'rlgrad 0.1.0, torch 2, stable-baselines3 2.9 (SB3 side: torch 3)'
    """
    text = ", ".join(f"{k} {v}" for k, v in rlgrad_side.items()) + f", stable-baselines3 {sb3_side.get('stable-baselines3')}"
    differ = [f"{k} {sb3_side.get(k)}" for k in SHARED_PACKAGES if k in rlgrad_side and sb3_side.get(k) != rlgrad_side[k]]
    return text + (f" (SB3 side: {', '.join(differ)})" if differ else "")


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


class Runner:
    """Runs the measured processes in a scratch directory, each with its output in a log file."""

    def __init__(self, scratch: Path, algo: str, sb3_python: str, sb3_threads: int):
        self.scratch = scratch
        self.algo = algo
        self.setup = SETUPS[algo]
        self.sb3_python = sb3_python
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
        seconds = self.timed([sys.executable, "-m", "rlgrad", "train", *self.setup.overrides, *overrides,
                              f"hydra.run.dir={run_dir}"], name)
        return seconds, json.loads((self.scratch / run_dir / "summary.json").read_text())

    def sb3(self, name: str, mode: str, args: list[str]) -> tuple[float, dict]:
        out = self.scratch / f"{name}.json"
        seconds = self.timed([self.sb3_python, str(SB3_SCRIPT), mode, "--algo", self.algo, *args,
                              "--threads", str(self.sb3_threads), "--out", str(out)], name)
        return seconds, json.loads(out.read_text())


# ---- the two parts ---------------------------------------------------------------------------

def time_to_solve(runner: Runner, seeds: list[int], budget: int | None) -> dict:
    rlgrad_budget = budget or runner.setup.rlgrad_budget
    sb3_budget = budget or runner.setup.sb3_budget
    runs: dict[str, list[dict]] = {"rlgrad": [], "sb3": []}
    for seed in seeds:  # alternating: rlgrad, SB3, rlgrad, SB3, ...
        overrides = [f"stop_return={STOP_RETURN}", f"seed={seed}"] + ([f"total_steps={budget}"] if budget else [])
        seconds, s = runner.rlgrad(f"time-rlgrad-{seed}", overrides)
        solved = s["solved_at_step"] is not None
        runs["rlgrad"].append({"seed": seed, "seconds": seconds, "solved": solved, "budget": rlgrad_budget,
                               "steps": s["solved_at_step"] if solved else s["env_steps"],
                               "in_run_seconds": s["wall_seconds"], "train_sps": s["train_sps"]})
        report("rlgrad", seed, runs["rlgrad"][-1])

        seconds, r = runner.sb3(f"time-sb3-{seed}", "solve", ["--env", runner.setup.solve_env, "--seed", str(seed),
                                                              "--budget", str(sb3_budget),
                                                              "--stop-return", str(STOP_RETURN),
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
        overrides, env_id, default_steps = runner.setup.sps_envs[env]
        n = steps or default_steps
        runs: dict[str, list[float]] = {"rlgrad": [], "sb3": []}
        trained: dict[str, list[int]] = {"rlgrad": [], "sb3": []}  # whole rollouts: n rounded up
        for i in range(repeats):  # alternating, as above
            seed = first_seed + i
            _, s = runner.rlgrad(f"sps-rlgrad-{env}-{i}", [*overrides, f"total_steps={n}", *NO_EVAL, f"seed={seed}"])
            runs["rlgrad"].append(s["train_sps"])
            trained["rlgrad"].append(s["env_steps"])
            _, r = runner.sb3(f"sps-sb3-{env}-{i}", "sps", ["--env", env_id, "--steps", str(n), "--seed", str(seed)])
            runs["sb3"].append(r["sps"])
            trained["sb3"].append(r["env_steps"])
            print(f"steps/s  {env_id:15s} repeat {i}: rlgrad {s['train_sps']:>9,.0f}  SB3 {r['sps']:>9,.0f}", flush=True)
        results[env] = {"env_id": env_id, "steps": n, **runs, "env_steps": trained}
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


def time_rows(runs: dict, env: str) -> list[list[str]]:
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
        (f"{env} time to solve, whole process, median (s)", "seconds", statistics.median, ".2f", True, ("faster", "slower")),
        (f"{env} time to solve, whole process, worst (s)", "seconds", max, ".2f", True, ("faster", "slower")),
        (f"{env} env steps to solve, median", "steps", statistics.median, ",.0f", True, ("fewer", "more")),
        (f"{env} env steps to solve, worst", "steps", max, ",.0f", True, ("fewer", "more")),
    ):
        (a, b), (va, vb) = cells(key, fn, fmt)
        ratio = va / vb if vb else 0.0
        rows.append([label, a, b, f"{ratio:.2f}", verdict(ratio, better_low, words)])
    solved = [f"{sum(r['solved'] for r in runs[side])}/{len(runs[side])}" for side in ("rlgrad", "sb3")]
    rows.append([f"{env} seeds solved within the budget", *solved, "", ""])
    return rows


def sps_rows(results: dict) -> list[list[str]]:
    rows = []
    for res in results.values():
        a, b = statistics.median(res["rlgrad"]), statistics.median(res["sb3"])
        ratio = a / b if b else 0.0
        rows.append([f"{res['env_id']} training steps/s, {res['steps']:,} steps, median", f"{a:,.0f}", f"{b:,.0f}",
                     f"{ratio:.2f}", verdict(ratio, False, ("faster", "slower"))])
    return rows


def merge_previous(result: dict, old: dict, env_order: list[str]) -> list[str]:
    """``--update``: the parts of ``old`` (an earlier run's JSON) that ``result`` did not measure go
    into ``result``: the time to solve, and each env's steps/s. Every part's date and load go into
    ``result["measured"]``; returns the labels of the parts kept, each with its date and load.

    >>> old = {"date": "d0", "load_before": [1], "load_after": [2], "time_to_solve": "T", "time_note": "n",
    ...        "steps_per_second": {"cartpole": "C", "lunarlander": "L0"}}
    >>> new = {"date": "d1", "load_before": [3], "load_after": [4], "steps_per_second": {"lunarlander": "L1"}}
    >>> merge_previous(new, old, ["cartpole", "lunarlander"])
    ['time to solve (d0, load average before 1, after 2)', 'cartpole steps/s (d0, load average before 1, after 2)']
    >>> new["time_to_solve"], new["steps_per_second"], new["measured"]["sps:lunarlander"]["date"]
    ('T', {'cartpole': 'C', 'lunarlander': 'L1'}, 'd1')
    """
    def when(source: dict, section: str) -> dict:
        return source.get("measured", {}).get(section) or {k: source[k] for k in ("date", "load_before", "load_after")}

    def label(name: str, at: dict) -> str:
        return (f"{name} ({at['date']}, load average before {' '.join(map(str, at['load_before']))}, "
                f"after {' '.join(map(str, at['load_after']))})")

    measured, kept = {}, []
    if "time_to_solve" in result:
        measured["time"] = when(result, "time")
    elif "time_to_solve" in old:
        result["time_to_solve"], result["time_note"] = old["time_to_solve"], old.get("time_note")
        measured["time"] = when(old, "time")
        kept.append(label("time to solve", measured["time"]))
    new_sps, old_sps = result.get("steps_per_second", {}), old.get("steps_per_second", {})
    sps = {}
    for env in [e for e in env_order if e in new_sps or e in old_sps]:
        if env in new_sps:
            sps[env], measured[f"sps:{env}"] = new_sps[env], when(result, f"sps:{env}")
        else:
            sps[env], measured[f"sps:{env}"] = old_sps[env], when(old, f"sps:{env}")
            kept.append(label(f"{env} steps/s", measured[f"sps:{env}"]))
    if sps:
        result["steps_per_second"] = sps
    result["measured"] = measured
    return kept


def unequal_work(results: dict, tolerance: float = 0.05) -> list[str]:
    """The envs whose two sides trained env step counts more than ``tolerance`` apart (each trains
    whole rollouts until it has counted the steps asked for), as ``env_id rlgrad N, SB3 M``.

    >>> unequal_work({"x": {"env_id": "X-v0", "env_steps": {"rlgrad": [48627], "sb3": [32768]}},
    ...               "y": {"env_id": "Y-v0", "env_steps": {"rlgrad": [50207], "sb3": [50176]}}})
    ['X-v0 rlgrad 48,627, SB3 32,768']
    """
    out = []
    for res in results.values():
        trained = res.get("env_steps")
        if not trained:
            continue
        a, b = statistics.median(trained["rlgrad"]), statistics.median(trained["sb3"])
        if abs(a - b) > tolerance * max(a, b):
            out.append(f"{res['env_id']} rlgrad {a:,.0f}, SB3 {b:,.0f}")
    return out


def markdown(rows: list[list[str]], setup: Setup = SETUPS["a2c"]) -> str:
    header = ["measure", setup.rlgrad_label, setup.sb3_label, "rlgrad / SB3", "rlgrad is"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=list(SETUPS), default="a2c",
                        help="a2c: rlgrad's default A2C vs SB3 A2C (compare.md); ppo: rlgrad's PPO presets vs "
                             "SB3 PPO (compare_ppo.md)")
    parser.add_argument("--only", choices=("time", "sps"), default=None, help="run one part (default: both)")
    parser.add_argument("--seeds", type=int, default=10, help="time to solve: seeds (default 10)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--budget", type=int, default=None,
                        help="time to solve: env steps at most, both sides (default: A2C rlgrad 500k, SB3 the zoo's "
                             "5e5; PPO rlgrad's preset 100k, SB3 the zoo's 1e5)")
    parser.add_argument("--repeats", type=int, default=3, help="steps/s: runs per side and env (default 3)")
    parser.add_argument("--sps-envs", default=None,
                        help="steps/s: envs, comma-separated (default: A2C cartpole,acrobot,lunarlander; "
                             "PPO cartpole,lunarlander)")
    parser.add_argument("--sps-steps", type=int, default=None,
                        help="steps/s: training steps of every env (default: A2C CartPole 200k, Acrobot and "
                             "LunarLander 100k; PPO CartPole 100k, LunarLander 96k: 6 rollouts)")
    parser.add_argument("--sb3-python", default=None,
                        help="the interpreter that runs the SB3 side (default: .venv-bench/bin/python where it "
                             "exists, else this one)")
    parser.add_argument("--sb3-threads", type=int, default=1,
                        help="SB3's torch threads (default 1, as rlgrad's torch_threads; 0: torch's default)")
    parser.add_argument("--no-warmup", action="store_true", help="skip the untimed first run of each side")
    parser.add_argument("--out-dir", type=Path, default=RESULTS)
    parser.add_argument("--update", action="store_true",
                        help="keep the parts this run does not measure (--only, --sps-envs) from the existing "
                             "results JSON of --algo, each with its own date and load, and write the whole table")
    args = parser.parse_args()

    setup = SETUPS[args.algo]
    sb3_python = args.sb3_python or default_sb3_python()
    envs = [e for e in (args.sps_envs or ",".join(setup.sps_envs)).split(",") if e]
    unknown = [e for e in envs if e not in setup.sps_envs]
    if unknown:
        sys.exit(f"compare.py: unknown --sps-envs {','.join(unknown)} for --algo {args.algo}: "
                 f"choose from {','.join(setup.sps_envs)}")

    machine = {"cpus": os.cpu_count(), "platform": platform.platform(), "processor": platform.processor() or None,
               "python": platform.python_version()}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="rlgrad-compare-") as tmp:
        runner = Runner(Path(tmp), args.algo, sb3_python, args.sb3_threads)
        _, sb3_vers = runner.sb3("versions-sb3", "versions", [])  # fails at once where SB3 is missing
        vers = versions()
        load_before = load()
        print(f"machine: {machine['cpus']} CPUs, {machine['platform']}, Python {machine['python']}")
        print(f"versions: {versions_note(vers, sb3_vers)}; SB3 side: {shown(sb3_python)}")
        print(f"load average before: {' '.join(map(str, load_before))}", flush=True)
        result: dict = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "machine": machine,
                        "versions": vers | {"stable-baselines3": sb3_vers["stable-baselines3"]},
                        "sb3_side": sb3_vers, "settings": vars(args) | {"out_dir": None, "sb3_python": shown(sb3_python)}}
        if not args.no_warmup:  # the first process after a while reads its imports from disk: pay it untimed
            runner.rlgrad("warmup-rlgrad", ["total_steps=80", *NO_EVAL])
            runner.sb3("warmup-sb3", "sps", ["--env", setup.solve_env, "--steps", "80"])
        if args.only in (None, "time"):
            seeds = list(range(args.first_seed, args.first_seed + args.seeds))
            result["time_to_solve"] = time_to_solve(runner, seeds, args.budget)
            budgets = (f"budget {args.budget:,} steps both sides" if args.budget else
                       f"budgets rlgrad {setup.rlgrad_budget:,}, SB3 {setup.sb3_budget:,} steps")
            result["time_note"] = (
                f"Time to solve: {args.seeds} seeds from {args.first_seed}, {budgets}; deterministic "
                f"{EVAL_EPISODES}-episode evaluation every {EVAL_EVERY:,} env steps, solved at mean >= {STOP_RETURN}; "
                "† includes runs that did not solve, counted at their full time and steps.")
        if args.only in (None, "sps"):
            result["steps_per_second"] = steps_per_second(runner, envs, args.repeats, args.sps_steps, args.first_seed)
    load_after = load()
    result |= {"load_before": load_before, "load_after": load_after, "seconds": time.perf_counter() - started}
    md, js = args.out_dir / f"{setup.stem}.md", args.out_dir / f"{setup.stem}.json"
    old = json.loads(js.read_text()) if args.update and js.exists() else {}
    kept = merge_previous(result, old, list(setup.sps_envs))
    rows = (time_rows(result["time_to_solve"], setup.solve_env) if "time_to_solve" in result else []) + (
        sps_rows(result["steps_per_second"]) if "steps_per_second" in result else [])
    result["table"] = rows

    notes = [
        f"Machine: {machine['cpus']} CPUs, {machine['platform']}, Python {machine['python']}; "
        + versions_note(vers, sb3_vers) + "; SB3 torch threads: "
        + (str(args.sb3_threads) if args.sb3_threads > 0 else "torch's default") + ", rlgrad's: its default (1).",
        f"Load average before {' '.join(map(str, load_before))}, after {' '.join(map(str, load_after))}.",
    ]
    if kept:
        notes.append("Kept from an earlier run (--update): " + "; ".join(kept) + ".")
    if result.get("time_note"):
        notes.append(result["time_note"])
    if "steps_per_second" in result:
        repeats = "/".join(str(n) for n in sorted({len(r["rlgrad"]) for r in result["steps_per_second"].values()}))
        notes.append(f"Steps/s: median of {repeats} run(s) per side, no evaluation; rlgrad's train_sps, "
                     "SB3's env steps / seconds of model.learn().")
        unequal = unequal_work(result["steps_per_second"])
        if unequal:
            notes.append("Steps/s with unequal work: each side trains whole rollouts until it has counted the steps "
                         "asked for, and rlgrad counts only real transitions, so it may take one rollout more; "
                         "env steps trained (median): " + "; ".join(unequal) + ".")
    notes += setup.notes
    table = markdown(rows, setup)
    print()
    print(table)
    print()
    for note in notes:
        print(note)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    md.write_text(f"# rlgrad vs Stable-Baselines3 {args.algo.upper()} (benchmarks/compare.py"
                  + ("" if args.algo == "a2c" else f" --algo {args.algo}") + ")\n\n"
                  + table + "\n\n" + "\n\n".join(notes) + "\n")
    js.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nwritten: {md}, {js}")


if __name__ == "__main__":
    main()
