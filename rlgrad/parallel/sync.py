"""Sync runs launched on this machine: ``parallel.workers`` ranks it starts, averaged gradients.

Every rank is a full learner with its own envs and an identical replica of the policy (same seed,
same initial weights, env seeds offset by rank); each update's one exchange averages the
gradients (:class:`~rlgrad.parallel.sync_world.SyncWorld`), and every replica takes the same optimizer
step on the same averaged gradient, so the replicas stay bit-identical without sending weights.
A checkpoint holds every rank's own state (RNG, envs, collector), so a resumed run is the run
left alone, bit for bit.
On the CPU the ranks sum through shared memory the launching process made; on GPUs through
nccl, rendezvousing on a TCP store the launching process holds. Rank 0 writes the run directory
and hands its summary back over its pipe (the final report's ``result``), whether the run ended
well or not.
"""

from __future__ import annotations

import logging
from datetime import timedelta
from pathlib import Path
from typing import cast

import torch.distributed as dist
import torch.multiprocessing as mp

from rlgrad import rundir
from rlgrad.build import resolve_device, torch_threads
from rlgrad.config.schema import TrainConfig, to_container
from rlgrad.errors import RunInterrupted, WorkerFailed
from rlgrad.parallel.sync_world import SharedSlots, SyncWorld, init_local, init_shared
from rlgrad.parallel.workers import (
    WorkerGroup,
    WorkerLink,
    forwarding_signals,
    other_threads,
    pin_gloo_to_loopback,
    start_method,
)
from rlgrad.trainer import train_rank

log = logging.getLogger("rlgrad")


def rank_payload(payload: dict | None, rank: int) -> dict | None:
    """What rank ``rank`` resumes from: the shared part of rank 0's checkpoint with the rank's own
    state (RNG, envs, collector, algorithm: ``rank_states``). A rank the checkpoint has none for
    (one from before rank states were saved, or a larger torchrun world) keeps its seeded RNG and
    starts new episodes."""
    if payload is None or rank == 0:
        return payload
    others = payload.get("rank_states") or []
    if rank - 1 < len(others):
        return {**payload, **others[rank - 1]}
    return {**payload, "rng": None, "env_state": None}


def join_world(rank: int, nprocs: int, rendezvous: SharedSlots | int, device_name: str = "cpu") -> SyncWorld:
    """Rank ``rank``'s world: through the launching process's shared slots, or its TCP store's port."""
    if isinstance(rendezvous, SharedSlots):
        return init_shared(rank, nprocs, rendezvous)
    pin_gloo_to_loopback()
    return init_local(rank, nprocs, rendezvous, device_name)


def _rank(rank: int, nprocs: int, link: WorkerLink, rendezvous, config: TrainConfig, run_dir: str,
          resume_payload: dict | None) -> None:
    world = join_world(rank, nprocs, rendezvous, config.device)

    def keep(summary: dict) -> None:
        link.result = summary

    train_rank(config, Path(run_dir), world, rank_payload(resume_payload, rank), on_summary=keep)


def launch(config: TrainConfig, run_dir: Path, resume_payload: dict | None = None) -> dict:
    """Start the ranks; returns rank 0's summary (or raises how the run ended)."""
    workers = config.parallel.workers
    on_failure = None
    device_type = resolve_device(config.device).type
    method = start_method(config.parallel.start_method, device_type, torch_threads(config), other_threads())
    rendezvous: SharedSlots | int  # what the ranks meet through: shared memory, or the TCP store's port
    if device_type == "cpu":
        rendezvous = SharedSlots.create(workers, mp.get_context(method))
        on_failure = rendezvous.abort  # a rank waiting for the failed one stops waiting
    else:
        # The parent holds the rendezvous store: its port is bound before any worker needs it.
        store = dist.TCPStore("127.0.0.1", 0, workers, is_master=True, wait_for_workers=False,
                              timeout=timedelta(seconds=60))
        rendezvous = store.port
    group = WorkerGroup(_rank, (rendezvous, config, str(run_dir), resume_payload), workers, label="sync worker",
                        on_failure=on_failure, method=method)
    with forwarding_signals(group):  # also around close(): a late Ctrl-C must not orphan a worker
        try:
            group.start()
            group.join()
        except WorkerFailed as exc:
            _record_failure(group, config, run_dir, str(exc))
            raise
        finally:
            group.close()
    first = group.reports.get(0)
    if all(group.reports.get(r) is not None and group.reports[r].kind == "done" for r in range(workers)):
        assert first is not None  # rank 0 reported done
        return cast(dict, first.result)  # even if a signal came as they finished; rank 0's result is its summary
    summary = first.result if first is not None and isinstance(first.result, dict) else {}
    raise RunInterrupted(group.interrupted_by(), run_dir, summary.get("env_steps"))


def _record_failure(group: WorkerGroup, config: TrainConfig, run_dir: Path, error: str) -> None:
    """Rank 0's failed summary (with its counters) gets the root cause; if rank 0 wrote none
    (it was killed), a failed summary is written from the config."""
    first = group.reports.get(0)
    summary = first.result if first is not None and isinstance(first.result, dict) else None
    if summary is None:
        summary = rundir.failed_summary(to_container(config), error)
    rundir.write_summary(run_dir, {**summary, "status": "failed", "error": error})
