"""Worker processes on this machine: started, watched together, stopped together.

Workers start by ``fork`` where that is safe (one-thread CPU workers on Linux: see
:func:`start_method`; a forked worker drops the log and signal handlers it inherits) and by
``spawn`` otherwise. Each runs in its own process group, so a terminal's Ctrl-C reaches only the
launching process, which forwards SIGINT/SIGTERM/SIGUSR2 once to every worker (:func:`forwarding_signals`).
Each worker has a pipe to the launcher: its target may send any picklable message on it, and the
wrapper sends a :class:`FinalReport` at the end (done / interrupted / the exception, and the target's result).
The launcher waits on the pipes and the process sentinels together. When a worker raises or dies
(even by SIGKILL), the others are told to stop and killed if still alive ``FAILURE_GRACE`` seconds
later, and :class:`~rlgrad.errors.WorkerFailed` names the worker and its exception, exit code or
signal. A worker whose launcher disappears stops itself (it watches its parent pid).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import wait as wait_for
from typing import TYPE_CHECKING, cast

import torch.multiprocessing as mp

from rlgrad.errors import (
    SIGNAL_EXIT_CODES,
    STOP_SIGNALS,
    ConfigError,
    PeerLost,
    RunInterrupted,
    TrainingFailed,
    UserError,
    WorkerFailed,
)
from rlgrad.parallel.sync_world import shutdown

if TYPE_CHECKING:
    from multiprocessing.context import ForkContext, ForkServerContext, SpawnContext

log = logging.getLogger("rlgrad")

FAILURE_GRACE = 10.0  # s a failed run's other workers get to stop on their own before SIGKILL
INTERRUPT_GRACE = 60.0  # s workers get to finish their update and save after SIGINT / SIGTERM
SECOND_SIGNAL_GRACE = 5.0  # s after a second Ctrl-C
PARENT_CHECK_EVERY = 1.0  # s between a worker's checks that its parent is alive
READY = "ready"  # a worker that has built everything and is about to learn


@dataclass
class FinalReport:
    """The last message of every worker: how its target ended."""

    kind: str  # done | interrupted | error | user_error
    detail: str | int | None = None  # the exception ("Type: message") or the exit code of an interruption
    secondary: bool = False  # an error caused by another worker's failure (a lost peer)
    result: object = None  # what the target left in ``link.result`` (sync rank 0: its summary)


class WorkerLink:
    """A worker's end of its pipe: ``send`` messages; set ``result`` for the final report."""

    def __init__(self, conn):
        self.conn = conn
        self.result = None

    def send(self, message) -> None:
        self.conn.send(message)


@dataclass
class _Exit:
    code: int
    report: FinalReport | None
    at: float


class WorkerGroup:
    """``nprocs`` processes running ``target(rank, nprocs, link, *args)``, watched together.

    ``poll`` / ``join`` return the messages the targets sent; a worker that raises, exits
    non-zero without having been interrupted, or dies makes them stop the others and raise
    :class:`WorkerFailed` (or ``ConfigError`` for a user error found in a worker).
    """

    def __init__(self, target, args: tuple = (), nprocs: int = 2, label: str = "worker", on_failure=None,
                 method: str = "spawn"):
        """``on_failure()``: called once when a failure is established, before the others are stopped.
        ``method``: the multiprocessing start method (:func:`start_method`)."""
        self.target, self.args, self.nprocs, self.label = target, args, nprocs, label
        self.on_failure = on_failure
        self.method = method
        # One of the three start methods (get_context of a str is typed as the base, which has no Process).
        self.ctx = cast("SpawnContext | ForkContext | ForkServerContext", mp.get_context(method))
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
                                    args=(self.target, rank, self.nprocs, writer, parent_pid, self.args,
                                          self.method == "fork"))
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
            if self.on_failure is not None:
                self.on_failure()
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

    def interrupted_by(self) -> int:
        """The signal that interrupted the workers (forwarded here, or the one they report)."""
        if self.signals:
            return self.signals[0]
        codes = {code: signum for signum, code in SIGNAL_EXIT_CODES.items()}
        for report in self.reports.values():
            if report.kind == "interrupted" and report.detail in codes:
                return codes[report.detail]
        return signal.SIGINT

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


@contextlib.contextmanager
def forwarding_signals(group: WorkerGroup):
    """While inside: SIGINT / SIGTERM / SIGUSR2 to this process go to every worker (they are in their
    own process groups, so a terminal's Ctrl-C reaches them only this way, exactly once)."""
    previous = {}

    def handler(signum, _frame):
        log.warning("%s received: stopping the workers after their current update", signal.Signals(signum).name)
        group.signal(signum)

    with contextlib.suppress(ValueError):  # not the main thread: nothing to forward
        for signum in STOP_SIGNALS:
            previous[signum] = signal.signal(signum, handler)
    try:
        yield group
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


