"""Process topology of a run: one process (``LocalWorld``) or several (distributed A2C, ``algo=da2c``).

A :class:`~rlgrad.train.Trainer` talks to the other processes of its run only through a *world*,
five operations: ``rank / size / is_main``, ``sync_gradients(model)``, ``gather_episodes(steps,
returns, lengths)``, ``broadcast_flag(flag)`` and ``any(flag)``. ``LocalWorld`` is the
single-process case; ``TorchWorld`` implements them on ``torch.distributed``.

Distributed A2C runs in one of two modes (``algo.mode``), with ``algo.workers`` processes that each
step their own ``env.num_envs`` envs (so a run steps ``workers * num_envs`` envs in all):

**sync** (default): data-parallel gradient averaging. Every worker is a full ``Trainer`` with a
``TorchWorld``: the same seed gives every replica the same initial weights, env seeds are offset by
rank, each update all-reduces ONE flat gradient vector (sum / world size), and every replica steps
an identical optimizer on the identical averaged gradient, so the replicas stay bit-identical
without ever broadcasting weights. Rank 0 alone writes the run directory (metrics, TensorBoard,
evaluations, checkpoints, summary); the others send it their step counts and finished episodes
every update, so ``charts/episodic_return`` covers every worker and ``charts/sps`` is the total.
Launched two ways::

    rlgrad train algo=da2c algo.workers=4        # this process (the Hydra job) spawns 4 workers
    torchrun --nproc-per-node=4 -m rlgrad train algo=da2c   # one Hydra job per rank (any nodes)

    parent (Hydra job, owns the run dir)      torchrun agent (one per node)
      |-- worker 0 = rank 0 --writes--> run dir   |-- rank 0: rlgrad train (its Hydra run dir)
      |-- worker 1 = rank 1                       |-- rank 1..: rlgrad train (temporary dir, quiet)
      '-- ...  (gloo on CPU, nccl on CUDA; a TCPStore held by the parent is the rendezvous)

Under torchrun the standard ``RANK / WORLD_SIZE / LOCAL_RANK / MASTER_ADDR / MASTER_PORT``
variables define the group; ``algo.workers`` is ignored there (the world size is torchrun's).

**async**: the book's Hogwild variant, on one machine. The parent process builds the model, puts
its parameters and the optimizer's state tensors in shared memory and spawns the workers; each
worker collects from its own envs, computes its A2C gradient into its private ``.grad`` tensors and
steps the *shared* parameters and optimizer state in place, without locks. A shared counter holds
the global step count (workers stop at ``total_steps``); every ~0.1 s a worker pipes its finished
episodes and loss terms to the parent. The parent is a ``Trainer`` (``HogwildTrainer``) whose
update waits for those reports instead of computing one: logging, evaluation (on a snapshot of the
shared weights, while the workers go on), checkpoints, signals and the summary are the Trainer's.

**Local launch and faults.** Workers are started with the ``spawn`` method (never fork a process
that holds torch threads), each in its own process group, so a terminal's Ctrl-C reaches only the
parent, which forwards SIGINT/SIGTERM once to every worker: the Trainers finish their update, rank 0
saves a checkpoint and an ``interrupted`` summary, and the parent raises ``RunInterrupted`` (exit
130/143). Each worker has a pipe to the parent for its final report (done / interrupted / the
exception) and, in async mode, its statistics; the parent waits on the pipes and the process
sentinels together. When a worker raises or dies (even by SIGKILL), the others lose their gloo
peer within milliseconds and stop; the parent kills any that are still alive after
``FAILURE_GRACE`` seconds, writes a ``failed`` summary and raises :class:`WorkerFailed` naming the
worker and its exception, exit code or signal. Checkpoints are written atomically, so the last one
stays valid. A worker whose parent disappears stops itself (it watches its parent pid).
"""

from __future__ import annotations

import contextlib
import copy
import json
import logging
import math
import os
import signal
import socket
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from datetime import timedelta
from multiprocessing.connection import wait as wait_for
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from rlgrad.errors import ConfigError, TrainingDiverged, UserError

log = logging.getLogger("rlgrad")

FAILURE_GRACE = 10.0  # s a failed run's other workers get to stop on their own before SIGKILL
INTERRUPT_GRACE = 60.0  # s workers get to finish their update and save after SIGINT / SIGTERM
SECOND_SIGNAL_GRACE = 5.0  # s after a second Ctrl-C
COLLECTIVE_TIMEOUT = timedelta(minutes=10)  # a hang with every process alive (a dead one fails at once)
EPISODES_PER_EXCHANGE = 32  # episodes per rank and update that fit the one usual all_gather
STATS_EVERY = 0.1  # s between an async worker's reports to the parent
PARENT_CHECK_EVERY = 1.0  # s between a worker's checks that its parent is alive
TORCHRUN_VARS = ("RANK", "WORLD_SIZE")


