"""rlgrad on MinAtar from pixels (``make bench-pixels``): the CNN presets' returns over seeds, the MLP
on flattened frames as the control, and SB3's PPO with the same CNN side by side.

rlgrad: ``rlgrad train algo=<algo> env=minatar env.id=<id>`` (the preset tuned/<algo>_minatar.yaml),
``--seeds`` seeds from ``--first-seed``, ``--budget`` env steps, a deterministic 20-episode
evaluation every 1/10 of the budget and at the end (the table's figure). Variants:

- ``ppo-cnn``, ``a2c-cnn``: the presets (MinAtar's CNN, rlgrad/encoders.py);
- ``ppo-mlp``: the same PPO settings on flattened frames (``model.encoder=mlp``,
  ``env.wrappers=[FlattenObservation]``, one hidden layer of 256, the CNN's width): the control.

``--sb3-python PATH`` also runs SB3's PPO (in that interpreter: ``make bench-venv`` makes one) with
the ppo preset's settings and the same network as a custom features extractor (SB3's NatureCNN needs
frames of at least 36 x 36): ``--sb3-steps`` env steps timed per seed, alternating with rlgrad's
PPO over the same window (training steps/s), and, with ``--sb3-full``, whole runs at the budget
with the same evaluation.

Random play on MinAtar/Breakout-v1 scores about 0.5 per episode (measured: ``--random``).

    python benchmarks/pixels.py --seeds 3 --budget 2000000 --variants ppo-cnn ppo-mlp
    python benchmarks/pixels.py --seeds 3 --sb3-python .venv-bench/bin/python --sb3-steps 100000 --variants
    python benchmarks/pixels.py torch_threads=1 --variants ppo-cnn --first-seed 2 --seeds 1   # beside other runs
    python benchmarks/pixels.py --seeds 0 --atari-run 1000000   # one PPO run on Breakout, about an hour here
    python benchmarks/pixels.py --replot

Each invocation merges its results into ``minatar.json`` by variant, budget and seed, so seeds run
in separate processes (the extra Hydra overrides first: ``torch_threads=1`` when they share the
cores) build one table.

Writes ``benchmarks/results/minatar.md``, ``minatar.json`` and ``minatar_<variant>.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lock import results_lock  # benchmarks/lock.py, beside this script (standard library only)

ROOT = Path(__file__).resolve().parent.parent
EVAL_EPISODES = 20
EVALS = 10
VARIANTS = {
    "ppo-cnn": ["algo=ppo"],
    "a2c-cnn": ["algo=a2c"],
    "ppo-mlp": ["algo=ppo", "model.encoder=mlp", "env.wrappers=[FlattenObservation]", "model.hidden=[256]"],
}
# tuned/ppo_minatar.yaml's settings in SB3's names (SB3's side must match them: tests/test_benchmarks.py),
# the CNN's width ("channels": its one 3x3 convolution's, "features": the linear layer's) included;
# "lin_<value>" (the zoo's notation): annealed linearly from the value to 0, a number: constant.
SB3_PPO = {"n_envs": 64, "n_steps": 128, "batch_size": 1024, "n_epochs": 4, "learning_rate": 5e-4,
           "clip_range": "lin_0.2",
           "ent_coef": 0.02, "vf_coef": 0.5, "gamma": 0.99, "gae_lambda": 0.95, "max_grad_norm": 0.5,
           "channels": 32, "features": 256}


# ---- the SB3 side (run in the SB3 interpreter; imports no rlgrad) --------------------------------
def sb3_main(argv: list[str]) -> None:
    import gymnasium as gym
    import minatar.gym
    import numpy as np
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
    from torch import nn

    parser = argparse.ArgumentParser()
    parser.add_argument("--env", default="MinAtar/Breakout-v1")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--evaluate", action="store_true")
    parser.add_argument("--atari", action="store_true", help="an ALE game: SB3's AtariWrapper, the zoo's settings")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    minatar.gym.register_envs()
    if args.atari:
        import ale_py
        from stable_baselines3.common.env_util import make_atari_env
        from stable_baselines3.common.vec_env import VecFrameStack

        gym.register_envs(ale_py)
        # rl-zoo's hyperparams/ppo.yml atari entry (what tuned/ppo_atari.yaml holds): CnnPolicy (the Nature CNN)
        envs = VecFrameStack(make_atari_env(args.env, n_envs=8, seed=args.seed), n_stack=4)
        model = PPO("CnnPolicy", envs, n_steps=128, n_epochs=4, batch_size=256, learning_rate=lambda p: p * 2.5e-4,
                    clip_range=lambda p: p * 0.1, vf_coef=0.5, ent_coef=0.01, seed=args.seed, verbose=0)
        start = time.perf_counter()
        model.learn(total_timesteps=args.steps)
        seconds = time.perf_counter() - start
        args.out.write_text(json.dumps({"env": args.env, "seed": args.seed, "steps": model.num_timesteps,
                                        "seconds": seconds, "sps": model.num_timesteps / seconds}))
        return

    class MinAtarCNN(BaseFeaturesExtractor):
        """rlgrad's small CNN (rlgrad/encoders.py) as the preset sizes it: one 3x3/1 convolution of
        ``filters`` channels, then ``features_dim`` units, ReLUs; HWC in."""

        def __init__(self, space: gym.spaces.Box, filters: int, features_dim: int):
            super().__init__(space, features_dim)
            height, width, channels = space.shape
            self.convs = nn.Sequential(nn.Conv2d(channels, filters, 3, 1), nn.ReLU(), nn.Flatten())
            self.linear = nn.Sequential(nn.Linear(filters * (height - 2) * (width - 2), features_dim), nn.ReLU())

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return self.linear(self.convs(obs.permute(0, 3, 1, 2)))

    def schedule(value: float | str):
        if isinstance(value, str):  # lin_<value>
            start = float(value.removeprefix("lin_"))
            return lambda progress: progress * start
        return value

    settings = dict(SB3_PPO)
    envs = make_vec_env(args.env, n_envs=settings.pop("n_envs"), seed=args.seed)
    lr, clip = settings.pop("learning_rate"), settings.pop("clip_range")
    cnn = {"filters": settings.pop("channels"), "features_dim": settings.pop("features")}
    model = PPO("MlpPolicy", envs, learning_rate=schedule(lr), clip_range=schedule(clip), seed=args.seed, verbose=0,
                policy_kwargs={"features_extractor_class": MinAtarCNN, "features_extractor_kwargs": cnn,
                               "net_arch": []},
                **settings)
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    seconds = time.perf_counter() - start
    result = {"env": args.env, "seed": args.seed, "steps": model.num_timesteps, "seconds": seconds,
              "sps": model.num_timesteps / seconds}
    if args.evaluate:
        eval_env = make_vec_env(args.env, n_envs=1, seed=10_000 + args.seed)
        returns, _ = evaluate_policy(model, eval_env, n_eval_episodes=EVAL_EPISODES, deterministic=True,
                                     return_episode_rewards=True)
        result["final"] = float(np.mean(returns))
    args.out.write_text(json.dumps(result))


# ---- rlgrad's side ---------------------------------------------------------------------------------
def rlgrad_run(variant: str, env_id: str, seed: int, budget: int, scratch: Path, evaluate: bool = True,
               extra: tuple[str, ...] = ()) -> dict:
    sys.path.insert(0, str(ROOT))
    from rlgrad.analysis.runs import read_eval_curve
    from rlgrad.config.compose import compose_config
    from rlgrad.run import train
    from rlgrad.rundir import EVAL

    overrides = [*VARIANTS[variant], "env=minatar", f"env.id={env_id}", f"seed={seed}", f"total_steps={budget}",
                 f"eval.every_steps={budget // EVALS if evaluate else 0}", f"eval.episodes={EVAL_EPISODES}",
                 "eval.deterministic=true", "stop_return=null", "checkpoint.every_steps=0", "progress=none", *extra]
    run_dir = scratch / f"{variant}-{seed}-{budget}-{'eval' if evaluate else 'sps'}"
    load = os.getloadavg()[0]
    start = time.perf_counter()
    summary = train(compose_config(*overrides), run_dir)
    seconds = time.perf_counter() - start
    steps, returns = read_eval_curve(run_dir / EVAL)
    return {"variant": variant, "env": env_id, "seed": seed, "budget": budget, "final": summary["final_eval_return"],
            "best": summary["best_eval_return"], "seconds": seconds, "sps": summary["train_sps"],
            "steps": [int(x) for x in steps], "returns": returns.tolist(), "overrides": overrides, "load": load}


def random_return(env_id: str, episodes: int = 500) -> float:
    import gymnasium as gym
    import numpy as np

    sys.path.insert(0, str(ROOT))
    import rlgrad.envs.minatar  # noqa: F401  (registers the games)

    env = gym.make(env_id)
    env.action_space.seed(0)
    totals = []
    env.reset(seed=0)
    for _ in range(episodes):
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += float(reward)
            done = terminated or truncated
        totals.append(total)
        env.reset()
    return float(np.mean(totals))


def sb3_run(python: str, env_id: str, seed: int, steps: int, evaluate: bool, atari: bool = False) -> dict:
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(scratch) / "sb3.json"
        subprocess.run([python, __file__, "sb3", "--env", env_id, "--seed", str(seed), "--steps", str(steps),
                        "--out", str(out), *(["--evaluate"] if evaluate else []), *(["--atari"] if atari else [])],
                       check=True)
        return {**json.loads(out.read_text()), "load": load}


def atari_sps(env_id: str, seed: int, steps: int, vectorization: str, scratch: Path) -> float:
    """rlgrad's PPO preset on an ALE game (tuned/ppo_atari.yaml), training steps/s over ``steps``."""
    sys.path.insert(0, str(ROOT))
    from rlgrad.config.compose import compose_config
    from rlgrad.run import train

    overrides = ["algo=ppo", "env=atari", f"env.id={env_id}", f"env.vectorization={vectorization}", f"seed={seed}",
                 f"total_steps={steps}", "eval.every_steps=0", "eval.episodes=1", "env.max_episode_steps=2000",
                 "checkpoint.every_steps=0", "progress=none"]
    return train(compose_config(*overrides), scratch / f"atari-{vectorization}-{seed}")["train_sps"]


