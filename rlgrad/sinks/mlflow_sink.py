"""An MLflow run (``logger=[...,mlflow]``, the ``mlflow`` extra): the metrics.csv columns under the
TensorBoard tags, evaluations, the resolved config as params and the summary's numbers as final
metrics, in ``mlflow.experiment`` of ``mlflow.tracking_uri``, named for what ran
(``CartPole-v1__a2c__3__<time>``); the runs of a sweep are children of one parent run. Each left null is MLflow's to decide
(``MLFLOW_EXPERIMENT_NAME``, ``MLFLOW_TRACKING_URI``; rlgrad's fallback experiment: ``rlgrad``); a
value in rlgrad's config wins, and train.log says what was resolved.

It talks to the store through :class:`mlflow.tracking.MlflowClient` rather than the fluent API:
no process-wide active run, so runs trained one after another in one process (tests, sweeps
with the basic launcher) never log into each other's run.

Resume: the run id is saved in every checkpoint; a resumed run reopens that MLflow run. MLflow
keeps every value logged for a step (it has no purge), and the points past the checkpoint that
the interrupted process logged are already there, so each metric continues after the last step
the run has for it: nothing is logged twice, nothing is deleted.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path

from rlgrad.sinks import eval_tags, run_name, scalar_tags, sweep_dir, tracked_config

log = logging.getLogger("rlgrad")
run_log = logging.getLogger("rlgrad.run")  # train.log only: what the tracker resolved

# MLflow retries an unreachable server 7 times with exponential backoff and a 120 s timeout: a
# run would wait minutes before its one warning. rlgrad's defaults (the user's variables win):
FAIL_FAST = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "2", "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1",
             "MLFLOW_HTTP_REQUEST_TIMEOUT": "20"}
DEFAULT_EXPERIMENT = "rlgrad"  # when neither mlflow.experiment nor MLFLOW_EXPERIMENT_NAME says
# What the summary's status makes of the MLflow run.
RUN_STATUS: dict[str | None, str] = {"completed": "FINISHED", "solved": "FINISHED", "interrupted": "KILLED", "failed": "FAILED"}


def quiet() -> None:
    """MLflow (database set-up), alembic (migrations) and urllib3 (each retry) log at INFO or
    WARNING on our behalf; a failure reaches the user as the sink's one warning line instead."""
    for name, level in (("mlflow", logging.WARNING), ("alembic", logging.WARNING), ("urllib3", logging.ERROR)):
        logging.getLogger(name).setLevel(level)