class WorkerFailed(TrainingDiverged):
    """A worker of a distributed run raised, exited or was killed; the run was stopped.

    A ``TrainingDiverged`` so that the CLI reports it like any failed training (one line, exit 1)
    and ``Trainer.run`` records it as a ``failed`` status.
    """


class PeerLost(TrainingDiverged):
    """A collective failed: another worker stopped or became unreachable (a consequence, not a cause)."""


# ---- worlds ------------------------------------------------------------------------------------
class LocalWorld:
    rank = 0
    size = 1
    is_main = True

    def sync_gradients(self, model) -> None:
        """Average gradients across processes (nothing to do alone)."""

    def gather_episodes(self, steps: int, returns: list, lengths: list):
        """Total env steps and every process's finished episodes."""
        return steps, returns, lengths

    def broadcast_flag(self, flag: bool) -> bool:
        """Rank 0's decision (for example "solved"), for every process."""
        return flag

    def any(self, flag: bool) -> bool:
        """True on every process if it is true on any (for example a received signal)."""
        return flag


class TorchWorld:
    """The five world operations on an initialized ``torch.distributed`` process group.

    ``device`` is where the collectives' tensors live: the CPU for gloo, the rank's GPU for nccl.
    A failed collective raises :class:`PeerLost`.
    """

    def __init__(self, device: torch.device | str = "cpu"):
        if not dist.is_initialized():
            raise RuntimeError("TorchWorld needs an initialized torch.distributed process group")
        self.rank = dist.get_rank()
        self.size = dist.get_world_size()
        self.is_main = self.rank == 0
        self.device = torch.device(device)

    def _collective(self, what: str, fn, *args):
        try:
            return fn(*args)
        except RuntimeError as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise PeerLost(f"{what} failed on worker {self.rank}: another worker stopped or is unreachable "
                           f"({first[:200]})") from exc

    def sync_gradients(self, model) -> None:
        """Replace every gradient by its mean over the workers: one all-reduce of one flat vector.

        Every replica runs the same graph, so the same parameters have gradients on every rank and
        the flat layouts agree.
        """
        grads = [p.grad for p in model.parameters() if p.grad is not None]
        if not grads or self.size == 1:
            return
        flat = torch.cat([g.reshape(-1) for g in grads])
        self._collective("gradient all_reduce", dist.all_reduce, flat)
        flat.div_(self.size)
        offset = 0
        for g in grads:
            g.copy_(flat[offset:offset + g.numel()].view_as(g))
            offset += g.numel()

    def gather_episodes(self, steps: int, returns: list, lengths: list):
        """Total env steps, and the finished episodes of every rank in rank order.

        Usually one all_gather of a fixed-size row per rank, ``[steps, n, returns[:C], lengths[:C]]``
        (float64 holds all of them exactly); a second round carries any episodes past the first
        ``C = EPISODES_PER_EXCHANGE`` (every rank learns from the first round that it is needed).
        """
        cap = EPISODES_PER_EXCHANGE
        row = torch.zeros(2 + 2 * cap, dtype=torch.float64)
        row[0], row[1] = steps, len(returns)
        first = min(len(returns), cap)
        if first:
            row[2:2 + first] = torch.tensor(returns[:first], dtype=torch.float64)
            row[2 + cap:2 + cap + first] = torch.tensor(lengths[:first], dtype=torch.float64)
        rows = self._all_gather("episode all_gather", row)
        counts = [int(r[1]) for r in rows]
        episodes = [(r[2:2 + min(n, cap)], r[2 + cap:2 + cap + min(n, cap)]) for r, n in zip(rows, counts, strict=True)]
        longest = max(counts) - cap
        if longest > 0:
            extra = torch.zeros((2, longest), dtype=torch.float64)
            if len(returns) > cap:
                extra[0, :len(returns) - cap] = torch.tensor(returns[cap:], dtype=torch.float64)
                extra[1, :len(lengths) - cap] = torch.tensor(lengths[cap:], dtype=torch.float64)
            extras = self._all_gather("episode all_gather", extra)
            episodes = [(torch.cat([r, e[0, :max(n - cap, 0)]]), torch.cat([le, e[1, :max(n - cap, 0)]]))
                        for (r, le), e, n in zip(episodes, extras, counts, strict=True)]
        all_returns = [x for r, _ in episodes for x in r.tolist()]
        all_lengths = [int(x) for _, le in episodes for x in le.tolist()]
        return int(sum(r[0] for r in rows)), all_returns, all_lengths

    def _all_gather(self, what: str, tensor: torch.Tensor) -> list[torch.Tensor]:
        local = tensor.to(self.device)
        out = [torch.empty_like(local) for _ in range(self.size)]
        self._collective(what, dist.all_gather, out, local)
        return [t.cpu() for t in out]

    def broadcast_flag(self, flag: bool) -> bool:
        value = torch.tensor([int(bool(flag))], dtype=torch.int64, device=self.device)
        self._collective("flag broadcast", dist.broadcast, value, 0)
        return bool(value.item())

    def any(self, flag: bool) -> bool:
        value = torch.tensor([int(bool(flag))], dtype=torch.int64, device=self.device)
        self._collective("flag all_reduce", dist.all_reduce, value, dist.ReduceOp.MAX)
        return bool(value.item())


