"""Check that this environment holds exactly the lock file's packages: ``python tools/check_lock.py LOCK``
(``--surplus LOCK``: list the installed packages the lock does not name, for ``pip uninstall``).

Exit 0 when every pinned package is installed at its pinned version and nothing else is (the
project itself, installed editable, and pip's own tools aside); exit 1 with one line per
difference otherwise. Run by ``make setup`` and CI, so a green run is a run on the lock.
"""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

# Not pinned: the project itself, and the installer (pip freeze leaves these out too).
IGNORED = {"rlgrad", "pip", "wheel", "distribute"}


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def pins(lock: Path) -> dict[str, str]:
    """``name==version`` lines of a pip-compile lock (comments and options skipped)."""
    found = {}
    for line in lock.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or line.startswith("-"):
            continue
        name, sep, version = line.partition("==")
        if not sep:
            raise SystemExit(f"{lock}: '{line}' is not pinned with ==: regenerate it with make lock")
        found[canonical(name)] = version.split(";", 1)[0].strip()
    return found


def installed() -> dict[str, str]:
    return {canonical(d.metadata["Name"]): d.version for d in metadata.distributions() if d.metadata["Name"]}


def differences(locked: dict[str, str], present: dict[str, str]) -> list[str]:
    out = []
    for name, version in sorted(locked.items()):
        if name not in present:
            out.append(f"{name}=={version} is locked but not installed")
        elif present[name] != version:
            out.append(f"{name} is {present[name]}, the lock says {version}")
    for name in sorted(set(present) - set(locked) - IGNORED):
        if name == "setuptools":  # the venv's own, when nothing in the lock needs it
            continue
        out.append(f"{name}=={present[name]} is installed but not in the lock")
    return out


def surplus(locked: dict[str, str], present: dict[str, str]) -> list[str]:
    """Installed packages the lock does not name (what an older install of the venv left)."""
    return sorted(set(present) - set(locked) - IGNORED - {"setuptools"})


def main(argv: list[str]) -> int:
    if len(argv) > 1 and argv[1] == "--surplus":  # names for pip uninstall, one per line
        print("\n".join(surplus(pins(Path(argv[2] if len(argv) > 2 else "requirements/lock.txt")), installed())))
        return 0
    lock = Path(argv[1] if len(argv) > 1 else "requirements/lock.txt")
    problems = differences(pins(lock), installed())
    for line in problems:
        print(f"check_lock: {line}", file=sys.stderr)
    if problems:
        print(f"check_lock: this environment is not {lock}: run make setup again (or make lock to re-lock)",
              file=sys.stderr)
        return 1
    print(f"check_lock: the environment is exactly {lock} ({len(pins(lock))} packages)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