ATARI_WINDOW = 100  # training episodes in the Atari run's running mean


def atari_run(env_id: str, seed: int, steps: int, run_dir: Path, extra: tuple[str, ...] = ()) -> dict:
    """One rlgrad PPO run of the preset (tuned/ppo_atari.yaml) on an ALE game for ``steps`` agent
    steps: its training episodes' raw game scores (every life, as the logged return counts them),
    their running mean over ``ATARI_WINDOW`` episodes, the wall time and steps/s. Checkpoints every
    100k steps in ``run_dir``: an interrupted run goes on with ``rlgrad train resume=<run_dir>``."""
    import numpy as np

    sys.path.insert(0, str(ROOT))
    from rlgrad.analysis.runs import read_episodes
    from rlgrad.config.compose import compose_config
    from rlgrad.run import train

    overrides = ["algo=ppo", "env=atari", f"env.id={env_id}", f"seed={seed}", f"total_steps={steps}",
                 "eval.every_steps=0", "eval.episodes=10", "env.max_episode_steps=27000",
                 "checkpoint.every_steps=100000", "progress=none", *extra]
    load = os.getloadavg()[0]
    start = time.perf_counter()
    summary = train(compose_config(*overrides), run_dir)
    seconds = time.perf_counter() - start
    read = read_episodes(run_dir / "episodes.csv")
    assert read is not None, f"no episodes.csv in {run_dir}"
    at, scores = read
    mean = np.convolve(scores, np.ones(ATARI_WINDOW) / ATARI_WINDOW, mode="valid")  # episodes W..n
    keep = np.unique(np.linspace(0, mean.size - 1, min(mean.size, 400)).astype(int))  # enough points for a curve
    return {"env": env_id, "seed": seed, "steps": steps, "seconds": seconds, "sps": summary["train_sps"],
            "episodes": int(scores.size), "first": float(scores[:ATARI_WINDOW].mean()),
            "last": float(scores[-ATARI_WINDOW:].mean()), "best_mean": float(mean.max()),
            "final_eval": summary["final_eval_return"], "curve_steps": at[ATARI_WINDOW - 1:][keep].tolist(),
            "curve": mean[keep].tolist(), "overrides": overrides, "load": load}