def _backend_and_device(device_name: str, local_rank: int) -> tuple[str, torch.device]:
    """gloo on CPU; nccl on CUDA, one GPU per process (``local_rank``)."""
    from rlgrad.train import resolve_device

    device = resolve_device(device_name)
    if device.type != "cuda":
        return "gloo", torch.device("cpu")
    count = torch.cuda.device_count()
    if local_rank >= count:
        raise ConfigError(f"device=cuda with {local_rank + 1}+ workers on a machine with {count} GPU(s): nccl needs "
                          "one GPU per worker; use fewer workers or device=cpu")
    torch.cuda.set_device(local_rank)  # "cuda" now means this rank's GPU, for the Trainer too
    return "nccl", torch.device("cuda", local_rank)


def init_torchrun(device_name: str = "cpu") -> TorchWorld:
    """Join the process group described by torchrun's variables (``env://``)."""
    local_rank = int(os.environ.get("LOCAL_RANK", os.environ["RANK"]))
    backend, device = _backend_and_device(device_name, local_rank)
    if not dist.is_initialized():
        dist.init_process_group(backend, timeout=COLLECTIVE_TIMEOUT)
    return TorchWorld(device)


def init_local(rank: int, world_size: int, store_port: int, device_name: str = "cpu") -> TorchWorld:
    """Join a localhost process group whose TCPStore the launching process holds on ``store_port``."""
    backend, device = _backend_and_device(device_name, rank)
    store = dist.TCPStore("127.0.0.1", store_port, world_size, is_master=False, timeout=timedelta(seconds=60))
    dist.init_process_group(backend, store=store, rank=rank, world_size=world_size, timeout=COLLECTIVE_TIMEOUT)
    return TorchWorld(device)


def shutdown() -> None:
    """Leave the process group (without it, gloo may abort the interpreter at exit after a failure)."""
    if dist.is_available() and dist.is_initialized():
        with contextlib.suppress(Exception):
            dist.destroy_process_group()


def under_torchrun(environ=os.environ) -> bool:
    return all(name in environ for name in TORCHRUN_VARS)


def is_secondary_torchrun_rank(environ=os.environ) -> bool:
    return under_torchrun(environ) and int(environ["RANK"]) != 0


def torchrun_rank_overrides(scratch: str) -> list[str]:
    """Hydra overrides for a torchrun process of rank > 0: no ``.hydra/``, no log file, and a
    throwaway run directory (given last, they win over the user's)."""
    return ["hydra.output_subdir=null", "hydra/job_logging=disabled", "hydra/hydra_logging=disabled",
            f"hydra.run.dir={scratch}"]


def prepare_torchrun_rank(environ=os.environ) -> list[str]:
    """For ``rlgrad train``: the extra Hydra overrides of this process (none unless it is a torchrun
    rank > 0, which also gets a quiet stdout so that the outcome is printed once, by rank 0).

    Each torchrun process is its own Hydra job; only rank 0's run directory holds the run.
    """
    if not is_secondary_torchrun_rank(environ):
        return []
    import atexit
    import shutil

    scratch = tempfile.mkdtemp(prefix=f"rlgrad-rank{environ['RANK']}-")
    atexit.register(shutil.rmtree, scratch, True)
    sys.stdout = open(os.devnull, "w")  # for the life of the process; errors still go to stderr
    return torchrun_rank_overrides(scratch)


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def warn_if_oversubscribed(workers: int, cores: int | None = None) -> bool:
    cores = available_cores() if cores is None else cores
    if workers > cores:
        log.warning("algo.workers=%d is more than the %d CPU core(s) available: the workers will share cores "
                    "and each run slower", workers, cores)
        return True
    return False


