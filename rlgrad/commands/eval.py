"""``rlgrad eval RUN_DIR [key=value ...]``: evaluate a trained policy, optionally record a video.

Keys (``rlgrad eval --help``): ``checkpoint=best|last|PATH`` (default best), ``episodes=N``
(default: the run's ``eval.episodes``, as training evaluated), ``deterministic=true|false`` (default:
the run's ``eval.deterministic``), ``seed=N`` (default: the run's seed), ``video=true`` (one more
episode rendered to ``RUN_DIR/videos/``), ``device=cpu|cuda|auto``.

The episodes run on the same batched :class:`~rlgrad.evaluation.Evaluator` that training uses, so
a deterministic evaluation with the same seed gives the same returns every time. Results go to
stdout and to ``RUN_DIR/eval_<timestamp>.json``.
"""

from __future__ import annotations

import json
import math
import os
import time
from datetime import datetime
from pathlib import Path
from typing import cast

import numpy as np
import torch

from rlgrad.artifacts import load_trained_policy
from rlgrad.build import eval_seed, resolve_device
from rlgrad.commands import CommandSpec, Key, parse_key_values
from rlgrad.encoders import as_observation, stored_dtype
from rlgrad.envs import make_env
from rlgrad.envs.actions import EnvActions
from rlgrad.errors import UserError
from rlgrad.evaluation import EpisodeMemory, Evaluator

SPEC = CommandSpec(
    name="eval", usage="RUN_DIR [key=value ...]",
    summary="Evaluate a trained policy of a run directory (or a .pt checkpoint); optionally record a video.",
    keys={
        "checkpoint": Key(str, "best", "best | last | a file in RUN_DIR/checkpoints | any .pt path"),
        "episodes": Key(int, "the run's eval.episodes", "episodes to play, in parallel envs"),
        "deterministic": Key(bool, "the run's eval.deterministic", "argmax / mean action; false samples"),
        "seed": Key(int, "the run's seed", "seeds the evaluation envs"),
        "video": Key(bool, "false", "also record one episode to RUN_DIR/videos/"),
        "device": Key(str, "cpu", "cpu | cuda | auto"),
    },
    examples=["outputs/a2c-cartpole/2026-01-01_12-00-00-000000",
              "outputs/a2c-cartpole/2026-01-01_12-00-00-000000 episodes=50 checkpoint=last",
              "outputs/a2c-cartpole/2026-01-01_12-00-00-000000 video=true deterministic=false"],
)
TIMESTAMP = "%Y-%m-%d_%H-%M-%S-%f"  # the run directories' format; microseconds keep two evals apart
VIDEO_SEED_OFFSET = 2_000_003  # the video episode is not one of the evaluated ones


def eval_command(args: list[str], debug: bool) -> dict:
    """Parse ``args``, evaluate, print the result, write ``eval_<timestamp>.json``; returns the record."""
    paths, options = parse_key_values(args, SPEC)
    if not paths:
        raise UserError("rlgrad eval needs a run directory: rlgrad eval RUN_DIR [episodes=20 checkpoint=best] "
                        "(rlgrad eval --help)")
    return evaluate_run(paths[0], **options)


def evaluate_run(target: str | Path, checkpoint: str = "best", episodes: int | None = None,
                 deterministic: bool | None = None, seed: int | None = None, video: bool = False,
                 device: str = "cpu") -> dict:
    """Evaluate the policy of ``target`` (a run directory or ``.pt`` file); see the module docstring."""
    if episodes is not None and episodes < 1:
        raise UserError(f"episodes={episodes} is invalid: give at least one episode, for example episodes=10")
    if seed is not None and seed < 0:
        raise UserError(f"seed={seed} is invalid: give a seed >= 0")
    if device not in ("cpu", "cuda", "auto"):
        raise UserError(f"device={device!r} is not allowed: choose one of cpu, cuda, auto")
    torch_device = resolve_device(device)
    trained = load_trained_policy(target, checkpoint, torch_device)
    config = trained.config
    deterministic = config.eval.deterministic if deterministic is None else deterministic
    episodes = config.eval.episodes if episodes is None else episodes  # as training evaluated it
    seed = config.seed if seed is None else seed

    started = time.monotonic()
    evaluator = Evaluator(config.env, episodes, torch_device)
    try:
        result = evaluator.evaluate(trained.policy, deterministic, eval_seed(seed, 0))
    finally:
        evaluator.close()
    record = {
        "run_dir": str(trained.run_dir),
        "checkpoint": str(trained.checkpoint_path),
        "checkpoint_env_steps": trained.env_steps,
        "env": config.env.id,
        "episodes": episodes,
        "deterministic": deterministic,
        "seed": seed,
        "return_mean": result.mean,
        "return_std": result.std,
        "length_mean": float(np.mean(result.lengths)),
        "length_std": float(np.std(result.lengths)),
        "returns": [float(r) for r in result.returns],
        "lengths": [int(n) for n in result.lengths],
        "seconds": round(time.monotonic() - started, 3),
        "video": None,
    }
    stamp = datetime.now().strftime(TIMESTAMP)
    if video:
        record["video"] = str(record_video(trained, deterministic, seed, stamp))
    out = trained.run_dir / f"eval_{stamp}.json"
    out.write_text(json.dumps(record, indent=2) + "\n")

    mode = "deterministic" if deterministic else "stochastic"
    steps = "" if trained.env_steps is None else f" (after {trained.env_steps:,} steps)"
    print(f"checkpoint: {trained.checkpoint_path}{steps}")
    print(f"{config.env.id}, {episodes} episodes, {mode}, seed {seed}")
    print(f"return: {record['return_mean']:.2f} ± {record['return_std']:.2f}   "
          f"length: {record['length_mean']:.1f} ± {record['length_std']:.1f}")
    if record["video"]:
        print(f"video: {record['video']}")
    print(f"results: {out}")
    return record


