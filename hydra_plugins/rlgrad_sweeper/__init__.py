"""rlgrad's Optuna sweeper for Hydra (Hydra finds sweepers in the ``hydra_plugins`` namespace only).

``hydra/sweeper=optuna`` (what ``hparams_search=...`` configs choose) is this sweeper, written on
Optuna's public ask-and-tell API, so it runs on current Optuna (>= 4) and SQLAlchemy 2. It reads
the same config as hydra-optuna-sweeper did: ``hydra.sweeper.params`` in Hydra's sweep syntax
(``choice(...)``, ``range(...)``, ``interval(...)``, ``tag(log, interval(...))``), ``sampler`` and
``pruner`` (any Optuna class, by ``_target_``), ``direction`` (one or a list), ``study_name``,
``storage``, ``n_trials``, ``n_jobs`` (trials per batch: the launcher runs a batch at once) and
``max_failure_rate`` (per batch).

Storage: a database URL (``sqlite:///optuna.db``, ``postgresql://...``), ``journal:PATH`` for
Optuna's journal file (a shared file system, no database server), or null (in memory).

A study in its storage is continued, not started again (re-running the same sweep command after
the launcher was killed): completed and failed trials are kept and count towards ``n_trials``; a
trial the dead launcher left running is marked failed and its parameters are queued again, so it
is re-run first; new jobs are numbered after the existing ones, so no job directory is overwritten;
a seeded sampler gets a new seed from its seed and the number of trials so far (from its seed
alone it would propose the first trials' parameters again).

A study knows what it optimises: the algorithm, env, objective, directions and search space are
stored in it, and a sweep whose experiment differs is refused in one line, naming a new study.
"""

# No `from __future__ import annotations`: Hydra loads plugin modules without a sys.modules entry,
# where dataclasses cannot resolve string annotations.
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

from hydra.core.config_store import ConfigStore
from hydra.plugins.sweeper import Sweeper

log = logging.getLogger("rlgrad")

IDENTITY = "rlgrad_identity"  # study user attribute: what the study optimises
REQUEUED = "rlgrad_requeued"  # study user attribute: numbers of trials a dead launcher left running
JOB = "rlgrad_job"  # trial user attribute: the Hydra job number (its directory under the sweep)
JOURNAL = "journal:"


@dataclass
class OptunaSweeperConf:
    """``hydra.sweeper`` for ``hydra/sweeper=optuna``."""

    _target_: str = "hydra_plugins.rlgrad_sweeper.OptunaSweeper"
    _recursive_: bool = False  # the sweeper makes its sampler and pruner (a continued study reseeds its sampler)
    # An Optuna sampler: {_target_: optuna.samplers.TPESampler, seed: 1234, ...}; GridSampler takes its
    # grid from params.
    sampler: Any = field(default_factory=lambda: {"_target_": "optuna.samplers.TPESampler", "seed": None})
    pruner: Any = None  # an Optuna pruner ({_target_: optuna.pruners.MedianPruner}); null: none
    direction: Any = "minimize"  # minimize | maximize, or a list of them (one per returned value)
    storage: Any = None  # sqlite:///PATH, another database URL, journal:PATH, or null (in memory)
    study_name: str | None = None
    n_trials: int = 20
    n_jobs: int = 1  # trials asked for at once: the launcher runs them as one batch
    max_failure_rate: float = 0.0  # a batch with a larger share of failed trials stops the sweep
    params: dict[str, str] | None = None  # search space: {key: sweep expression}


ConfigStore.instance().store(group="hydra/sweeper", name="optuna", node=OptunaSweeperConf, provider="rlgrad")


class StudyMismatch(ValueError):
    """The study in the storage optimises another experiment."""


