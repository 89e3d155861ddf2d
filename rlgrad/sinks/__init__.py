"""Where a run's metrics go: the sinks named by ``logger=[csv,tensorboard,...]``, fanned out by :class:`Sinks`.

Every sink gets the same calls (``log_row``, ``log_eval``, ``log_episodes``, ``finish``) and uses
the same names: the ``metrics.csv`` columns, as TensorBoard tags (:func:`tag_for`) in every tracker,
and the ``eval.csv`` columns under ``eval/`` (:data:`EVAL_TAGS`).
Only rank 0 of a run has sinks. A resumed run passes each sink the step of its checkpoint (rows
and points past it are dropped, as the run writes them again) and the state the sink saved in
the checkpoint (a tracker's run id, so the run continues the same tracker run).

A tracker (MLflow, W&B) starts in a background thread while training begins (:class:`TrackerStart`):
importing MLflow, opening its store, creating the runs and ``wandb.init`` take seconds. What the run
logs before a tracker is up waits in order and is sent when it is; a checkpoint, and the end of
the run, wait for the start (every checkpoint records the tracker's run id). The start begins
once the run's workers exist, and a fork while it is under way waits for it (:func:`_before_fork`).

A tracker that fails, when it starts or later, gives one warning line and is dropped, and the run
goes on with the other sinks, unless ``logger.strict=true``. A tracker whose package is not
installed is a config error (the extra to install), found before training. The run's own files
(CSV, TensorBoard) are never dropped: a full disk is an error.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from pathlib import Path

from rlgrad.config.schema import to_container
from rlgrad.errors import ConfigError, TrainingFailed

log = logging.getLogger("rlgrad")

# metrics.csv column -> tag (CleanRL's namespaced tags); loss terms go under losses/.
TAGS = {
    "episode_return": "charts/episodic_return",
    "episode_length": "charts/episodic_length",
    "sps": "charts/sps",
    "episode": "charts/episodes",
    "lr": "charts/learning_rate",
}
NOT_LOGGED_AS_TAGS = ("step", "wall_seconds", "update")
# eval.csv columns that trackers and TensorBoard plot, as eval/<column>.
EVAL_TAGS = ("return_mean", "return_std", "length_mean")
WALL_COLUMNS = ("sps", "wall_seconds")  # the only metrics.csv columns that differ between identical runs
SINK_NAMES = ("csv", "tensorboard", "mlflow", "wandb")
SLOW_START = 3.0  # s the run waits for a tracker still starting before it says so on the console
TIMED = ("log_row", "log_eval")  # the calls a tracker stamps with the time they were made


def tag_for(column: str) -> str:
    return TAGS.get(column, f"losses/{column}")


def scalar_tags(row: dict) -> dict[str, float]:
    """A metrics.csv row as ``{tag: value}``: numbers only, finite only."""
    import math

    return {tag_for(k): float(v) for k, v in row.items()
            if k not in NOT_LOGGED_AS_TAGS and isinstance(v, (int, float)) and not isinstance(v, bool)
            and math.isfinite(v)}


class Sinks:
    """Every sink of the run behind one object; trackers that fail are dropped with a warning.
    ``starting``: the trackers to start in the background (:meth:`start`); until one is up, what
    is logged to it waits in its queue."""

    def __init__(self, sinks: list, strict: bool = False, starting: list[TrackerStart] | None = None):
        self.sinks = sinks
        self.strict = strict
        self.starting = list(starting or [])
        self.begun = False
        self.waited = 0.0  # s the run has waited for trackers to start: not training time

    def start(self) -> None:
        """Begin the trackers' start in the background (once; the trainer calls it when the run's
        workers exist, so that no fork copies a tracker halfway through its start)."""
        if not self.begun:
            self.begun = True
            for tracker in self.starting:
                tracker.begin()

    def ready(self) -> None:
        """Wait for the trackers still starting and send them what was logged meanwhile; one that
        could not start is a warning here, or with ``logger.strict=true`` the run's failure."""
        self._settle(wait=True)

    def _settle(self, wait: bool, strict: bool | None = None) -> None:
        """Take in the trackers that are up (``wait``: all of them, started now if need be) and
        send each its queue, in order."""
        strict = self.strict if strict is None else strict
        if wait:
            self.start()
        for tracker in list(self.starting):
            if wait and not tracker.done.is_set():
                waiting = time.monotonic()
                tracker.wait()
                self.waited += time.monotonic() - waiting
            elif not tracker.done.is_set():
                continue
            self.starting.remove(tracker)
            if tracker.error is not None:
                if strict:
                    raise TrainingFailed(f"logger {tracker.name} could not start ({first_line(tracker.error)}); "
                                         "logger.strict=true") from tracker.error
                log.warning("logger %s could not start and is left out of this run (%s); "
                            "logger.strict=true makes this an error", tracker.name, first_line(tracker.error))
                continue
            self.sinks.append(tracker.sink)
            queue, tracker.queue = tracker.queue, []
            for method, args, at in queue:
                if not self._call(tracker.sink, method, args, {"at": at} if method in TIMED else {}, strict):
                    break  # dropped: the rest of its queue goes with it

    def _call(self, sink, method: str, args: tuple, kwargs: dict | None = None, strict: bool | None = None) -> bool:
        """``sink.method(*args)``; False: a tracker that failed, dropped (or raised, if strict)."""
        try:
            getattr(sink, method)(*args, **(kwargs or {}))
            return True
        except Exception as exc:
            if not getattr(sink, "tracker", False):
                raise  # the run's own files: a full disk is the run's failure
            if self.strict if strict is None else strict:
                raise TrainingFailed(f"logger {sink.name} failed ({first_line(exc)}); logger.strict=true") from exc
            log.warning("logger %s failed and is dropped for the rest of the run (%s); "
                        "logger.strict=true makes this an error", sink.name, first_line(exc))
            self.sinks.remove(sink)
            with_close = getattr(sink, "close", None)
            if with_close is not None:
                try:
                    with_close()
                except Exception:  # noqa: BLE001 - it has failed already
                    pass
            return False

    def _each(self, method: str, *args) -> None:
        self._settle(wait=False)
        for sink in list(self.sinks):
            self._call(sink, method, args)
        if self.starting:
            now = time.time()
            for tracker in self.starting:
                tracker.queue.append((method, args, now))

    def log_row(self, row: dict) -> None:
        """One metrics.csv row (``step`` first)."""
        self._each("log_row", row)

    def log_eval(self, row: dict) -> None:
        """One eval.csv row: ``step``, ``return_mean``, ``return_std``, ``episodes`` (evaluated),
        ``length_mean``, ``episode`` (training episodes by then)."""
        self._each("log_eval", row)

    def log_episodes(self, rows: list[dict]) -> None:
        """Finished training episodes: ``step, episode, return, length, worker`` each."""
        if rows:
            self._each("log_episodes", rows)

    def finish(self, config, summary: dict) -> None:
        """The run's end: hyperparameters / params and the summary's values."""
        self._settle(wait=True)
        self._each("finish", config, summary)

    def state(self) -> dict:
        """What each sink needs to continue after a resume (saved in the checkpoint): it waits for
        the trackers still starting, whose run ids it holds."""
        self._settle(wait=True)
        return {sink.name: sink.state() for sink in self.sinks if hasattr(sink, "state")}

    def close(self) -> None:
        """Waits for the trackers still starting (a run that failed before ``finish``), sends them
        their queue and closes every sink; a tracker failing here is a warning: the run is over."""
        if self.begun:
            self._settle(wait=True, strict=False)
        self.starting = []
        for sink in self.sinks:
            sink.close()
        self.sinks = []