def record_video(trained, deterministic: bool, seed: int, stamp: str) -> Path:
    """Play one episode on an ``rgb_array`` env and write it to ``RUN_DIR/videos/``.

    MP4 through imageio's ffmpeg plugin when ``imageio-ffmpeg`` is installed, else a GIF. Frames
    are streamed to the writer, so a long episode does not sit in memory.
    """
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame-based renderers need no display
    try:
        import imageio.v2 as imageio
    except ImportError:
        raise UserError("video=true needs imageio: pip install 'rlgrad[video]'") from None
    import gymnasium as gym

    config = trained.config
    try:
        env = make_env(config.env, render_mode="rgb_array")
    except (ValueError, TypeError, gym.error.Error) as exc:
        raise UserError(f"env '{config.env.id}' cannot render rgb_array frames ({exc}): run without video=true") from None
    policy, device = trained.policy, next(trained.policy.parameters()).device
    to_env = EnvActions(env.action_space)  # the same clipping as training and evaluation
    obs_dtype = stored_dtype(env.observation_space)
    fps = int(env.metadata.get("render_fps") or 30)
    directory = trained.run_dir / "videos"
    directory.mkdir(parents=True, exist_ok=True)
    suffix = ".mp4" if _have_ffmpeg() else ".gif"
    partial = directory / f".recording_{stamp}{suffix}"
    episode_return = 0.0
    try:
        obs, _ = env.reset(seed=seed + VIDEO_SEED_OFFSET)
        frame = env.render()
        if frame is None:
            raise UserError(f"env '{config.env.id}' returned no rgb_array frame: run without video=true")
        writer_args = {"fps": fps, "macro_block_size": 1} if suffix == ".mp4" else {"duration": 1000 / fps, "loop": 0}
        writer = imageio.get_writer(partial, **writer_args)
        with writer:  # not `as`: imageio's stub types __enter__'s result as a base class without append_data
            writer.append_data(_even(cast(np.ndarray, frame)))  # render_mode="rgb_array": one array
            done = False
            memory = EpisodeMemory(policy, 1)  # a recurrent policy's state: initial at the episode's start
            with torch.inference_mode():
                exploration = None if deterministic else policy.exploration_noise(1)  # gSDE: held for the episode
                while not done:
                    action = to_env(memory.act(as_observation(obs, obs_dtype, device).unsqueeze(0),
                                               deterministic, exploration=exploration))[0]
                    obs, reward, terminated, truncated, _ = env.step(int(action) if to_env.discrete else action)
                    episode_return += float(reward)
                    done = terminated or truncated
                    writer.append_data(_even(cast(np.ndarray, env.render())))
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    finally:
        env.close()
    shown = f"{episode_return:.1f}" if math.isfinite(episode_return) else "nan"
    final = directory / f"{trained.checkpoint_label}_{stamp}_return_{shown}{suffix}"
    partial.replace(final)
    return final


def _have_ffmpeg() -> bool:
    try:
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
        return True
    except Exception:  # not installed, or no binary for this platform
        return False


MIN_VIDEO_SIDE = 160  # tiny frames (MinAtar's 10 x 10) are enlarged, pixel for pixel, to at least this


def _even(frame: np.ndarray) -> np.ndarray:
    """A frame as a video takes it: uint8 RGB (float frames in [0, 1] scaled), tiny frames enlarged
    by whole pixels, padded to even height and width (H.264's yuv420p cannot encode odd sizes)."""
    frame = np.asarray(frame)
    if frame.dtype.kind == "f":
        frame = np.clip(frame * 255.0 if frame.max(initial=0.0) <= 1.0 else frame, 0, 255)
    frame = frame.astype(np.uint8)
    small = min(frame.shape[0], frame.shape[1])
    if small < MIN_VIDEO_SIDE:
        factor = -(-MIN_VIDEO_SIDE // small)
        frame = frame.repeat(factor, axis=0).repeat(factor, axis=1)
    pad_h, pad_w = frame.shape[0] % 2, frame.shape[1] % 2
    if pad_h or pad_w:
        frame = np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)), mode="edge")
    return frame