# ---- search space ------------------------------------------------------------------------------
def distribution_of(override) -> Any:
    """A parsed Hydra override -> an Optuna distribution, or its plain value (a fixed parameter)."""
    from hydra.core.override_parser.types import Transformer
    from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

    if not override.is_sweep_override():
        return override.get_value_element_as_str()
    value = override.value()
    if override.is_choice_sweep() or (override.is_range_sweep() and value.shuffle):
        return CategoricalDistribution(list(override.sweep_iterator(transformer=Transformer.encode)))
    if override.is_range_sweep():  # Hydra's range stops before `stop`, Optuna's includes `high`
        count = math.ceil((value.stop - value.start) / value.step)
        last = value.start + (count - 1) * value.step
        if any(isinstance(x, float) for x in (value.start, value.stop, value.step)):
            return FloatDistribution(float(value.start), float(last), step=float(value.step))
        return IntDistribution(int(value.start), int(last), step=int(value.step))
    if override.is_interval_sweep():
        log_scale = "log" in value.tags
        if isinstance(value.start, int) and isinstance(value.end, int):
            return IntDistribution(value.start, value.end, log=log_scale)
        return FloatDistribution(float(value.start), float(value.end), log=log_scale)
    raise ValueError(f"hydra.sweeper.params: {override.input_line} is not a sweep the Optuna sweeper knows: "
                     "use choice(...), range(...) or interval(...)")


def search_space(params: dict | None, arguments: list[str]) -> tuple[dict, dict]:
    """``hydra.sweeper.params`` and the command line's overrides -> (distributions, fixed values);
    the command line wins over params for the same key."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    lines = [f"{key}={value}" for key, value in (params or {}).items()] + list(arguments)
    distributions: dict[str, Any] = {}  # Optuna distributions
    fixed: dict[str, str] = {}
    for override in OverridesParser.create().parse_overrides(lines):
        name = override.get_key_element()
        value = distribution_of(override)
        distributions.pop(name, None)
        fixed.pop(name, None)
        if isinstance(value, str):
            fixed[name] = value
        else:
            distributions[name] = value
    return distributions, fixed


def grid_of(distributions: dict) -> dict[str, list]:
    """GridSampler's grid: every value of each (discrete) distribution."""
    from optuna.distributions import CategoricalDistribution

    grid = {}
    for name, dist in distributions.items():
        if isinstance(dist, CategoricalDistribution):
            grid[name] = list(dist.choices)
        elif getattr(dist, "step", None) is not None and not getattr(dist, "log", False):
            count = int(round((dist.high - dist.low) / dist.step)) + 1
            grid[name] = [dist.low + i * dist.step for i in range(count)]
        else:
            raise ValueError(f"GridSampler needs discrete values: hydra.sweeper.params.{name} is an interval; "
                             "use choice(...) or range(...)")
    return grid


# ---- storage, sampler, identity ----------------------------------------------------------------
def make_storage(storage: Any):
    """The Optuna storage a config names (its directory made first for files)."""
    import optuna

    if storage is None:
        return None
    text = str(storage)
    if text.startswith(JOURNAL):
        from optuna.storages.journal import JournalFileBackend

        path = Path(text[len(JOURNAL):])
        path.parent.mkdir(parents=True, exist_ok=True)
        return optuna.storages.JournalStorage(JournalFileBackend(str(path)))
    if text.startswith("sqlite:///"):
        Path(text[len("sqlite:///"):]).parent.mkdir(parents=True, exist_ok=True)  # sqlite makes the file only
    return text


def derived_seed(seed: int | None, trials_so_far: int) -> int | None:
    """A new study uses the sampler's seed; a continued one a seed of (seed, trials so far), so it is
    as reproducible as an uninterrupted study without repeating the first trials' parameters."""
    import numpy as np

    if seed is None or trials_so_far == 0:
        return seed
    return int(np.random.SeedSequence([int(seed), trials_so_far]).generate_state(1)[0])


def instantiate_sampler(sampler_config: Any, distributions: dict, trials_so_far: int):
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    if sampler_config is None:
        return None
    # A sampler config is a mapping ({_target_: ..., seed: ...}): its container is a dict.
    options = cast("dict[str, Any]", OmegaConf.to_container(OmegaConf.create(sampler_config), resolve=True))
    if "seed" in options:
        options["seed"] = derived_seed(options["seed"], trials_so_far)
    if str(options.get("_target_", "")).endswith("GridSampler"):
        options["search_space"] = grid_of(distributions)
    return instantiate(options)


def identity_of(config, directions: list[str], distributions: dict) -> dict:
    """What a study optimises, as stored in it: compared when the study is continued."""
    from optuna.distributions import distribution_to_json

    def pick(key: str):
        node: Any = config
        for part in key.split("."):
            node = node.get(part) if hasattr(node, "get") else None
        return None if node is None else str(node)

    return {"algo": pick("algo.name"), "env": pick("env.id"), "objective": pick("optimized_metric"),
            "directions": list(directions),
            "search_space": {name: distribution_to_json(d) for name, d in sorted(distributions.items())}}


