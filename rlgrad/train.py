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
from rlgrad.config import TrainConfig, load_config, to_container
from rlgrad.envs import resolve_vectorization
from rlgrad.parallel import torchrun
from rlgrad.parallel.launch import launch
from rlgrad.trainer import train_rank


def train(cfg: DictConfig | Mapping | TrainConfig, run_dir: str | Path | None = None,
          resume_payload: dict | None = None) -> dict:
    """Train one run into ``run_dir`` (default: Hydra's output directory); returns the summary.

    ``cfg``: a config from :func:`rlgrad.config.compose_config`, a (partial) mapping that
    :func:`rlgrad.config.load_config` completes, or a validated ``TrainConfig``. With
    ``resume_payload`` (a checkpoint of this run) the run continues where it stopped.
    """
    config = cfg if isinstance(cfg, TrainConfig) else load_config(cfg)
    # The backend auto stands for is recorded: the same config must step the same envs on resume.
    config.env.vectorization = resolve_vectorization(config.env)
    if run_dir is None:
        from hydra.core.hydra_config import HydraConfig

        run_dir = HydraConfig.get().runtime.output_dir
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    rundir.save_config_if_missing(run_dir, to_container(config))
    if config.parallel.mode == "none" and not torchrun.under_torchrun():
        return train_rank(config, run_dir, resume_payload=resume_payload)
    return launch(config, run_dir, resume_payload)
