"""The world of a sync run on ``torch.distributed``: one collective per update.

Every replica has the same parameters, so their flat gradient buffers (``rlgrad.optim``) agree. An update's exchange packs everything the ranks share into ONE float64
vector and one ``all_reduce`` (sum)::

    [ gradients (P values) | moments (M values) | rank 0's block | rank 1's block | ... ]
    block = [steps, episodes, stop, returns[:C], lengths[:C]]   (zeros in the other ranks' blocks)

so the sum gives every rank the summed gradients (then divided by the world size), the summed
moments of the normalization statistics, every rank's steps and finished episodes, and whether
any rank asked to stop. float64 holds every float32
gradient, step count and episode return exactly. A second, rarer collective carries the episodes
past the first ``C = EPISODES_PER_EXCHANGE`` of any rank (every rank learns from the first round
that it is needed). A failed collective raises :class:`~rlgrad.errors.PeerLost`.
"""

from __future__ import annotations

import contextlib
import os
from datetime import timedelta

import torch
import torch.distributed as dist

from rlgrad.build import resolve_device
from rlgrad.errors import ConfigError, PeerLost
from rlgrad.stats import UpdateStats

COLLECTIVE_TIMEOUT = timedelta(minutes=10)  # a hang with every process alive (a dead one fails at once)
EPISODES_PER_EXCHANGE = 32  # episodes per rank and update that fit the one usual collective
HEADER = 3  # steps, episodes, stop


class TorchWorld:
    """The world operations on an initialized ``torch.distributed`` process group.

    ``device`` is where the collectives' tensors live: the CPU for gloo, the rank's GPU for nccl.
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
            buffer[n_grads:total] = summed.to(self.device, torch.float64)
        start = total + self.rank * width
        buffer[start:start + width] = block.to(self.device)
        self._collective("update all_reduce", dist.all_reduce, buffer)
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
        self._collective("episode all_reduce", dist.all_reduce, extra)
        extra = extra.cpu()
        for rank, n in enumerate(counts):
            if n > cap:
                returns[rank] += extra[rank, 0, :n - cap].tolist()
                lengths[rank] += extra[rank, 1, :n - cap].tolist()

    def broadcast_flag(self, flag: bool) -> bool:
        value = torch.tensor([int(bool(flag))], dtype=torch.int64, device=self.device)
        self._collective("flag broadcast", dist.broadcast, value, 0)
        return bool(value.item())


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
