"""Trained policies from run directories: the one loader behind ``rlgrad eval`` and ``rlgrad export``.

A run directory holds the run's resolved config (``.hydra/config.yaml``) and its checkpoints
(``checkpoints/best.pt``, ``last.pt``, ``step_<n>.pt``). :func:`load_trained_policy` finds the
checkpoint that ``checkpoint=best|last|PATH`` names, checks that it was trained on the run's env
(same env id, same observation and action spaces) and rebuilds the policy from the checkpoint's
own model config, so the weights always fit the network they are loaded into. Every mismatch is a
one-line :class:`~rlgrad.errors.CheckpointError` (exit code 2 at the CLI).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import cast

import gymnasium as gym
import torch
from omegaconf import DictConfig, OmegaConf

from rlgrad import checkpoint as ckpt
from rlgrad.build import build_policy
from rlgrad.config.schema import TrainConfig
from rlgrad.config.validate import load_config
from rlgrad.envs import env_spaces
from rlgrad.errors import CheckpointError, ConfigError, UserError
from rlgrad.rundir import CONFIG as RUN_CONFIG
from rlgrad.rundir import TRIAL, TRIAL_RUN_PREFIX, is_run_dir

CHECKPOINT_NAMES = ("best", "last")


@dataclass
class TrainedPolicy:
    """A policy restored from a checkpoint, with what it was trained on."""

    policy: torch.nn.Module  # rlgrad.policies.PolicyNetwork, in eval mode
    config: TrainConfig  # the run's config (env to evaluate on, seed)
    run_dir: Path  # where eval results and exports go by default
    checkpoint_path: Path
    observation_space: gym.Space
    action_space: gym.Space
    env_steps: int | None  # training steps the checkpoint had seen

    @property
    def checkpoint_label(self) -> str:
        """``best``, ``last``, ``step_1000``...: the checkpoint's file stem, for file names."""
        return self.checkpoint_path.stem


RESULTS = "optimization_results.yaml"  # what an Optuna sweep leaves in its directory


def best_run(directory: Path) -> Path:
    """The run a directory stands for: a search's directory (``optimization_results.yaml``) its best
    trial, a trial of ``trial_seeds`` runs its best seed by the search's direction; a run itself.
    A trial given directly names its seed runs (no direction to rank them by)."""
    import json

    import yaml

    direction = None
    if (directory / RESULTS).is_file():
        results = yaml.safe_load((directory / RESULTS).read_text()) or {}
        best = results.get("best_trial") or {}
        if "job" not in best:
            raise UserError(f"'{directory}' is a search with no single best trial in {RESULTS} (a multi-objective "
                            "or older search): give one of its trial directories")
        directory, direction = directory / str(best["job"]), results.get("direction")
        print(f"the search's best trial: {directory} (value {results.get('best_value')})", flush=True)
    if not (directory / TRIAL).is_file():
        return directory
    record = json.loads((directory / TRIAL).read_text())
    seeds, values = record.get("seeds") or [], record.get("values")
    runs = [directory / f"{TRIAL_RUN_PREFIX}{s}" for s in seeds]
    if direction not in ("maximize", "minimize") or not values or len(values) != len(runs):
        raise UserError(f"'{directory}' is a trial of {len(runs)} seed runs, not a run: give one of them, "
                        f"{', '.join(str(r) for r in runs)}")
    pick = max if direction == "maximize" else min
    chosen = runs[values.index(pick(values))]
    print(f"its best seed run: {chosen} ({record.get('metric')} {pick(values):.4g})", flush=True)
    return chosen


