"""``train(cfg) -> summary``: seed, build, then loop collect -> update -> log -> evaluate -> checkpoint.

The loop is the same for every algorithm; an algorithm only supplies ``collect`` and ``losses``
(see :mod:`rlgrad.algos`). A :class:`~rlgrad.distributed.World` decides who writes the run
directory and how gradients and episode statistics are combined across processes.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import random
import signal
import sys
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig

from rlgrad import checkpoint
from rlgrad.algos import make_algorithm
from rlgrad.config import DA2CConfig, TrainConfig, load_config, resolve_stop_return, to_container
from rlgrad.envs import make_vec_env
from rlgrad.envs.state import get_env_state, set_env_state
from rlgrad.errors import ConfigError, TrainingDiverged
from rlgrad.evaluation import Evaluator
from rlgrad.metrics import MetricSink, Progress
from rlgrad.policies import PolicyNetwork
from rlgrad.rollout import Collector

log = logging.getLogger("rlgrad")

SUMMARY_FILE = "summary.json"
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}


class RunInterrupted(BaseException):
    """SIGINT / SIGTERM: the run saved a checkpoint and its summary; the CLI exits 130 / 143.

    A BaseException so that Hydra's launchers do not swallow it and go on with the next job.
    """

    def __init__(self, signum: int):
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.exit_code = EXIT_CODES.get(signum, 1)


@dataclass
class Counters:
    env_steps: int = 0
    episodes: int = 0
    updates: int = 0
    evaluations: int = 0
    last_eval_step: int = -1
    wall_seconds: float = 0.0  # spent before this process started (resumed runs)
    eval_seconds: float = 0.0
    best_eval_return: float | None = None
    final_eval_return: float | None = None
    final_eval_std: float | None = None
    solved_at_step: int | None = None
    solved_at_episode: int | None = None
    solved_at_seconds: float | None = None


@dataclass
class Pending:
    """What has accumulated since the last metrics.csv row."""

    returns: list = field(default_factory=list)
    lengths: list = field(default_factory=list)
    terms: dict = field(default_factory=dict)
    updates: int = 0


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda but torch sees no CUDA device: use device=cpu or device=auto")
    return torch.device(name)


def build_optimizer(cfg, params):
    # foreach: one batched kernel per step instead of a Python loop over parameters (small nets).
    if cfg.optimizer == "rmsprop":
        # Stable-Baselines3's A2C settings (alpha 0.99, eps 1e-5).
        return torch.optim.RMSprop(params, lr=cfg.lr, alpha=0.99, eps=1e-5, foreach=True)
    return torch.optim.Adam(params, lr=cfg.lr, foreach=True)


def write_summary(run_dir: Path, summary: dict) -> None:
    text = json.dumps(summary, indent=2, sort_keys=False) + "\n"
    checkpoint.atomic_write(Path(run_dir) / SUMMARY_FILE, lambda f: f.write(text.encode()))


def failed_summary(run_dir: Path, cfg_like: dict, error: str) -> dict:
    """The summary of a run that never started (bad config): marks the directory as no real run."""
    algo = (cfg_like.get("algo") or {}).get("name")
    env = (cfg_like.get("env") or {}).get("id")
    summary = {
        "status": "failed", "algo": algo, "env": env, "seed": cfg_like.get("seed"),
        "env_steps": 0, "episodes": 0, "wall_seconds": 0.0, "final_eval_return": None,
        "best_eval_return": None, "solved_at_step": None, "error": error,
    }
    write_summary(run_dir, summary)
    return summary


class Trainer:
    def __init__(self, config: TrainConfig, run_dir: Path, world=None):
        from rlgrad.distributed import LocalWorld

        self.config = config
        self.run_dir = Path(run_dir)
        self.world = world or LocalWorld()
        self.is_main = self.world.is_main
        self.device = resolve_device(config.device)
        torch.set_num_threads(config.torch_threads)
        self.stop_return = resolve_stop_return(config)

        seed_everything(config.seed)  # same init on every rank
        env_seed = config.seed + self.world.rank * config.env.num_envs
        self.envs = make_vec_env(config.env, config.env.num_envs)
        self.policy = PolicyNetwork(self.envs.single_observation_space, self.envs.single_action_space, config.model)
        self.policy.to(self.device)
        self.parameters = list(self.policy.parameters())
        self.optimizer = build_optimizer(config.algo, self.parameters)
        self.collector = Collector(self.envs, self.policy, env_seed, self.device)
        if self.world.rank:  # identical initial weights, but each worker samples its own actions
            torch.manual_seed(config.seed + 7919 * self.world.rank)
        self.algorithm = make_algorithm(config.algo, self.policy, self.collector)
        self.evaluator = Evaluator(config.env, config.eval.episodes, config.seed, self.device) if self.is_main else None
        self.counters = Counters()
        self.pending = Pending()
        self.sink: MetricSink | None = None
        self.progress: Progress | None = None
        self.signal_received: int | None = None
        self.recent_returns: deque = deque(maxlen=100)  # the progress display's running mean
        self.started = time.monotonic()

    # ---- state -------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "model": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "counters": asdict(self.counters) | {"wall_seconds": self.wall_seconds()},
            "pending": {
                "returns": list(self.pending.returns), "lengths": list(self.pending.lengths),
                "terms": dict(self.pending.terms), "updates": self.pending.updates,
            },
            "rng": checkpoint.rng_state(),
            "collector": self.collector.state_dict(),
            "env_state": get_env_state(self.envs),
            "config": to_container(self.config),
            "spaces": {
                "observation": str(self.envs.single_observation_space),
                "action": str(self.envs.single_action_space),
            },
        }

    def load_state_dict(self, payload: dict) -> None:
        self.policy.load_state_dict(payload["model"])
        self.optimizer.load_state_dict(payload["optimizer"])
        self.counters = Counters(**payload["counters"])
        self.pending = Pending(**payload["pending"])
        checkpoint.set_rng_state(payload["rng"])
        restored = set_env_state(self.envs, payload.get("env_state"))
        self.collector.load_state_dict(payload["collector"], env_restored=restored)
        if payload.get("env_state") is not None and not restored:
            log.warning("env '%s' state cannot be saved: resumed episodes restart from a reset", self.config.env.id)

    def wall_seconds(self) -> float:
        return self.counters.wall_seconds + (time.monotonic() - self.started)

    # ---- loop --------------------------------------------------------------------------------
    def run(self, resume_payload: dict | None = None) -> dict:
        cfg = self.config
        if resume_payload is not None:
            self.load_state_dict(resume_payload)
        # Derived from the step count, not saved: a resumed run may have been given a new schedule.
        self.intervals = {"log": cfg.log_every_steps, "eval": cfg.eval.every_steps,
                          "checkpoint": cfg.checkpoint.every_steps}
        self.next_step = {}
        for name in self.intervals:
            self._advance(name)
        if self.is_main:
            resume_step = self.counters.env_steps if resume_payload is not None else None
            self.sink = MetricSink(self.run_dir, resume_step=resume_step)
            self.progress = Progress(cfg.total_steps, cfg.progress, start_step=self.counters.env_steps)
        status, error, failure = "completed", None, None
        self._start_steps = self.counters.env_steps
        previous_handlers = self._install_signal_handlers()
        try:
            while self.counters.env_steps < cfg.total_steps:
                self._update()
                if self.is_main and self._due("log"):
                    self._log_row()
                if self._due("eval") and self._evaluate():
                    status = "solved"
                    break
                if self._due("checkpoint"):
                    self._advance("checkpoint")
                    self._save_checkpoint(periodic=True)
                if self.world.any(self.signal_received is not None):
                    status = "interrupted"
                    break
            else:
                if self.counters.last_eval_step != self.counters.env_steps and self._evaluate(final=True):
                    status = "solved"
        except TrainingDiverged as exc:
            status, error, failure = "failed", str(exc), exc
        except BaseException as exc:
            # A crash, a full disk or a second Ctrl-C: record it, keep the checkpoints as they are.
            if isinstance(exc, KeyboardInterrupt):
                status, error = "interrupted", "stopped at once by a second SIGINT; the last checkpoint is kept"
            else:
                status, error = "failed", f"{type(exc).__name__}: {exc}"
            try:
                self._finish(status, error, save=False)
            except Exception as finish_exc:  # the disk may be what failed: do not hide the first error
                log.error("could not write the summary: %s", finish_exc)
            raise
        finally:
            self._restore_signal_handlers(previous_handlers)
        summary = self._finish(status, error, save=status != "failed")
        if status == "interrupted":
            raise RunInterrupted(self.signal_received or signal.SIGINT)
        if failure is not None:
            raise failure
        return summary

    def _advance(self, name: str) -> None:
        """Schedule ``name`` (log, eval, checkpoint) at the next multiple of its interval."""
        every = self.intervals[name]
        self.next_step[name] = (self.counters.env_steps // every + 1) * every if every else None

    def _due(self, name: str) -> bool:
        return self.next_step[name] is not None and self.counters.env_steps >= self.next_step[name]

    def _update(self) -> None:
        cfg = self.config
        batch = self.algorithm.collect()
        terms = self.algorithm.losses(batch)
        loss = terms.pop("loss")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.world.sync_gradients(self.policy)
        max_norm = cfg.algo.max_grad_norm if cfg.algo.max_grad_norm is not None else float("inf")
        grad_norm = torch.nn.utils.clip_grad_norm_(self.parameters, max_norm, foreach=True)
        values = {"loss": float(loss.detach()), **{k: float(v) for k, v in terms.items()}, "grad_norm": float(grad_norm)}
        for name, value in values.items():
            if not math.isfinite(value) and name != "explained_variance":
                raise TrainingDiverged(
                    f"losses/{name} became {value} at step {self.counters.env_steps} (update {self.counters.updates + 1}): "
                    "lower algo.lr or set algo.max_grad_norm; the last good checkpoint is kept"
                )
        self.optimizer.step()
        steps, returns, lengths = self.world.gather_episodes(batch.steps, batch.episodes.returns, batch.episodes.lengths)
        self.counters.env_steps += steps
        self.counters.episodes += len(returns)
        self.counters.updates += 1
        self.pending.returns.extend(returns)
        self.pending.lengths.extend(lengths)
        self.pending.updates += 1
        for name, value in values.items():
            self.pending.terms[name] = self.pending.terms.get(name, 0.0) + value
        self.recent_returns.extend(returns)
        if self.progress is not None:
            recent = float(np.mean(self.recent_returns)) if self.recent_returns else float("nan")
            self.progress.update(self.counters.env_steps, self.counters.episodes, recent,
                                 self._sps(), self.counters.final_eval_return)

    def _sps(self) -> float:
        elapsed = time.monotonic() - self.started
        steps = self.counters.env_steps - self._start_steps
        return steps / elapsed if elapsed > 0 else 0.0

    def _log_row(self) -> None:
        self._advance("log")
        pending = self.pending
        row = {
            "step": self.counters.env_steps,
            "episode": self.counters.episodes,
            "update": self.counters.updates,
            "episode_return": float(np.mean(pending.returns)) if pending.returns else None,
            "episode_length": float(np.mean(pending.lengths)) if pending.lengths else None,
        }
        for name, total in pending.terms.items():
            row[name] = total / max(pending.updates, 1)
        row["sps"] = self._sps()
        row["wall_seconds"] = self.wall_seconds()
        self.sink.log(row)
        self.pending = Pending()

    def _evaluate(self, final: bool = False) -> bool:
        """Evaluate on rank 0, tell every rank whether the run is solved."""
        if not final:
            self._advance("eval")
        solved = False
        self.counters.last_eval_step = self.counters.env_steps
        if self.is_main:
            eval_start = time.monotonic()
            result = self.evaluator.evaluate(self.policy, self.config.eval.deterministic, self.counters.evaluations)
            c = self.counters
            c.eval_seconds += time.monotonic() - eval_start
            c.evaluations += 1
            c.final_eval_return, c.final_eval_std = result.mean, result.std
            self.sink.log_eval(c.env_steps, result.mean, result.std, len(result.returns))
            if c.best_eval_return is None or result.mean > c.best_eval_return:
                c.best_eval_return = result.mean
                self._save(self.run_dir / "checkpoints" / "best.pt")
            solved = self.stop_return is not None and result.mean >= self.stop_return
            if solved and c.solved_at_step is None:
                c.solved_at_step, c.solved_at_episode, c.solved_at_seconds = c.env_steps, c.episodes, self.wall_seconds()
        else:
            self.counters.evaluations += 1
        return self.world.broadcast_flag(solved)

    def _save(self, path: Path) -> None:
        if self.is_main:
            checkpoint.save(path, self.state_dict())

    def _save_checkpoint(self, periodic: bool) -> None:
        if not self.is_main:
            return
        directory = self.run_dir / "checkpoints"
        last = directory / "last.pt"
        keep = self.config.checkpoint.keep
        if not (periodic and keep):
            self._save(last)
            return
        # The periodic file is written once; last.pt becomes a hard link to it, atomically.
        step_file = directory / f"step_{self.counters.env_steps}.pt"
        self._save(step_file)
        tmp = directory / ".last.pt.link"
        tmp.unlink(missing_ok=True)
        try:
            os.link(step_file, tmp)
            os.replace(tmp, last)
        except OSError:
            self._save(last)
        periodic_files = sorted(directory.glob("step_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
        for old in periodic_files[:-keep]:
            old.unlink(missing_ok=True)

    def summary(self, status: str, error: str | None) -> dict:
        c = self.counters
        return {
            "status": status,
            "algo": self.config.algo.name,
            "env": self.config.env.id,
            "seed": self.config.seed,
            "env_steps": c.env_steps,
            "episodes": c.episodes,
            "updates": c.updates,
            "wall_seconds": round(self.wall_seconds(), 3),
            "final_eval_return": c.final_eval_return,
            "final_eval_std": c.final_eval_std,
            "best_eval_return": c.best_eval_return,
            "stop_return": self.stop_return,
            "solved_at_step": c.solved_at_step,
            "solved_at_episode": c.solved_at_episode,
            "solved_at_seconds": None if c.solved_at_seconds is None else round(c.solved_at_seconds, 3),
            "sps": round(c.env_steps / max(self.wall_seconds(), 1e-9), 1),
            "train_sps": round(c.env_steps / max(self.wall_seconds() - c.eval_seconds, 1e-9), 1),
            "workers": self.world.size,
            "error": error,
        }

    def _finish(self, status: str, error: str | None, save: bool) -> dict:
        summary = self.summary(status, error)
        if not self.is_main:
            return summary
        if self.pending.updates and status in ("completed", "solved"):
            # An interrupted run keeps its partial row in the checkpoint: resuming completes it.
            self._log_row()
        if save:
            self._save_checkpoint(periodic=False)
        if self.sink is not None:
            cfg = self.config
            hparams = {"algo": cfg.algo.name, "env": cfg.env.id, "seed": cfg.seed, "total_steps": cfg.total_steps,
                       "env.num_envs": cfg.env.num_envs,
                       **{f"algo.{k}": v for k, v in asdict(cfg.algo).items() if k != "name"},
                       **{f"model.{k}": v for k, v in asdict(cfg.model).items() if k != "name"}}
            try:
                self.sink.log_hparams(hparams, {k: summary[k] for k in ("best_eval_return", "final_eval_return")
                                                if summary[k] is not None})
            finally:
                self.sink.close()
        if self.progress is not None:
            self.progress.close()
        write_summary(self.run_dir, summary)
        return summary

    # ---- signals -----------------------------------------------------------------------------
    def _install_signal_handlers(self):
        def handler(signum, _frame):
            if self.signal_received is not None and signum == signal.SIGINT:
                raise KeyboardInterrupt  # a second Ctrl-C: stop at once
            self.signal_received = signum
            log.warning("%s received: finishing the current update, then saving", signal.Signals(signum).name)

        previous = {}
        try:
            for signum in (signal.SIGINT, signal.SIGTERM):
                previous[signum] = signal.signal(signum, handler)
        except ValueError:  # not the main thread (some launchers): keep the default handlers
            return {}
        return previous

    def _restore_signal_handlers(self, previous) -> None:
        for signum, old in previous.items():
            signal.signal(signum, old)

    def close(self) -> None:
        self.envs.close()
        if self.evaluator is not None:
            self.evaluator.close()


def train(cfg: DictConfig | TrainConfig, run_dir: str | Path | None = None, world=None,
          resume_payload: dict | None = None) -> dict:
    """Train one run into ``run_dir`` (default: Hydra's output directory); returns the summary.

    With ``resume_payload`` (a checkpoint of this run) the run continues where it stopped.
    """
    config = cfg if isinstance(cfg, TrainConfig) else load_config(cfg)
    if run_dir is None:
        from hydra.core.hydra_config import HydraConfig

        run_dir = HydraConfig.get().runtime.output_dir
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    saved_config = run_dir / ".hydra" / "config.yaml"
    if not saved_config.exists():  # called without Hydra: keep the run directory complete
        from omegaconf import OmegaConf

        saved_config.parent.mkdir(exist_ok=True)
        OmegaConf.save(OmegaConf.create(to_container(config)), saved_config)
    if world is None and isinstance(config.algo, DA2CConfig):
        from rlgrad.distributed import train_da2c  # launches or joins the workers, each a Trainer

        return train_da2c(config, run_dir, resume_payload)
    trainer = Trainer(config, run_dir, world=world)
    try:
        return trainer.run(resume_payload)
    finally:
        trainer.close()


def _print_outcome(summary: dict, run_dir: Path) -> None:
    ret, std = summary["final_eval_return"], summary["final_eval_std"]
    with contextlib.suppress(ValueError):  # shown relative to the working directory when inside it
        run_dir = run_dir.resolve().relative_to(Path.cwd().resolve())
    outcome = f"{summary['status']}"
    if summary["solved_at_step"] is not None:
        outcome += f" at step {summary['solved_at_step']:,} ({summary['solved_at_seconds']:.1f} s)"
    print(f"run directory: {run_dir}")
    if ret is not None:
        print(f"final evaluation return: {ret:.2f} ± {std:.2f}  [{outcome}; {summary['env_steps']:,} steps, "
              f"{summary['wall_seconds']:.1f} s]")
    print(f"tensorboard --logdir {run_dir / 'tb'}")


def hydra_task(cfg: DictConfig):
    """The ``@hydra.main`` task: validate, train, print the outcome, return the sweep objective.

    User mistakes and diverged runs end here in one line and an exit code (2 and 1): raised as
    SystemExit, they pass through Hydra's job runner, which would otherwise print its own report.
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from rlgrad.errors import EXIT_FAILED, UserError, debugging, fail

    try:
        return _run_job(cfg)
    except (UserError, TrainingDiverged, OSError) as exc:
        if debugging():
            raise
        if HydraConfig.get().mode == RunMode.MULTIRUN:
            # One job of a sweep: report it and let Hydra mark it failed, so the others still run
            # (and Optuna records a failed trial); the CLI reports the first failure at the end.
            print(f"rlgrad: error: job {HydraConfig.get().job.num}: {_user_message(exc)}", file=sys.stderr, flush=True)
            raise
        fail(_user_message(exc), code=2 if isinstance(exc, UserError) else EXIT_FAILED)


def _user_message(exc: BaseException) -> str:
    """The one line a user sees for an error that ends a job."""
    if isinstance(exc, TrainingDiverged):
        return f"training failed: {exc}"
    if isinstance(exc, OSError):  # an unwritable output directory, a full disk
        where = f" ({exc.filename})" if exc.filename else ""
        return (f"cannot write the run directory{where}: {exc.strerror or exc}; "
                "free space or pick another hydra.run.dir; checkpoints already written are intact")
    return str(exc)


def _run_job(cfg: DictConfig):
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    payload = None
    if cfg.get("resume"):
        # Nothing is written on failure here: the directory holds the run being resumed.
        from rlgrad.resume import prepare_resume

        config, payload, run_dir = prepare_resume(cfg, list(hydra_cfg.overrides.task))
    else:
        try:
            config = load_config(cfg)
        except ConfigError as exc:
            failed_summary(run_dir, OmegaConf.to_container(cfg, resolve=False), str(exc))
            raise
    summary = train(config, run_dir, resume_payload=payload)
    _print_outcome(summary, run_dir)
    if config.optimized_metric is None:
        return summary
    value = summary[config.optimized_metric]
    if value is None and config.optimized_metric == "solved_at_step":
        value = config.total_steps  # unsolved within the budget counts as the whole budget
    return float(value) if value is not None else float("nan")
