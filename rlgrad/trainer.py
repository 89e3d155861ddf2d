"""The training loop, the same for every algorithm and every process layout.

``update -> log -> evaluate -> checkpoint`` until the budget is spent, the evaluation reaches
``stop_return`` or a signal arrives; then the summary. The loop drives a *learner* (one process's
:class:`~rlgrad.learner.Learner`, or the Hogwild launcher's stand-in for its workers) and a
*world* (who writes the run directory, how rank 0's decisions reach the other ranks); it knows
nothing of processes beyond that.
"""

from __future__ import annotations

import logging
import signal
import time
from collections import deque
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from rlgrad import rundir
from rlgrad.build import (
    build_agent,
    build_lr_schedule,
    build_optimizer,
    describe_scaled_lr,
    eval_seed,
    resolve_device,
    scaled_lr,
    torch_threads,
)
from rlgrad.checkpoint import CheckpointRotation, continue_command
from rlgrad.checkpoint import load as load_checkpoint
from rlgrad.config.schema import TrainConfig, to_container
from rlgrad.config.validate import resolve_stop_return
from rlgrad.errors import CheckpointError, RunInterrupted, TrainingFailed
from rlgrad.learner import Learner
from rlgrad.loop import Budget, Counters, Schedule, SignalWatch
from rlgrad.progress import Progress
from rlgrad.rundir import RunLog
from rlgrad.sinks import Sinks, build_sinks
from rlgrad.stats import UpdateStats
from rlgrad.world import LocalWorld, World

if TYPE_CHECKING:
    from rlgrad.evaluation import Evaluator

log = logging.getLogger("rlgrad")


