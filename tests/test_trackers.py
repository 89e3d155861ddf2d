"""MLflow and W&B sinks with the real libraries, offline: what they log, resume into the same
tracker run without a step twice, and how a tracker that cannot start or is not installed fails.
A tracker starts in the background while training goes on: a slow start holds nothing back."""

import logging
import multiprocessing
import os
import re
import shutil
import sys
import threading
import time
import types
from pathlib import Path

import pytest
import torch

from conftest import SMOKE, compose_config, learning_rows, read_csv, run_cli, run_main, summary_of
from rlgrad.errors import ConfigError, TrainingFailed, exit_code
from rlgrad.run import train
from rlgrad.sinks import eval_tags, scalar_tags

# Periodic checkpoints to resume from; the resumed run raises the budget, so it has steps to add.
RUN = (*SMOKE, "total_steps=600", "checkpoint.every_steps=200", "checkpoint.keep=5")
RAISED = "total_steps=1000"
# sqlalchemy 2.1 deprecates a loader MLflow's store uses: not ours to fix.
pytestmark = pytest.mark.filterwarnings("ignore:The ``noload`` loader strategy:DeprecationWarning")
MLFLOW_VARIABLES = ("MLFLOW_TRACKING_URI", "MLFLOW_HTTP_REQUEST_MAX_RETRIES", "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR",
                    "MLFLOW_HTTP_REQUEST_TIMEOUT")


def points(run_dir: Path) -> dict[str, list[int]]:
    """{tag: steps} as the sinks log them: every metrics.csv row through scalar_tags, and eval.csv."""
    tags: dict[str, list[int]] = {}
    for row in read_csv(run_dir / "metrics.csv"):
        numbers = {k: float(v) for k, v in row.items() if v != ""}
        for tag in scalar_tags(numbers):
            tags.setdefault(tag, []).append(int(numbers["step"]))
    for row in read_csv(run_dir / "eval.csv"):
        for tag in eval_tags({k: float(v) for k, v in row.items() if v != ""}):
            tags.setdefault(tag, []).append(int(row["step"]))
    return tags


def resumed_copy(run_dir: Path, tmp_path: Path) -> Path:
    """The run as if it had stopped right after its first periodic checkpoint (tests/test_reliability.py)."""
    periodic = sorted((run_dir / "checkpoints").glob("step_*.pt"), key=lambda p: int(p.stem[5:]))
    stopped = tmp_path / "stopped"
    shutil.copytree(run_dir, stopped)
    shutil.copy(periodic[0], stopped / "checkpoints" / "last.pt")
    return stopped


def noise(result) -> list[str]:
    """The lines of a CLI run besides its own outcome lines: what a tracker printed. rlgrad's line
    for a wait of seconds for a tracker's start (a checkpoint, the run's end) is rlgrad's own."""
    outcome = ("resuming ", "run directory:", "final evaluation return:", "best evaluation return:",
               "tensorboard --logdir", "no metrics.csv", "rlgrad: waiting for logger ")
    return [line for line in (result.stdout + result.stderr).splitlines() if not line.startswith(outcome)]


def saved_state(run_dir: Path) -> dict:
    return torch.load(run_dir / "checkpoints" / "last.pt", weights_only=False)["sinks"]


# ---- MLflow ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def mlflow_db(tmp_path_factory):
    """One sqlite store for the module: creating its tables takes seconds."""
    pytest.importorskip("mlflow")
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path_factory.mktemp('mlflow') / 'mlflow.db'}"
    MlflowClient(tracking_uri=uri).search_experiments()
    return uri


@pytest.fixture
def mlflow_env(monkeypatch):
    """No MLflow setting of the machine's environment; the sink's defaults are undone afterwards."""
    for variable in MLFLOW_VARIABLES:
        monkeypatch.delenv(variable, raising=False)
    return monkeypatch


def history(client, run_id: str) -> dict[str, list[tuple[int, float]]]:
    run = client.get_run(run_id)
    return {key: sorted((m.step, m.value) for m in client.get_metric_history(run_id, key))
            for key in run.data.metrics}


