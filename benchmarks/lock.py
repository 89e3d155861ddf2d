"""An exclusive lock on a results directory while a benchmark reads, merges and rewrites its JSON:
invocations on different seeds or envs may end at the same moment, and each must merge what the
others wrote (``zoo.py --add-seeds``, ``pixels.py``)."""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def results_lock(directory: Path) -> Iterator[None]:
    """Hold ``directory``'s lock (``flock`` on the directory itself: no lock file is left behind)."""
    directory.mkdir(parents=True, exist_ok=True)
    fd = os.open(directory, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock
