"""Atomic file writes: a crash or SIGKILL at any moment leaves the old file or the new one, never a torn one.

The content goes to a temporary file in the same directory, is fsynced, then moved over the old
file with ``os.replace``, and the directory is fsynced so the rename itself survives a power cut.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

_UMASK = os.umask(0)
os.umask(_UMASK)

# Tests only: a directory. Once a file named ``pause`` exists in it, the next write leaves
# ``<name>.paused`` there and sleeps between writing its temporary file and renaming it, so that a
# test can kill the process exactly inside a write.
PAUSE_ENV = "RLGRAD_TEST_PAUSE_DIR"
TEMP_SUFFIX = ".tmp"


def atomic_write(path: Path, write) -> None:
    """``write(file_object)`` into a temp file beside ``path``, fsync, then rename over it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TEMP_SUFFIX)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; give them the usual mode
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        _test_pause(path)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def remove_stale_temp_files(directory: Path) -> None:
    """Temp files left by a process killed inside a write (never the newest of anything)."""
    for stale in Path(directory).glob(f".*{TEMP_SUFFIX}"):
        stale.unlink(missing_ok=True)


def _test_pause(path: Path) -> None:
    where = os.environ.get(PAUSE_ENV)
    if where and (Path(where) / "pause").exists():
        (Path(where) / f"{path.name}.paused").touch()
        time.sleep(3600)