def merge_results(saved: dict, fresh: dict) -> dict:
    """``saved`` (minatar.json) with ``fresh`` results over it: a run replaces the saved run of its
    variant, env, budget and seed (SB3's whole runs: of its env, budget and seed), so invocations on
    different seeds, even at the same time, build one table; the side-by-side tables are replaced whole.

    >>> merge_results({"runs": [{"variant": "v", "env": "e", "budget": 1, "seed": s} for s in (0, 1)]},
    ...               {"runs": [{"variant": "v", "env": "e", "budget": 1, "seed": 1, "new": True}]})["runs"]
    [{'variant': 'v', 'env': 'e', 'budget': 1, 'seed': 0}, {'variant': 'v', 'env': 'e', 'budget': 1, 'seed': 1, 'new': True}]
    """
    merged = {**saved, **{k: v for k, v in fresh.items() if k not in ("runs", "sb3_full")}}
    for name, key in (("runs", ("variant", "env", "budget", "seed")), ("sb3_full", ("env", "steps", "seed"))):
        new = fresh.get(name, [])
        replaced = {tuple(r[k] for k in key) for r in new}
        kept = [r for r in saved.get(name, []) if tuple(r.get(k) for k in key) not in replaced]
        merged[name] = sorted([*kept, *new], key=lambda r: tuple(r.get(k) for k in key))
    return merged