class Trainer:
    def __init__(self, config: TrainConfig, run_dir: Path, learner, world: World | None = None, on_summary=None):
        """``on_summary(summary)`` is called once rank 0 has written ``summary.json`` (a parallel
        run's launcher learns the outcome that way, whether the run ended well or not)."""
        self.config = config
        self.config_dict = to_container(config)  # what every checkpoint stores
        self.run_dir = Path(run_dir)
        self.learner = learner
        self.world = world or LocalWorld()
        self.is_main = self.world.is_main
        self.stop_return = resolve_stop_return(config)
        self.budget = Budget.of(config)
        self.device = resolve_device(config.device)
        self.counters = Counters()
        self.pending = UpdateStats()  # since the last metrics.csv row
        self.recent_returns: deque = deque(maxlen=100)  # the progress display's running mean
        # Rank 0 alone touches the run directory (its rotation also clears temp files of a killed writer).
        self.checkpoints = (CheckpointRotation(self.run_dir / rundir.CHECKPOINTS, config.checkpoint.keep)
                            if self.is_main else None)
        self.on_summary = on_summary
        self.evaluator: Evaluator | None = None  # built at the first evaluation
        self.evaluated = None  # the policy the last evaluation saw
        self.sinks: Sinks | None = None
        self.progress: Progress | None = None
        self.started = time.monotonic()
        self.start_steps = 0
        self.saved_sinks: dict = {}  # the sinks' state in the checkpoint a resumed run starts from
        self.run_log: RunLog | None = None  # train.log (rank 0)

    def note(self, message: str) -> None:
        """A line of the run's own log (train.log)."""
        if self.run_log is not None:
            self.run_log.info(message)

    # ---- state -------------------------------------------------------------------------------
    def payload(self, policy: torch.nn.Module | None = None, ranks: list[dict] | None = None) -> dict:
        """A checkpoint of the run; ``policy``: weights to save instead of the learner's own;
        ``ranks``: the other ranks' own states (:meth:`rank_states`), for a checkpoint to resume from."""
        payload = {
            **self.learner.state_dict(),
            "counters": asdict(self.counters) | {"wall_seconds": self.wall_seconds()},
            "pending": self.pending.to_dict(),
            "config": self.config_dict,
            "sinks": self.sinks.state() if self.sinks is not None else {},
        }
        if ranks is not None and self.world.size > 1:
            payload["rank_states"] = ranks
        if policy is not None and policy is not self.learner.policy:
            payload["model"] = policy.state_dict()
        return payload

    def rank_states(self) -> list[dict] | None:
        """Ranks 1.. own states (RNG, envs, collector, algorithm) on rank 0, None on the others.
        Every rank calls it at the same point: in a parallel run it is a collective."""
        if self.world.size == 1:
            return []
        states = self.world.gather(self.learner.rank_state())
        return None if states is None else states[1:]

    def load_state_dict(self, payload: dict) -> None:
        restored = self.learner.load_state_dict(payload)
        if not restored and self.learner.restores_envs:
            log.warning("the state of env '%s' (%s) was not restored: the training envs start new episodes",
                        self.config.env.id, self.config.env.vectorization)
        self.counters = Counters(**payload["counters"])
        self.pending = UpdateStats.from_dict(payload["pending"])
        self.saved_sinks = payload.get("sinks") or {}

    def elapsed(self) -> float:
        """Seconds this process has trained; a wait for a tracker's start is not training."""
        return time.monotonic() - self.started - (self.sinks.waited if self.sinks is not None else 0.0)

    def wall_seconds(self) -> float:
        return self.counters.wall_seconds + self.elapsed()

    def sps(self) -> float:
        elapsed = self.elapsed()
        return (self.counters.env_steps - self.start_steps) / elapsed if elapsed > 0 else 0.0

    # ---- loop --------------------------------------------------------------------------------
    def run(self, resume_payload: dict | None = None) -> dict:
        cfg = self.config
        if resume_payload is not None:
            self.load_state_dict(resume_payload)
        step = self.counters.env_steps
        self.schedule = Schedule({"log": cfg.log_every_steps, "eval": cfg.eval.every_steps,
                                  "checkpoint": cfg.checkpoint.every_steps}, step)
        if self.is_main:
            self.run_log = RunLog(self.run_dir)  # first: the trackers say in it what they resolved
            try:
                self.sinks = build_sinks(cfg, self.run_dir, step if resume_payload is not None else None,
                                         self.saved_sinks)
            except BaseException:  # a run refused here (a tracker not installed) keeps no log handler open
                self.run_log.close()
                self.run_log = None
                raise
            self.progress = Progress(cfg.total_steps, cfg.progress, total_episodes=cfg.total_episodes)
            start = f"resumed at step {step:,}" if resume_payload is not None else "started"
            scaling = describe_scaled_lr(cfg, self.learner.workers)
            self.note(f"{start}: {cfg.algo.name} on {cfg.env.id} ({cfg.env.vectorization}, {cfg.env.num_envs} envs "
                      f"x {self.learner.workers} process(es)), seed {cfg.seed}, until {self.budget.describe()}"
                      + (f", {scaling}" if scaling else ""))
        status, error, failure = "completed", None, None
        with SignalWatch() as signals:
            try:
                self.learner.start()
                if self.sinks is not None:  # the trackers start in the background, after the workers' fork
                    self.sinks.start()
                self.started, self.start_steps = time.monotonic(), self.counters.env_steps
                while not self.budget.spent(self.counters.env_steps, self.counters.episodes):
                    stats = self.learner.update(at_step=self.counters.env_steps, stop=signals.received is not None,
                                                episodes_left=self.budget.episodes_left(self.counters.episodes))
                    self.record(stats)
                    step = self.counters.env_steps
                    if self.is_main and self.schedule.due("log", step):
                        self.log_row()
                    if self.schedule.due("eval", step) and self.evaluate():
                        status = "solved"
                        break
                    if self.schedule.due("checkpoint", step):
                        ranks = self.rank_states()
                        if self.is_main:
                            assert self.checkpoints is not None  # rank 0 has them
                            self.checkpoints.save_periodic(step, self.payload(ranks=ranks))
                            self.note(f"checkpoint at step {step:,}")
                    if stats.stop:
                        status = "interrupted"
                        break
                else:
                    if self.counters.last_eval_step != self.counters.env_steps and self.evaluate():
                        status = "solved"
                if self.sinks is not None:  # a tracker that could not start fails a strict run here, summary and all
                    self.sinks.ready()
            except TrainingFailed as exc:
                status, error, failure = "failed", str(exc), exc
            except BaseException as exc:
                # A crash, a full disk or a second Ctrl-C: record it, keep the checkpoints as they are.
                if isinstance(exc, KeyboardInterrupt):
                    status, error = "interrupted", "stopped at once by a second SIGINT; the last checkpoint is kept"
                else:
                    status, error = "failed", f"{type(exc).__name__}: {exc}"
                try:
                    self.finish(status, error, save=False)
                except Exception as finish_exc:  # the disk may be what failed: do not hide the first error
                    log.error("could not write the summary: %s", finish_exc)
                raise
            finally:
                if self.evaluator is not None:
                    self.evaluator.close()
            summary = self.finish(status, error, save=status != "failed")
        if status == "interrupted":  # the run directory is rank 0's (a torchrun rank > 0 has a scratch one)
            raise RunInterrupted(signals.received or signal.SIGINT, self.run_dir if self.is_main else None,
                                 self.counters.env_steps)
        if failure is not None:
            raise failure
        return summary

    def record(self, stats: UpdateStats) -> None:
        """Count an update's steps and episodes, keep them for the next row, show progress."""
        c = self.counters
        c.env_steps += stats.steps
        c.episodes += len(stats.returns)
        c.updates += stats.updates
        self.pending.add(stats)
        self.recent_returns.extend(stats.returns)
        if self.sinks is not None and stats.returns:
            first = c.episodes - len(stats.returns) + 1
            self.sinks.log_episodes([
                {"step": c.env_steps, "episode": first + i, "return": r, "length": n, "worker": w}
                for i, (r, n, w) in enumerate(zip(stats.returns, stats.lengths, stats.workers, strict=True))])
        self.show_progress()

    def show_progress(self, force: bool = False) -> None:
        if self.progress is not None:
            c = self.counters
            recent = float(np.mean(self.recent_returns)) if self.recent_returns else float("nan")
            self.progress.update(c.env_steps, c.episodes, recent, self.sps(), c.final_eval_return, force=force)

    def log_row(self) -> None:
        pending = self.pending
        row = {
            "step": self.counters.env_steps,
            "episode": self.counters.episodes,
            "update": self.counters.updates,
            "episode_return": float(np.mean(pending.returns)) if pending.returns else None,
            "episode_length": float(np.mean(pending.lengths)) if pending.lengths else None,
            **pending.mean_terms(),
            "sps": self.sps(),
            "wall_seconds": self.wall_seconds(),
        }
        assert self.sinks is not None  # rank 0 (the one that logs rows) has them
        self.sinks.log_row(row)
        ret = "-" if row["episode_return"] is None else f"{row['episode_return']:.2f}"
        self.note(f"step {row['step']:,}: episode return {ret} over {len(pending.returns)} episode(s), "
                  + ", ".join(f"{k} {v:.4g}" for k, v in pending.mean_terms().items()) + f", {row['sps']:,.0f} steps/s")
        self.pending = UpdateStats()

    def evaluate(self) -> bool:
        """Evaluate on rank 0 and tell every rank whether the run is solved."""
        c = self.counters
        c.last_eval_step = c.env_steps
        solved = False
        if self.is_main:
            eval_start = time.monotonic()
            policy = self.learner.eval_policy()
            if self.evaluator is None:
                from rlgrad.evaluation import Evaluator

                self.evaluator = Evaluator(self.config.env, self.config.eval.episodes, self.device)
            result = self.evaluator.evaluate(policy, self.config.eval.deterministic,
                                             eval_seed(self.config.seed, c.evaluations))
            c.eval_seconds += time.monotonic() - eval_start
            c.final_eval_return, c.final_eval_std, c.final_eval_length = result.mean, result.std, result.length_mean
            self.evaluated = policy
            assert self.sinks is not None and self.checkpoints is not None  # rank 0 has them
            self.sinks.log_eval({"step": c.env_steps, "return_mean": result.mean, "return_std": result.std,
                                 "episodes": len(result.returns), "length_mean": result.length_mean,
                                 "episode": c.episodes})
            best = c.best_eval_return is None or result.mean > c.best_eval_return
            self.note(f"evaluation at step {c.env_steps:,}: {result.mean:.2f} ± {result.std:.2f} over "
                      f"{len(result.returns)} episodes of mean length {result.length_mean:.1f}"
                      + (" (best so far: checkpoints/best.pt)" if best else ""))
            if best:
                c.best_eval_return = result.mean
                self.checkpoints.save_best(self.payload(policy))
            solved = self.stop_return is not None and result.mean >= self.stop_return
            if solved and c.solved_at_step is None:
                c.solved_at_step, c.solved_at_episode, c.solved_at_seconds = c.env_steps, c.episodes, self.wall_seconds()
            self.show_progress(force=True)  # the bar's eval field: this evaluation, not the one before
        c.evaluations += 1
        return self.world.broadcast_flag(solved)

    def summary(self, status: str, error: str | None) -> dict:
        c = self.counters
        wall = self.wall_seconds()
        return {
            "status": status,
            "algo": self.config.algo.name,
            "env": self.config.env.id,
            "seed": self.config.seed,
            "env_steps": c.env_steps,
            "episodes": c.episodes,
            "updates": c.updates,
            "wall_seconds": round(wall, 3),
            "final_eval_return": c.final_eval_return,
            "final_eval_std": c.final_eval_std,
            "final_eval_length": c.final_eval_length,
            "best_eval_return": c.best_eval_return,
            "stop_return": self.stop_return,
            "solved_at_step": c.solved_at_step,
            "solved_at_episode": c.solved_at_episode,
            "solved_at_seconds": None if c.solved_at_seconds is None else round(c.solved_at_seconds, 3),
            "sps": round(c.env_steps / max(wall, 1e-9), 1),
            "train_sps": round(c.env_steps / max(wall - c.eval_seconds, 1e-9), 1),
            "workers": self.learner.workers,
            "error": error,
            "continue_with": None,  # an interrupted run: the command that continues it
        }

    def continue_command(self, payload: dict | None) -> str | None:
        """The command that continues this run from ``payload`` (None: from ``last.pt``, if any)."""
        if payload is None:  # stopped at once (a second Ctrl-C): the last checkpoint on disk
            try:
                payload = load_checkpoint(rundir.checkpoint_path(self.run_dir))
            except CheckpointError:
                return None
        return continue_command(self.run_dir.absolute(), payload)

    def finish(self, status: str, error: str | None, save: bool) -> dict:
        """Stop the learner, write the last row, checkpoint and summary; returns the summary."""
        self.record(self.learner.stop())
        if status == "solved" and self.evaluated is not None and self.evaluated is not self.learner.policy:
            self.learner.policy.load_state_dict(self.evaluated.state_dict())  # the weights that solved it
        summary = self.summary(status, error)
        ranks = self.rank_states() if save else None  # every rank is here when a checkpoint is saved
        if not self.is_main:
            return summary
        if self.pending.updates and status in rundir.FINISHED:
            # An interrupted run keeps its partial row in the checkpoint: resuming completes it.
            self.log_row()
        payload = None
        if save:
            payload = self.payload(ranks=ranks)
            assert self.checkpoints is not None  # rank 0 has them
            self.checkpoints.save_last(payload)
        if status == "interrupted":
            summary["continue_with"] = self.continue_command(payload)
        try:
            if self.sinks is not None:
                try:
                    self.sinks.finish(self.config, summary)
                finally:
                    self.sinks.close()
            rundir.write_summary(self.run_dir, summary)
            self.note(f"{status} at step {summary['env_steps']:,} after {summary['wall_seconds']:.1f} s"
                      + (f": {error}" if error else ""))
        finally:  # also when a strict tracker or a full disk fails here: no handler outlives the run
            if self.progress is not None:
                self.progress.close()
            if self.run_log is not None:
                self.run_log.close()
                self.run_log = None
        if self.on_summary is not None:
            self.on_summary(summary)
        return summary


def build_trainer(config: TrainConfig, run_dir: Path, world: World | None = None, on_summary=None) -> Trainer:
    """This process's learner (its agent, optimizer and world) under a trainer for ``run_dir``."""
    world = world or LocalWorld()
    torch.set_num_threads(torch_threads(config))
    agent = build_agent(config, world.rank, resolve_device(config.device))
    lr = scaled_lr(config, world.size)
    learner = Learner(agent, build_optimizer(config.algo, agent.policy.parameters(), lr=lr), config.algo.max_grad_norm,
                      world, world.rank, lr_at=build_lr_schedule(config, lr))
    return Trainer(config, run_dir, learner, world, on_summary)


def train_rank(config: TrainConfig, run_dir: Path, world: World | None = None,
               resume_payload: dict | None = None, on_summary=None) -> dict:
    """Build this process's trainer and run it into ``run_dir``; returns the summary."""
    trainer = build_trainer(config, run_dir, world, on_summary)
    try:
        return trainer.run(resume_payload)
    finally:
        trainer.learner.close()
