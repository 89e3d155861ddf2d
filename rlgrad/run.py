"""``train(cfg, run_dir) -> summary``: the Python entry point of a run, whatever its process layout.

``parallel.mode=none`` trains in this process; ``sync`` and ``async`` (and any run under
torchrun) go to :mod:`rlgrad.parallel`, which starts or joins the workers. Every layout ends in
the same :class:`~rlgrad.trainer.Trainer` loop and returns the summary that ``summary.json`` holds.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from omegaconf import DictConfig

from rlgrad import rundir
from rlgrad.config.schema import TrainConfig
from rlgrad.config.validate import load_config
from rlgrad.envs import resolve_vectorization
from rlgrad.errors import UserError
from rlgrad.parallel import torchrun
from rlgrad.parallel.launch import launch
from rlgrad.trainer import train_rank


def resolve_run_config(config: TrainConfig) -> TrainConfig:
    """What a run records beyond validation: the env backend ``auto`` stands for (the same config
    must step the same envs on resume). In place; returns ``config``."""
    config.env.vectorization = resolve_vectorization(config.env)
    return config


def train(cfg: DictConfig | Mapping | TrainConfig, run_dir: str | Path | None = None,
          resume_payload: dict | None = None) -> dict:
    """Train one run into ``run_dir`` (default: Hydra's output directory); returns the summary.
    A directory that already holds a run is refused (RunDirError) unless ``overwrite`` is set.

    ``cfg``: a config from :func:`rlgrad.config.compose_config`, a (partial) mapping that
    :func:`rlgrad.config.load_config` completes, or a validated ``TrainConfig``. With
    ``resume_payload`` (a checkpoint of this run) the run continues where it stopped.
    """
    config = resolve_run_config(cfg if isinstance(cfg, TrainConfig) else load_config(cfg))
    if run_dir is None:
        from hydra.core.hydra_config import HydraConfig

        run_dir = HydraConfig.get().runtime.output_dir
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    if resume_payload is None:  # a directory holding a run is refused, unless config.overwrite
        rundir.claim(run_dir, config.overwrite)
    # One process per run directory (a torchrun rank > 0 trains into a scratch directory of its own).
    with rundir.RunLock(run_dir):
        if resume_payload is None:  # the run's config as it runs (derived values resolved); a resumed run keeps its own
            rundir.save_config(run_dir, config)
        try:
            if config.parallel.mode == "none" and not torchrun.under_torchrun():
                return train_rank(config, run_dir, resume_payload=resume_payload)
            return launch(config, run_dir, resume_payload)
        except UserError:
            if resume_payload is None:  # a resumed run's directory is the run itself
                rundir.remove_if_never_started(run_dir)
            raise
