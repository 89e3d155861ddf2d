"""Runs launched by ``torchrun``: every process is one rank and its own Hydra job.

The standard ``RANK / WORLD_SIZE / LOCAL_RANK / MASTER_ADDR / MASTER_PORT`` variables define the
group; the world size replaces ``parallel.workers``. Rank 0's Hydra run directory holds the run;
the other ranks get a throwaway one, no log file and a quiet stdout, so the outcome is printed once.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile

TORCHRUN_VARS = ("RANK", "WORLD_SIZE")


def under_torchrun(environ=os.environ) -> bool:
    return all(name in environ for name in TORCHRUN_VARS)


def is_secondary_rank(environ=os.environ) -> bool:
    return under_torchrun(environ) and int(environ["RANK"]) != 0


def secondary_rank_overrides(scratch: str) -> list[str]:
    """Hydra overrides for a rank > 0: no ``.hydra/``, no log file, and a throwaway run directory
    (given last, they win over the user's)."""
    return ["hydra.output_subdir=null", "hydra/job_logging=disabled", "hydra/hydra_logging=disabled",
            f"hydra.run.dir={scratch}"]


def prepare_rank(environ=os.environ) -> list[str]:
    """For ``rlgrad train``: the extra Hydra overrides of this process (none unless it is a
    torchrun rank > 0, which also gets a quiet stdout for the life of the process)."""
    if not is_secondary_rank(environ):
        return []
    scratch = tempfile.mkdtemp(prefix=f"rlgrad-rank{environ['RANK']}-")
    atexit.register(shutil.rmtree, scratch, True)
    sys.stdout = open(os.devnull, "w")  # errors still go to stderr
    return secondary_rank_overrides(scratch)
