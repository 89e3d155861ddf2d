"""Parallel layouts on localhost with 2 processes (shared memory and gloo): sync replicas stay
identical, the real update of 2 workers equals the update of 1 on the same data, the packed
exchange, faults (a raising worker, SIGKILL, Ctrl-C), torchrun (equal to a local run), every
algorithm in every layout, and learning."""

import hashlib
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from datetime import timedelta
from pathlib import Path

import gymnasium as gym
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from conftest import ROOT, SMOKE, FixedBatch, compose_config, learning_rows, read_csv
from rlgrad import checkpoint
from rlgrad.algos import make_algorithm
from rlgrad.build import Agent, build_agent, build_optimizer, build_policy, seed_everything
from rlgrad.config.validate import load_config
from rlgrad.errors import ConfigError, PeerLost, WorkerFailed
from rlgrad.learner import Learner
from rlgrad.parallel import sync_world as world_module
from rlgrad.parallel.launch import launch
from rlgrad.parallel.sync import join_world
from rlgrad.parallel.sync_world import SharedMemorySum, SharedSlots
from rlgrad.parallel.torchrun import is_secondary_rank, secondary_rank_overrides
from rlgrad.parallel.workers import WorkerGroup, other_threads, start_method, warn_if_oversubscribed
from rlgrad.rollout import EpisodeStats, Rollout
from rlgrad.run import train
from rlgrad.stats import UpdateStats
from rlgrad.trainer import Trainer
from rlgrad.world import LocalWorld

DA2C = ("algo=da2c", *SMOKE)


WORLDS = ("shared", "gloo")  # how the ranks sum: shared memory (local CPU runs) or torch.distributed


def store(nprocs: int = 2) -> dist.TCPStore:
    """The rendezvous the launching process holds (as rlgrad's local launcher does for GPUs)."""
    return dist.TCPStore("127.0.0.1", 0, nprocs, is_master=True, wait_for_workers=False,
                         timeout=timedelta(seconds=60))


def rendezvous(kind: str, nprocs: int = 2):
    """(what the workers get, what this process keeps alive, the group's on_failure) for ``kind``."""
    if kind == "shared":
        slots = SharedSlots.create(nprocs, mp.get_context("spawn"))
        return slots, slots, slots.abort
    holder = store(nprocs)
    return holder.port, holder, None


def run_group(target, *args, nprocs=2, on_failure=None, method="spawn") -> dict:
    """Run ``target`` in ``nprocs`` workers; {rank: the message it sent}.

    Messages hold numpy arrays, not tensors: torch would pass a tensor's shared memory, which
    needs the sender alive until the message is read.
    """
    group = WorkerGroup(target, args, nprocs, on_failure=on_failure, method=method)
    group.start()
    try:
        return dict(group.join(timeout=60))
    finally:
        group.close()


def flat_params(model) -> torch.Tensor:
    return torch.nn.utils.parameters_to_vector(model.parameters()).detach().clone()


def digest(t: torch.Tensor) -> str:
    return hashlib.sha256(t.numpy().tobytes()).hexdigest()


# ---- sync mode: a pair of workers per world for the replica, equivalence and exchange tests ------
OBS_SPACE = gym.spaces.Box(-5.0, 5.0, (4,))
ACTION_SPACE = gym.spaces.Discrete(2)
OPTIMIZERS = ("adam", "rmsprop")