def test_mlflow_logs_the_run_and_resume_continues_it(mlflow_db, mlflow_env, tmp_path):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=mlflow_db)
    run_dir = tmp_path / "a2c-cartpole" / "2026-01-01_00-00-00-000001"
    summary = train(compose_config(*RUN, "logger=[csv,mlflow]", f"mlflow.tracking_uri={mlflow_db}",
                                   "mlflow.experiment=logs"), run_dir)
    (run,) = client.search_runs([client.get_experiment_by_name("logs").experiment_id])
    assert re.fullmatch(r"CartPole-v1__a2c__0__\d{4}-\d\d-\d\d_\d\d-\d\d-\d\d", run.info.run_name)  # what ran
    assert run.info.status == "FINISHED" and run.data.tags["rlgrad.status"] == "completed"
    assert saved_state(run_dir) == {"mlflow": {"run_id": run.info.run_id}}
    params = run.data.params
    assert params["algo.name"] == "a2c" and params["algo.lr"] == "0.002" and params["env.id"] == "CartPole-v1"
    assert params["model.hidden"] == "[64, 64]" and params["stop_return"] == "null" and params["total_steps"] == "600"
    assert "resume" not in params
    logged = history(client, run.info.run_id)
    expected = points(run_dir)
    assert {k: [s for s, _ in v] for k, v in logged.items() if k in expected} == expected  # TensorBoard's tags
    for key in ("best_eval_return", "final_eval_return", "env_steps", "wall_seconds"):
        assert logged[key] == [(summary["env_steps"], pytest.approx(summary[key]))]

    stopped = resumed_copy(run_dir, tmp_path)
    result = run_cli("train", f"resume={stopped}", RAISED)
    assert result.returncode == 0, result.stderr
    assert noise(result) == []
    (again,) = client.search_runs([run.info.experiment_id])
    assert again.info.run_id == run.info.run_id and again.info.status == "FINISHED"  # the same MLflow run
    assert again.data.tags["resumed.total_steps"] == "1000"  # params cannot change: the new budget is a tag
    resumed = history(client, run.info.run_id)
    last = summary["env_steps"]
    for key, values in resumed.items():
        steps = [s for s, _ in values]
        assert len(steps) == len(set(steps)), (key, steps)  # no step twice
        assert [p for p in values if p[0] <= last] == logged[key]  # what it had is untouched
    after = {k: [s for s in v if s > last] for k, v in points(stopped).items()}
    assert {k: [s for s, _ in v if s > last] for k, v in resumed.items() if k in after} == after
    final_steps = summary_of(stopped)["env_steps"]
    assert final_steps >= 1000 and resumed["env_steps"][-1] == (final_steps, final_steps)


def test_mlflow_settings_come_from_its_variables_unless_rlgrad_sets_them(mlflow_db, mlflow_env, tmp_path):
    from mlflow.tracking import MlflowClient

    mlflow_env.setenv("MLFLOW_TRACKING_URI", mlflow_db)
    mlflow_env.setenv("MLFLOW_EXPERIMENT_NAME", "from-env")
    client = MlflowClient(tracking_uri=mlflow_db)
    train(compose_config(*SMOKE, "total_steps=400", "logger=[csv,mlflow]"), tmp_path / "run")  # no mlflow.* key
    (run,) = client.search_runs([client.get_experiment_by_name("from-env").experiment_id])
    assert run.data.tags["rlgrad.run_dir"] == str((tmp_path / "run").resolve())
    assert f"in experiment from-env of {mlflow_db}" in (tmp_path / "run" / "train.log").read_text()
    train(compose_config(*SMOKE, "total_steps=400", "logger=[csv,mlflow]", "mlflow.experiment=mine"), tmp_path / "run2")
    (mine,) = client.search_runs([client.get_experiment_by_name("mine").experiment_id])  # rlgrad's value wins
    assert mine.data.tags["rlgrad.run_dir"] == str((tmp_path / "run2").resolve())
    other = f"sqlite:///{tmp_path / 'other.db'}"
    train(compose_config(*SMOKE, "total_steps=400", "logger=[csv,mlflow]", f"mlflow.tracking_uri={other}"),
          tmp_path / "run3")
    assert len(MlflowClient(tracking_uri=other).search_runs(
        [MlflowClient(tracking_uri=other).get_experiment_by_name("from-env").experiment_id])) == 1


