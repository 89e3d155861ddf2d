"""Helpers shared by the tests: the real configs, the CLI in a subprocess, reading run directories."""

import csv
import json
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from rlgrad.config.compose import compose_config
from rlgrad.config.schema import CONFIG_DIR  # noqa: F401  (re-exported for the tests)
from rlgrad.sinks import WALL_COLUMNS

ROOT = Path(__file__).resolve().parent.parent
SMOKE = ("experiment=smoke", "progress=none")


def cli_env(extra: dict | None = None) -> dict:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **(extra or {})}
    env.pop("HYDRA_FULL_ERROR", None)
    return env


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 120, env: dict | None = None):
    """``python -m rlgrad ARGS`` in a subprocess; returns the CompletedProcess."""
    return subprocess.run([sys.executable, "-m", "rlgrad", *args], cwd=cwd or ROOT, capture_output=True, text=True,
                          timeout=timeout, env=cli_env(env))


def start_cli(*args: str, cwd: Path | None = None, env: dict | None = None) -> subprocess.Popen:
    """``python -m rlgrad ARGS`` started in the background (stdout and stderr piped)."""
    return subprocess.Popen([sys.executable, "-m", "rlgrad", *args], cwd=cwd or ROOT, env=cli_env(env),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def run_main(capsys, *args: str) -> subprocess.CompletedProcess:
    """``rlgrad ARGS`` in this process: the CLI's whole path (Hydra, the exit code, the one-line
    errors) without a Python start-up and ``import torch`` (about 1.5 s per call). Returns what
    :func:`run_cli` returns; for what needs a process of its own (signals, locks held by another
    process, a fresh interpreter), use that. The logging set-up Hydra makes for the command (its
    handlers write to this test's captured streams) is undone afterwards."""
    from rlgrad.cli import main

    loggers = [logging.getLogger()] + [x for x in logging.Logger.manager.loggerDict.values()
                                       if isinstance(x, logging.Logger)]
    saved = {id(x): (x.handlers[:], x.level, x.propagate, x.disabled) for x in loggers}
    capsys.readouterr()  # only this command's output
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        for x in [logging.getLogger()] + [x for x in logging.Logger.manager.loggerDict.values()
                                          if isinstance(x, logging.Logger)]:
            handlers, level, propagate, disabled = saved.get(id(x), ([], logging.NOTSET, True, False))
            x.handlers[:] = handlers
            x.setLevel(level)
            x.propagate, x.disabled = propagate, disabled
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(["rlgrad", *args], code, out, err)


def wait_for(predicate, timeout: float = 60.0, what: str = "a condition") -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


def read_csv(path: Path) -> list[dict]:
    with Path(path).open(newline="") as f:
        return list(csv.DictReader(f))


def learning_rows(path: Path) -> list[dict]:
    """A CSV's rows without the wall-clock columns (the only ones that differ between identical runs)."""
    return [{k: v for k, v in row.items() if k not in WALL_COLUMNS} for row in read_csv(path)]


def summary_of(run_dir: Path) -> dict:
    return json.loads((Path(run_dir) / "summary.json").read_text())


@pytest.fixture
def compose_cfg():
    return compose_config


class FixedBatch:
    """An agent's algorithm whose collect() returns a given batch: the real algorithm on known data."""

    def __init__(self, algorithm, batch):
        self.algorithm, self.batch = algorithm, batch

    def collect(self, max_episodes=None):
        return self.batch

    def __getattr__(self, name):  # minibatches, losses, statistics...: the algorithm's own
        return getattr(self.algorithm, name)


class CountingEnv(gym.Env):
    """obs = [10 * episode + t] (t = 0: an episode's first observation); reward t + 1; terminates after 3
    steps (or is cut by a time limit)."""

    observation_space = gym.spaces.Box(-1e6, 1e6, (1,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, length: int = 3):
        self.length, self.episode, self.t = length, -1, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode, self.t = self.episode + 1, 0
        return np.array([10.0 * self.episode], dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        obs = np.array([10.0 * self.episode + self.t], dtype=np.float32)
        return obs, float(self.t), self.t >= self.length, False, {}