# ---- entry point -------------------------------------------------------------------------------
def train_da2c(config, run_dir: Path, resume_payload: dict | None = None) -> dict:
    """Run ``algo=da2c`` into ``run_dir``: under torchrun, or by launching the workers here.

    ``resume_payload`` (rank 0's ``last.pt``) restarts every replica from the same weights,
    optimizer and counters; only rank 0 saved its envs, so the other workers begin new episodes.
    """
    from rlgrad.train import Trainer

    algo = config.algo
    if under_torchrun():
        if algo.mode == "async":
            raise ConfigError("algo.mode=async shares one model in this machine's memory and cannot run under "
                              "torchrun: use algo.mode=sync, or launch with rlgrad train algo.workers=N")
        world = init_torchrun(config.device)
        if world.is_main and algo.workers != world.size:
            log.info("torchrun started %d processes: algo.workers=%d is not used", world.size, algo.workers)
        try:
            return _run_trainer(Trainer(config, run_dir, world=world), rank_payload(resume_payload, world.rank))
        finally:
            shutdown()
    warn_if_oversubscribed(algo.workers)
    if algo.mode == "async":
        return train_async(config, run_dir, resume_payload)
    if algo.workers == 1:  # one replica has nothing to average: plain A2C in this process
        return _run_trainer(Trainer(config, run_dir, world=LocalWorld()), resume_payload)
    return train_sync_local(config, run_dir, resume_payload)


def _run_trainer(trainer, resume_payload: dict | None = None) -> dict:
    try:
        return trainer.run(resume_payload)
    finally:
        trainer.close()


def rank_payload(payload: dict | None, rank: int) -> dict | None:
    """What rank ``rank`` resumes from: rank 0's checkpoint without rank 0's env state."""
    if payload is None or rank == 0:
        return payload
    return {**payload, "env_state": None}


# ---- local launcher ----------------------------------------------------------------------------
@dataclass
class FinalReport:
    """The last message of every worker: how its target ended."""

    kind: str  # done | interrupted | error | user_error
    detail: str | int | None = None  # the exception ("Type: message") or the exit code of an interruption
    secondary: bool = False  # an error caused by another worker's failure (a lost peer)


@dataclass
class _Exit:
    code: int
    report: FinalReport | None
    at: float