def test_the_runs_of_a_sweep_are_children_of_one_mlflow_parent_run(mlflow_db, mlflow_env, tmp_path, capsys):
    from mlflow.tracking import MlflowClient

    sweep = tmp_path / "sweep"
    result = run_main(capsys, "train", "-m", *SMOKE, "total_steps=300", "eval.every_steps=0", "seed=0,1",
                      "logger=[csv,mlflow]", f"mlflow.tracking_uri={mlflow_db}", "mlflow.experiment=sweeps",
                      f"hydra.sweep.dir={sweep}")
    assert result.returncode == 0, result.stderr
    client = MlflowClient(tracking_uri=mlflow_db)
    runs = client.search_runs([client.get_experiment_by_name("sweeps").experiment_id])
    (parent,) = [r for r in runs if "rlgrad.sweep_dir" in r.data.tags]
    assert parent.info.run_name == "sweep__sweep" and parent.info.run_id == (sweep / "mlflow_parent_run.txt").read_text()
    children = sorted((r for r in runs if r is not parent), key=lambda r: r.data.params["seed"])
    assert [r.data.params["seed"] for r in children] == ["0", "1"]
    assert {r.data.tags["mlflow.parentRunId"] for r in children} == {parent.info.run_id}
    assert parent.info.status == "FINISHED"


def test_unreachable_mlflow_is_one_warning_and_the_run_goes_on(mlflow_env, tmp_path):
    pytest.importorskip("mlflow")
    run_dir = tmp_path / "run"
    # The sink's own retry defaults (no MLFLOW_HTTP_* set) make the warning come in seconds.
    result = run_cli("train", *SMOKE, "total_steps=600", "logger=[csv,mlflow]", "mlflow.tracking_uri=http://127.0.0.1:9",
                     f"hydra.run.dir={run_dir}", timeout=90)
    assert result.returncode == 0, result.stderr
    others = noise(result)
    assert len(others) == 1 and "[WARNING] - logger mlflow could not start" in others[0], others  # nothing else
    assert summary_of(run_dir)["status"] == "completed"
    assert read_csv(run_dir / "metrics.csv") and read_csv(run_dir / "eval.csv")


