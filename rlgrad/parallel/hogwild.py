"""Async (Hogwild) runs: one policy and optimizer state in shared memory, workers that update it without locks.

The launching process builds the policy, moves its parameters and the optimizer's state to shared
memory and starts ``parallel.workers`` workers. Each worker runs the one
:class:`~rlgrad.learner.Learner` update on its own envs, with an optimizer whose state tensors
are the shared ones, so its steps change the shared weights in place. Shared counters hold the
global step and episode counts: a worker starts an update only while the run's
:class:`~rlgrad.loop.Budget` is not spent, collects at most the episodes left when it starts,
and adds its own after it (so workers updating at the same time may together pass
``total_episodes``). Every ``STATS_EVERY`` seconds a worker pipes its
:class:`~rlgrad.stats.UpdateStats` to the launcher.

In the launcher, :class:`HogwildLearner` stands in for a learner: its ``update`` returns the
workers' reports, ``eval_policy`` a snapshot of the shared weights (the workers go on while it is
evaluated), so the :class:`~rlgrad.trainer.Trainer` logs, evaluates, checkpoints and handles
signals exactly as for one process. Runs are not reproducible: the interleaving of the workers'
updates depends on timing.
"""

from __future__ import annotations

import contextlib
import copy
import logging
import signal
import time
from pathlib import Path

import torch
import torch.multiprocessing as mp

from rlgrad import checkpoint
from rlgrad.build import (
    build_agent,
    build_lr_schedule,
    build_optimizer,
    build_policy,
    resolve_device,
    seed_everything,
    torch_threads,
)
from rlgrad.config.schema import TrainConfig
from rlgrad.envs import env_spaces
from rlgrad.errors import STOP_SIGNALS, ConfigError, RunInterrupted, WorkerFailed
from rlgrad.learner import Learner
from rlgrad.loop import Budget
from rlgrad.parallel.workers import FAILURE_GRACE, READY, WorkerGroup, WorkerLink, other_threads, start_method
from rlgrad.stats import UpdateStats
from rlgrad.trainer import Trainer

log = logging.getLogger("rlgrad")

STATS_EVERY = 0.1  # s between a worker's reports to the launcher
POLL_EVERY = 0.2  # s the launcher waits for reports before it looks again


def _worker(rank: int, nprocs: int, link: WorkerLink, config: TrainConfig, policy, optimizer_state: list,
            global_steps, global_episodes, stop_event) -> None:
    """One Hogwild worker: its own envs, actions and gradients; the shared weights and optimizer state."""
    stopping: list[int] = []
    for signum in STOP_SIGNALS:
        signal.signal(signum, lambda s, _f: stopping.append(s))
    torch.set_num_threads(torch_threads(config))
    agent = build_agent(config, rank, torch.device("cpu"), policy=policy)
    try:
        optimizer = build_optimizer(config.algo, policy.parameters(), state=optimizer_state)
        # The normalization statistics are shared too: one worker at a time adds to them.
        learner = Learner(agent, optimizer, config.algo.max_grad_norm, rank=rank, lr_at=build_lr_schedule(config),
                          stats_lock=global_steps.get_lock())
        link.send(READY)
        report, last = UpdateStats(), time.monotonic()
        budget = Budget.of(config)
        while not stop_event.is_set() and not stopping and not budget.spent(global_steps.value, global_episodes.value):
            stats = learner.update(at_step=global_steps.value,
                                   episodes_left=budget.episodes_left(global_episodes.value))
            with global_steps.get_lock():  # the one lock of both counters
                global_steps.value += stats.steps
                global_episodes.value += len(stats.returns)
            report.add(stats)
            if time.monotonic() - last >= STATS_EVERY:
                link.send(report)
                report, last = UpdateStats(), time.monotonic()
        link.send(report)
    finally:
        agent.close()
    if stopping and not stop_event.is_set():
        raise RunInterrupted(stopping[0])  # signalled directly, not told to stop by the launcher