def param_value(value) -> str:
    """A config value as the command line writes it: null, true, [64, 64]."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value)
    return str(value)


def flatten(node: dict, prefix: str = "") -> dict[str, str]:
    """Nested config -> ``{"algo.lr": "0.002", ...}`` (an empty mapping stays one ``{}`` param)."""
    flat = {}
    for key, value in node.items():
        if isinstance(value, dict) and value:
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = param_value(value)
    return flat


def params_of(config) -> dict[str, str]:
    from mlflow.utils import validation

    longest = getattr(validation, "MAX_PARAM_VAL_LENGTH", 500)  # 500 before MLflow 1.29's raise
    return {key: value[:longest] for key, value in flatten(tracked_config(config)).items()}


def chunks(items: list, size: int):
    for start in range(0, len(items), size):
        yield items[start:start + size]


PARENT_FILE = "mlflow_parent_run.txt"  # in a sweep directory: the id of the sweep's MLflow parent run
PARENT_WAIT = 30.0  # s a job waits for the parent run another job of the sweep is creating


def sweep_parent(client, experiment_id: str, sweep: Path) -> str:
    """The MLflow parent run of a sweep's runs (named ``sweep__<sweep dir name>``): the sweep's first
    job makes it and writes its id to ``<sweep>/mlflow_parent_run.txt``, taken with O_EXCL so that
    parallel jobs make one; the others read it. A continued sweep keeps its parent."""
    record = sweep / PARENT_FILE
    sweep.mkdir(parents=True, exist_ok=True)
    try:
        descriptor = os.open(record, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        deadline = time.monotonic() + PARENT_WAIT
        while not (parent_id := record.read_text().strip()) and time.monotonic() < deadline:
            time.sleep(0.05)
        if not parent_id:
            raise RuntimeError(f"{record} stayed empty for {PARENT_WAIT:.0f} s: delete it to make a new parent run") from None
        return parent_id
    with os.fdopen(descriptor, "w") as out:
        parent = client.create_run(experiment_id, run_name=f"sweep__{sweep.name}",
                                   tags={"rlgrad.sweep_dir": str(sweep)})
        out.write(parent.info.run_id)
    return parent.info.run_id


class MlflowSink:
    name = "mlflow"
    tracker = True

    def __init__(self, config, run_dir: Path, resume_step: int | None = None, saved: dict | None = None):
        for variable, value in FAIL_FAST.items():
            os.environ.setdefault(variable, value)
        quiet()
        import mlflow
        from mlflow.entities import Param, RunTag
        from mlflow.tracking import MlflowClient

        self.client = MlflowClient(tracking_uri=config.mlflow.tracking_uri)  # null: MLFLOW_TRACKING_URI / default
        self.last_steps: dict[str, int] = {}  # per metric: the last step the run has (a resumed run)
        self.parent_id: str | None = None  # the sweep's parent run
        params = params_of(config)
        run_id = (saved or {}).get("run_id")
        if run_id:
            run = self.client.get_run(run_id)
            self.client.update_run(run_id, status="RUNNING")
            for key in run.data.metrics:
                self.last_steps[key] = max(m.step for m in self.client.get_metric_history(run_id, key))
            logged = run.data.params
            # Params cannot change once logged: a raised budget (total_steps) is kept as a tag.
            new = [Param(k, v) for k, v in params.items() if k not in logged]
            changed = [RunTag(f"resumed.{k}", v) for k, v in params.items() if k in logged and logged[k] != v]
            name = self.client.get_experiment(run.info.experiment_id).name
        else:
            name = config.mlflow.experiment or os.environ.get("MLFLOW_EXPERIMENT_NAME") or DEFAULT_EXPERIMENT
            experiment = self.client.get_experiment_by_name(name)
            experiment_id = experiment.experiment_id if experiment is not None else self.client.create_experiment(name)
            tags = {"rlgrad.run_dir": str(Path(run_dir).resolve())}
            sweep = sweep_dir()
            if sweep is not None:  # the runs of one sweep under one parent run
                self.parent_id = sweep_parent(self.client, experiment_id, sweep)
                tags["mlflow.parentRunId"] = self.parent_id
            run = self.client.create_run(experiment_id, run_name=run_name(config), tags=tags)
            run_id = run.info.run_id
            new, changed = [Param(k, v) for k, v in params.items()], []
        self.run_id = run_id
        run_log.info("mlflow: run %s in experiment %s of %s", run_id, name,
                     config.mlflow.tracking_uri or mlflow.get_tracking_uri())
        for batch in chunks(new, 100):  # MLflow's limit of params per batch
            self.client.log_batch(run_id, params=batch)
        if changed:
            self.client.log_batch(run_id, tags=changed)

    def _log(self, values: dict[str, float], step: int, at: float | None = None) -> None:
        from mlflow.entities import Metric

        now = int((time.time() if at is None else at) * 1000)
        metrics = [Metric(key, float(value), now, step) for key, value in values.items()
                   if step > self.last_steps.get(key, -1)]
        if metrics:
            self.client.log_batch(self.run_id, metrics=metrics)

    def log_row(self, row: dict, at: float | None = None) -> None:
        """``at``: when the row was logged (a row that waited for the start), else now."""
        self._log(scalar_tags(row), int(row["step"]), at)

    def log_eval(self, row: dict, at: float | None = None) -> None:
        self._log(eval_tags(row), int(row["step"]), at)

    def log_episodes(self, rows: list[dict]) -> None:
        """Not sent: thousands of points per run, one request each batch; episodes.csv has them and
        charts/episodic_return their mean per row."""

    def finish(self, config, summary: dict) -> None:
        finals = {k: v for k, v in summary.items()
                  if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)}
        self._log(finals, int(summary.get("env_steps") or 0))
        self.client.set_tag(self.run_id, "rlgrad.status", str(summary.get("status")))
        self.client.set_terminated(self.run_id, RUN_STATUS.get(summary.get("status"), "FINISHED"))
        if self.parent_id is not None:  # ends with its last job (each job's end marks it finished)
            self.client.set_terminated(self.parent_id, "FINISHED")

    def state(self) -> dict:
        return {"run_id": self.run_id}

    def close(self) -> None:
        """Nothing held open: every call went to the store as it was made."""