class WorkerGroup:
    """``nprocs`` spawned processes running ``target(rank, nprocs, conn, *args)``, watched together.

    ``conn`` is the worker's end of a pipe to this process: a target may ``conn.send(message)``
    any picklable message (``poll`` returns them); the final report is sent by the wrapper. A
    worker that raises, exits non-zero without having been interrupted, or dies makes ``poll`` /
    ``join`` stop the others and raise :class:`WorkerFailed` (or ``ConfigError`` for a user error).
    """

    def __init__(self, target, args: tuple = (), nprocs: int = 2, label: str = "da2c worker"):
        self.target, self.args, self.nprocs, self.label = target, args, nprocs, label
        self.ctx = mp.get_context("spawn")
        self.procs: list = []
        self.conns: list = []
        self.exits: dict[int, _Exit] = {}
        self.reports: dict[int, FinalReport] = {}
        self.deadline = math.inf  # past it, every live worker is killed
        self.killed: set[int] = set()  # ranks this process killed: not a cause of failure
        self.stopped: set[int] = set()  # ranks this process sent SIGTERM after a failure
        self.signals: list[int] = []
        self.failure_seen: float | None = None

    def start(self) -> None:
        parent_pid = os.getpid()
        for rank in range(self.nprocs):
            reader, writer = self.ctx.Pipe(duplex=False)
            proc = self.ctx.Process(target=_worker_main, name=f"{self.label} {rank}",
                                    args=(self.target, rank, self.nprocs, writer, parent_pid, self.args))
            proc.start()
            writer.close()  # the worker holds the only write end: EOF on the reader means it is gone
            self.procs.append(proc)
            self.conns.append(reader)
            log.info("started %s %d (pid %d)", self.label, rank, proc.pid)

    def alive(self) -> list[int]:
        return [r for r in range(len(self.procs)) if r not in self.exits]

    # -- watching --
    def poll(self, timeout: float) -> list[tuple[int, object]]:
        """Messages that arrived within ``timeout``; raises once a failure is established."""
        messages: list[tuple[int, object]] = []
        live = self.alive()
        waitables = [self.conns[r] for r in live if not self.conns[r].closed] + [self.procs[r].sentinel for r in live]
        if waitables:
            wait_for(waitables, timeout=timeout)
        for rank in live:
            messages.extend((rank, m) for m in self._drain(rank))
        now = time.monotonic()
        for rank in live:
            proc = self.procs[rank]
            if proc.exitcode is not None:
                messages.extend((rank, m) for m in self._drain(rank))  # what it sent just before exiting
                proc.join()
                self.exits[rank] = _Exit(proc.exitcode, self.reports.get(rank), now)
        if self.failure_seen is None and self._failures():
            self.failure_seen = now
            self.stop_others(now + FAILURE_GRACE)
        if now > self.deadline:
            self.kill()
        if self.failure_seen is not None and not self.alive():
            raise self._error()
        return messages

    def _drain(self, rank: int) -> list:
        conn, out = self.conns[rank], []
        try:
            while not conn.closed and conn.poll():
                message = conn.recv()
                if isinstance(message, FinalReport):
                    self.reports[rank] = message
                else:
                    out.append(message)
        except EOFError:  # the worker is gone and everything it sent has been read
            conn.close()
        except Exception as exc:  # noqa: BLE001 - e.g. a tensor whose sender exited before it was read
            log.warning("lost a message from %s %d: %s: %s", self.label, rank, type(exc).__name__, exc)
            conn.close()
        return out

    def join(self, timeout: float = math.inf) -> list[tuple[int, object]]:
        """Wait for every worker to exit; returns the messages they sent (raises on failure)."""
        end = time.monotonic() + timeout
        messages = []
        while self.alive():
            messages.extend(self.poll(0.2))
            if time.monotonic() > end:
                self.kill()
        messages.extend(self.poll(0))
        return messages

    def _failures(self) -> list[tuple[int, _Exit]]:
        out = []
        for rank, ex in self.exits.items():
            kind = ex.report.kind if ex.report else None
            if rank in self.killed or kind in ("done", "interrupted"):  # its report is what counts
                continue
            out.append((rank, ex))
        return out

    def describe(self, rank: int, ex: _Exit) -> str:
        who = f"{self.label} {rank} of {self.nprocs} (pid {self.procs[rank].pid})"
        if ex.report and ex.report.kind in ("error", "user_error"):
            return f"{who} failed: {ex.report.detail}"
        if ex.code < 0:
            name = signal.Signals(-ex.code).name if -ex.code in signal.valid_signals() else f"signal {-ex.code}"
            return f"{who} was killed by {name}"
        return f"{who} exited with code {ex.code} without reporting an error"

    def _error(self) -> Exception:
        """The root cause: a worker's own failure before one that only lost its peers or was
        stopped by this process."""
        failures = self._failures()

        def primary(rank: int, ex: _Exit) -> bool:
            if ex.report is not None and ex.report.kind in ("error", "user_error"):
                return not ex.report.secondary
            return rank not in self.stopped  # died or exited on its own

        causes = [(r, ex) for r, ex in failures if primary(r, ex)]
        rank, ex = min(causes or failures, key=lambda item: (item[1].at, item[0]))
        if ex.report and ex.report.kind == "user_error":
            return ConfigError(ex.report.detail)
        others = len(self.procs) - 1
        suffix = f"; the other {others} worker(s) were stopped" if others else ""
        return WorkerFailed(self.describe(rank, ex) + suffix)

    # -- acting --
    def signal(self, signum: int) -> None:
        """Forward a signal to every live worker and give them time to finish their update."""
        self.signals.append(signum)
        grace = INTERRUPT_GRACE if len(self.signals) == 1 else SECOND_SIGNAL_GRACE
        self.deadline = min(self.deadline, time.monotonic() + grace)
        for rank in self.alive():
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.procs[rank].pid, signum)

    def stop_others(self, deadline: float) -> None:
        """After a failure: SIGTERM makes a worker stop after its update (sync workers usually
        fail first, on the lost peer); whoever is still alive at ``deadline`` is killed."""
        self.deadline = min(self.deadline, deadline)
        for rank in self.alive():
            if self.procs[rank].exitcode is None:
                self.stopped.add(rank)
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.procs[rank].pid, signal.SIGTERM)

    def kill(self) -> None:
        for rank in self.alive():
            proc = self.procs[rank]
            if proc.is_alive():
                log.warning("killing %s %d (pid %d): it did not stop in time", self.label, rank, proc.pid)
                self.killed.add(rank)
                proc.kill()

    def close(self, grace: float = FAILURE_GRACE) -> None:
        """Make sure no worker outlives this: wait up to ``grace``, then SIGKILL; reap all."""
        end = time.monotonic() + grace
        for proc in self.procs:
            proc.join(max(0.0, end - time.monotonic()))
        for proc in self.procs:
            if proc.is_alive():
                proc.kill()
            proc.join()
        for conn in self.conns:
            conn.close()


READY = "ready"  # an async worker has built its envs and optimizer


@contextlib.contextmanager
def forwarding_signals(group: WorkerGroup):
    """While inside: SIGINT / SIGTERM to this process go to every worker (they are in their own
    process groups, so a terminal's Ctrl-C reaches them only this way, exactly once)."""
    previous = {}

    def handler(signum, _frame):
        log.warning("%s received: stopping the workers after their current update", signal.Signals(signum).name)
        group.signal(signum)

    with contextlib.suppress(ValueError):  # not the main thread: nothing to forward
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, handler)
    try:
        yield group
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


