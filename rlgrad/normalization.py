"""Running normalization statistics that live inside the policy module.

``model.normalize_obs`` standardizes observations, ``algo.normalize_reward`` divides rewards by the
running standard deviation of the discounted return (Stable-Baselines3's VecNormalize, as the zoo
uses it). Here the statistics are buffers of the policy (:class:`RunningNorm`), so they are saved
with the weights in every checkpoint, restored on exact resume, and folded into exported
policies, which then take raw observations. Nothing outside a training update changes them: an
evaluation or an exported policy only reads them.

A learner adds an update's new data to them *after* the update's optimizer step, so the update
learns with the statistics its actions were taken with. Every rank of a sync run adds the moments
of every rank's data (summed in the update's one exchange), so the replicas stay identical.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

EPS = 1e-8


def moments(x: Tensor) -> Tensor:
    """``[count, sum..., sum of squares...]`` of the rows of ``x`` (float64): what ranks add up.

    >>> moments(torch.tensor([[1.0, 2.0], [3.0, 4.0]])).tolist()
    [2.0, 4.0, 6.0, 10.0, 20.0]
    """
    x = x.detach().to(torch.float64).reshape(x.shape[0], -1) if x.dim() else x.reshape(1, 1).double()
    return torch.cat([x.new_tensor([x.shape[0]]), x.sum(0), (x * x).sum(0)])


def merge(count: float, mean: Tensor, var: Tensor, summed: Tensor) -> tuple[float, Tensor, Tensor]:
    """Chan et al.'s parallel update: running (count, mean, var) plus a batch given as its
    :func:`moments`. Returns the new (count, mean, var) in float64.

    >>> c, m, v = merge(0.0, torch.zeros(1), torch.ones(1), moments(torch.tensor([[1.0], [3.0]])))
    >>> c, m.item(), v.item()
    (2.0, 2.0, 1.0)
    """
    n = float(summed[0])
    if n <= 0:
        return count, mean.double(), var.double()
    size = (summed.numel() - 1) // 2
    batch_mean = summed[1:1 + size] / n
    batch_var = (summed[1 + size:] / n - batch_mean * batch_mean).clamp_min(0.0)
    mean, var = mean.double(), var.double()
    total = count + n
    delta = batch_mean - mean
    new_mean = mean + delta * (n / total)
    m2 = var * count + batch_var * n + delta * delta * (count * n / total)
    return total, new_mean, m2 / total


class RunningNorm(nn.Module):
    """Running mean and variance of a quantity, as buffers (saved in the state dict).

    ``normalize(x)`` standardizes and clips; ``scale(x)`` only divides by the standard deviation
    (rewards: their sign and zero stay). The variance starts at 1 and the count at 0, so before
    any data both are the identity.
    """

    count: Tensor  # buffers, registered in __init__
    mean: Tensor
    var: Tensor

    def __init__(self, shape: tuple[int, ...] | int, clip: float):
        super().__init__()
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        self.clip = float(clip)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(shape))
        self.register_buffer("var", torch.ones(shape))

    @property
    def moments_size(self) -> int:
        """The length of the :func:`moments` of a batch of its rows: count, sums, sums of squares."""
        return 1 + 2 * self.mean.numel()

    def normalize(self, x: Tensor) -> Tensor:
        return ((x - self.mean) * torch.rsqrt(self.var + EPS)).clamp(-self.clip, self.clip)

    def scale(self, x: Tensor) -> Tensor:
        return (x * torch.rsqrt(self.var + EPS)).clamp(-self.clip, self.clip)

    @torch.no_grad()
    def add(self, summed: Tensor) -> None:
        """Add a batch given as the :func:`moments` (summed over ranks) of its rows, in place."""
        count, mean, var = merge(float(self.count), self.mean, self.var, summed)
        self.count.fill_(count)
        self.mean.copy_(mean.reshape(self.mean.shape))
        self.var.copy_(var.reshape(self.var.shape))

    def forward(self, x: Tensor) -> Tensor:
        return self.normalize(x)