def make_rollout(T: int = 6, N: int = 4) -> Rollout:
    """Random transitions; each half of the envs (one per worker) has one termination and one
    truncation, each followed by a masked autoreset step, so both halves hold equally many samples."""
    g = torch.Generator().manual_seed(123)
    terminated = torch.zeros(T, N, dtype=torch.bool)
    done = torch.zeros(T, N, dtype=torch.bool)
    valid = torch.ones(T, N, dtype=torch.bool)
    for env in (0, N // 2):  # first env of each half terminates at t=1
        terminated[1, env] = done[1, env] = True
        valid[2, env] = False
    for env in (1, N // 2 + 1):  # second env of each half is truncated at t=3
        done[3, env] = True
        valid[4, env] = False
    starts = torch.zeros(T + 1, N, dtype=torch.bool)  # a recurrent policy's: the row after each autoreset row
    starts[1:] = ~valid
    starts[0, N - 1] = True  # one env begins an episode with the rollout; the others go on with theirs
    return Rollout(
        obs=torch.randn(T + 1, N, 4, generator=g), actions=torch.randint(0, 2, (T, N), generator=g),
        rewards=torch.rand(T, N, generator=g), terminated=terminated, done=done, valid=valid,
        steps=int(valid.sum()), episodes=EpisodeStats(), starts=starts,
        states=torch.randn(T, N, RECURRENT_STATE, generator=g),
    )


def envs_slice(batch: Rollout, start: int, stop: int) -> Rollout:
    cols = slice(start, stop)
    return Rollout(obs=batch.obs[:, cols], actions=batch.actions[:, cols], rewards=batch.rewards[:, cols],
                   terminated=batch.terminated[:, cols], done=batch.done[:, cols], valid=batch.valid[:, cols],
                   steps=int(batch.valid[:, cols].sum()), episodes=EpisodeStats(), starts=batch.starts[:, cols],
                   states=batch.states[:, cols])


def update_config(optimizer: str):
    # gae_lambda < 1 and a small clip norm: the bootstrap, the masks and the clipping all take part.
    return load_config(compose_config(*DA2C, f"algo.optimizer={optimizer}", "algo.gae_lambda=0.9",
                                      "algo.entropy_coef=0.01", "algo.max_grad_norm=0.3"))


def ppo_config(*extra: str):
    # Two epochs of 4 minibatches of the 6 x 4 rollout, every PPO term taking part.
    return load_config(compose_config(*SMOKE, "algo=ppo", "parallel=sync", "parallel.workers=2", "env.num_envs=2",
                                      "algo.n_steps=6", "algo.batch_size=6", "algo.n_epochs=2", "algo.lr=0.01",
                                      "algo.clip_range_vf=0.1", "algo.entropy_coef=0.01", "algo.max_grad_norm=0.3",
                                      *extra))


# A recurrent PPO: each minibatch is one whole env column of the global rollout (6 rows = one
# sequence), so in each a rank holds its column or none; separate actor and critic LSTMs of 4 units.
RECURRENT = ("model.recurrent=lstm", "model.recurrent_hidden=4")
RECURRENT_STATE = 16  # [actor h | actor c | critic h | critic c]
# The same cut into pieces of 3 steps (two per column, 8 in the global rollout), two per minibatch.
PIECES = ("algo.sequence_length=3",)


def one_update(config, batch: Rollout, world) -> tuple[torch.Tensor, torch.Tensor]:
    """The real Learner.update on a given batch; returns (the gradient it applied, the new weights)."""
    seed_everything(config.seed)
    policy = build_policy(config.model, OBS_SPACE, ACTION_SPACE)
    agent = Agent(envs=None, policy=policy, collector=None,
                  algorithm=FixedBatch(make_algorithm(config.algo, policy, None, config), batch))
    learner = Learner(agent, build_optimizer(config.algo, policy.parameters()), config.algo.max_grad_norm, world,
                      world.rank)
    learner.update()
    grads = torch.cat([p.grad.flatten() for p in policy.parameters()]).clone()  # averaged and clipped
    return grads, flat_params(policy)


def _pair_worker(rank, nprocs, link, meeting, train_config, run_dir, update_configs, batch):
    world = join_world(rank, nprocs, meeting)
    out = {}
    # 1. a real sync training run, built as train_rank builds it
    agent = build_agent(train_config, rank)
    learner = Learner(agent, build_optimizer(train_config.algo, agent.policy.parameters()),
                      train_config.algo.max_grad_norm, world, rank)
    initial = digest(flat_params(agent.policy))
    first_obs = agent.collector.obs.numpy().copy()
    try:
        summary = Trainer(train_config, Path(run_dir), learner, world).run()
    finally:
        learner.close()
    out["replica"] = {
        "initial": initial, "final": digest(flat_params(agent.policy)),
        "buffers": digest(torch.cat([b.flatten().double() for b in agent.policy.buffers()])),
        "optimizer": digest(torch.cat([v.flatten().float() for entry in learner.optimizer.state for v in entry.values()])),
        "first_obs": first_obs, "updates": summary["updates"], "env_steps": summary["env_steps"],
    }
    # 2. one update on this rank's half of a fixed batch
    half = batch.rewards.shape[1] // nprocs
    mine = envs_slice(batch, rank * half, (rank + 1) * half)
    out["update"] = {name: tuple(t.numpy() for t in one_update(cfg, mine, world)) for name, cfg in update_configs.items()}
    # 3. the packed exchange; rank 1 finishes more episodes than one collective carries
    grad = torch.full((3,), float(rank + 1))
    episodes = 3 if rank == 0 else 45
    local = UpdateStats(steps=7 + rank, updates=1, returns=[float(100 * rank + i) + 0.25 for i in range(episodes)],
                        lengths=[10 * rank + i for i in range(episodes)], workers=[rank] * episodes,
                        terms={"loss": float(rank)}, stop=rank == 1)
    exchanged, summed = world.exchange(grad, local, torch.tensor([rank + 1.0, 10.0 * rank], dtype=torch.float64))
    out["grad"] = grad.tolist()
    quiet, nothing = world.exchange(grad, UpdateStats(steps=5, updates=1))
    out["ops"] = {
        "exchanged": exchanged.to_dict(), "grad": out.pop("grad"), "quiet": quiet.to_dict(),
        "summed": summed.tolist(), "nothing": nothing,
        "broadcast": (world.broadcast_flag(rank == 1), world.broadcast_flag(rank == 0)),
    }
    link.send(out)


@pytest.fixture(scope="module", params=["shared"])
def pair(request, tmp_path_factory):
    """Two workers (one spawn for three tests): {"run_dir", 0: results, 1: results}. The world of
    local CPU runs; torch.distributed's sum is held to it by the torchrun test (the same run, bit
    for bit) and to its failures by the raising-worker test."""
    run_dir = tmp_path_factory.mktemp(f"replicas-{request.param}")
    # Normalization statistics too: every replica adds every rank's moments, so they stay identical
    # (the observations' with the first gradients, the returns' before the update: reward_stats_first).
    train_config = load_config(compose_config(*DA2C, "total_steps=1000", "env.num_envs=4", "model.normalize_obs=true",
                                              "algo.normalize_reward=true", "algo.reward_stats_first=true"))
    configs = {**{name: update_config(name) for name in OPTIMIZERS}, "ppo": ppo_config(),
               "ppo_lstm": ppo_config(*RECURRENT), "ppo_lstm_pieces": ppo_config(*RECURRENT, *PIECES)}
    meeting, _kept, on_failure = rendezvous(request.param)
    results = run_group(_pair_worker, meeting, train_config, str(run_dir), configs, make_rollout(),
                        on_failure=on_failure)
    return {"run_dir": run_dir, **results}


def test_sync_replicas_stay_identical(pair):
    a, b = pair[0]["replica"], pair[1]["replica"]
    assert a["updates"] == b["updates"] >= 10  # several updates
    assert a["env_steps"] == b["env_steps"] >= 1000  # both count every worker's steps
    assert a["initial"] == b["initial"]  # same init on every rank
    assert (a["first_obs"] != b["first_obs"]).any()  # env seeds offset by rank: different data
    assert a["final"] == b["final"] != a["initial"]  # bit-identical after training
    assert a["optimizer"] == b["optimizer"]
    assert a["buffers"] == b["buffers"]  # the normalization statistics too
    run_dir = pair["run_dir"]
    assert (run_dir / "summary.json").exists() and (run_dir / "metrics.csv").exists()  # rank 0 wrote the run


@pytest.mark.parametrize("optimizer", OPTIMIZERS)
def test_two_workers_compute_the_one_worker_update(pair, optimizer):
    batch = make_rollout()
    assert envs_slice(batch, 0, 2).steps == envs_slice(batch, 2, 4).steps
    grads_one, params_one = one_update(update_config(optimizer), batch, LocalWorld())
    for rank in (0, 1):
        grads, params = (torch.from_numpy(x) for x in pair[rank]["update"][optimizer])
        # the averaged gradient is the gradient of the mean loss over the concatenated envs
        torch.testing.assert_close(grads, grads_one, atol=1e-6, rtol=1e-5)
        # Adam's and RMSprop's first step is about lr * g / (|g| + eps): where g is near 0 it magnifies
        # float rounding (up to lr / 4 eps per unit of g), so 1e-6 holds where the gradient is not tiny...
        clear = grads_one.abs() > 1e-5
        torch.testing.assert_close(params[clear], params_one[clear], atol=1e-6, rtol=0)
        # ...and everywhere the two steps differ by far less than one step (lr = 1e-3)
        torch.testing.assert_close(params, params_one, atol=1e-4, rtol=0)


def test_two_ppo_workers_take_the_steps_of_one_process_on_the_concatenated_rollout(pair):
    # The minibatches are cut from the global rollout and weighted by its valid rows: each of the 8
    # steps (2 epochs x 4 minibatches, rows of both workers mixed) is the one process's step.
    config = ppo_config()
    grads_one, params_one = one_update(config, make_rollout(), LocalWorld())
    seed_everything(config.seed)
    initial = flat_params(build_policy(config.model, OBS_SPACE, ACTION_SPACE))
    assert (params_one - initial).abs().max() > 1e-3  # it learned
    for rank in (0, 1):
        grads, params = (torch.from_numpy(x) for x in pair[rank]["update"]["ppo"])
        torch.testing.assert_close(grads, grads_one, atol=1e-5, rtol=1e-4)  # the last step's averaged gradient
        torch.testing.assert_close(params, params_one, atol=1e-5, rtol=0)


def test_two_recurrent_ppo_workers_take_the_steps_of_one_process_cut_by_global_env_columns(pair):
    config = ppo_config(*RECURRENT)
    batch = make_rollout()
    grads_one, params_one = one_update(config, batch, LocalWorld())
    seed_everything(config.seed)
    policy = build_policy(config.model, OBS_SPACE, ACTION_SPACE)
    assert policy.state_size == RECURRENT_STATE
    assert (params_one - flat_params(policy)).abs().max() > 1e-3  # it learned
    for rank in (0, 1):
        grads, params = (torch.from_numpy(x) for x in pair[rank]["update"]["ppo_lstm"])
        torch.testing.assert_close(grads, grads_one, atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(params, params_one, atol=1e-5, rtol=0)
    # The sequences matter: another initial state gives another update.
    other = envs_slice(batch, 0, 4)
    other.states = other.states.clone()
    other.states[0] = 0.0
    assert (one_update(config, other, LocalWorld())[1] - params_one).abs().max() > 1e-5


def test_two_recurrent_ppo_workers_take_the_steps_of_one_process_cut_into_pieces(pair):
    # algo.sequence_length=3: each minibatch holds two 3-step pieces of the global columns, each
    # replayed from the state recorded before its first step; a rank may hold 0, 1 or 2 of them.
    config = ppo_config(*RECURRENT, *PIECES)
    batch = make_rollout()
    grads_one, params_one = one_update(config, batch, LocalWorld())
    for rank in (0, 1):
        grads, params = (torch.from_numpy(x) for x in pair[rank]["update"]["ppo_lstm_pieces"])
        torch.testing.assert_close(grads, grads_one, atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(params, params_one, atol=1e-5, rtol=0)
    # Not the whole-column update, and the recorded states are where the second pieces start.
    assert (one_update(ppo_config(*RECURRENT), batch, LocalWorld())[1] - params_one).abs().max() > 1e-5
    other = envs_slice(batch, 0, 4)
    other.states = other.states.clone()
    other.states[3] = 0
    assert (one_update(config, other, LocalWorld())[1] - params_one).abs().max() > 1e-5


def test_one_exchange_carries_gradients_steps_episodes_and_the_stop_flag(pair):
    expected_returns = [0.25, 1.25, 2.25] + [100.25 + i for i in range(45)]
    expected_lengths = [0, 1, 2] + [10 + i for i in range(45)]
    for rank in (0, 1):
        ops = pair[rank]["ops"]
        exchanged = ops["exchanged"]
        assert ops["grad"] == [1.5, 1.5, 1.5]  # the mean of 1 and 2
        assert ops["summed"] == [3.0, 10.0] and ops["nothing"] is None  # normalization moments: summed
        assert exchanged["steps"] == 15 and exchanged["updates"] == 1
        assert exchanged["returns"] == expected_returns and exchanged["lengths"] == expected_lengths  # rank order
        assert exchanged["workers"] == [0] * 3 + [1] * 45
        assert exchanged["stop"] is True  # rank 1 asked to stop: every rank knows
        assert exchanged["terms"] == {"loss": float(rank)}  # loss terms stay each rank's own
        quiet = ops["quiet"]
        assert (quiet["steps"], quiet["returns"], quiet["stop"]) == (10, [], False)
        assert ops["broadcast"] == (False, True)  # rank 0's flag everywhere


# ---- faults ---------------------------------------------------------------------------------------
def _raising_worker(rank, nprocs, link, meeting):
    world = join_world(rank, nprocs, meeting)
    if rank == 1:
        raise ValueError("boom in the rollout")
    if rank == 2:
        time.sleep(600)  # busy elsewhere, never reaching a collective: the launcher must stop it
    world.broadcast_flag(False)  # waits for rank 1, which is gone


@pytest.mark.parametrize("kind", WORLDS)
def test_a_raising_worker_stops_the_group(kind):
    meeting, _kept, on_failure = rendezvous(kind, nprocs=3)
    group = WorkerGroup(_raising_worker, (meeting,), 3, label="sync worker", on_failure=on_failure)
    start = time.monotonic()
    group.start()
    try:
        with pytest.raises(WorkerFailed, match=r"sync worker 1 of 3 \(pid \d+\) failed: ValueError: boom in the rollout"):
            group.join(timeout=60)
    finally:
        group.close()
    assert time.monotonic() - start < 30
    assert all(not p.is_alive() for p in group.procs)


def test_shared_memory_sum_in_chunks_and_rounds(monkeypatch):
    """Two ranks (threads here) sum vectors longer than a round's chunk, round after round."""
    monkeypatch.setattr(world_module, "SHARED_CHUNK", 4)
    slots = SharedSlots.create(2, mp.get_context("spawn"))
    sums = [SharedMemorySum(slots, rank) for rank in (0, 1)]
    results = {}

    def rank_main(rank):
        out = []
        for round_ in range(5):  # every round reuses the two slots
            vector = torch.arange(10, dtype=torch.float64) * (rank + 1) + round_
            sums[rank](vector)
            out.append(vector.tolist())
        results[rank] = out

    threads = [threading.Thread(target=rank_main, args=(rank,)) for rank in (0, 1)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=30)
    expected = [(torch.arange(10, dtype=torch.float64) * 3 + 2 * r).tolist() for r in range(5)]
    assert results[0] == results[1] == expected


def test_a_rank_waiting_for_a_lost_peer_stops_when_the_launcher_aborts():
    slots = SharedSlots.create(2, mp.get_context("spawn"))
    lonely = SharedMemorySum(slots, 0)  # rank 1 never arrives
    threading.Timer(0.3, slots.abort).start()  # what the launcher does once a worker has failed
    start = time.monotonic()
    with pytest.raises(PeerLost, match="another worker stopped"):
        lonely(torch.zeros(3, dtype=torch.float64))
    assert time.monotonic() - start < 5


def descendants(pid: int) -> list[int]:
    """Live (non-zombie) descendants of ``pid``."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        try:
            return [p.pid for p in psutil.Process(pid).children(recursive=True) if p.status() != psutil.STATUS_ZOMBIE]
        except psutil.NoSuchProcess:
            return []
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] != "Z":
                parents.setdefault(int(fields[1]), []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        children = parents.get(todo.pop(), [])
        out.extend(children)
        todo.extend(children)
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def worker_pids(parent: int) -> list[int]:
    """The workers of a run: the descendants that lead their own process group (every worker
    does, forked or spawned; multiprocessing's resource tracker does not)."""
    pids = []
    for pid in descendants(parent):
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pid:  # the process group id
            pids.append(pid)
    return sorted(pids)


def start_run(tmp_path: Path, *overrides: str) -> tuple[subprocess.Popen, Path]:
    run_dir = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("HYDRA_FULL_ERROR", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "rlgrad", "train", *DA2C, "total_steps=100000000", "eval.every_steps=0",
         "checkpoint.every_steps=2000", "env.max_episode_steps=500", f"hydra.run.dir={run_dir}", *overrides],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    return proc, run_dir


def wait_for_training(proc: subprocess.Popen, run_dir: Path, timeout: float = 60) -> list[int]:
    """Wait until both workers are up and a periodic checkpoint exists; returns the worker pids."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()
        pids = worker_pids(proc.pid)
        if len(pids) == 2 and (run_dir / "checkpoints" / "last.pt").exists():
            return pids
        time.sleep(0.2)
    proc.kill()
    pytest.fail(f"the run did not start training in {timeout} s: {proc.communicate()}")


def finish(proc: subprocess.Popen, timeout: float) -> tuple[int, str, float]:
    start = time.monotonic()
    try:
        _, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail(f"the run did not stop within {timeout} s: {proc.communicate()}")
    return proc.returncode, stderr, time.monotonic() - start


def assert_no_process_left(pids: list[int]) -> None:
    end = time.monotonic() + 5
    while any(alive(p) for p in pids) and time.monotonic() < end:
        time.sleep(0.1)
    assert not [p for p in pids if alive(p)]


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_a_killed_worker_ends_the_run_with_a_clear_error(tmp_path, mode):
    proc, run_dir = start_run(tmp_path, f"parallel={mode}")
    pids = wait_for_training(proc, run_dir)
    everything = descendants(proc.pid)
    victim = pids[-1]
    os.kill(victim, signal.SIGKILL)
    code, stderr, seconds = finish(proc, timeout=30)
    assert seconds < 30
    assert code == 1, stderr
    line = [entry for entry in stderr.splitlines() if entry.startswith("rlgrad: error:")]
    assert line and f"(pid {victim}) was killed by SIGKILL" in line[0] and f"{mode} worker" in line[0], stderr
    assert "Traceback" not in stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "failed" and f"pid {victim}" in summary["error"]
    assert checkpoint.load(run_dir / "checkpoints" / "last.pt")["counters"]["env_steps"] >= 2000  # still valid
    assert_no_process_left(everything)


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_sigint_stops_every_worker_and_saves(tmp_path, mode):
    proc, run_dir = start_run(tmp_path, f"parallel={mode}")
    wait_for_training(proc, run_dir)
    everything = descendants(proc.pid)
    proc.send_signal(signal.SIGINT)  # what Ctrl-C sends to the launching process
    code, stderr, _ = finish(proc, timeout=60)
    assert code == 130, stderr
    assert "interrupted by SIGINT" in stderr and "Traceback" not in stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["workers"] == 2
    payload = checkpoint.load(run_dir / "checkpoints" / "last.pt")
    assert payload["counters"]["env_steps"] == summary["env_steps"]  # saved at the stop, not before
    assert_no_process_left(everything)


# ---- launching ------------------------------------------------------------------------------------
@pytest.mark.parametrize("run", [
    ("algo=da2c",),
    # A recurrent policy: the envs' states on every rank, minibatches of global env columns.
    ("algo=ppo", "env=cartpole_novel", "parallel=sync", "parallel.workers=2", "algo.n_epochs=2",
     "algo.batch_size=64", "model.recurrent_hidden=16"),
], ids=["da2c", "ppo-lstm"])
def test_torchrun_standalone_smoke_run(tmp_path, run):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("HYDRA_FULL_ERROR", None)
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(name, None)
    result = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node=2",
         "-m", "rlgrad", "train", *run, "experiment=smoke", "progress=none", "hydra.run.dir=run"],
        cwd=tmp_path, env={**env, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("run directory:") == 1  # the outcome is printed by rank 0 only
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["workers"] == 2 and summary["env_steps"] >= 1500
    assert (tmp_path / "run" / "metrics.csv").exists() and (tmp_path / "run" / ".hydra" / "config.yaml").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # rank 1 made no run directory
    # torch.distributed (gloo) and the shared memory of a local launch sum alike: the same run.
    train(compose_config(*run, "experiment=smoke", "progress=none"), tmp_path / "local")
    for name in ("metrics.csv", "eval.csv", "episodes.csv"):
        assert learning_rows(tmp_path / "local" / name) == learning_rows(tmp_path / "run" / name), name


def test_torchrun_ranks_above_zero_get_no_run_directory():
    assert not is_secondary_rank({})
    assert not is_secondary_rank({"RANK": "0", "WORLD_SIZE": "2"})
    assert is_secondary_rank({"RANK": "3", "WORLD_SIZE": "4"})
    overrides = secondary_rank_overrides("/tmp/scratch")
    assert "hydra.output_subdir=null" in overrides and overrides[-1] == "hydra.run.dir=/tmp/scratch"


def test_async_is_refused_under_torchrun(tmp_path, monkeypatch):
    monkeypatch.setenv("RANK", "0")
    monkeypatch.setenv("WORLD_SIZE", "2")
    config = load_config(compose_config(*SMOKE, "parallel=async"))
    with pytest.raises(ConfigError, match="parallel=async .* torchrun"):
        launch(config, tmp_path)


def test_config_checks_and_oversubscription_warning(caplog):
    with pytest.raises(ConfigError, match="parallel.workers=0 is invalid"):
        load_config(compose_config(*SMOKE, "parallel=sync", "parallel.workers=0"))
    with pytest.raises(ConfigError, match="parallel.workers=3 needs a parallel layout: add parallel=sync"):
        load_config(compose_config(*SMOKE, "parallel.workers=3"))
    with pytest.raises(ConfigError, match="algo.workers=0 is invalid"):  # da2c's alias names itself
        load_config(compose_config(*DA2C, "algo.workers=0"))
    with pytest.raises(ConfigError, match="algo.mode='hogwild' is not allowed"):
        load_config(compose_config(*DA2C, "algo.mode=hogwild"))
    assert not warn_if_oversubscribed(2, cores=2)
    with caplog.at_level("WARNING", logger="rlgrad"):
        assert warn_if_oversubscribed(3, cores=2)
    assert "parallel.workers=3 is more than the 2 CPU core(s)" in caplog.text


def test_start_method_forks_cpu_workers_on_linux_only():
    assert start_method("auto", "cpu") == ("fork" if sys.platform.startswith("linux") else "spawn")
    assert start_method("auto", "cuda") == "spawn"  # a forked child cannot use its parent's CUDA context
    assert start_method("spawn", "cpu") == "spawn"
    assert start_method("auto", "cpu", torch_threads=2) == "spawn"  # OpenMP's pool does not survive a fork
    with pytest.raises(ConfigError, match="fork is not safe with torch_threads=2"):
        start_method("fork", "cpu", torch_threads=2)
    assert start_method("auto", "cpu", threads=other_threads(trackers=True)) == "spawn"  # async + MLflow / W&B
    started, release = threading.Event(), threading.Event()
    helper = threading.Thread(target=lambda: (started.set(), release.wait()), name="notebook-io")
    helper.start()
    started.wait()
    try:
        # (Other tests in this process may have left threads too: W&B's, tqdm's monitor.)
        assert other_threads().startswith("other threads running in the launching process (")
        assert "notebook-io" in other_threads()
        assert start_method("auto", "cpu", threads=other_threads()) == "spawn"
        with pytest.raises(ConfigError, match=r"fork is not safe with other threads running in the launching process"):
            start_method("fork", "cpu", threads=other_threads())
    finally:
        release.set()
        helper.join()
    with pytest.raises(ConfigError, match="parallel.start_method=fork is not safe with device=cuda: use "
                                          "parallel.start_method=spawn"):
        start_method("fork", "cuda")
    with pytest.raises(ConfigError, match="parallel.start_method='forkserver' is not allowed"):
        load_config(compose_config(*DA2C, "parallel.start_method=forkserver"))


def _inherited_state(rank, nprocs, link) -> None:
    link.send({"handlers": [type(h).__name__ for h in logging.getLogger().handlers],
               "rlgrad_handlers": len(logging.getLogger("rlgrad").handlers),
               "sigint_default": signal.getsignal(signal.SIGINT) is signal.default_int_handler,
               "sigterm_default": signal.getsignal(signal.SIGTERM) == signal.SIG_DFL})


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork start: Linux only")
def test_a_forked_worker_keeps_none_of_the_launchers_log_files_or_signal_handlers(tmp_path):
    job_log = logging.FileHandler(tmp_path / "train.log")  # as Hydra's job log and the run's train.log
    logging.getLogger().addHandler(job_log)
    logging.getLogger("rlgrad").addHandler(job_log)
    previous = signal.signal(signal.SIGTERM, lambda *_: None)  # as the launcher's forwarding handler
    try:
        messages = run_group(_inherited_state, method="fork")
    finally:
        signal.signal(signal.SIGTERM, previous)
        logging.getLogger().removeHandler(job_log)
        logging.getLogger("rlgrad").removeHandler(job_log)
        job_log.close()
    for rank in (0, 1):
        assert messages[rank] == {"handlers": ["StreamHandler"], "rlgrad_handlers": 0, "sigint_default": True,
                                  "sigterm_default": True}, rank
    assert (tmp_path / "train.log").read_text() == ""


def test_forked_and_spawned_sync_workers_make_the_same_run(tmp_path, monkeypatch):
    """The start method is an implementation detail: the run's metrics are the same bits."""
    # Threads other tests leave in this process (W&B's) would make an explicit fork refused; they
    # do nothing while these runs go, and the refusal itself is tested above.
    monkeypatch.setattr("rlgrad.parallel.sync.other_threads", lambda: None)
    for method in ("fork", "spawn"):
        summary = train(compose_config(*DA2C, f"parallel.start_method={method}", "total_steps=1200",
                                       "eval.every_steps=600", "eval.episodes=2"), tmp_path / method)
        assert summary["status"] == "completed" and summary["workers"] == 2
    for name in ("metrics.csv", "eval.csv", "episodes.csv"):
        assert learning_rows(tmp_path / "fork" / name) == learning_rows(tmp_path / "spawn" / name), name


def test_sync_runs_scale_the_learning_rate_by_the_square_root_of_the_workers(tmp_path):
    """parallel=sync's lr_scaling=sqrt is the run with algo.lr x sqrt(2) typed in, schedule included."""
    import math

    common = (*DA2C, "total_steps=1200", "eval.every_steps=600", "eval.episodes=2", "algo.lr_schedule=linear")
    train(compose_config(*common, "algo.lr=0.002"), tmp_path / "scaled")
    train(compose_config(*common, f"algo.lr={0.002 * math.sqrt(2)!r}", "parallel.lr_scaling=none"), tmp_path / "typed")
    train(compose_config(*common, "algo.lr=0.002", "parallel.lr_scaling=none"), tmp_path / "unscaled")
    for name in ("metrics.csv", "eval.csv"):
        assert learning_rows(tmp_path / "scaled" / name) == learning_rows(tmp_path / "typed" / name), name
    assert learning_rows(tmp_path / "scaled" / "metrics.csv") != learning_rows(tmp_path / "unscaled" / "metrics.csv")
    assert "lr 0.00283 = algo.lr 0.002 x sqrt(2)" in (tmp_path / "scaled" / "train.log").read_text()


# With test_two_workers_learn_cartpole below (nstep sync, reinforce async, A2C both): every
# algorithm in every layout.
@pytest.mark.parametrize("algo, mode", [("reinforce", "sync"), ("nstep", "async")])
def test_every_algorithm_runs_in_every_layout(tmp_path, algo, mode):
    summary = train(compose_config(f"algo={algo}", f"parallel={mode}", *SMOKE, "total_steps=600",
                                   "eval.every_steps=0", "eval.episodes=2"), tmp_path)
    assert summary["status"] == "completed" and summary["workers"] == 2 and summary["env_steps"] >= 600
    assert summary["algo"] == algo and summary["episodes"] > 0


def test_an_episode_budget_counts_the_episodes_of_every_worker(tmp_path):
    budget = (*SMOKE, "algo=reinforce", "total_steps=1000000", "eval.every_steps=0", "eval.episodes=2",
              "checkpoint.every_steps=0")
    # Sync: an update brings 2 workers x 2 envs; of the last, 1 episode is left: worker 0's alone
    # (worker 1 collects none and adds a zero gradient), so the run ends on exactly 5.
    summary = train(compose_config(*budget, "parallel=sync", "total_episodes=5"), tmp_path / "sync")
    assert summary["status"] == "completed" and summary["episodes"] == 5
    workers = [int(r["worker"]) for r in read_csv(tmp_path / "sync" / "episodes.csv")]
    assert workers == [0, 0, 1, 1, 0]
    # Async: the global counter; workers updating at once may pass the budget by their last updates.
    summary = train(compose_config(*budget, "parallel=async", "total_episodes=6"), tmp_path / "async")
    assert summary["status"] == "completed" and 6 <= summary["episodes"] <= 6 + 2  # 1 update of the other worker
    assert summary["env_steps"] < 1000000


# ---- learning -------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("overrides", [("algo=da2c", "parallel=async"), ("algo=da2c",),
                                       ("algo=nstep", "parallel=sync"), ("algo=reinforce", "parallel=async")])
def test_two_workers_learn_cartpole(tmp_path, overrides):
    """``rlgrad train algo=nstep parallel=sync parallel.workers=2 stop_return=475`` and the others solve CartPole-v1."""
    summary = train(compose_config(*overrides, "parallel.workers=2", "progress=none", "stop_return=475",
                                   "total_steps=300000", "eval.every_steps=5000", "eval.episodes=20",
                                   "checkpoint.every_steps=0"), tmp_path)
    assert summary["status"] == "solved", summary
    assert summary["workers"] == 2


def _take_the_lock_and_die(lock) -> None:
    lock.acquire()
    os._exit(0)  # nothing releases a semaphore its dead holder took


def test_a_rank_waiting_for_a_lock_a_dead_worker_held_raises_peer_lost(monkeypatch):
    """A worker killed while it held the shared sum's lock: the others raise instead of hanging."""
    monkeypatch.setattr(world_module, "LOCK_TIMEOUT", 0.5)
    ctx = mp.get_context("fork")
    slots = SharedSlots.create(2, ctx)
    holder = ctx.Process(target=_take_the_lock_and_die, args=(slots.lock,))
    holder.start()
    holder.join(timeout=30)
    assert holder.exitcode == 0
    waiting, outcome = SharedMemorySum(slots, 0), {}

    def exchange():
        try:
            waiting(torch.zeros(3, dtype=torch.float64))
        except PeerLost as exc:
            outcome["error"] = str(exc)

    start = time.monotonic()
    thread = threading.Thread(target=exchange, daemon=True)  # daemon: a hang must not keep pytest alive
    thread.start()
    thread.join(timeout=10)
    assert not thread.is_alive(), "the wait for the lock hung"
    assert time.monotonic() - start < 5
    error = outcome["error"]
    assert "worker 0" in error and "0.5 s" in error and "\n" not in error
