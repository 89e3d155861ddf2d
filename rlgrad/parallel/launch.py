"""Start or join the processes of a parallel run: the one entry point of this package."""

from __future__ import annotations

import logging
from pathlib import Path

from rlgrad.config.schema import TrainConfig
from rlgrad.errors import ConfigError
from rlgrad.parallel import hogwild, sync, torchrun
from rlgrad.parallel.sync_world import init_torchrun, shutdown
from rlgrad.parallel.workers import warn_if_oversubscribed
from rlgrad.trainer import train_rank

log = logging.getLogger("rlgrad")


def launch(config: TrainConfig, run_dir: Path, resume_payload: dict | None = None) -> dict:
    """Run ``config`` into ``run_dir`` with its process layout; returns the summary."""
    mode, workers = config.parallel.mode, config.parallel.workers
    if torchrun.under_torchrun():
        if mode == "async":
            raise ConfigError("parallel=async shares one model in this machine's memory and cannot run under "
                              "torchrun: use parallel=sync, or launch with rlgrad train parallel=async parallel.workers=N")
        world = init_torchrun(config.device)
        if world.is_main and workers != world.size:
            log.info("torchrun started %d processes: parallel.workers=%d is not used", world.size, workers)
        try:
            return train_rank(config, run_dir, world, sync.rank_payload(resume_payload, world.rank))
        finally:
            shutdown()
    warn_if_oversubscribed(workers)
    if mode == "async":
        return hogwild.launch(config, run_dir, resume_payload)
    if workers == 1:  # one replica has nothing to average: the plain learner in this process
        return train_rank(config, run_dir, resume_payload=resume_payload)
    return sync.launch(config, run_dir, resume_payload)