def test_unreachable_mlflow_with_strict_is_a_one_line_error(mlflow_env, tmp_path):
    pytest.importorskip("mlflow")
    result = run_cli("train", *SMOKE, "total_steps=600", "logger=[csv,mlflow]", "logger.strict=true",
                     "mlflow.tracking_uri=http://127.0.0.1:9", f"hydra.run.dir={tmp_path / 'run'}",
                     env={"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "0"}, timeout=90)
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rlgrad: error: training failed: logger mlflow could not start")
    assert "logger.strict=true" in lines[0]


# ---- W&B ---------------------------------------------------------------------------------------
@pytest.fixture
def wandb_home(tmp_path, monkeypatch):
    """W&B with no account and its settings and caches under tmp_path (nothing of this machine's)."""
    pytest.importorskip("wandb")
    for variable in ("WANDB_API_KEY", "WANDB_BASE_URL", "WANDB_MODE", "WANDB_DIR", "WANDB_RUN_ID", "WANDB_RESUME",
                     "WANDB_PROJECT", "WANDB_ENTITY", "WANDB_INIT_TIMEOUT"):
        monkeypatch.delenv(variable, raising=False)
    for variable, folder in (("HOME", "home"), ("WANDB_CONFIG_DIR", "wandb-config"), ("WANDB_CACHE_DIR", "wandb-cache"),
                             ("WANDB_DATA_DIR", "wandb-data")):
        monkeypatch.setenv(variable, str(tmp_path / folder))
    return monkeypatch


class WandbSpy:
    """What rlgrad hands W&B, read through W&B's public API as it happens: each run that
    ``wandb.init`` returns (id, name, project, mode, config), the steps and keys of each
    ``Run.log``, and the run's summary just before ``Run.finish`` (W&B keeps no summary after it)."""

    def __init__(self, monkeypatch):
        import wandb

        self.runs: list[dict] = []
        real_init, real_log, real_finish = wandb.init, wandb.Run.log, wandb.Run.finish
        spy = self

        def init(*args, **kwargs):
            run = real_init(*args, **kwargs)
            spy.runs.append({"run": run, "id": run.id, "name": run.name, "project": run.project,
                             "mode": run.settings.mode, "history": [], "summary": {}})
            return run

        def log(run, values, step=None, **kwargs):
            spy.record(run)["history"].append({**values, "_step": step})
            return real_log(run, values, step=step, **kwargs)

        def finish(run, *args, **kwargs):
            record = spy.record(run)
            record["summary"], record["config"] = dict(run.summary), run.config.as_dict()
            return real_finish(run, *args, **kwargs)

        monkeypatch.setattr(wandb, "init", init)
        monkeypatch.setattr(wandb.Run, "log", log)
        monkeypatch.setattr(wandb.Run, "finish", finish)

    def record(self, run) -> dict:
        return next(r for r in self.runs if r["run"] is run)


def offline_dirs(wandb_dir: Path, run_id: str) -> list[Path]:
    """W&B's documented layout: one ``offline-run-<time>-<id>`` folder per offline start of a run."""
    return sorted(wandb_dir.glob(f"offline-run-*-{run_id}"))


def wandb_points(runs: list[dict]) -> dict[str, list[int]]:
    tags: dict[str, list[int]] = {}
    for run in runs:
        for row in run["history"]:
            for key in row:
                if key != "_step":
                    tags.setdefault(key, []).append(row["_step"])
    return tags


def test_wandb_offline_logs_the_run_and_resume_continues_it(wandb_home, tmp_path, capsys):
    spy = WandbSpy(wandb_home)
    run_dir = tmp_path / "a2c-cartpole" / "2026-01-01_00-00-00-000002"
    summary = train(compose_config(*RUN, "logger=[csv,wandb]", "wandb.mode=offline", "wandb.tags=[smoke]"), run_dir)
    (run,) = spy.runs
    assert re.fullmatch(r"CartPole-v1__a2c__0__\d{4}-\d\d-\d\d_\d\d-\d\d-\d\d", run["name"]) and run["mode"] == "offline"
    assert run["project"] == "rlgrad"  # rlgrad's fallback: neither wandb.project nor WANDB_PROJECT
    assert saved_state(run_dir) == {"wandb": {"run_id": run["id"], "name": run["name"]}}
    assert len(offline_dirs(run_dir / "wandb", run["id"])) == 1  # W&B's files in the run directory
    assert run["config"]["algo"]["lr"] == 0.002 and run["config"]["model"]["hidden"] == [64, 64]
    assert run["config"]["total_steps"] == 600 and "resume" not in run["config"]
    assert wandb_points([run]) == points(run_dir)  # TensorBoard's tags at the env steps
    for key in ("best_eval_return", "final_eval_return", "env_steps", "wall_seconds"):
        assert run["summary"][key] == pytest.approx(summary[key])
    assert run["summary"]["status"] == "completed"

    stopped = resumed_copy(run_dir, tmp_path)
    (stopped / "wandb-steps.txt").write_text((stopped / "wandb-steps.txt").read_text() + "12")  # a torn last line
    spy.runs.clear()
    result = run_main(capsys, "train", f"resume={stopped}", RAISED)
    assert result.returncode == 0, result.stderr
    assert noise(result) == []  # no banner, no sync hint, no warning
    (second,) = spy.runs
    assert second["id"] == run["id"] and len(offline_dirs(stopped / "wandb", run["id"])) == 2  # one more file, same id
    assert second["name"] == run["name"]
    assert second["config"]["total_steps"] == 1000
    last = summary["env_steps"]
    after = {k: [s for s in v if s > last] for k, v in points(stopped).items()}
    assert wandb_points([second]) == {k: v for k, v in after.items() if v}  # only what the first run had not sent
    assert second["summary"]["env_steps"] == summary_of(stopped)["env_steps"]


def test_wandb_settings_come_from_its_variables_unless_rlgrad_sets_them(wandb_home, tmp_path):
    spy = WandbSpy(wandb_home)
    elsewhere = tmp_path / "wandb-files"
    for variable, value in (("WANDB_MODE", "offline"), ("WANDB_PROJECT", "from-env"), ("WANDB_DIR", str(elsewhere))):
        wandb_home.setenv(variable, value)
    run_dir = tmp_path / "run"
    summary = train(compose_config(*SMOKE, "total_steps=400", "logger=[csv,wandb]"), run_dir)  # no wandb.* key
    assert summary["status"] == "completed"
    assert len(spy.runs) == 1, (run_dir / "train.log").read_text()
    (run,) = spy.runs
    assert run["mode"] == "offline" and run["project"] == "from-env"
    assert len(offline_dirs(elsewhere / "wandb", run["id"])) == 1 and not (run_dir / "wandb").exists()
    said = [line for line in (run_dir / "train.log").read_text().splitlines() if "wandb: run" in line]
    assert len(said) == 1 and "mode offline, project from-env" in said[0] and str(elsewhere / "wandb") in said[0]

    spy.runs.clear()
    train(compose_config(*SMOKE, "total_steps=400", "logger=[csv,wandb]", "wandb.project=mine",
                         f"wandb.dir={tmp_path / 'mine'}"), tmp_path / "run2")
    (run,) = spy.runs
    assert run["project"] == "mine" and offline_dirs(tmp_path / "mine" / "wandb", run["id"])  # rlgrad's values win
    spy.runs.clear()
    train(compose_config(*SMOKE, "total_steps=400", "logger=[csv,wandb]", "wandb.mode=disabled"), tmp_path / "run3")
    assert [r["mode"] for r in spy.runs] == ["disabled"]


def test_wandb_groups_the_seeds_of_one_setting_unless_told_otherwise(wandb_home, tmp_path):
    spy = WandbSpy(wandb_home)
    wandb_home.setenv("WANDB_MODE", "offline")
    for n, extra in enumerate((["seed=0"], ["seed=1"], ["seed=0", "algo.lr=0.001"], ["seed=0", "wandb.group=mine"])):
        train(compose_config(*SMOKE, "total_steps=300", "eval.every_steps=0", "logger=[wandb]", *extra), tmp_path / str(n))
    groups = [r["run"].group for r in spy.runs]
    assert groups[0] == groups[1] and groups[0].startswith("CartPole-v1__a2c__")  # two seeds, one variant
    assert groups[2] != groups[0] and groups[3] == "mine"
    assert [r["name"].split("__")[2] for r in spy.runs] == ["0", "1", "0", "0"]


def test_wandb_that_cannot_start_is_one_warning_and_the_run_goes_on(wandb_home, tmp_path, caplog):
    # Online with no API key: W&B refuses at once, without the network.
    run_dir = tmp_path / "run"
    summary = train(compose_config(*SMOKE, "total_steps=600", "logger=[csv,wandb]"), run_dir)
    assert summary["status"] == "completed" and read_csv(run_dir / "metrics.csv")
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and warnings[0].startswith("logger wandb could not start"), warnings
    assert "\n" not in warnings[0]


# ---- choosing a logger -------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["mlflow", "wandb"])
def test_a_tracker_that_is_not_installed_is_a_config_error(name, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, name, None)  # its import now fails as if it were not installed
    with pytest.raises(ConfigError) as caught:
        train(compose_config(*SMOKE, "total_steps=600", f"logger=[csv,{name}]"), tmp_path / "run")
    message = str(caught.value)
    assert "\n" not in message and f"pip install 'rlgrad[{name}]'" in message
    assert exit_code(caught.value) == 2
    assert not (tmp_path / "run" / "metrics.csv").exists()
    import logging

    left = [h for name in ("rlgrad", "rlgrad.run") for h in logging.getLogger(name).handlers
            if isinstance(h, logging.FileHandler)]
    assert not left  # no train.log handler left behind for the next run in the process


def test_a_bare_directory_named_like_a_tracker_is_not_the_tracker(monkeypatch, tmp_path):
    import rlgrad.sinks as sinks

    (tmp_path / "rlgrad_tracker_nowhere").mkdir()  # importable as a namespace package, with nothing in it
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ConfigError, match=r"pip install 'rlgrad\[rlgrad_tracker_nowhere\]'"):
        sinks._require("rlgrad_tracker_nowhere")
    sinks._require("json")  # found without importing anything


def test_an_unknown_logger_is_refused():
    result = run_cli("train", "logger=[csv,mlflw]")
    assert result.returncode == 2 and "unknown logger 'mlflw'" in result.stderr


class FakeTracker:
    """A tracker with no library: what it is sent, and how long its start takes (``delay``)."""

    name, tracker = "mlflow", True
    delay = 0.0
    made: list = []

    def __init__(self, config, run_dir, resume_step=None, saved=None):
        time.sleep(self.delay)
        self.calls: list = []
        FakeTracker.made.append(self)

    def log_row(self, row, at=None):
        self.calls.append(("row", row["step"], at))

    def log_eval(self, row, at=None):
        self.calls.append(("eval", row["step"], at))

    def log_episodes(self, rows):
        self.calls.append(("episodes", rows[-1]["step"], None))

    def finish(self, config, summary):
        self.calls.append(("finish", summary["env_steps"], None))

    def state(self):
        return {"run_id": "fake"}

    def close(self):
        pass


@pytest.fixture
def fake_tracker(monkeypatch):
    """``logger=[...,mlflow]`` builds a :class:`FakeTracker` (MLflow must be there to be chosen)."""
    pytest.importorskip("mlflow")
    import rlgrad.sinks as sinks

    monkeypatch.setitem(sys.modules, "tests_fake_tracker", types.SimpleNamespace(FakeTracker=FakeTracker))
    monkeypatch.setitem(sinks.TRACKERS, "mlflow", ("tests_fake_tracker", "FakeTracker"))
    monkeypatch.setattr(FakeTracker, "made", [])
    return monkeypatch


def test_a_wait_for_a_tracker_still_starting_says_so(fake_tracker, tmp_path, capsys):
    import rlgrad.sinks as sinks

    fake_tracker.setattr(sinks, "SLOW_START", 0.1)
    fake_tracker.setattr(FakeTracker, "delay", 0.5)
    config = compose_config(*SMOKE, "logger=[csv,mlflow]")
    waiting = sinks.build_sinks(config, tmp_path)
    waiting.start()
    waiting.ready()
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("rlgrad: waiting for logger mlflow to finish starting ("), out
    waiting.close()
    fake_tracker.setattr(sinks, "SLOW_START", 5.0)
    quick = sinks.build_sinks(config, tmp_path / "quick")
    quick.start()
    quick.ready()
    quick.close()
    assert capsys.readouterr() == ("", "")  # a quick start says nothing


# ---- the background start ------------------------------------------------------------------------
def first_row_written(run_dir: Path, timeout: float = 30.0) -> bool:
    """Whether metrics.csv gets a row within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (run_dir / "metrics.csv").exists() and read_csv(run_dir / "metrics.csv"):
            return True
        time.sleep(0.02)
    return False


def hold_start(monkeypatch, sink_class, fail: str | None = None) -> dict:
    """``sink_class``'s start waits for the run's first metrics.csv row before it goes on (or raises
    RuntimeError(``fail``)): a start that holds training back waits 30 s in vain. The record:
    ``row_first`` (the row came while the tracker was starting), ``returned`` (time.time())."""
    record: dict = {}
    real = sink_class.__init__

    def init(self, config, run_dir, *args):
        record["row_first"] = first_row_written(Path(run_dir))
        if fail:
            raise RuntimeError(fail)
        real(self, config, run_dir, *args)
        record["returned"] = time.time()

    monkeypatch.setattr(sink_class, "__init__", init)
    return record


# Rows every 100 steps, checkpoints (which wait for a tracker's run id) from step 300.
HELD = (*SMOKE, "total_steps=600", "log_every_steps=100", "checkpoint.every_steps=300", "checkpoint.keep=5")


def csv_points(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """{tag: [(step, value)]} of metrics.csv and eval.csv, as the sinks send them."""
    tags: dict[str, list[tuple[int, float]]] = {}
    for name, to_tags in (("metrics.csv", scalar_tags), ("eval.csv", eval_tags)):
        for row in read_csv(run_dir / name):
            numbers = {k: float(v) for k, v in row.items() if v != ""}
            for tag, value in to_tags(numbers).items():
                tags.setdefault(tag, []).append((int(numbers["step"]), value))
    return tags


def test_a_slow_mlflow_start_holds_training_back_no_more(mlflow_db, mlflow_env, tmp_path):
    from mlflow.tracking import MlflowClient

    from rlgrad.sinks.mlflow_sink import MlflowSink

    held = hold_start(mlflow_env, MlflowSink)
    run_dir = tmp_path / "run"
    summary = train(compose_config(*HELD, "logger=[csv,mlflow]", f"mlflow.tracking_uri={mlflow_db}",
                                   "mlflow.experiment=held"), run_dir)
    assert held["row_first"]  # training logged while MLflow was starting
    client = MlflowClient(tracking_uri=mlflow_db)
    (run,) = client.search_runs([client.get_experiment_by_name("held").experiment_id])
    logged = history(client, run.info.run_id)
    expected = csv_points(run_dir)
    # The rows that waited for the start arrived, every one at its step with its value.
    assert {k: [s for s, _ in v] for k, v in logged.items() if k in expected} == {k: [s for s, _ in v]
                                                                                for k, v in expected.items()}
    for key, values in expected.items():
        assert [v for _, v in logged[key]] == pytest.approx([v for _, v in values]), key
    first = min(m.timestamp for m in client.get_metric_history(run.info.run_id, "charts/sps"))
    assert first < held["returned"] * 1000  # stamped when it was logged, not when it was sent
    for key in ("best_eval_return", "final_eval_return", "env_steps"):
        assert logged[key] == [(summary["env_steps"], pytest.approx(summary[key]))]
    checkpoints = sorted((run_dir / "checkpoints").glob("*.pt"))
    assert len(checkpoints) >= 3  # best, step_300, step_600 / last
    for path in checkpoints:  # each waited for the run id
        assert torch.load(path, weights_only=False)["sinks"] == {"mlflow": {"run_id": run.info.run_id}}, path.name
    assert run.info.status == "FINISHED"


def test_a_slow_wandb_start_gets_the_rows_logged_meanwhile_in_order(wandb_home, tmp_path):
    from rlgrad.sinks.wandb_sink import WandbSink

    spy = WandbSpy(wandb_home)
    held = hold_start(wandb_home, WandbSink)
    run_dir = tmp_path / "run"
    train(compose_config(*HELD, "logger=[csv,wandb]", "wandb.mode=offline"), run_dir)
    assert held["row_first"]
    (run,) = spy.runs
    steps = [row["_step"] for row in run["history"]]
    assert steps == sorted(steps)  # in order: W&B drops a step lower than one it has
    assert wandb_points([run]) == points(run_dir)
    sent = [int(line) for line in (run_dir / "wandb-steps.txt").read_text().split()]
    assert sent == steps
    assert saved_state(run_dir) == {"wandb": {"run_id": run["id"], "name": run["name"]}}


def test_a_tracker_that_fails_to_start_during_training_is_one_warning(mlflow_env, tmp_path, caplog):
    pytest.importorskip("mlflow")
    from rlgrad.sinks.mlflow_sink import MlflowSink

    held = hold_start(mlflow_env, MlflowSink, fail="no server")
    run_dir = tmp_path / "run"
    summary = train(compose_config(*HELD, "logger=[csv,mlflow]", f"mlflow.tracking_uri=sqlite:///{tmp_path}/m.db"),
                    run_dir)
    assert held["row_first"]
    assert summary["status"] == "completed" and summary["env_steps"] >= 600
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert warnings == ["logger mlflow could not start and is left out of this run (RuntimeError: no server); "
                        "logger.strict=true makes this an error"]
    steps = [int(r["step"]) for r in read_csv(run_dir / "metrics.csv")]
    assert len(steps) == 6 and steps == sorted(steps) and steps[-1] == summary["env_steps"]  # every row
    assert saved_state(run_dir) == {}  # as for a tracker that failed before training


def test_a_tracker_that_fails_to_start_during_training_fails_a_strict_run(mlflow_env, tmp_path):
    pytest.importorskip("mlflow")
    from rlgrad.sinks.mlflow_sink import MlflowSink

    held = hold_start(mlflow_env, MlflowSink, fail="no server")
    run_dir = tmp_path / "run"
    with pytest.raises(TrainingFailed) as caught:
        train(compose_config(*HELD, "logger=[csv,mlflow]", "logger.strict=true",
                             f"mlflow.tracking_uri=sqlite:///{tmp_path}/m.db"), run_dir)
    assert held["row_first"]
    message = str(caught.value)
    assert message == "logger mlflow could not start (RuntimeError: no server); logger.strict=true"
    summary = summary_of(run_dir)
    assert summary["status"] == "failed" and summary["error"] == message  # the run stopped, and says why
    assert summary["env_steps"] < 600 and not (run_dir / "checkpoints" / "last.pt").exists()
    left = [h for name in ("rlgrad", "rlgrad.run") for h in logging.getLogger(name).handlers
            if isinstance(h, logging.FileHandler)]
    assert not left


def test_training_is_the_same_with_a_tracker_starting_alongside(mlflow_db, mlflow_env, tmp_path):
    from rlgrad.sinks.mlflow_sink import MlflowSink

    real = MlflowSink.__init__

    def late(self, *args):
        time.sleep(1.0)  # while training runs beside it
        real(self, *args)

    mlflow_env.setattr(MlflowSink, "__init__", late)
    runs = {}
    for name, logger in (("csv", "logger=[csv]"), ("tracked", "logger=[csv,mlflow]")):
        runs[name] = tmp_path / name
        train(compose_config(*SMOKE, "total_steps=1000", "log_every_steps=100", logger,
                             f"mlflow.tracking_uri={mlflow_db}"), runs[name])
        assert torch.get_num_threads() == 1  # torch_threads: the training thread's, untouched
    for csv_name in ("metrics.csv", "eval.csv", "episodes.csv"):
        assert learning_rows(runs["csv"] / csv_name) == learning_rows(runs["tracked"] / csv_name), csv_name
    plain, tracked = (torch.load(runs[n] / "checkpoints" / "last.pt", weights_only=False) for n in ("csv", "tracked"))
    assert plain["rng"]["python"] == tracked["rng"]["python"]  # the start thread took no random number
    assert all(torch.equal(plain["model"][k], tracked["model"][k]) for k in plain["model"])
    assert list(tracked["sinks"]) == ["mlflow"]


def test_a_fork_waits_for_a_tracker_still_starting():
    from rlgrad.sinks import TrackerStart

    release = threading.Event()
    tracker = TrackerStart("mlflow", lambda: release.wait(10) and object())
    tracker.begin()
    threading.Timer(0.3, release.set).start()
    child = multiprocessing.get_context("fork").Process(target=os._exit, args=(0,))
    child.start()  # the fork waited for the start (a child must not hold a half-started tracker)
    assert tracker.done.is_set() and tracker.error is None
    child.join(timeout=30)
    assert child.exitcode == 0


def test_the_wait_for_a_tracker_to_start_is_not_training_time(fake_tracker, tmp_path):
    fake_tracker.setattr(FakeTracker, "delay", 3.0)  # longer than the training
    summary = train(compose_config(*SMOKE, "total_steps=200", "log_every_steps=100", "eval.every_steps=0",
                                   "checkpoint.every_steps=0", "logger=[csv,mlflow]"), tmp_path / "run")
    (tracker,) = FakeTracker.made
    assert [step for kind, step, _ in tracker.calls if kind == "row"] == [
        int(r["step"]) for r in read_csv(tmp_path / "run" / "metrics.csv")]
    assert summary["wall_seconds"] < 2.5  # the seconds the run's end waited for the tracker are not counted
    assert summary["sps"] > 200 / 2.5


def test_an_async_runs_trackers_start_once_its_workers_are_up(fake_tracker, tmp_path):
    from rlgrad.parallel import hogwild

    up = threading.Event()
    real_start = hogwild.HogwildLearner.start

    def start(self):
        real_start(self)
        up.set()

    workers_up_at_start = []
    real_init = FakeTracker.__init__

    def init(self, *args):
        workers_up_at_start.append(up.is_set())
        real_init(self, *args)

    fake_tracker.setattr(hogwild.HogwildLearner, "start", start)
    fake_tracker.setattr(FakeTracker, "__init__", init)
    summary = train(compose_config(*SMOKE, "parallel=async", "total_steps=400", "eval.every_steps=0",
                                   "checkpoint.every_steps=0", "logger=[csv,mlflow]"), tmp_path / "run")
    assert summary["status"] == "completed"
    assert workers_up_at_start == [True]  # the start thread came after the workers' fork
    (tracker,) = FakeTracker.made
    rows = [int(r["step"]) for r in read_csv(tmp_path / "run" / "metrics.csv")]
    assert [step for kind, step, _ in tracker.calls if kind == "row"] == rows
    assert tracker.calls[-1][0] == "finish"