def check_identity(stored: dict | None, ours: dict, study_name: str) -> None:
    if stored is None or stored == ours:
        return
    key = next(k for k in ours if stored.get(k) != ours[k])
    raise StudyMismatch(
        f"study {study_name} optimises {key} {stored.get(key)!r}, this sweep {ours[key]!r}: start a new study "
        f"with hydra.sweeper.study_name=<name> (or another hydra.sweep.dir), or run the sweep it was made for")


def directions_of(direction: Any) -> list[str]:
    if isinstance(direction, str):
        return [direction]
    return [str(d) for d in direction]


# ---- the sweeper -------------------------------------------------------------------------------
class OptunaSweeper(Sweeper):
    """Hydra's ``Sweeper`` over an Optuna study: ask a batch, launch it, tell the results."""

    def __init__(self, sampler: Any = None, pruner: Any = None, direction: Any = "minimize", storage: Any = None,
                 study_name: str | None = None, n_trials: int = 20, n_jobs: int = 1, max_failure_rate: float = 0.0,
                 params: Any = None) -> None:
        self.sampler_config, self.pruner_config = sampler, pruner
        self.directions = directions_of(direction)
        self.storage, self.study_name = storage, study_name
        self.n_trials, self.n_jobs, self.max_failure_rate = int(n_trials), int(n_jobs), float(max_failure_rate)
        self.params = params
        if not 0.0 <= self.max_failure_rate <= 1.0:
            raise ValueError(f"hydra.sweeper.max_failure_rate={max_failure_rate} is invalid: it must be in [0, 1]")
        if self.n_jobs < 1 or self.n_trials < 0:
            raise ValueError(f"hydra.sweeper.n_jobs={n_jobs}, n_trials={n_trials}: n_jobs must be >= 1, n_trials >= 0")
        bad = [d for d in self.directions if d not in ("minimize", "maximize")]
        if bad:
            raise ValueError(f"hydra.sweeper.direction={bad[0]!r} is invalid: choose minimize or maximize")

    def setup(self, *, hydra_context, task_function, config) -> None:
        from hydra.core.plugins import Plugins

        self.config, self.hydra_context = config, hydra_context
        self.launcher = Plugins.instance().instantiate_launcher(config=config, hydra_context=hydra_context,
                                                                task_function=task_function)

    def sweep(self, arguments: list[str]) -> None:
        from hydra.utils import instantiate
        from omegaconf import OmegaConf

        from rlgrad.errors import ConfigError

        try:
            import optuna
        except ImportError as exc:
            raise ConfigError(f"hydra/sweeper=optuna needs the sweep extra ({exc}): pip install 'rlgrad[sweep]'") from None
        params = cast("dict | None", OmegaConf.to_container(self.params) if self.params else None)  # a mapping
        distributions, fixed = search_space(params, arguments)
        storage = make_storage(self.storage)
        existing = self._existing_trials(storage)
        sampler = instantiate_sampler(self.sampler_config, distributions, len(existing))
        pruner = instantiate(self.pruner_config) if self.pruner_config else None
        study = optuna.create_study(study_name=self.study_name, storage=storage, sampler=sampler, pruner=pruner,
                                    directions=cast("list[Literal['minimize', 'maximize']]", self.directions),
                                    load_if_exists=True)  # directions: checked in __init__
        ours = identity_of(self.config, self.directions, distributions)
        try:
            check_identity(study.user_attrs.get(IDENTITY), ours, study.study_name)
        except StudyMismatch as exc:
            raise ConfigError(str(exc)) from None
        study.set_user_attr(IDENTITY, ours)
        to_go, job = self._continue(study)
        if isinstance(sampler, optuna.samplers.GridSampler):
            to_go = min(to_go, math.prod(len(v) for v in grid_of(distributions).values()))
        log.info("study %s: %s %s, %d trial(s) to run, sampler %s", study.study_name, "/".join(self.directions),
                 ours["objective"], to_go, type(sampler).__name__ if sampler else "default")
        while to_go > 0:
            batch = [study.ask(fixed_distributions=distributions) for _ in range(min(self.n_jobs, to_go))]
            for offset, trial in enumerate(batch):
                trial.set_user_attr(JOB, job + offset)
            overrides = [tuple(f"{k}={v}" for k, v in {**trial.params, **fixed}.items()) for trial in batch]
            assert self.launcher is not None  # made by setup()
            returns = self.launcher.launch(overrides, initial_job_idx=job)
            job += len(returns)
            failures = [self._tell(study, trial, result) for trial, result in zip(batch, returns, strict=True)]
            failed = [f for f in failures if f is not None]
            if failed and len(failed) / len(returns) > self.max_failure_rate:
                raise failed[0]  # the first failed job's own error, as Hydra's basic sweeper reports it
            to_go -= len(batch)
        self._write_results(study)

    def _existing_trials(self, storage) -> list:
        import optuna

        if storage is None:
            return []
        try:
            return optuna.load_study(study_name=self.study_name, storage=storage).get_trials(deepcopy=False)
        except KeyError:  # no such study in this storage yet
            return []

    def _continue(self, study) -> tuple[int, int]:
        """(trials still to run, the next job number) for a study that may have trials already."""
        from optuna.trial import TrialState

        trials = study.get_trials(deepcopy=False)
        if not trials:
            return self.n_trials, 0
        requeued = set(study.user_attrs.get(REQUEUED, []))
        left_running = [t for t in trials if t.state == TrialState.RUNNING]
        # A trial cut short by a dead launcher is queued again: it counts once it has run, not twice.
        finished = sum(t.state in (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
                       and t.number not in requeued for t in trials)
        for trial in left_running:
            requeued.add(trial.number)
            study.tell(trial.number, state=TrialState.FAIL)
            study.enqueue_trial(trial.params)
        study.set_user_attr(REQUEUED, sorted(requeued))
        to_go = max(0, self.n_trials - finished)
        log.info("continuing study %s: %d trial(s) finished, %d left running by a stopped launcher (re-run first), "
                 "%d to go", study.study_name, finished, len(left_running), to_go)
        jobs = [t.user_attrs.get(JOB, t.number) for t in trials]
        return to_go, max(max(jobs) + 1, len(trials))

    def _tell(self, study, trial, result) -> Exception | None:
        """Tell the study a job's outcome; the job's error (or a bad return value) for a failed one."""
        from optuna.trial import TrialState

        try:
            returned = result.return_value  # raises the job's own error for a failed job
            values = [float(returned)] if len(self.directions) == 1 else [float(v) for v in returned]
            if len(values) != len(self.directions) or any(math.isnan(v) for v in values):
                raise ValueError(f"trial {trial.number} returned {returned!r}, not {len(self.directions)} number(s): "
                                 "set optimized_metric to a summary metric")
        except Exception as exc:  # noqa: BLE001 - one failed trial; the batch rule decides
            study.tell(trial, state=TrialState.FAIL)
            log.warning("trial %d (job %d) failed: %s", trial.number, trial.user_attrs.get(JOB, trial.number),
                        str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__)
            return exc
        study.tell(trial, values)
        return None

    def _write_results(self, study) -> None:
        from omegaconf import OmegaConf
        from optuna.trial import TrialState

        assert self.config is not None  # given by setup()
        sweep_dir = Path(str(self.config.hydra.sweep.dir))
        if not any(t.state == TrialState.COMPLETE for t in study.get_trials(deepcopy=False)):
            log.warning("study %s has no completed trial: no optimization_results.yaml", study.study_name)
            return

        def described(trial) -> dict:
            job = trial.user_attrs.get(JOB, trial.number)
            return {"number": trial.number, "job": job, "directory": str(sweep_dir / str(job)),
                    "params": dict(trial.params)}

        if len(self.directions) == 1:
            best = study.best_trial
            results = {"name": "optuna", "study_name": study.study_name, "direction": self.directions[0],
                       "best_params": dict(best.params), "best_value": best.value, "best_trial": described(best)}
            log.info("best trial %d (job %s): value %s, parameters %s", best.number,
                     best.user_attrs.get(JOB, best.number), best.value, best.params)
        else:
            results = {"name": "optuna", "study_name": study.study_name,
                       "solutions": [{**described(t), "values": list(t.values)} for t in study.best_trials]}
            log.info("%d Pareto-optimal trial(s)", len(results["solutions"]))
        sweep_dir.mkdir(parents=True, exist_ok=True)
        OmegaConf.save(OmegaConf.create(results), sweep_dir / "optimization_results.yaml")