# The tracker starts under way in this process, waited for by a fork (_before_fork).
_STARTING: set[TrackerStart] = set()


class TrackerStart:
    """A tracker starting in a background thread: ``make()`` builds its sink (imports the library,
    reaches the store or server, creates the run). Once ``done`` is set, ``sink`` is the sink or
    ``error`` what stopped it; until then :class:`Sinks` queues the calls for it in ``queue``
    (``(method, args, time.time())``, in order). The thread touches nothing of the training
    thread's but the config it reads: no RNG, no torch op, no sink of the others."""

    def __init__(self, name: str, make):
        self.name = name
        self.make = make
        self.sink = None
        self.error: BaseException | None = None
        self.queue: list[tuple[str, tuple, float]] = []
        self.done = threading.Event()
        self.began = 0.0
        self.thread = threading.Thread(target=self._run, name=f"rlgrad {name} start", daemon=True)

    def begin(self) -> None:
        self.began = time.monotonic()
        _watch_forks()
        _STARTING.add(self)
        self.thread.start()

    def _run(self) -> None:
        try:
            self.sink = self.make()
        except BaseException as exc:  # noqa: BLE001 - handed to the training thread, which reports it
            self.error = exc
        finally:
            self.done.set()
            _STARTING.discard(self)

    def wait(self) -> None:
        """Until the start is over; a wait that lasts says so, instead of a silent pause."""
        if not self.done.wait(SLOW_START):
            print(f"rlgrad: waiting for logger {self.name} to finish starting "
                  f"({time.monotonic() - self.began:.0f} s so far)", flush=True)
            self.done.wait()


FORK_WAIT = 120.0  # s a fork waits for a tracker's start at most (the libraries' own timeouts end it sooner)
_forks_watched = False


def _before_fork() -> None:
    """A fork copies the calling thread only: a tracker halfway through its start (an import's
    lock, its client's) would stay so in the child forever. The fork waits for it instead."""
    for tracker in list(_STARTING):
        if tracker.thread is not threading.current_thread():
            tracker.thread.join(FORK_WAIT)