def resolve_checkpoint(target: str | Path, checkpoint: str = "best") -> tuple[Path, Path]:
    """``(run_dir, checkpoint_path)`` for a run directory (or a ``.pt`` file) and ``checkpoint=``.

    ``checkpoint`` is ``best``, ``last``, a file name inside ``RUN_DIR/checkpoints`` or any path.
    When ``target`` is itself a ``.pt`` file, the run directory is the one it lies in (the parent
    of ``checkpoints/``); a search's or a trial's directory stands for its best run (:func:`best_run`).
    """
    target = Path(target)
    if not target.exists():
        raise UserError(f"'{target}' does not exist: give a run directory (one with {RUN_CONFIG}) or a .pt checkpoint")
    if target.is_file():
        parent = target.parent
        run_dir = parent.parent if parent.name == "checkpoints" else parent
        return run_dir, target
    run_dir = best_run(target)
    if checkpoint in CHECKPOINT_NAMES:
        path = run_dir / "checkpoints" / f"{checkpoint}.pt"
    else:
        path = Path(checkpoint)
        if not path.is_absolute() and not path.exists() and (run_dir / "checkpoints" / path).exists():
            path = run_dir / "checkpoints" / path
    if not path.is_file():
        if not is_run_dir(run_dir) and not (run_dir / "checkpoints").is_dir():
            raise UserError(f"'{run_dir}' is not a run directory (no {RUN_CONFIG}, no checkpoints/): "
                            "give outputs/<algo>-<env>/<date>_<time> or a .pt file")
        available = sorted(p.name for p in (run_dir / "checkpoints").glob("*.pt"))
        hint = f"available: {', '.join(available)}" if available else "the run saved no checkpoint yet"
        raise CheckpointError(f"checkpoint '{path}' does not exist: use checkpoint=best|last|PATH ({hint})")
    return run_dir, path


def run_config(run_dir: Path, payload: dict, look_up_env: bool = True) -> TrainConfig:
    """The run's saved config; a bare checkpoint outside a run directory brings its own.
    ``look_up_env``: import the run's ``env.imports`` and look its env id up (evaluation needs the
    env; rebuilding the policy alone does not)."""
    path = Path(run_dir) / RUN_CONFIG
    try:
        if path.is_file():
            return load_config(cast(DictConfig, OmegaConf.load(path)), look_up_env=look_up_env)  # a mapping
        return load_config(payload["config"], look_up_env=look_up_env)
    except ConfigError as exc:
        source = path if path.is_file() else "the checkpoint"
        raise CheckpointError(f"the run's config ({source}) cannot be used: {exc}") from None


def check_compatible(payload: dict, config: TrainConfig, observation_space: gym.Space, action_space: gym.Space,
                     path: Path) -> None:
    """Raise CheckpointError unless the checkpoint was trained on this env and these spaces."""
    trained_env = ((payload.get("config") or {}).get("env") or {}).get("id")
    if trained_env is not None and trained_env != config.env.id:
        raise CheckpointError(
            f"checkpoint '{path}' was trained on env '{trained_env}', but the run is for '{config.env.id}': "
            "give a checkpoint of this run (checkpoint=best|last)"
        )
    spaces = payload.get("spaces") or {}
    for name, space in (("observation", observation_space), ("action", action_space)):
        saved = spaces.get(name)
        if saved is not None and saved != str(space):
            raise CheckpointError(
                f"checkpoint '{path}' has {name} space {saved}, but env '{config.env.id}' has {space}: "
                "give a checkpoint trained on this env"
            )


def load_trained_policy(target: str | Path, checkpoint: str = "best", device: str | torch.device = "cpu",
                        need_env: bool = True) -> TrainedPolicy:
    """Load ``checkpoint`` of the run at ``target`` and rebuild its policy (see the module docstring).

    ``need_env=False`` (an export): the spaces come from the checkpoint, so the env is neither
    imported nor built; only a checkpoint that does not hold its spaces (an older one) needs it."""
    run_dir, path = resolve_checkpoint(target, checkpoint)
    payload = ckpt.load(path)
    config = run_config(run_dir, payload, look_up_env=need_env)
    spaces = None if need_env else ckpt.saved_spaces(payload)
    observation_space, action_space = spaces if spaces is not None else env_spaces(config.env)
    check_compatible(payload, config, observation_space, action_space, path)
    try:
        # The checkpoint's config describes the saved weights, whatever the run config says.
        trained = load_config(payload["config"], look_up_env=False) if payload.get("config") else config
    except ConfigError as exc:
        raise CheckpointError(f"checkpoint '{path}' holds an invalid config: {exc}") from None
    policy = build_policy(trained.model, observation_space, action_space, trained.algo)
    try:
        policy.load_state_dict(payload["model"])
    except (RuntimeError, KeyError, TypeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"checkpoint '{path}' does not fit the policy of its config ({first[:160]})") from None
    policy.to(device).eval()
    counters = payload.get("counters") or {}
    return TrainedPolicy(policy, config, Path(run_dir), path, observation_space, action_space,
                         counters.get("env_steps"))
