"""rlgrad's Hydra sweeper plugin (Hydra finds sweepers in the ``hydra_plugins`` namespace only).

Optuna studies that survive a dead launcher, on hydra-optuna-sweeper.

:class:`ResumableOptunaSweeper` is the plugin's ``OptunaSweeper`` with one step before its sweep:
when the study already exists in its storage (re-running the same sweep command after the
launcher was killed), it goes on instead of starting over. Completed (and failed) trials are kept
and count towards ``n_trials``; a trial the dead launcher left running is marked failed and its
parameters are queued again, so it is re-run first; new jobs are numbered after the existing ones,
so no job directory is overwritten. A seeded sampler is reseeded from its seed and the number of
trials so far: started again from its seed it would propose the first trials' parameters again.
``hparams_search`` configs keep the study in
``<sweep dir>/optuna.db`` (sqlite), the sweep directory named after the study.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

try:  # the `sweep` extra; without it there is nothing to register (Hydra imports every plugin module)
    from hydra_plugins.hydra_optuna_sweeper.optuna_sweeper import OptunaSweeper
except ImportError:
    OptunaSweeper = None

log = logging.getLogger("rlgrad")
REQUEUED = "rlgrad_requeued"  # user attribute of a trial a dead launcher left running


def _sqlite_file(storage: str) -> Path | None:
    prefix = "sqlite:///"
    return Path(storage[len(prefix):]) if isinstance(storage, str) and storage.startswith(prefix) else None


def continue_study(impl) -> None:
    """Bring the plugin's sweeper (``impl``: storage, study_name, n_trials, job_idx) up to a
    study that exists already; nothing for a new study or an in-memory one."""
    import optuna
    from optuna.trial import TrialState

    if not impl.storage:
        return
    database = _sqlite_file(str(impl.storage))
    if database is not None:
        database.parent.mkdir(parents=True, exist_ok=True)  # sqlite makes the file, not its directory
        if not database.exists():
            return
    try:
        study = optuna.load_study(study_name=impl.study_name, storage=impl.storage)
    except KeyError:  # no such study in this storage yet
        return
    trials = study.get_trials(deepcopy=False)
    left_running = [t for t in trials if t.state == TrialState.RUNNING]
    # A trial cut short by a dead launcher is queued again: it counts once it has run, not twice.
    finished = sum(t.state in (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
                   and not t.user_attrs.get(REQUEUED) for t in trials)
    with warnings.catch_warnings():  # enqueue_trial is "experimental" in optuna 2.10
        warnings.simplefilter("ignore")
        for trial in left_running:
            optuna.trial.Trial(study, trial._trial_id).set_user_attr(REQUEUED, True)
            study.tell(trial.number, state=TrialState.FAIL)
            study.enqueue_trial(trial.params)
    impl.n_trials = max(0, impl.n_trials - finished)
    impl.job_idx = len(trials)
    if trials:
        _reseed(impl.sampler, _sampler_seed(impl), len(trials))
    log.info("continuing study %s: %d trial(s) finished, %d left running by a stopped launcher (re-run first), "
             "%d to go", impl.study_name, finished, len(left_running), impl.n_trials)


def _sampler_seed(impl) -> int | None:
    config = getattr(impl, "config", None)  # the job config the sweeper was set up with
    try:
        return config.hydra.sweeper.sampler.get("seed")
    except AttributeError:
        return None


def _reseed(sampler, seed: int | None, trials_so_far: int) -> None:
    """Give a seeded sampler a new stream: a function of its seed and of the trials so far, so a
    continued study is as reproducible as an uninterrupted one (an unseeded one draws afresh)."""
    import numpy as np

    if seed is None:
        return
    state = int(np.random.SeedSequence([int(seed), trials_so_far]).generate_state(1)[0])
    # Optuna's samplers keep their stream in a RandomState (and their fallback sampler's); 2.10
    # has no public way to seed it again, only reseed_rng() from the OS's entropy.
    owners = [sampler] + [getattr(sampler, name) for name in ("_random_sampler", "_independent_sampler")
                          if hasattr(sampler, name)]
    if not all(isinstance(getattr(owner, "_rng", None), np.random.RandomState) for owner in owners):
        sampler.reseed_rng()
        return
    for offset, owner in enumerate(owners):
        owner._rng = np.random.RandomState((state + offset) % 2**32)


if OptunaSweeper is not None:

    class ResumableOptunaSweeper(OptunaSweeper):
        """hydra-optuna-sweeper's sweeper that continues a study it finds in its storage."""

        def sweep(self, arguments: list[str]) -> None:
            continue_study(self.sweeper)
            return super().sweep(arguments)