def _watch_forks() -> None:
    """Registered at the first start, not at import: fork hooks run newest first, and those that
    take a lock (concurrent.futures', imported with torch) must come after this wait, or a start
    that needs the lock would never end."""
    global _forks_watched
    if not _forks_watched and hasattr(os, "register_at_fork"):
        os.register_at_fork(before=_before_fork)
        _forks_watched = True


# Trackers: logger name (also the package it needs and rlgrad's extra) -> (module, class).
TRACKERS = {"mlflow": ("rlgrad.sinks.mlflow_sink", "MlflowSink"), "wandb": ("rlgrad.sinks.wandb_sink", "WandbSink")}


def eval_tags(row: dict) -> dict[str, float]:
    """An eval.csv row as ``{eval/<column>: value}`` (:data:`EVAL_TAGS`)."""
    return {f"eval/{k}": float(row[k]) for k in EVAL_TAGS if row.get(k) is not None}


def first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0]}" if text else type(exc).__name__


def run_name(config) -> str:
    """A tracker run's name says what ran, CleanRL's way: ``<env id>__<algo>__<seed>__<start time>``
    (``CartPole-v1__a2c__3__2026-05-01_12-00-00``). The run directory is in the run's config
    (``rlgrad.run_dir`` in MLflow's tags)."""
    import time

    return f"{config.env.id}__{config.algo.name}__{config.seed}__{time.strftime('%Y-%m-%d_%H-%M-%S')}"


# Keys that do not make another experiment: the seed, and where and how a run is recorded.
NOT_THE_VARIANT = ("seed", "resume", "resume_new_episodes", "progress", "logger", "mlflow", "wandb", "checkpoint",
                   "log_every_steps", "torch_threads", "optimized_metric", "trial_seeds", "trial_aggregate",
                   "overwrite")


def variant_name(config) -> str:
    """The name of a run's experiment variant: its env, algorithm and a digest of every key that is
    not a seed or bookkeeping (``CartPole-v1__a2c__3f2a1c``). Runs that differ only by seed (a trial's
    seeds, ``-m seed=0,1,2``) share it: the W&B group rlgrad gives a run by default."""
    import hashlib
    import json

    values = {k: v for k, v in to_container(config).items() if k not in NOT_THE_VARIANT}
    digest = hashlib.sha1(json.dumps(values, sort_keys=True, default=str).encode()).hexdigest()[:6]
    return f"{config.env.id}__{config.algo.name}__{digest}"


def sweep_dir() -> Path | None:
    """The sweep directory of the Hydra multirun job this run is (None outside a sweep)."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode
    except ImportError:
        return None
    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        return None
    return Path(str(HydraConfig.get().sweep.dir)).resolve()


def tracked_config(config) -> dict:
    """The resolved config a tracker records: all of it but ``resume`` (a path, not a setting)."""
    values = to_container(config)
    values.pop("resume", None)
    return values


def _require(name: str) -> None:
    """A chosen tracker's package, or a one-line ConfigError naming the extra. Found, not imported:
    importing MLflow takes seconds, which its background start spends instead."""
    import importlib.util

    try:
        spec = importlib.util.find_spec(name)
    except ValueError:  # in sys.modules without a spec: there
        return
    if spec is None or spec.origin is None:  # no origin: a bare directory of that name (a namespace package)
        raise ConfigError(f"logger {name} needs the {name} extra (no module named '{name}'): "
                          f"pip install 'rlgrad[{name}]'")


def _start_tracker(name: str, config, run_dir: Path, resume_step: int | None, saved: dict):
    """The tracker's sink, built in its start thread (:class:`TrackerStart`); raises what stopped it."""
    import importlib

    module, cls = TRACKERS[name]
    return getattr(importlib.import_module(module), cls)(config, run_dir, resume_step, saved.get(name))


def build_sinks(config, run_dir: Path, resume_step: int | None = None, saved: dict | None = None) -> Sinks:
    """The sinks ``config.logger`` names, for ``run_dir``; ``resume_step`` and ``saved`` on resume.
    The trackers start when :meth:`Sinks.start` is called."""
    from rlgrad.sinks.files import CsvSink
    from rlgrad.sinks.tensorboard import TensorBoardSink

    chosen = config.logger
    saved = saved or {}
    trackers = [name for name in TRACKERS if getattr(chosen, name)]
    for name in trackers:  # before any sink touches the run directory
        _require(name)
    sinks: list = []
    if chosen.csv:
        sinks.append(CsvSink(run_dir, resume_step))
    if chosen.tensorboard:
        sinks.append(TensorBoardSink(run_dir, resume_step))
    starting = [TrackerStart(name, lambda name=name: _start_tracker(name, config, Path(run_dir), resume_step, saved))
                for name in trackers]
    return Sinks(sinks, strict=chosen.strict, starting=starting)
