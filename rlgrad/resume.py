"""``rlgrad train resume=RUN_DIR``: continue a run in its own directory from ``checkpoints/last.pt``.

The experiment is the checkpoint's config. Overrides may change only what does not change the
experiment (budget, evaluation and checkpoint schedule, output); anything else (algo, env, model,
seed...) is refused, since the resumed run would no longer be the run it continues. A run whose
envs could not be saved (envpool's, Box2D's) is refused too unless ``resume_new_episodes=true``:
resume is exact, or it says it is not.
"""

from __future__ import annotations

from pathlib import Path
from typing import cast

from omegaconf import DictConfig, OmegaConf

from rlgrad import checkpoint
from rlgrad.config.schema import TrainConfig, to_container
from rlgrad.config.validate import load_config
from rlgrad.errors import ConfigError
from rlgrad.run import resolve_run_config
from rlgrad.rundir import CONFIG as RUN_CONFIG

# Keys (or key prefixes ending in ".") that a resumed run may change.
RESUMABLE = ("total_steps", "total_episodes", "stop_return", "eval.", "checkpoint.", "log_every_steps", "progress",
             "torch_threads", "device", "resume", "optimized_metric", "resume_new_episodes")
# Keys of a run's config that its checkpoint may hold otherwise: what registers the env is not the
# experiment (a run trained from Python after ``import myenvs`` may have env.imports added later).
NOT_EXPERIMENT = ("env.imports",)


def check_run_dir(path: str | Path) -> Path:
    run_dir = Path(path).expanduser()
    if not run_dir.is_dir():
        raise ConfigError(f"resume={path}: no such directory; give a run directory from outputs/")
    if not (run_dir / ".hydra" / "config.yaml").is_file():
        raise ConfigError(f"resume={path} is not a run directory (no .hydra/config.yaml)")
    if not (run_dir / "checkpoints" / "last.pt").is_file():
        raise ConfigError(f"resume={path} has no checkpoints/last.pt to continue from")
    return run_dir


def _key(override: str) -> str:
    key = override.split("=", 1)[0].lstrip("+~")
    return key


def _resumable(key: str) -> bool:
    return any(key == k or (k.endswith(".") and key.startswith(k)) for k in RESUMABLE)


def prepare_resume(cfg: DictConfig, task_overrides: list[str]) -> tuple[TrainConfig, dict, Path]:
    """The resumed run's config (checkpoint config + allowed overrides), checkpoint and directory."""
    run_dir = check_run_dir(cfg.resume)
    if cfg.get("overwrite"):
        raise ConfigError(f"resume={cfg.resume} continues that run and overwrite=true would replace it: "
                          "drop one of them")
    refused = [o for o in task_overrides
               if not o.startswith("hydra.") and not _resumable(_key(o)) and _key(o) != "overwrite"]
    if refused:
        raise ConfigError(
            f"resume={cfg.resume}: '{refused[0]}' would change the experiment; a resumed run may only change "
            f"{', '.join(k.rstrip('.') + ('.*' if k.endswith('.') else '') for k in RESUMABLE)}"
        )
    payload = checkpoint.load(run_dir / "checkpoints" / "last.pt")
    try:  # both as the run used them: validated, derived values resolved
        saved = to_container(resolve_run_config(load_config(cast(DictConfig, OmegaConf.load(run_dir / RUN_CONFIG)))))
    except ConfigError as exc:
        raise ConfigError(f"resume={cfg.resume}: the run's {RUN_CONFIG} is not valid: {exc}") from None
    for section in ("env", "model", "algo"):
        ours, theirs = saved.get(section) or {}, payload["config"].get(section) or {}
        differs = sorted(k for k in ours if k in theirs and ours[k] != theirs[k] and f"{section}.{k}" not in NOT_EXPERIMENT)
        if differs:
            raise ConfigError(
                f"resume={cfg.resume}: checkpoints/last.pt is from another run ({section}.{differs[0]} is "
                f"{theirs[differs[0]]!r} in the checkpoint, {ours[differs[0]]!r} in the run's config); "
                "put this run's own checkpoint back or start a new run"
            )
    merged = OmegaConf.create(payload["config"])
    for override in task_overrides:
        key = _key(override)
        if not override.startswith("hydra.") and key != "resume":
            OmegaConf.update(merged, key, OmegaConf.select(cfg, key), force_add=True)
    merged.resume = str(run_dir)
    merged.env.imports = saved["env"]["imports"]  # the run's config names what registers its env
    config = load_config(merged)
    unsaved = checkpoint.unsaved_envs(payload)
    if unsaved and not config.resume_new_episodes:
        # Exact or refused: a run whose envs were not saved would silently differ from itself.
        raise ConfigError(
            f"resume={cfg.resume}: the run's envs ({unsaved}) could not be saved in its checkpoint, so it cannot "
            "continue exactly; add resume_new_episodes=true to continue with new episodes (the resumed run then "
            "differs from an uninterrupted one)"
        )
    steps, episodes = payload["counters"]["env_steps"], payload["counters"]["episodes"]
    if steps >= config.total_steps:
        raise ConfigError(
            f"resume={cfg.resume}: the run already has {steps:,} of total_steps={config.total_steps:,}; "
            f"raise the budget, for example total_steps={2 * config.total_steps}"
        )
    if config.total_episodes is not None and episodes >= config.total_episodes:
        raise ConfigError(
            f"resume={cfg.resume}: the run already has {episodes:,} of total_episodes={config.total_episodes:,}; "
            f"raise the budget, for example total_episodes={2 * config.total_episodes}"
        )
    return config, payload, run_dir
