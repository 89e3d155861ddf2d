"""Checkpoints: atomic saves, safe loads, RNG states, and the rotation of periodic files.

Every write goes through :func:`rlgrad.atomic.atomic_write`, so a crash or SIGKILL at any moment
leaves the previous checkpoint loadable. Loads always use ``torch.load(weights_only=True)``, so a
crafted pickle cannot run code; every failure is a one-line :class:`CheckpointError`.
"""

from __future__ import annotations

import os
import pickle
import random
import re
import shlex
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rlgrad import __version__
from rlgrad.atomic import atomic_write, remove_stale_temp_files
from rlgrad.errors import CheckpointError
from rlgrad.rundir import BEST, LAST

FORMAT_VERSION = 1


def save(path: Path, payload: dict) -> None:
    payload = {"format": FORMAT_VERSION, "rlgrad_version": __version__, **payload}
    atomic_write(path, lambda f: torch.save(payload, f))


def load(path: Path | str) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint '{path}' does not exist: give a .pt file or a run directory")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch warns about odd pickle protocols in random bytes
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # the unpickler of random bytes raises almost anything
        text = str(exc).strip()
        if isinstance(exc, pickle.UnpicklingError) and "GLOBAL" in text:
            # A pickle that names code to run (a class, a function): never executed.
            name = re.search(r"GLOBAL ([\w.]+)", text)
            what = f" (it wants to load {name.group(1)})" if name else ""
            raise CheckpointError(
                f"checkpoint '{path}' was refused by the safe loader (weights_only=True){what}: "
                "only load checkpoints you trust, from rlgrad runs"
            ) from None
        first = text.splitlines()[0][:160] if text else type(exc).__name__
        raise CheckpointError(f"checkpoint '{path}' is corrupt or truncated ({first}): use another checkpoint") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT_VERSION or "model" not in payload:
        raise CheckpointError(f"'{path}' is not an rlgrad checkpoint (format {FORMAT_VERSION})")
    return payload


class CheckpointRotation:
    """``checkpoints/``: ``last.pt``, ``best.pt`` and the newest ``keep`` periodic ``step_<n>.pt``.

    A periodic file is written once and ``last.pt`` becomes a hard link to it (atomically), so a
    periodic checkpoint costs one write, not two.
    """

    def __init__(self, directory: Path, keep: int):
        self.directory = Path(directory)
        self.keep = keep
        if self.directory.is_dir():
            remove_stale_temp_files(self.directory)  # left by a process killed inside a write

    def save_last(self, payload: dict) -> None:
        save(self.directory / LAST, payload)

    def save_best(self, payload: dict) -> None:
        save(self.directory / BEST, payload)

    def save_periodic(self, step: int, payload: dict) -> None:
        if not self.keep:
            self.save_last(payload)
            return
        step_file = self.directory / f"step_{step}.pt"
        save(step_file, payload)
        link = self.directory / ".last.pt.link"
        link.unlink(missing_ok=True)
        try:
            os.link(step_file, link)
            os.replace(link, self.directory / LAST)
        except OSError:  # a filesystem without hard links
            self.save_last(payload)
        periodic = sorted(self.directory.glob("step_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
        for old in periodic[:-self.keep]:
            old.unlink(missing_ok=True)


def unsaved_envs(payload: dict) -> str | None:
    """The training envs a checkpoint could not save, in words (``Acrobot-v1, env.vectorization=envpool``),
    or None when it holds every rank's: then ``resume=`` continues exactly.

    An async run's envs always start new episodes (its runs are not reproducible anyway): None.
    A sync checkpoint without ``rank_states`` (written before they were saved) lacks ranks > 0.
    """
    config = payload.get("config") or {}
    parallel, env = config.get("parallel") or {}, config.get("env") or {}
    if parallel.get("mode") == "async":
        return None
    states = [payload.get("env_state"), *(rank.get("env_state") for rank in payload.get("rank_states") or [])]
    if "rank_states" not in payload and parallel.get("mode") == "sync":
        states += [None] * (int(parallel.get("workers") or 1) - 1)
    missing = [rank for rank, state in enumerate(states) if state is None]
    if not missing:
        return None
    what = f"{env.get('id')}, env.vectorization={env.get('vectorization')}"
    if len(missing) < len(states):
        what += f", of worker{'s' if len(missing) > 1 else ''} {', '.join(map(str, missing))}"
    return what


def resume_overrides(payload: dict | None) -> list[str]:
    """What ``rlgrad train resume=RUN_DIR`` needs beside it to continue from ``payload`` (None: unknown)."""
    return ["resume_new_episodes=true"] if payload and unsaved_envs(payload) else []


def continue_command(run_dir: Path | str, payload: dict | None) -> str:
    """The command that continues the run in ``run_dir`` from its checkpoint ``payload``."""
    return shlex.join(["rlgrad", "train", f"resume={run_dir}", *resume_overrides(payload)])


def spaces_entry(observation_space, action_space) -> dict:
    """A checkpoint's ``spaces``: each space as text (what a mismatch names) and, for Box and
    Discrete spaces, as values the safe loader reads back (:func:`saved_spaces`), so the policy can
    be rebuilt without its env (``rlgrad export``)."""
    return {"observation": str(observation_space), "action": str(action_space),
            "observation_space": _space_record(observation_space), "action_space": _space_record(action_space)}


def saved_spaces(payload: dict) -> tuple[Any, Any] | None:
    """The (observation, action) spaces a checkpoint was trained on, or None where it does not
    hold them as values (a checkpoint from before they were saved, another kind of space)."""
    spaces = payload.get("spaces") or {}
    observation = _space_from_record(spaces.get("observation_space"))
    action = _space_from_record(spaces.get("action_space"))
    return None if observation is None or action is None else (observation, action)


def _space_record(space) -> dict | None:
    import gymnasium as gym

    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, gym.spaces.Box):
        return {"type": "Box", "low": torch.from_numpy(np.array(space.low)), "high": torch.from_numpy(np.array(space.high)),
                "dtype": str(space.dtype)}
    return None


def _space_from_record(record: dict | None):
    import gymnasium as gym

    if not isinstance(record, dict):
        return None
    if record.get("type") == "Discrete":
        return gym.spaces.Discrete(int(record["n"]), start=int(record.get("start", 0)))
    if record.get("type") == "Box":
        return gym.spaces.Box(record["low"].numpy(), record["high"].numpy(), dtype=np.dtype(record["dtype"]))
    return None


def rng_state() -> dict:
    """Python, numpy (global) and torch RNG states, in types the safe loader accepts."""
    np_state = np.random.get_state(legacy=False)
    return {
        "python": random.getstate(),
        "numpy": {
            "key": torch.from_numpy(np_state["state"]["key"].astype(np.int64)),
            "pos": int(np_state["state"]["pos"]),
            "has_gauss": int(np_state["has_gauss"]),
            "gauss": float(np_state["gauss"]),
        },
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: dict) -> None:
    random.setstate(_as_tuple(state["python"]))
    numpy = state["numpy"]
    np.random.set_state({
        "bit_generator": "MT19937",
        "state": {"key": numpy["key"].numpy().astype(np.uint32), "pos": numpy["pos"]},
        "has_gauss": numpy["has_gauss"],
        "gauss": numpy["gauss"],
    })
    torch.set_rng_state(state["torch"])


def _as_tuple(value):
    return tuple(_as_tuple(v) for v in value) if isinstance(value, (list, tuple)) else value
