"""Atomic checkpoint writes and safe loads.

A checkpoint is written to a temporary file in the same directory, fsynced, then moved over the
old one with ``os.replace``: a crash or SIGKILL at any moment leaves either the old or the new
file, never a torn one. Loads always use ``torch.load(weights_only=True)``, so a crafted pickle
cannot run code; every failure is a one-line :class:`CheckpointError`.
"""

from __future__ import annotations

import os
import pickle
import random
import re
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

from rlgrad import __version__
from rlgrad.errors import CheckpointError

FORMAT_VERSION = 1
_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write(path: Path, write) -> None:
    """``write(file_object)`` into a temp file beside ``path``, fsync, then rename over it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; give them the usual mode
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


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