def _worker_main(target, rank: int, nprocs: int, conn, parent_pid: int, args: tuple) -> None:
    """A spawned worker: run ``target``, send the final report, leave the process group, exit."""
    from rlgrad.train import RunInterrupted

    with contextlib.suppress(OSError, AttributeError):
        os.setpgid(0, 0)  # the terminal's Ctrl-C goes to the parent, which forwards it once
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format=f"[%(asctime)s][worker {rank}][%(levelname)s] - %(message)s")
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    code, report = 0, FinalReport("done")
    try:
        target(rank, nprocs, conn, *args)
    except RunInterrupted as exc:
        code, report = exc.exit_code, FinalReport("interrupted", exc.exit_code)
    except KeyboardInterrupt:
        code, report = 130, FinalReport("interrupted", 130)
    except UserError as exc:
        code, report = 2, FinalReport("user_error", str(exc))
    except BaseException as exc:  # noqa: BLE001 - every failure is reported to the parent
        code = 1
        report = FinalReport("error", f"{type(exc).__name__}: {exc}", secondary=isinstance(exc, PeerLost))
        if not isinstance(exc, (PeerLost, TrainingDiverged)):
            import traceback

            traceback.print_exc()
    finally:
        # The report first: leaving the group makes the peers fail, and the parent must know why.
        with contextlib.suppress(OSError, ValueError):
            conn.send(report)
            conn.close()
        shutdown()
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
    # Everything is written and reported. Skipping the interpreter's teardown avoids gloo's rare
    # "terminate called without an active exception" abort while torch's C++ threads are destroyed.
    os._exit(code)


def _watch_parent(parent_pid: int) -> None:
    """Stop this worker if its parent dies (even by SIGKILL): first gently, then for sure."""
    while os.getppid() == parent_pid:
        time.sleep(PARENT_CHECK_EVERY)
    log.warning("the launching process (pid %d) is gone: stopping", parent_pid)
    os.kill(os.getpid(), signal.SIGTERM)  # the Trainer stops after its update and saves
    time.sleep(INTERRUPT_GRACE)
    os._exit(1)


def _pin_gloo_to_loopback() -> None:
    """Local runs talk over the loopback, whatever interface the hostname resolves to."""
    if "GLOO_SOCKET_IFNAME" in os.environ:
        return
    with contextlib.suppress(OSError, AttributeError):
        names = [name for _, name in socket.if_nameindex()]
        for name in ("lo", "lo0"):
            if name in names:
                os.environ["GLOO_SOCKET_IFNAME"] = name
                return


# ---- sync mode, local launch ---------------------------------------------------------------------
def _sync_worker(rank: int, nprocs: int, conn, store_port: int, config, run_dir: str, resume_payload) -> None:
    from rlgrad.train import Trainer

    _pin_gloo_to_loopback()
    world = init_local(rank, nprocs, store_port, config.device)
    _run_trainer(Trainer(config, Path(run_dir), world=world), rank_payload(resume_payload, rank))


def train_sync_local(config, run_dir: Path, resume_payload: dict | None = None) -> dict:
    """Spawn ``algo.workers`` sync workers on this machine; rank 0 writes ``run_dir``."""
    from rlgrad.config import to_container
    from rlgrad.train import SUMMARY_FILE, RunInterrupted

    run_dir = Path(run_dir)
    summary_path = run_dir / SUMMARY_FILE
    before = summary_path.stat().st_mtime_ns if summary_path.exists() else None
    # The parent holds the rendezvous store: its port is bound before any worker needs it.
    store = dist.TCPStore("127.0.0.1", 0, config.algo.workers, is_master=True, wait_for_workers=False,
                          timeout=timedelta(seconds=60))
    group = WorkerGroup(_sync_worker, (store.port, config, str(run_dir), resume_payload), config.algo.workers)
    with forwarding_signals(group):  # also around close(): a late Ctrl-C must not orphan a worker
        try:
            group.start()
            group.join()
        except WorkerFailed as exc:
            _record_failure(run_dir, summary_path, before, to_container(config), str(exc))
            raise
        finally:
            group.close()
    if all(rank in group.reports and group.reports[rank].kind == "done" for rank in range(group.nprocs)):
        return json.loads(summary_path.read_text())  # even if a signal came as they finished
    interrupted = [r.detail for r in group.reports.values() if r.kind == "interrupted"]
    signum = group.signals[0] if group.signals else _SIGNAL_OF_EXIT_CODE.get(interrupted[0] if interrupted else 0)
    raise RunInterrupted(signum or signal.SIGINT)


_SIGNAL_OF_EXIT_CODE = {130: signal.SIGINT, 143: signal.SIGTERM}


def _record_failure(run_dir: Path, summary_path: Path, before, cfg: dict, error: str) -> None:
    """Rank 0 may have written a ``failed`` summary (with its counters) or none at all (killed)."""
    from rlgrad.train import failed_summary, write_summary

    written = summary_path.exists() and summary_path.stat().st_mtime_ns != before
    if written:
        with contextlib.suppress(OSError, ValueError):
            summary = json.loads(summary_path.read_text())
            summary.update(status="failed", error=error)
            write_summary(run_dir, summary)
            return
    failed_summary(run_dir, cfg, error)