class HogwildLearner:
    """The launcher's side of an async run, behind the learner interface the Trainer drives."""

    restores_envs = False  # every resumed worker starts new episodes: its envs are not in the checkpoint

    def __init__(self, config: TrainConfig):
        if resolve_device(config.device).type != "cpu":
            raise ConfigError("parallel=async shares the model in CPU memory: use device=cpu, "
                              "or parallel=sync for GPUs")
        self.config = config
        self.workers = config.parallel.workers
        observation_space, action_space = env_spaces(config.env)
        self.spaces = checkpoint.spaces_entry(observation_space, action_space)
        seed_everything(config.seed)
        self.policy = build_policy(config.model, observation_space, action_space, config.algo)
        self.policy.share_memory()
        self.optimizer = build_optimizer(config.algo, self.policy.parameters())
        method = start_method(config.parallel.start_method, "cpu", torch_threads(config),
                              other_threads(trackers=config.logger.mlflow or config.logger.wandb))
        ctx = mp.get_context(method)
        self.global_steps = ctx.Value("q", 0)
        self.global_episodes = ctx.Value("q", 0)  # changed under global_steps' lock, with it
        self.budget = Budget.of(config)
        self.stop_event = ctx.Event()
        self.group = WorkerGroup(_worker, (config, self.policy, self.optimizer.share_memory(), self.global_steps,
                                           self.global_episodes, self.stop_event), self.workers,
                                 label="async worker", method=method)
        self.reported = 0  # steps the reports have counted so far
        self.waiting = UpdateStats()  # reports that came while the workers were starting

    def start(self) -> None:
        """Start the workers (after a resume has loaded the shared state) and wait until they learn."""
        self.group.start()
        ready = 0
        while ready < self.workers:
            for _, message in self.group.poll(POLL_EVERY):
                if message == READY:
                    ready += 1
                elif isinstance(message, UpdateStats):
                    self.waiting.add(message)

    def update(self, at_step: int = 0, stop: bool = False, episodes_left: int | None = None) -> UpdateStats:
        """The reports that have come since the last call (at least one, unless the run must stop);
        the workers keep to the budget themselves, through the shared counters."""
        stats, self.waiting = self.waiting, UpdateStats()
        while not (stats.updates or stop):
            for _, message in self.group.poll(POLL_EVERY):
                if isinstance(message, UpdateStats):
                    stats.add(message)
            if not stats.updates and not self.group.alive():  # every worker has stopped and reported
                if not self.budget.spent(self.global_steps.value, self.global_episodes.value):
                    log.warning("every worker stopped before the budget was spent: ending the run as interrupted")
                    stop = True
                else:  # done: count what no report carried, never wait for reports that cannot come
                    stats.steps += max(0, self.global_steps.value - self.reported - stats.steps)
                    break
        stats.stop = stats.stop or stop
        self.reported += stats.steps
        return stats

    def eval_policy(self) -> torch.nn.Module:
        """A copy of the shared weights: the workers keep changing the originals."""
        return copy.deepcopy(self.policy)

    def stop(self) -> UpdateStats:
        """The workers finish their update and report; failures after the end do not matter."""
        leftovers = UpdateStats()
        if self.stop_event.is_set() or not self.group.procs:
            return leftovers
        self.stop_event.set()
        with contextlib.suppress(WorkerFailed, ConfigError):
            for _, message in self.group.join(timeout=FAILURE_GRACE):
                if isinstance(message, UpdateStats):
                    leftovers.add(message)
        self.reported += leftovers.steps
        return leftovers

    def state_dict(self) -> dict:
        return {"model": self.policy.state_dict(), "optimizer": self.optimizer.state_dict(),
                "rng": checkpoint.rng_state(), "collector": None, "env_state": None, "spaces": self.spaces}

    def load_state_dict(self, payload: dict) -> bool:
        """Weights and optimizer state are copied into the shared tensors; the workers' envs start anew."""
        self.policy.load_state_dict(payload["model"])
        self.optimizer.load_state_dict(payload["optimizer"])
        checkpoint.set_rng_state(payload["rng"])
        self.global_steps.value = self.reported = int(payload["counters"]["env_steps"])
        self.global_episodes.value = int(payload["counters"]["episodes"])
        return False

    def close(self) -> None:
        self.stop()
        self.group.close()


def launch(config: TrainConfig, run_dir: Path, resume_payload: dict | None = None) -> dict:
    learner = HogwildLearner(config)
    try:
        return Trainer(config, run_dir, learner).run(resume_payload)
    finally:
        learner.close()