def start_method(requested: str, device_type: str, torch_threads: int = 1, threads: str | None = None) -> str:
    """The start method of this machine's workers for ``parallel.start_method=requested``.

    ``auto`` forks CPU workers on Linux that run torch on one thread (the default): a forked
    worker has torch and rlgrad imported already (a spawned one imports them again, about a
    second on a small machine, in every worker). Fork is never used for CUDA (a forked child
    cannot use its parent's CUDA context), off Linux (macOS's system libraries are not fork-safe;
    Windows has no fork), with ``torch_threads`` > 1 (OpenMP's thread pool does not survive a
    fork: a forked worker's first threaded op can hang if the launcher ever ran one), nor while
    the launching process runs other threads (``threads``, from :func:`other_threads`: a fork
    copies the calling thread only, and a lock another thread held stays locked in the worker)."""
    why = None
    if device_type != "cpu":
        why = f"device={device_type}"
    elif not sys.platform.startswith("linux"):
        why = f"this platform ({sys.platform})"
    elif torch_threads != 1:
        why = f"torch_threads={torch_threads} (OpenMP's threads do not survive a fork)"
    elif threads is not None:
        why = threads
    if why is None:
        return "fork" if requested == "auto" else requested
    if requested == "fork":
        raise ConfigError(f"parallel.start_method=fork is not safe with {why}: "
                          f"use parallel.start_method=spawn (or auto)")
    return "spawn"


def other_threads(trackers: bool = False) -> str | None:
    """What makes the launching process multi-threaded at the fork, or None. ``trackers``: an
    async run's launcher will start MLflow or W&B (their threads start after this check)."""
    if trackers:
        return "parallel=async and logger=mlflow or wandb (their threads run in the launching process)"
    names = [t.name for t in threading.enumerate() if t is not threading.current_thread()]
    return f"other threads running in the launching process ({', '.join(names)})" if names else None


def _forget_the_parents_state() -> None:
    """What a forked worker must not keep of its launcher: the log handlers (Hydra's job log,
    the run's train.log: a worker logs to stderr only, as a spawned one does) and the signal
    handlers (the launcher's forwarding or its trainer's), until the worker installs its own."""
    for logger in [logging.getLogger(), *logging.Logger.manager.loggerDict.values()]:
        if isinstance(logger, logging.Logger):
            for handler in list(logger.handlers):
                logger.removeHandler(handler)  # not closed: the launcher's copy is still in use
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.default_int_handler if signum == signal.SIGINT else signal.SIG_DFL)


def _worker_main(target, rank: int, nprocs: int, conn, parent_pid: int, args: tuple, forked: bool = False) -> None:
    """A worker: run ``target``, send the final report, leave the process group, exit."""
    if forked:
        _forget_the_parents_state()
    with contextlib.suppress(OSError, AttributeError):
        os.setpgid(0, 0)  # the terminal's Ctrl-C goes to the parent, which forwards it once
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format=f"[%(asctime)s][worker {rank}][%(levelname)s] - %(message)s")
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    link = WorkerLink(conn)
    code, report = 0, FinalReport("done")
    try:
        target(rank, nprocs, link, *args)
    except RunInterrupted as exc:
        code, report = exc.exit_code, FinalReport("interrupted", exc.exit_code)
    except KeyboardInterrupt:
        code, report = 130, FinalReport("interrupted", 130)
    except UserError as exc:
        code, report = 2, FinalReport("user_error", str(exc))
    except BaseException as exc:  # noqa: BLE001 - every failure is reported to the parent
        code = 1
        report = FinalReport("error", f"{type(exc).__name__}: {exc}", secondary=isinstance(exc, PeerLost))
        if not isinstance(exc, TrainingFailed):
            import traceback

            traceback.print_exc()
    finally:
        report.result = link.result
        # The report first: the parent must know why before it sees this process gone and stops the others.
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
    os.kill(os.getpid(), signal.SIGTERM)  # the trainer stops after its update and saves
    time.sleep(INTERRUPT_GRACE)
    os._exit(1)


def pin_gloo_to_loopback() -> None:
    """Local runs talk over the loopback, whatever interface the hostname resolves to."""
    if "GLOO_SOCKET_IFNAME" in os.environ:
        return
    with contextlib.suppress(OSError, AttributeError):
        names = [name for _, name in socket.if_nameindex()]
        for name in ("lo", "lo0"):
            if name in names:
                os.environ["GLOO_SOCKET_IFNAME"] = name
                return


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def warn_if_oversubscribed(workers: int, cores: int | None = None) -> bool:
    cores = available_cores() if cores is None else cores
    if workers > cores:
        log.warning("parallel.workers=%d is more than the %d CPU core(s) available: the workers will share cores "
                    "and each run slower", workers, cores)
        return True
    return False
