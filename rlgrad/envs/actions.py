"""Policy actions as a vector env takes them."""

from __future__ import annotations

from typing import cast

import gymnasium as gym
import numpy as np
import torch


class EnvActions:
    """Policy actions -> what a vector env takes: Gaussian samples are clipped to the bounds
    (the policy keeps the log-probability of the unclipped sample)."""

    def __init__(self, action_space: gym.Space):
        self.discrete = isinstance(action_space, gym.spaces.Discrete)
        box = cast(gym.spaces.Box, action_space)  # when not Discrete: the policies take no other action space
        self.low = None if self.discrete else torch.as_tensor(box.low, dtype=torch.float32)
        self.high = None if self.discrete else torch.as_tensor(box.high, dtype=torch.float32)

    def __call__(self, actions: torch.Tensor) -> np.ndarray:
        actions = actions.cpu()
        if self.discrete:
            return actions.numpy()
        return torch.clamp(actions, self.low, self.high).numpy()
