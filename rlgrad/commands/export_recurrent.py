"""The export of a recurrent policy (``model.recurrent``): ``(obs, state) -> (outputs..., new_state)``,
the actor's recurrent layer with its weights as constants, and the check of an export against the
checkpoint over whole sequences (the state carried, and reset at episode starts, as a user must).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, cast

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F

from rlgrad.recurrent import gru_cell, lstm_cell


class StatefulCell(nn.Module):
    """The actor's recurrent layer, its weights as constants: ``(x, state) -> (h, new state)``."""

    if TYPE_CHECKING:  # buffers, registered in __init__ (TorchScript cannot read postponed class annotations)
        weight_ih: Tensor
        weight_hh: Tensor
        bias_ih: Tensor
        bias_hh: Tensor

    def __init__(self, cell):
        super().__init__()
        for name, weight in zip(("weight_ih", "weight_hh", "bias_ih", "bias_hh"), cell.weights(), strict=True):
            self.register_buffer(name, weight.detach().clone())
        self.lstm = bool(cell.lstm)
        self.hidden = int(cell.hidden)

    def forward(self, x: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        gates = F.linear(x, self.weight_ih, self.bias_ih)
        if self.lstm:
            state = lstm_cell(gates, state, self.weight_hh, self.bias_hh)
        else:
            state = gru_cell(gates, state, self.weight_hh, self.bias_hh)
        return state[..., :self.hidden], state


class RecurrentDiscretePolicy(nn.Module):
    """(obs, state) -> (argmax action, softmax probabilities, new state)."""

    def __init__(self, normalize: nn.Module, memory: StatefulCell, trunk: nn.Module, logits: nn.Linear,
                 state_size: int):
        super().__init__()
        self.normalize, self.memory, self.trunk, self.logits = normalize, memory, trunk, logits
        self.state_size = state_size

    def forward(self, obs: Tensor, state: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        features, state = self.memory(self.normalize(obs), state)
        logits = self.logits(self.trunk(features))
        return torch.argmax(logits, dim=-1), torch.softmax(logits, dim=-1), state

    @torch.jit.export
    def initial_state(self, batch: int) -> Tensor:
        """The state of an episode's first step: zeros [batch, state_size]."""
        return torch.zeros(batch, self.state_size)


class RecurrentContinuousPolicy(nn.Module):
    """(obs, state) -> (Gaussian mean clipped to the action bounds, new state)."""

    if TYPE_CHECKING:  # buffers, registered in __init__
        low: Tensor
        high: Tensor

    def __init__(self, normalize: nn.Module, memory: StatefulCell, trunk: nn.Module, mean: nn.Linear,
                 low: np.ndarray, high: np.ndarray, state_size: int):
        super().__init__()
        self.normalize, self.memory, self.trunk, self.mean = normalize, memory, trunk, mean
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))
        self.state_size = state_size

    def forward(self, obs: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        features, state = self.memory(self.normalize(obs), state)
        return torch.clamp(self.mean(self.trunk(features)), self.low, self.high), state

    @torch.jit.export
    def initial_state(self, batch: int) -> Tensor:
        """The state of an episode's first step: zeros [batch, state_size]."""
        return torch.zeros(batch, self.state_size)


def exported_state_size(policy) -> int:
    """The width of an export's state: the actor's recurrent state (0: a feed-forward policy)."""
    return policy.memory.state_size if policy.recurrent else 0


def check_sequences(policy, action_space: gym.Space, path: Path, fmt: str, observation_space: gym.spaces.Box,
                    seed: int = 0) -> float:
    """The largest difference between the export at ``path`` and the checkpoint's ``policy`` over
    CHECK_BATCH random sequences of CHECK_STEPS steps, episodes starting at random steps."""
    from rlgrad.commands.export import CHECK_BATCH, CHECK_STEPS, load_exported, max_difference, random_observations

    steps, batch = CHECK_STEPS, CHECK_BATCH
    obs = random_observations(observation_space, steps * batch, seed).view(steps, batch, *observation_space.shape)
    starts = torch.as_tensor(np.random.default_rng(seed).random((steps, batch)) < 0.15)
    starts[0] = True
    run = load_exported(path, fmt)
    size = exported_state_size(policy)
    worst = 0.0
    with torch.inference_mode():
        # The checkpoint's policy: its actions and state step by step, its probabilities as an update replays them.
        dist, _ = policy.evaluate_sequences(obs, starts, policy.initial_state(batch), steps)
        state, exported = policy.initial_state(batch), torch.zeros(batch, size)
        for t in range(steps):
            action, state = policy.act_with_state(obs[t], state, starts[t], deterministic=True)
            expected: tuple[Tensor, ...]
            if isinstance(action_space, gym.spaces.Discrete):
                expected = (action, dist.probs.view(steps, batch, -1)[t], state[:, :size])
            else:
                box = cast(gym.spaces.Box, action_space)
                low, high = torch.as_tensor(box.low), torch.as_tensor(box.high)
                expected = (torch.clamp(action, low, high), state[:, :size])
            exported = torch.where(starts[t].unsqueeze(-1), torch.zeros_like(exported), exported)  # the convention
            outputs = run(obs[t], exported)
            exported = torch.as_tensor(outputs[-1])
            worst = max(worst, max_difference(expected, outputs))
    return worst
