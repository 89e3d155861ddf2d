"""Where a run's metrics go: the sinks named by ``logger=[csv,tensorboard,...]``, fanned out by :class:`Sinks`.

Every sink gets the same calls (``log_row``, ``log_eval``, ``log_episodes``, ``finish``) and uses
the same names: the ``metrics.csv`` columns, as TensorBoard tags (:func:`tag_for`) in every tracker,
and the ``eval.csv`` columns under ``eval/`` (:data:`EVAL_TAGS`).
Only rank 0 of a run has sinks. A resumed run passes each sink the step of its checkpoint (rows
and points past it are dropped, as the run writes them again) and the state the sink saved in
the checkpoint (a tracker's run id, so the run continues the same tracker run).

A tracker (MLflow, W&B) that fails, when it starts or later, gives one warning line and is dropped,
and the run goes on with the other sinks, unless ``logger.strict=true``. A tracker whose package
is not installed is a config error (the extra to install). The run's own files (CSV,
TensorBoard) are never dropped: a full disk is an error.
"""

from __future__ import annotations

import logging
import sys
import threading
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
SLOW_START = 3.0  # s after which a tracker that is still starting says so on the console


def tag_for(column: str) -> str:
    return TAGS.get(column, f"losses/{column}")


def scalar_tags(row: dict) -> dict[str, float]:
    """A metrics.csv row as ``{tag: value}``: numbers only, finite only."""
    import math

    return {tag_for(k): float(v) for k, v in row.items()
            if k not in NOT_LOGGED_AS_TAGS and isinstance(v, (int, float)) and not isinstance(v, bool)
            and math.isfinite(v)}


class Sinks:
    """Every sink of the run behind one object; trackers that fail are dropped with a warning."""

    def __init__(self, sinks: list, strict: bool = False):
        self.sinks = sinks
        self.strict = strict

    def _each(self, method: str, *args) -> None:
        for sink in list(self.sinks):
            try:
                getattr(sink, method)(*args)
            except Exception as exc:
                if not getattr(sink, "tracker", False):
                    raise  # the run's own files: a full disk is the run's failure
                if self.strict:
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
        self._each("finish", config, summary)

    def state(self) -> dict:
        """What each sink needs to continue after a resume (saved in the checkpoint)."""
        return {sink.name: sink.state() for sink in self.sinks if hasattr(sink, "state")}

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()
        self.sinks = []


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
    """A chosen tracker's package, or a one-line ConfigError naming the extra."""
    import importlib

    try:
        importlib.import_module(name)
    except ImportError as exc:
        raise ConfigError(f"logger {name} needs the {name} extra ({first_line(exc)}): "
                          f"pip install 'rlgrad[{name}]'") from None


def _start_tracker(name: str, config, run_dir: Path, resume_step: int | None, saved: dict, strict: bool):
    """The tracker's sink, or None (one warning line) when it cannot start: a bad URI, no server."""
    import importlib

    module, cls = TRACKERS[name]
    slow = threading.Timer(SLOW_START, lambda: print(f"rlgrad: logger {name} is still starting ({SLOW_START:.0f} s so far; "
                                                     "training begins once it is up)", file=sys.stderr, flush=True))
    slow.daemon = True
    slow.start()  # a start that takes long says so, instead of a silent wait
    try:
        return getattr(importlib.import_module(module), cls)(config, run_dir, resume_step, saved.get(name))
    except Exception as exc:
        if strict:
            raise TrainingFailed(f"logger {name} could not start ({first_line(exc)}); logger.strict=true") from exc
        log.warning("logger %s could not start and is left out of this run (%s); "
                    "logger.strict=true makes this an error", name, first_line(exc))
        return None
    finally:
        slow.cancel()


def build_sinks(config, run_dir: Path, resume_step: int | None = None, saved: dict | None = None) -> Sinks:
    """The sinks ``config.logger`` names, for ``run_dir``; ``resume_step`` and ``saved`` on resume."""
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
    try:
        for name in trackers:
            sink = _start_tracker(name, config, Path(run_dir), resume_step, saved, chosen.strict)
            if sink is not None:
                sinks.append(sink)
    except BaseException:  # a strict tracker that could not start: close what was opened
        Sinks(sinks, strict=chosen.strict).close()
        raise
    return Sinks(sinks, strict=chosen.strict)
