"""Policy evaluation on a separate vector env: every env plays one episode per round, batched.

Each evaluation reseeds its envs (``seed``: training passes ``build.eval_seed(run seed, index)``),
so the result depends only on the policy and that seed, which also makes resumed runs evaluate
identically. A recurrent policy's state is the evaluation's own (:class:`EpisodeMemory`): initial at
every episode's first step, never training's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from rlgrad.config.schema import EnvConfig
from rlgrad.encoders import as_observation, stored_dtype
from rlgrad.envs import make_vec_env
from rlgrad.envs.actions import EnvActions

MAX_EVAL_ENVS = 64


@dataclass
class EvalResult:
    returns: list[float]
    lengths: list[int]

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        return float(np.std(self.returns))

    @property
    def length_mean(self) -> float:
        """The mean episode length: a return far below the best often comes with every episode
        running to the time limit (a LunarLander lander hovering instead of landing)."""
        return float(np.mean(self.lengths))


class EpisodeMemory:
    """A recurrent policy's state over envs that play episodes, for evaluation and videos: the
    state is initial at each episode's first step (after ``reset``, and after the autoreset row
    that follows an episode's end); a feed-forward policy acts without one."""

    def __init__(self, policy, num_envs: int):
        self.policy = policy
        self.state = policy.initial_state(num_envs) if policy.recurrent else None
        self.start = np.ones(num_envs, dtype=bool)  # the next observation is an episode's first
        self.pending = np.zeros(num_envs, dtype=bool)  # the next step is an autoreset row

    def act(self, obs: torch.Tensor, deterministic: bool, generator=None, exploration=None) -> torch.Tensor:
        if self.state is None:
            return self.policy.act(obs, deterministic, generator, exploration)
        starts = torch.from_numpy(self.start).to(obs.device)
        actions, self.state = self.policy.act_with_state(obs, self.state, starts, deterministic, generator,
                                                         exploration)
        return actions

    def stepped(self, done: np.ndarray) -> None:
        """After a step with these terminated | truncated flags."""
        self.start, self.pending = self.pending.copy(), np.asarray(done, dtype=bool) & ~self.pending


class Evaluator:
    def __init__(self, env_cfg: EnvConfig, episodes: int, device: torch.device):
        self.episodes = episodes
        self.num_envs = min(episodes, MAX_EVAL_ENVS)
        self.envs = make_vec_env(env_cfg, self.num_envs)
        self.device = device
        self.env_actions = EnvActions(self.envs.single_action_space)
        self.obs_dtype = stored_dtype(self.envs.single_observation_space)

    def evaluate(self, policy, deterministic: bool, seed: int) -> EvalResult:
        """``episodes`` episodes of ``policy``; envs ``i`` of the first round are reset with ``seed + i``."""
        returns: list[float] = []
        lengths: list[int] = []
        # Sampled actions draw from a generator of the evaluation's own: training's stream (and so
        # training itself) must not depend on whether or how often it is evaluated.
        generator = None if deterministic else torch.Generator(device=self.device).manual_seed(seed)
        while len(returns) < self.episodes:
            obs, _ = self.envs.reset(seed=seed if not returns else None)
            active = np.ones(self.num_envs, dtype=bool)
            ep_return = np.zeros(self.num_envs)
            ep_length = np.zeros(self.num_envs, dtype=np.int64)
            memory = EpisodeMemory(policy, self.num_envs)
            with torch.inference_mode():
                # gSDE's noise weights, held for the episode as in training (sampled evaluation only).
                exploration = None if deterministic else policy.exploration_noise(self.num_envs, generator)
                while active.any():
                    actions = memory.act(as_observation(obs, self.obs_dtype, self.device), deterministic,
                                         generator, exploration)
                    obs, reward, terminated, truncated, _ = self.envs.step(self.env_actions(actions))
                    memory.stepped(terminated | truncated)
                    ep_return += reward * active
                    ep_length += active
                    active &= ~(terminated | truncated)
            take = min(self.num_envs, self.episodes - len(returns))
            returns.extend(ep_return[:take].tolist())
            lengths.extend(ep_length[:take].tolist())
        return EvalResult(returns, lengths)

    def close(self) -> None:
        self.envs.close()