def loads(runs: list[dict]) -> str:
    """The load averages the runs started at, as a range (their steps/s depend on it)."""
    known = [r["load"] for r in runs if r.get("load") is not None]
    if not known:
        return "-"
    low, high = min(known), max(known)
    return f"{low:.1f}" if f"{low:.1f}" == f"{high:.1f}" else f"{low:.1f}-{high:.1f}"


def result_row(label: str, env: str, budget: int, runs: list[dict]) -> str:
    """One row of the returns table: the runs' final evaluations over seeds, their time and load."""
    finals = [r["final"] for r in runs]
    std = statistics.stdev(finals) if len(finals) > 1 else float("nan")
    return (f"| {label} | {env} | {budget:,} | {len(runs)} | {statistics.mean(finals):.2f} ± {std:.2f} | "
            f"{min(finals):.2f} | {', '.join(f'{x:.1f}' for x in finals)} | {sum(r['seconds'] for r in runs):.0f} | "
            f"{statistics.median(r['sps'] for r in runs):,.0f} | {loads(runs)} |")


def markdown(saved: dict) -> str:
    lines = ["# rlgrad on MinAtar from pixels", "",
             f"`python benchmarks/pixels.py` ({saved['machine']}). rlgrad: `rlgrad train algo=<algo> env=minatar` "
             f"(tuned/<algo>_minatar.yaml), final deterministic evaluation over {EVAL_EPISODES} episodes; mean ± "
             "sample std over seeds, worst seed. The MLP control reads the flattened frames with the same PPO settings.",
             ""]
    if saved.get("note"):  # how the saved runs were made, where the command does not say it
        lines += [saved["note"], ""]
    if saved.get("random") is not None:
        lines += [f"Random play: {saved['random']:.2f} per episode (500 episodes); 20x random: {20 * saved['random']:.1f}.",
                  ""]
    rows = saved.get("runs", [])
    if rows:
        lines += ["| variant | env | budget | seeds | final mean ± std | worst | per seed | wall s | steps/s | "
                  "load average at the runs' starts |", "|---|---|---|---|---|---|---|---|---|---|"]
        for variant, env, budget in sorted({(r["variant"], r["env"], r["budget"]) for r in rows}):
            runs = [r for r in rows if (r["variant"], r["env"], r["budget"]) == (variant, env, budget)]
            lines.append(result_row(f"rlgrad {variant}", env, budget, runs))
        sb3 = saved.get("sb3_full", [])
        for env, steps in sorted({(r["env"], r["steps"]) for r in sb3}):
            runs = sorted((r for r in sb3 if (r["env"], r["steps"]) == (env, steps)), key=lambda r: r["seed"])
            lines.append(result_row(f"SB3 PPO, same CNN (seeds {', '.join(str(r['seed']) for r in runs)})", env, steps,
                                    runs))
    side = saved.get("side_by_side", [])
    if side:
        lines += ["", f"Training steps/s side by side, alternating, {side[0]['steps']:,} env steps each "
                  "(rlgrad's figure: train_sps, which leaves out evaluations; SB3: model.learn's wall time):", "",
                  "| seed | rlgrad PPO steps/s | SB3 PPO steps/s | ratio | load average at its start |",
                  "|---|---|---|---|---|"]
        for s in side:
            lines.append(f"| {s['seed']} | {s['rlgrad_sps']:,.0f} | {s['sb3_sps']:,.0f} | "
                         f"{s['rlgrad_sps'] / s['sb3_sps']:.2f}x | {loads([s])} |")
        ratios = [s["rlgrad_sps"] / s["sb3_sps"] for s in side]
        lines += ["", f"Median ratio {statistics.median(ratios):.2f}x, worst {min(ratios):.2f}x."]
    atari = saved.get("atari_side_by_side", [])
    if atari:
        lines += ["", f"Atari ({atari[0]['env']}), PPO with rl-zoo's Atari settings and the Nature CNN on both sides, "
                  f"{atari[0]['steps']:,} env steps each, alternating (rlgrad: tuned/ppo_atari.yaml on gymnasium's "
                  "wrappers (sync) and on envpool; SB3: make_atari_env + VecFrameStack):", "",
                  "| seed | rlgrad sync steps/s | rlgrad envpool steps/s | SB3 steps/s | sync / SB3 | envpool / SB3 | "
                  "load average at its start |", "|---|---|---|---|---|---|---|"]
        for a in atari:
            lines.append(f"| {a['seed']} | {a['rlgrad_sync_sps']:,.0f} | {a['rlgrad_envpool_sps']:,.0f} | "
                         f"{a['sb3_sps']:,.0f} | {a['rlgrad_sync_sps'] / a['sb3_sps']:.2f}x | "
                         f"{a['rlgrad_envpool_sps'] / a['sb3_sps']:.2f}x | {a.get('load', float('nan')):.1f} |")
    run = saved.get("atari_run")
    if run:
        lines += ["", f"One Atari run: rlgrad PPO (tuned/ppo_atari.yaml, env.vectorization=auto) on {run['env']}, seed "
                  f"{run['seed']}, {run['steps']:,} agent steps ({4 * run['steps']:,} frames) in {run['seconds']:,.0f} s "
                  f"({run['seconds'] / 3600:.2f} h, {run['sps']:,.0f} training steps/s, load average {run['load']:.1f} "
                  f"at its start). Training episodes' raw game scores (whole games), mean of {ATARI_WINDOW}: "
                  f"{run['first']:.2f} over the first {ATARI_WINDOW} episodes, {run['last']:.2f} over the last, "
                  f"{run['best_mean']:.2f} at best ({run['episodes']:,} episodes); the final deterministic "
                  f"evaluation (10 episodes): {run['final_eval']:.2f}.", "",
                  f"![atari]({atari_png(run['env'])})"]
    lines += ["", *(f"![{v}](minatar_{v}.png)" for v in sorted({r['variant'] for r in rows})), ""]
    return "\n".join(lines)