# ---- async (Hogwild) mode ------------------------------------------------------------------------
def share_optimizer_state(optimizer: torch.optim.Optimizer) -> None:
    """Create the optimizer's state now and move it to shared memory, for every worker to update.

    One step on zero gradients makes torch build the state exactly as it would lazily (it leaves
    the parameters of Adam and RMSprop unchanged); zeroing it afterwards gives the initial state.
    """
    params = [p for group in optimizer.param_groups for p in group["params"]]
    saved = [p.grad for p in params]
    for p in params:
        p.grad = torch.zeros_like(p)
    before = [p.detach().clone() for p in params]
    optimizer.step()
    for p, old in zip(params, before, strict=True):
        p.data.copy_(old)
    for p, grad in zip(params, saved, strict=True):
        p.grad = grad
    for state in optimizer.state.values():
        for value in state.values():
            if torch.is_tensor(value):
                value.zero_()
                value.share_memory_()


def _async_worker(rank: int, nprocs: int, conn, config, policy, optimizer_state: list, global_steps, stop) -> None:
    """One Hogwild worker: its own envs and gradients, the shared weights and optimizer state."""
    from rlgrad.algos import make_algorithm
    from rlgrad.envs import make_vec_env
    from rlgrad.rollout import Collector
    from rlgrad.train import build_optimizer, seed_everything

    stopping = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda s, _f: stopping.append(s))
    torch.set_num_threads(config.torch_threads)
    seed_everything(config.seed + 7919 * (rank + 1))  # each worker samples its own actions
    envs = make_vec_env(config.env, config.env.num_envs)
    try:
        collector = Collector(envs, policy, config.seed + rank * config.env.num_envs, torch.device("cpu"))
        algorithm = make_algorithm(config.algo, policy, collector)
        optimizer = build_optimizer(config.algo, policy.parameters())
        for p, state in zip(policy.parameters(), optimizer_state, strict=True):
            optimizer.state[p] = state  # the shared tensors themselves: steps update them in place
        max_norm = config.algo.max_grad_norm if config.algo.max_grad_norm is not None else math.inf
        conn.send(READY)
        report = _StatsReport()
        while not stop.is_set() and not stopping and global_steps.value < config.total_steps:
            batch = algorithm.collect()
            terms = algorithm.losses(batch)
            loss = terms.pop("loss")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(policy.parameters(), max_norm)
            values = {"loss": float(loss.detach()), **{k: float(v) for k, v in terms.items()},
                      "grad_norm": float(grad_norm)}
            for name, value in values.items():
                if not math.isfinite(value) and name != "explained_variance":
                    raise TrainingDiverged(f"losses/{name} became {value} in worker {rank} near step "
                                           f"{global_steps.value}: lower algo.lr or set algo.max_grad_norm")
            optimizer.step()
            with global_steps.get_lock():
                global_steps.value += batch.steps
            report.add(batch, values)
            if report.due():
                conn.send(report.pop())
        conn.send(report.pop())
    finally:
        envs.close()
    if stopping and not stop.is_set():
        from rlgrad.train import RunInterrupted

        raise RunInterrupted(stopping[0])  # signalled directly, not told to stop by the parent


class _StatsReport:
    """What an async worker has done since its last message to the parent."""

    def __init__(self):
        self.last = time.monotonic()
        self.clear()

    def clear(self) -> None:
        self.steps, self.updates, self.returns, self.lengths, self.terms = 0, 0, [], [], {}

    def add(self, batch, values: dict) -> None:
        self.steps += batch.steps
        self.updates += 1
        self.returns.extend(batch.episodes.returns)
        self.lengths.extend(batch.episodes.lengths)
        for name, value in values.items():
            self.terms[name] = self.terms.get(name, 0.0) + value

    def due(self) -> bool:
        return time.monotonic() - self.last >= STATS_EVERY

    def pop(self) -> dict:
        message = {"steps": self.steps, "updates": self.updates, "returns": self.returns,
                   "lengths": self.lengths, "terms": self.terms}
        self.last = time.monotonic()
        self.clear()
        return message


