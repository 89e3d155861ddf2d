"""The world of a sync run: one sum over the ranks per update.

Every replica has the same parameters, so their flat gradient buffers (``rlgrad.optim``) agree.
An update's exchange packs everything the ranks share into ONE float64 vector and sums it over
the ranks once::

    [ gradients (P values) | moments (M values) | rank 0's block | rank 1's block | ... ]
    block = [steps, episodes, stop, returns[:C], lengths[:C]]   (zeros in the other ranks' blocks)

so the sum gives every rank the summed gradients (then divided by the world size), the summed
moments of the normalization statistics, every rank's steps and finished episodes, and whether
any rank asked to stop. float64 holds every float32 gradient, step count and episode return
exactly. A second, rarer sum carries the episodes past the first ``C = EPISODES_PER_EXCHANGE`` of
any rank (every rank learns from the first round that it is needed). At a checkpoint,
:meth:`SyncWorld.gather` brings every rank's own state (its envs, collector and RNG) to rank 0 in
two more sums: each rank's byte count, then the bytes, one value per byte, in disjoint ranges.

Two ways to sum, one :class:`SyncWorld`:

- ``torch.distributed``'s ``all_reduce`` (gloo on CPU, nccl on GPUs): torchrun's ranks on any
  number of machines, and local runs on GPUs (:func:`init_torchrun`, :func:`init_local`).
- :class:`SharedMemorySum`: the ranks of a CPU run launched on this machine write their vectors
  into shared memory and each adds them up in rank order (:func:`init_shared`). A gloo
  ``all_reduce`` hands its work to two helper threads and costs 0.5-1.5 ms here whatever its
  size, as much as the update of 8 CartPole envs; this costs a few microseconds when every rank
  has a core, so 2 workers run nearly twice as fast as one.

A failed sum raises :class:`~rlgrad.errors.PeerLost`.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import time
from dataclasses import dataclass
from datetime import timedelta
from typing import TYPE_CHECKING

import torch
import torch.distributed as dist

from rlgrad.build import resolve_device
from rlgrad.errors import ConfigError, PeerLost
from rlgrad.stats import UpdateStats

if TYPE_CHECKING:
    from multiprocessing.synchronize import Lock

COLLECTIVE_TIMEOUT = timedelta(minutes=10)  # a hang with every process alive (a dead one fails at once)
EPISODES_PER_EXCHANGE = 32  # episodes per rank and update that fit the one usual collective
HEADER = 3  # steps, episodes, stop


class SyncWorld:
    """The world operations of a sync run, over ``all_reduce_sum(tensor)``: sums ``tensor`` over
    the ranks in place, the same result on every rank.

    ``device`` is where the exchanged tensors live: the CPU, or the rank's GPU for nccl.
    """

    def __init__(self, rank: int, size: int, all_reduce_sum, device: torch.device | str = "cpu"):
        self.rank, self.size = rank, size
        self.is_main = rank == 0
        self.all_reduce_sum = all_reduce_sum
        self.device = torch.device(device)

    def _sum(self, what: str, tensor: torch.Tensor) -> None:
        try:
            self.all_reduce_sum(tensor)
        except RuntimeError as exc:  # torch.distributed's way of saying a peer is gone
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise PeerLost(f"{what} failed on worker {self.rank}: another worker stopped or is unreachable "
                           f"({first[:200]})") from exc

    def exchange(self, grad: torch.Tensor, local: UpdateStats,
                 summed: torch.Tensor | None = None) -> tuple[UpdateStats, torch.Tensor | None]:
        n_grads = grad.numel()
        n_moments = 0 if summed is None else summed.numel()
        total = n_grads + n_moments
        cap = EPISODES_PER_EXCHANGE
        width = HEADER + 2 * cap
        count = len(local.returns)
        first = min(count, cap)
        block = torch.zeros(width, dtype=torch.float64)
        block[0], block[1], block[2] = local.steps, count, float(local.stop)
        if first:
            block[HEADER:HEADER + first] = torch.tensor(local.returns[:first], dtype=torch.float64)
            block[HEADER + cap:HEADER + cap + first] = torch.tensor(local.lengths[:first], dtype=torch.float64)
        buffer = torch.zeros(total + self.size * width, dtype=torch.float64, device=self.device)
        buffer[:n_grads] = grad
        if n_moments:
            assert summed is not None  # n_moments counts its elements
            buffer[n_grads:total] = summed.to(self.device, torch.float64)
        start = total + self.rank * width
        buffer[start:start + width] = block.to(self.device)
        self._sum("update all_reduce", buffer)
        grad.copy_(buffer[:n_grads] / self.size)
        blocks = buffer[total:].view(self.size, width).cpu()
        counts = [int(n) for n in blocks[:, 1].tolist()]
        returns = [blocks[r, HEADER:HEADER + min(n, cap)].tolist() for r, n in enumerate(counts)]
        lengths = [blocks[r, HEADER + cap:HEADER + cap + min(n, cap)].tolist() for r, n in enumerate(counts)]
        if max(counts) > cap:
            self._exchange_overflow(local, counts, returns, lengths)
        stats = UpdateStats(
            steps=int(blocks[:, 0].sum()), updates=local.updates,
            returns=[x for r in returns for x in r], lengths=[int(x) for r in lengths for x in r],
            workers=[rank for rank, n in enumerate(counts) for _ in range(n)],
            terms=dict(local.terms), stop=bool(blocks[:, 2].sum() > 0),
        )
        return stats, (buffer[n_grads:total].cpu() if n_moments else None)

    def _exchange_overflow(self, local: UpdateStats, counts: list[int], returns: list, lengths: list) -> None:
        cap, longest = EPISODES_PER_EXCHANGE, max(counts) - EPISODES_PER_EXCHANGE
        extra = torch.zeros((self.size, 2, longest), dtype=torch.float64, device=self.device)
        mine = len(local.returns) - cap
        if mine > 0:
            extra[self.rank, 0, :mine] = torch.tensor(local.returns[cap:], dtype=torch.float64)
            extra[self.rank, 1, :mine] = torch.tensor(local.lengths[cap:], dtype=torch.float64)
        self._sum("episode all_reduce", extra)
        extra = extra.cpu()
        for rank, n in enumerate(counts):
            if n > cap:
                returns[rank] += extra[rank, 0, :n - cap].tolist()
                lengths[rank] += extra[rank, 1, :n - cap].tolist()

    def all_sum(self, tensor: torch.Tensor) -> torch.Tensor:
        summed = tensor.to(self.device, torch.float64, copy=True)
        self._sum("all_sum", summed)
        return summed.cpu()

    def broadcast_flag(self, flag: bool) -> bool:
        value = torch.tensor([float(bool(flag)) if self.is_main else 0.0], dtype=torch.float64, device=self.device)
        self._sum("flag broadcast", value)  # only rank 0 adds anything
        return bool(value.item())

    def gather(self, state: object) -> list | None:
        """Every rank's picklable ``state`` in rank order on rank 0 (None on the others).

        Bytes travel as float64 values 0..255, each rank's in a range of its own: a sum of one
        value and zeros, exact. Rank 0's own state does not travel.
        """
        data = b"" if self.is_main else pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
        sizes = torch.zeros(self.size, dtype=torch.float64, device=self.device)
        sizes[self.rank] = len(data)
        self._sum("state gather", sizes)
        lengths = [int(n) for n in sizes.tolist()]
        starts = [sum(lengths[:r]) for r in range(self.size)]
        buffer = torch.zeros(sum(lengths), dtype=torch.float64, device=self.device)
        if data:
            mine = torch.frombuffer(bytearray(data), dtype=torch.uint8)
            buffer[starts[self.rank]:starts[self.rank] + len(data)] = mine.to(self.device, torch.float64)
        self._sum("state gather", buffer)
        if not self.is_main:
            return None
        raw = buffer.to(torch.uint8).cpu().numpy().tobytes()
        return [state, *(pickle.loads(raw[starts[r]:starts[r] + lengths[r]]) for r in range(1, self.size))]


# ---- the shared-memory sum of a local CPU run --------------------------------------------------------
SHARED_CHUNK = 1 << 15  # float64 values per rank and round (256 KiB); longer vectors take several rounds
SPIN_SECONDS = 0.002  # a wait first yields the core in a loop (the usual wait is microseconds) ...
SLEEP_SECONDS = 0.0002  # ... then sleeps between checks (a peer evaluating, or more workers than cores)
# The lock is held for an instant: a wait this long means a worker died holding it (a semaphore
# stays taken when its holder dies). A waiter also stops at once when the launcher aborts.
LOCK_TIMEOUT = 60.0
LOCK_POLL = 0.05  # s between a lock waiter's checks of the abort flag


@dataclass
class SharedSlots:
    """What the ranks of a local CPU sync run share; made by the launching process, passed to the workers it starts."""

    rows: torch.Tensor  # float64 [2, size, SHARED_CHUNK]: two alternating slots, one row per rank
    arrived: torch.Tensor  # int64 [size]: the last round each rank has written
    aborted: torch.Tensor  # int64 [1]: set by the launching process once a worker has failed
    lock: Lock  # a multiprocessing lock: taking it orders the rows' writes before their reads

    @classmethod
    def create(cls, size: int, ctx) -> SharedSlots:
        return cls(rows=torch.zeros(2, size, SHARED_CHUNK, dtype=torch.float64).share_memory_(),
                   arrived=torch.zeros(size, dtype=torch.int64).share_memory_(),
                   aborted=torch.zeros(1, dtype=torch.int64).share_memory_(), lock=ctx.Lock())

    def abort(self) -> None:
        """Make every rank waiting for a lost peer raise instead of waiting out the timeout."""
        self.aborted[0] = 1


class SharedMemorySum:
    """Rank ``rank``'s ``all_reduce_sum`` over :class:`SharedSlots`.

    A round: write this rank's row into the round's slot, record the round in ``arrived``, wait
    until every rank has, then add the rows up in rank order (the same float operations on every
    rank, so every replica gets the same bits). Rounds alternate between the two slots, so one wait
    per round is enough: a rank can only write a slot again two rounds later, after every rank has
    arrived at the round in between, that is after every rank has read it.
    """

    def __init__(self, slots: SharedSlots, rank: int):
        self.slots, self.rank = slots, rank
        self.round = int(slots.arrived[rank])
        self.arrived = slots.arrived.numpy()  # views of the shared memory: every read sees the others' writes
        self.aborted = slots.aborted.numpy()

    def __call__(self, tensor: torch.Tensor) -> None:
        flat = tensor.view(-1)
        for start in range(0, flat.numel(), SHARED_CHUNK):
            chunk = flat[start:start + SHARED_CHUNK]
            self.round += 1
            rows = self.slots.rows[self.round % 2, :, :chunk.numel()]
            rows[self.rank].copy_(chunk)
            with self._locked():  # released after the row is written ...
                self.arrived[self.rank] = self.round
            self._wait_for_everyone()
            with self._locked():  # ... and taken before the others' rows are read
                pass
            torch.sum(rows, dim=0, out=chunk)

    @contextlib.contextmanager
    def _locked(self):
        """The shared lock, or :class:`PeerLost` once the launcher aborts or ``LOCK_TIMEOUT`` passes."""
        lock, start = self.slots.lock, time.monotonic()
        while not lock.acquire(timeout=min(LOCK_POLL, LOCK_TIMEOUT)):
            if self.aborted[0]:
                raise PeerLost(f"update exchange failed on worker {self.rank}: another worker stopped")
            if time.monotonic() - start >= LOCK_TIMEOUT:
                raise PeerLost(f"update exchange failed on worker {self.rank}: the shared lock stayed taken for "
                               f"{LOCK_TIMEOUT:g} s, so another worker died holding it; continue the run from its last "
                               "checkpoint with resume=")
        try:
            yield
        finally:
            lock.release()

    def _wait_for_everyone(self) -> None:
        if self.arrived.min() >= self.round:
            return
        start = time.perf_counter()
        while self.arrived.min() < self.round:
            waited = time.perf_counter() - start
            if waited < SPIN_SECONDS:
                os.sched_yield()
                continue
            if self.aborted[0]:
                raise PeerLost(f"update exchange failed on worker {self.rank}: another worker stopped")
            if waited > COLLECTIVE_TIMEOUT.total_seconds():
                raise PeerLost(f"update exchange timed out on worker {self.rank} after {waited:.0f} s: "
                               "another worker stopped answering")
            time.sleep(SLEEP_SECONDS)


def _backend_and_device(device_name: str, local_rank: int) -> tuple[str, torch.device]:
    """gloo on CPU; nccl on CUDA, one GPU per process (``local_rank``)."""
    device = resolve_device(device_name)
    if device.type != "cuda":
        return "gloo", torch.device("cpu")
    count = torch.cuda.device_count()
    if local_rank >= count:
        raise ConfigError(f"device=cuda with {local_rank + 1}+ workers on a machine with {count} GPU(s): nccl needs "
                          "one GPU per worker; use fewer workers or device=cpu")
    torch.cuda.set_device(local_rank)  # "cuda" now means this rank's GPU, for the learner too
    return "nccl", torch.device("cuda", local_rank)


def init_torchrun(device_name: str = "cpu") -> SyncWorld:
    """Join the process group described by torchrun's variables (``env://``)."""
    local_rank = int(os.environ.get("LOCAL_RANK", os.environ["RANK"]))
    backend, device = _backend_and_device(device_name, local_rank)
    if not dist.is_initialized():
        dist.init_process_group(backend, timeout=COLLECTIVE_TIMEOUT)
    return SyncWorld(dist.get_rank(), dist.get_world_size(), dist.all_reduce, device)


def init_local(rank: int, world_size: int, store_port: int, device_name: str = "cpu") -> SyncWorld:
    """Join a localhost process group whose TCPStore the launching process holds on ``store_port``."""
    backend, device = _backend_and_device(device_name, rank)
    store = dist.TCPStore("127.0.0.1", store_port, world_size, is_master=False, timeout=timedelta(seconds=60))
    dist.init_process_group(backend, store=store, rank=rank, world_size=world_size, timeout=COLLECTIVE_TIMEOUT)
    return SyncWorld(rank, world_size, dist.all_reduce, device)


def init_shared(rank: int, world_size: int, slots: SharedSlots) -> SyncWorld:
    """Rank ``rank`` of a local CPU run, summing through the launching process's ``slots``."""
    return SyncWorld(rank, world_size, SharedMemorySum(slots, rank))


def shutdown() -> None:
    """Leave the process group (without it, gloo may abort the interpreter at exit after a failure)."""
    if dist.is_available() and dist.is_initialized():
        with contextlib.suppress(Exception):
            dist.destroy_process_group()