def atari_png(env_id: str) -> str:
    return f"atari_{env_id.replace('/', '_').lower()}.png"


def plot(saved: dict, out: Path) -> None:
    import numpy as np
    from matplotlib.figure import Figure

    run = saved.get("atari_run")
    if run:
        fig = Figure(figsize=(7, 4.2), dpi=110)
        ax = fig.subplots()
        ax.plot(np.asarray(run["curve_steps"]), np.asarray(run["curve"]), linewidth=1.2, label=f"seed {run['seed']}")
        ax.set_title(f"{run['env']}: rlgrad PPO, training game scores (mean of {ATARI_WINDOW})", fontsize=10)
        ax.set_xlabel("agent steps (x 4 frames)")
        ax.set_ylabel("game score")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / atari_png(run["env"]))

    for variant in sorted({r["variant"] for r in saved.get("runs", [])}):
        runs = [r for r in saved["runs"] if r["variant"] == variant]
        fig = Figure(figsize=(7, 4.2), dpi=110)
        ax = fig.subplots()
        for r in runs:
            ax.plot(np.asarray(r["steps"]), np.asarray(r["returns"]), linewidth=1, label=f"seed {r['seed']}")
        if saved.get("random") is not None:
            ax.axhline(saved["random"], color="grey", linestyle=":", label=f"random play {saved['random']:.2f}")
        ax.set_title(f"{runs[0]['env']}: rlgrad {variant}, deterministic evaluation, {EVAL_EPISODES} episodes")
        ax.set_xlabel("env steps")
        ax.set_ylabel("evaluation return")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / f"minatar_{variant}.png")


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "sb3":
        sb3_main(sys.argv[2:])
        return
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="MinAtar/Breakout-v1")
    parser.add_argument("--variants", nargs="*", choices=sorted(VARIANTS), default=["ppo-cnn"])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--budget", type=int, default=2_000_000)
    parser.add_argument("--sb3-python", default=None, help="an interpreter with stable-baselines3 and minatar")
    parser.add_argument("--sb3-steps", type=int, default=100_000, help="the MinAtar side-by-side window, env steps "
                        "(0: none)")
    parser.add_argument("--sb3-full", action="store_true", help="also whole SB3 runs at --budget, evaluated")
    parser.add_argument("--random", action="store_true", help="measure random play's return")
    parser.add_argument("--atari-steps", type=int, default=0, help="also time PPO on --atari-env side by side with "
                        "SB3 (the zoo's Atari settings) over this many env steps per seed (needs --sb3-python)")
    parser.add_argument("--atari-env", default="BreakoutNoFrameskip-v4")
    parser.add_argument("--atari-run", type=int, default=0, metavar="STEPS",
                        help="one rlgrad PPO run of STEPS agent steps on --atari-env (seed --first-seed): curve, wall time")
    parser.add_argument("--atari-dir", type=Path, default=ROOT / "outputs" / "bench-atari",
                        help="the --atari-run run directory (kept: its checkpoints resume an interrupted run)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    parser.add_argument("--replot", action="store_true")
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides for rlgrad's runs (torch_threads=1 for "
                        "runs side by side with others)")
    args = parser.parse_args()
    path = args.out / "minatar.json"
    fresh: dict = {}  # this invocation's results, merged into minatar.json as it is when they are done
    if not args.replot:
        if args.variants or args.sb3_steps or args.sb3_full:  # the runs' machine line (each run records its load)
            fresh["machine"] = (f"{os.cpu_count()} CPUs, {platform.machine()}, no GPU used, Python "
                                f"{platform.python_version()}")
        seeds = list(range(args.first_seed, args.first_seed + args.seeds))
        if args.random:
            fresh["random"] = random_return(args.env)
        with tempfile.TemporaryDirectory() as scratch:
            fresh["runs"] = []
            for variant in args.variants:
                for seed in seeds:
                    run = rlgrad_run(variant, args.env, seed, args.budget, Path(scratch), extra=tuple(args.overrides))
                    fresh["runs"].append(run)
                    print(f"{variant} seed {seed}: final {run['final']:.2f} (best {run['best']:.2f}) in "
                          f"{run['seconds']:.0f} s, {run['sps']:,.0f} steps/s", flush=True)
            if args.sb3_python and args.sb3_steps:
                side = []
                for seed in seeds:  # alternating: rlgrad, then SB3, on the same seed and window
                    ours = rlgrad_run("ppo-cnn", args.env, seed, args.sb3_steps, Path(scratch), evaluate=False,
                                      extra=tuple(args.overrides))
                    theirs = sb3_run(args.sb3_python, args.env, seed, args.sb3_steps, evaluate=False)
                    side.append({"seed": seed, "steps": args.sb3_steps, "rlgrad_sps": ours["sps"],
                                 "sb3_sps": theirs["sps"], "load": ours["load"]})
                    print(f"side by side seed {seed}: rlgrad {ours['sps']:,.0f} steps/s, SB3 {theirs['sps']:,.0f}",
                          flush=True)
                fresh["side_by_side"] = side
            if args.sb3_python and args.atari_steps:
                atari = []
                for seed in seeds:
                    row = {"seed": seed, "steps": args.atari_steps, "env": args.atari_env, "load": os.getloadavg()[0]}
                    for backend in ("sync", "envpool"):
                        row[f"rlgrad_{backend}_sps"] = atari_sps(args.atari_env, seed, args.atari_steps, backend,
                                                                 Path(scratch))
                    row["sb3_sps"] = sb3_run(args.sb3_python, args.atari_env, seed, args.atari_steps, False,
                                             atari=True)["sps"]
                    atari.append(row)
                    print(f"atari seed {seed}: {row}", flush=True)
                fresh["atari_side_by_side"] = atari
            if args.atari_run:
                fresh["atari_run"] = atari_run(args.atari_env, args.first_seed, args.atari_run, args.atari_dir,
                                                extra=tuple(args.overrides))
                print(f"atari run: {fresh['atari_run']['last']:.2f} over the last {ATARI_WINDOW} episodes in "
                      f"{fresh['atari_run']['seconds']:.0f} s", flush=True)
            if args.sb3_python and args.sb3_full:
                fresh["sb3_full"] = []
                for seed in seeds:
                    run = sb3_run(args.sb3_python, args.env, seed, args.budget, evaluate=True)
                    fresh["sb3_full"].append(run)
                    print(f"SB3 seed {seed}: final {run['final']:.2f} in {run['seconds']:.0f} s", flush=True)
    with results_lock(args.out):  # another invocation (other seeds) may be merging its runs right now
        saved = merge_results(json.loads(path.read_text()) if path.is_file() else {}, fresh)
        if not args.replot:
            path.write_text(json.dumps(saved, indent=1))
        plot(saved, args.out)
        (args.out / "minatar.md").write_text(markdown(saved))
    print(markdown(saved))


if __name__ == "__main__":
    main()