def _hogwild_trainer_class():
    from rlgrad.train import Trainer, resolve_device

    class HogwildTrainer(Trainer):
        """The parent of an async run: a Trainer whose updates are the workers' reports.

        Its policy and optimizer state live in shared memory; the workers change them. Everything
        else (logging, evaluation, checkpoints, signals, summary) is the Trainer's own.
        """

        def __init__(self, config, run_dir: Path):
            if resolve_device(config.device).type != "cpu":
                raise ConfigError("algo.mode=async shares the model in CPU memory: use device=cpu, "
                                  "or algo.mode=sync for GPUs")
            super().__init__(config, run_dir, world=LocalWorld())
            self.policy.share_memory()
            share_optimizer_state(self.optimizer)
            self.shared_state = [self.optimizer.state[p] for p in self.policy.parameters()]
            ctx = mp.get_context("spawn")
            self.global_steps = ctx.Value("q", 0)
            self.stop_event = ctx.Event()
            self.group = WorkerGroup(_async_worker, (config, self.policy, self.shared_state, self.global_steps,
                                                     self.stop_event), config.algo.workers)
            self.snapshot = None

        def load_state_dict(self, payload: dict) -> None:
            super().load_state_dict(payload)  # weights are copied into the shared tensors in place...
            for p, shared in zip(self.policy.parameters(), self.shared_state, strict=True):
                for key, value in self.optimizer.state[p].items():  # ...the optimizer state is not
                    shared[key].copy_(value)
                self.optimizer.state[p] = shared

        def run(self, resume_payload: dict | None = None) -> dict:
            try:
                return super().run(resume_payload)
            finally:
                self._stop_workers()
                self.group.close()

        def _stop_workers(self) -> None:
            """Workers finish their update and report; failures after the end do not matter."""
            if self.stop_event.is_set():
                return
            self.stop_event.set()
            with contextlib.suppress(WorkerFailed, ConfigError):
                for _, message in self.group.join(timeout=FAILURE_GRACE):
                    if isinstance(message, dict):
                        self._add(message)

        def _update(self) -> None:
            if not self.group.procs:
                self._start_workers()
            while True:
                messages = [(r, m) for r, m in self.group.poll(0.2) if isinstance(m, dict)]
                if messages or self.signal_received is not None:
                    break
                if not self.group.alive():  # every worker has stopped and reported
                    if self.global_steps.value < self.config.total_steps:
                        log.warning("every worker stopped before total_steps: ending the run as interrupted")
                        self.signal_received = self.signal_received or signal.SIGTERM
                    else:  # they are done: never wait for reports that cannot come
                        self.counters.env_steps = max(self.counters.env_steps, self.global_steps.value)
                    return
            for _, message in messages:
                self._add(message)
            if self.progress is not None:
                recent = sum(self.recent_returns) / len(self.recent_returns) if self.recent_returns else float("nan")
                self.progress.update(self.counters.env_steps, self.counters.episodes, recent, self._sps(),
                                     self.counters.final_eval_return)

        def _start_workers(self) -> None:
            """Here rather than in ``run``: after a resume has loaded the shared state."""
            self.global_steps.value = self.counters.env_steps
            self.group.start()
            ready = 0
            while ready < self.group.nprocs and self.signal_received is None:
                for _, message in self.group.poll(0.2):
                    if message == READY:
                        ready += 1
                    else:  # a worker that is ready already reports
                        self._add(message)
            self.started = time.monotonic()  # like sync workers, the clock starts once they are set up

        def _add(self, message: dict) -> None:
            c, pending = self.counters, self.pending
            c.env_steps += message["steps"]
            c.episodes += len(message["returns"])
            c.updates += message["updates"]
            pending.returns.extend(message["returns"])
            self.recent_returns.extend(message["returns"])
            pending.lengths.extend(message["lengths"])
            pending.updates += message["updates"]
            for name, total in message["terms"].items():
                pending.terms[name] = pending.terms.get(name, 0.0) + total

        def _evaluate(self, final: bool = False) -> bool:
            # The workers go on changing the shared weights: evaluate (and save as best.pt) a copy,
            # at the step count of the copy (the shared counter; reports lag up to STATS_EVERY).
            reported = self.counters.env_steps
            self.counters.env_steps = max(reported, self.global_steps.value)
            shared, self.policy = self.policy, copy.deepcopy(self.policy)
            self.snapshot = self.policy
            try:
                return super()._evaluate(final)
            finally:
                self.policy = shared
                self.counters.env_steps = reported  # the reports still to come count the rest

        def _finish(self, status: str, error: str | None, save: bool) -> dict:
            self._stop_workers()  # the last checkpoint holds the weights the workers left
            if status == "solved" and self.snapshot is not None:
                self.policy.load_state_dict(self.snapshot.state_dict())  # ...or the ones that solved it
            return super()._finish(status, error, save)

        def summary(self, status: str, error: str | None) -> dict:
            return super().summary(status, error) | {"workers": self.config.algo.workers}

    return HogwildTrainer


def train_async(config, run_dir: Path, resume_payload: dict | None = None) -> dict:
    """Hogwild A2C: this process logs, evaluates and checkpoints; ``algo.workers`` processes learn."""
    HogwildTrainer = _hogwild_trainer_class()
    return _run_trainer(HogwildTrainer(config, Path(run_dir)), resume_payload)
