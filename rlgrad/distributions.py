"""Action distributions, and the one factory that maps a gymnasium action space to one.

``Discrete -> Categorical`` (softmax over the action axis, log-probabilities from ``log_softmax``
so a zero probability cannot give ``-inf``); ``Box -> DiagGaussian`` (state-independent log-std).
Both expose ``sample`` (from torch's global generator, or the one given), ``mode`` (argmax / mean),
``log_prob`` and ``entropy``, and match
``torch.distributions`` (see tests) at a fraction of its per-call overhead on the rollout path.
"""

from __future__ import annotations

import math

import gymnasium as gym
import torch
from torch import Tensor, nn
from torch.nn import functional as F

from rlgrad.errors import ConfigError

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


class Categorical:
    def __init__(self, logits: Tensor):
        self.logits = logits
        self._log_probs: Tensor | None = None  # made when first asked for: acting needs none

    @property
    def log_probs(self) -> Tensor:
        if self._log_probs is None:
            # Normalize over the action axis (the last one), never over the batch.
            self._log_probs = torch.log_softmax(self.logits, dim=-1)
        return self._log_probs

    @property
    def probs(self) -> Tensor:
        return self.log_probs.exp()

    def sample(self, generator: torch.Generator | None = None) -> Tensor:
        # Exponential-race sampling: argmax(p_i / E_i) with E_i ~ Exp(1) is distributed as p (a
        # third of torch.multinomial's cost on small batches). Taken on the logits, as
        # argmax(logits_i - log E_i), it is the same sample and needs no softmax at all.
        noise = torch.empty_like(self.logits).exponential_(generator=generator)
        return (self.logits - noise.log_()).argmax(dim=-1)

    def mode(self) -> Tensor:
        return self.logits.argmax(dim=-1)

    def log_prob(self, actions: Tensor) -> Tensor:
        return self.log_probs.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)

    def entropy(self) -> Tensor:
        return -(self.log_probs.exp() * self.log_probs).sum(-1)


class DiagGaussian:
    def __init__(self, mean: Tensor, log_std: Tensor):
        self.mean = mean
        self.log_std = log_std.expand_as(mean)

    def sample(self, generator: torch.Generator | None = None) -> Tensor:
        noise = torch.randn(self.mean.shape, generator=generator, dtype=self.mean.dtype, device=self.mean.device)
        return self.mean + self.log_std.exp() * noise

    def mode(self) -> Tensor:
        return self.mean

    def log_prob(self, actions: Tensor) -> Tensor:
        z = (actions - self.mean) * torch.exp(-self.log_std)
        return (-0.5 * z * z - self.log_std - _HALF_LOG_2PI).sum(-1)

    def entropy(self) -> Tensor:
        return (0.5 + _HALF_LOG_2PI + self.log_std).sum(-1)


class CategoricalHead(nn.Module):
    def __init__(self, in_dim: int, num_actions: int):
        super().__init__()
        self.logits = nn.Linear(in_dim, num_actions)

    def forward(self, features: Tensor) -> Categorical:
        return Categorical(F.linear(features, self.logits.weight, self.logits.bias))


class GaussianHead(nn.Module):
    def __init__(self, in_dim: int, action_dim: int, log_std_init: float):
        super().__init__()
        self.mean = nn.Linear(in_dim, action_dim)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(log_std_init)))

    def forward(self, features: Tensor) -> DiagGaussian:
        return DiagGaussian(F.linear(features, self.mean.weight, self.mean.bias), self.log_std)


def make_action_head(action_space: gym.Space, in_dim: int, log_std_init: float = 0.0) -> nn.Module:
    """The factory: action space -> module mapping features to a distribution."""
    if isinstance(action_space, gym.spaces.Discrete):
        return CategoricalHead(in_dim, int(action_space.n))
    if isinstance(action_space, gym.spaces.Box) and len(action_space.shape) == 1:
        return GaussianHead(in_dim, int(action_space.shape[0]), log_std_init)
    raise ConfigError(
        f"unsupported action space {action_space}: rlgrad handles Discrete and 1-D Box actions; "
        "pick another env (env.id=...)"
    )


def check_observation_space(space: gym.Space) -> int:
    """Flat Box observations only; returns the observation size."""
    if isinstance(space, gym.spaces.Box) and len(space.shape) == 1:
        return int(space.shape[0])
    if isinstance(space, gym.spaces.Box):
        shown = f"Box(shape={space.shape}, {space.dtype})"  # its bounds would fill the screen
        hint = "flatten it with 'env.wrappers=[FlattenObservation]' (after a FrameStackObservation, say)"
    else:  # Discrete, Dict, Tuple, MultiDiscrete...: FlattenObservation one-hot encodes / concatenates them
        shown = " ".join(str(space).split())
        hint = "train on it with 'env.wrappers=[FlattenObservation]' (a one-hot / concatenated Box)"
    raise ConfigError(f"unsupported observation space {shown}: rlgrad handles flat 1-D Box observations; {hint}")
