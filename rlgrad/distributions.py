"""Action distributions, and the one factory that maps a gymnasium action space to one.

``Discrete -> Categorical`` (softmax over the action axis, log-probabilities from ``log_softmax``
so a zero probability cannot give ``-inf``); ``Box -> DiagGaussian`` (state-independent log-std),
or ``StateDependentGaussian`` with ``model.sde`` (gSDE). All expose ``sample`` (from torch's
global generator, or the one given), ``mode`` (argmax / mean), ``log_prob`` and ``entropy``, and
match ``torch.distributions`` (see tests) at a fraction of its per-call overhead on the rollout path.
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
        return -(self.probs * self.log_probs).sum(-1)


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


class StateDependentGaussian(DiagGaussian):
    """Generalized state-dependent exploration (gSDE, Raffin et al. 2022; SB3's ``use_sde``).

    The action noise is a linear function of the policy's last features, ``features @ W``, with
    ``W ~ N(0, std^2)`` element-wise: drawn once per env and held for a whole rollout (see
    ``exploration_noise``), the noise changes smoothly with the state instead of flipping at every
    step. Given the features it is Gaussian with variance ``features^2 @ std^2`` per action
    dimension: a :class:`DiagGaussian` with that state-dependent log-std, whose ``log_prob``,
    ``entropy``, ``mode`` and ``sample`` (a fresh draw, no held noise) it keeps. The features
    enter the noise detached: its scale trains ``log_std`` only, not the trunk (SB3's
    ``learn_features=False``).
    """

    VARIANCE_FLOOR = 1e-6  # SB3's epsilon: a state whose features are all 0 keeps a finite log-prob

    def __init__(self, mean: Tensor, features: Tensor, log_std: Tensor):
        self.features = features.detach()
        variance = (self.features * self.features) @ torch.exp(2 * log_std) + self.VARIANCE_FLOOR
        super().__init__(mean, 0.5 * torch.log(variance))

    def perturb(self, exploration: Tensor) -> Tensor:
        """The action with held noise: ``exploration`` is ``[N, features, action_dim]``, one
        matrix per env (row i of ``mean``)."""
        return self.mean + torch.bmm(self.features.unsqueeze(1), exploration).squeeze(1)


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


class StateDependentGaussianHead(nn.Module):
    """gSDE's head: ``log_std`` is ``[features, action_dim]``, the log-std of each noise weight."""

    def __init__(self, in_dim: int, action_dim: int, log_std_init: float):
        super().__init__()
        self.mean = nn.Linear(in_dim, action_dim)
        self.log_std = nn.Parameter(torch.full((in_dim, action_dim), float(log_std_init)))

    def forward(self, features: Tensor) -> StateDependentGaussian:
        return StateDependentGaussian(F.linear(features, self.mean.weight, self.mean.bias), features, self.log_std)

    def exploration_noise(self, num_envs: int, generator: torch.Generator | None = None) -> Tensor:
        """New noise weights ``W ~ N(0, std^2)``, one ``[features, action_dim]`` matrix per env."""
        std = self.log_std.detach().exp()
        noise = torch.randn((num_envs,) + tuple(std.shape), generator=generator, dtype=std.dtype, device=std.device)
        return noise * std


def make_action_head(action_space: gym.Space, in_dim: int, log_std_init: float = 0.0, sde: bool = False) -> nn.Module:
    """The factory: action space -> module mapping features to a distribution."""
    if isinstance(action_space, gym.spaces.Discrete):
        if sde:
            raise ConfigError(
                f"model.sde=true needs a continuous (Box) action space, and this env's is {action_space}: "
                "drop model.sde (it is gSDE, exploration noise for continuous actions)"
            )
        return CategoricalHead(in_dim, int(action_space.n))
    if isinstance(action_space, gym.spaces.Box) and len(action_space.shape) == 1:
        head = StateDependentGaussianHead if sde else GaussianHead
        return head(in_dim, int(action_space.shape[0]), log_std_init)
    raise ConfigError(
        f"unsupported action space {action_space}: rlgrad handles Discrete and 1-D Box actions; "
        "pick another env (env.id=...)"
    )
