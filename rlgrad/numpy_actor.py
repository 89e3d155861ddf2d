"""A rollout's actions from a feed-forward MLP policy, computed in numpy on the policy's own memory.

At every env step the collector asks the policy for one action per env: a handful of rows. On
the CPU each torch call costs several µs of dispatch whatever its size, so the 12-15 calls of
:meth:`rlgrad.policies.PolicyNetwork.act` (normalize, linear layers, activations, sample) take
50-100 µs, as long as a MuJoCo step; numpy's calls on the same few rows cost about 1 µs each.

:class:`NumpyActor` reads the parameters and normalization statistics through numpy views of
their memory (updated in place by the optimizer and by the statistics' merge, so a view stays
current for as long as the tensors keep their storage: the collector makes one per rollout). It
does the same arithmetic as the torch path, to float32 rounding, and draws its noise from the
same torch generator with the same calls, so a run's random streams are unchanged.

numpy's matrix products run in its OpenBLAS, which takes a second thread for products of more than
262,144 multiply-adds (measured; torch's threads are set by ``torch_threads``, OpenBLAS's are not):
a policy with a larger layer at the rollout's number of envs acts through torch.

Covered: a CPU float32 :class:`~rlgrad.policies.PolicyNetwork` without a CNN encoder or recurrent
layer, its trunk of linear layers with tanh, ReLU or LeakyReLU, a Categorical or diagonal Gaussian head (not
gSDE). :meth:`NumpyActor.for_policy` returns None for any other policy, which acts through torch.
``tests/test_numpy_actor.py`` checks every covered shape against the torch path.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from rlgrad.distributions import CategoricalHead, GaussianHead
from rlgrad.normalization import EPS
from rlgrad.policies import PolicyNetwork, linear_pairs

SINGLE_THREAD_MACS = 262_144  # OpenBLAS's sgemm runs on one thread up to this many multiply-adds


def _view(tensor: Tensor) -> np.ndarray:
    return tensor.detach().numpy()


# (weight, bias, the activation after the layer: "tanh" | "leaky" | None, LeakyReLU's slope: 0 for ReLU)
Layer = tuple[np.ndarray, np.ndarray, str | None, float]


class NumpyActor:
    def __init__(self, policy, layers: list[Layer]):
        self.layers = layers
        norm = policy.obs_norm
        self.norm = None if norm is None else (_view(norm.mean), _view(norm.var), norm.clip)
        self.obs_scale = policy.obs_scale
        self.gaussian = isinstance(policy.actor, GaussianHead)
        head = policy.actor.mean if self.gaussian else policy.actor.logits
        self.head = (_view(head.weight), _view(head.bias))
        self.log_std = _view(policy.actor.log_std) if self.gaussian else None

    @classmethod
    def for_policy(cls, policy, rows: int) -> NumpyActor | None:
        """The numpy actor of ``policy`` for ``rows`` observations at a time (the envs), or None."""
        if (type(policy) is not PolicyNetwork or policy.recurrent or policy.encoder is not None
                or type(policy.actor) not in (CategoricalHead, GaussianHead)):
            return None
        if any(p.device.type != "cpu" or p.dtype != torch.float32 for p in policy.parameters()):
            return None
        pairs = linear_pairs(policy.trunk)
        if pairs is None:
            return None
        layers: list[Layer] = []
        for linear, activation in pairs:
            if activation is None or type(activation) is nn.Tanh:
                kind = None if activation is None else "tanh"
            elif type(activation) in (nn.ReLU, nn.LeakyReLU):
                kind = "leaky"
            else:  # another activation: torch's path
                return None
            layers.append((_view(linear.weight), _view(linear.bias), kind, getattr(activation, "negative_slope", 0.0)))
        actor = cls(policy, layers)
        if max(rows * w.size for w in [*(layer[0] for layer in layers), actor.head[0]]) > SINGLE_THREAD_MACS:
            return None
        return actor

    def act(self, obs: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """A sampled action per row of raw ``obs``: :meth:`PolicyNetwork.act`'s, to float32 rounding."""
        x = obs.numpy()
        if self.obs_scale is not None:  # a vector of bytes, read as floats in [0, 1]
            x = x.astype(np.float32) * np.float32(self.obs_scale)
        if self.norm is not None:
            mean, var, clip = self.norm
            x = (x - mean) / np.sqrt(var + np.float32(EPS))
            np.clip(x, -clip, clip, out=x)
        for weight, bias, activation, slope in self.layers:
            x = x @ weight.T
            x += bias
            if activation == "tanh":
                np.tanh(x, out=x)
            elif activation == "leaky":  # max(x, slope x) with 0 <= slope < 1; ReLU's slope is 0
                np.maximum(x, np.float32(slope) * x if slope else np.float32(0.0), out=x)
        weight, bias = self.head
        out = x @ weight.T
        out += bias
        if self.log_std is not None:  # DiagGaussian.sample: mean + std * N(0, 1)
            noise = torch.randn(out.shape, generator=generator, dtype=torch.float32).numpy()
            out += np.exp(self.log_std) * noise
            return torch.from_numpy(out)
        # Categorical.sample: argmax(logits - log E), E ~ Exp(1), drawn as torch draws it
        noise = torch.empty(out.shape, dtype=torch.float32).exponential_(generator=generator).numpy()
        return torch.from_numpy(np.argmax(out - np.log(noise), axis=-1))
