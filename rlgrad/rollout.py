"""Rollout collection from a gymnasium vector env into preallocated ``[T, N]`` tensors.

gymnasium 1.x vector envs autoreset on the *next* step: the step that ends an episode returns the
real final observation, and the following step ignores the action, returns the reset observation
with reward 0 and both flags false. So:

- ``obs[t + 1]`` is always the observation step t reached, the final one when the episode ended
  there: its value is exactly the bootstrap a truncation needs.
- the step after an episode end is not a transition; ``valid[t]`` is false for it, it is masked out
  of every loss, and it is not counted as an env step.

Collection runs under ``torch.inference_mode`` with one batched forward per vector step; the
gradient pass re-evaluates the stored observations in one batch at update time.

A recurrent policy's state (``model.recurrent``) is carried here, one row per env, across rollouts:
``starts[t]`` marks the rows whose observation is an episode's first (after ``envs.reset`` and
after each autoreset row, whose observation is the reset one), where the policy reads the initial
state. The autoreset row itself still reads the ended episode's state: its only use is V of that
episode's final observation, a truncation's bootstrap. Each rollout keeps the state before each
step (``states``): the update replays every env's sequence from the first (``initial_state``), and
PPO's ``algo.sequence_length`` pieces of the sequences from their own first.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

from rlgrad.encoders import as_observation, stored_dtype
from rlgrad.envs.actions import EnvActions
from rlgrad.numpy_actor import NumpyActor
from rlgrad.policies import PolicyNetwork, draw


def life_lost(lives_before: np.ndarray | None, lives: np.ndarray | None, done: np.ndarray) -> np.ndarray:
    """Where a step lost a life without ending the game (``env.atari.terminal_on_life_loss``).

    >>> life_lost(np.array([3, 3, 1]), np.array([2, 3, 0]), np.array([False, False, True])).tolist()
    [True, False, False]
    """
    if lives_before is None or lives is None:
        return np.zeros_like(done, dtype=bool)
    return (np.asarray(lives) < np.asarray(lives_before)) & ~done


@dataclass
class EpisodeStats:
    """Episodes finished during one collection."""

    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)


@dataclass
class Rollout:
    obs: Tensor  # [T + 1, N, *obs_shape] (uint8 for image frames); obs[T] is the observation to bootstrap from
    actions: Tensor  # [T, N] (discrete) or [T, N, act_dim]
    rewards: Tensor  # [T, N]
    terminated: Tensor  # [T, N] bool
    done: Tensor  # [T, N] bool, terminated or truncated
    valid: Tensor  # [T, N] bool, false on autoreset steps
    steps: int  # real env transitions in this rollout
    episodes: EpisodeStats
    starts: Tensor | None = None  # [T + 1, N] bool: obs[t] is the first observation of an episode
    # [T, N, state_size]: a recurrent policy's state each env held before acting on obs[t]: A2C and
    # PPO replay whole columns from states[0], PPO's algo.sequence_length pieces from their first.
    states: Tensor | None = None
    # Recorded while acting when the algorithm asks (collect(record_terms=True), PPO with a CNN):
    # log pi(actions[t] | obs[t]) [T, N] and V(obs[t]) [T + 1, N] of the policy that collected.
    log_probs: Tensor | None = None
    values: Tensor | None = None

    @property
    def initial_state(self) -> Tensor | None:
        """``[N, state_size]``: a recurrent policy's state before ``obs[0]``; None for a feed-forward one."""
        return None if self.states is None else self.states[0]

    def new_observations(self) -> Tensor:
        """The observations this rollout brought (obs[0] came with the previous one), as rows."""
        return self.obs[1:].flatten(0, 1)


@dataclass
class EpisodeBatch:
    """Whole episodes for Monte Carlo updates; entry i of each list is episode i."""

    obs: list[Tensor] = field(default_factory=list)  # [L_i, obs_dim]
    actions: list[Tensor] = field(default_factory=list)  # [L_i] or [L_i, act_dim]
    rewards: list[Tensor] = field(default_factory=list)  # [L_i]
    steps: int = 0
    episodes: EpisodeStats = field(default_factory=EpisodeStats)
    obs_shape: tuple[int, ...] = ()  # one observation's shape: the rows of a batch of no episodes

    def new_observations(self) -> Tensor:
        """Every observation the episodes saw, as rows."""
        return torch.cat(self.obs) if self.obs else torch.zeros((0, *self.obs_shape))


class Collector:
    """Steps a vector env with a policy, remembering where each env is between collections."""

    def __init__(self, envs: gym.vector.VectorEnv, policy: PolicyNetwork, seed: int, device: torch.device,
                 clip_reward: bool = False, terminal_on_life_loss: bool = False):
        """``clip_reward``: learn from each reward's sign; ``terminal_on_life_loss``: a life lost
        (``info["lives"]`` dropping) ends the episode for learning. Neither touches the logged
        returns and lengths, which are always the env's own episodes (``env.atari``)."""
        self.envs = envs
        self.clip_reward = clip_reward
        self.terminal_on_life_loss = terminal_on_life_loss
        self.lives: np.ndarray | None = None  # each env's lives after the last step (None: not known yet)
        self.policy = policy
        self.device = device
        self.num_envs = envs.num_envs
        self.discrete = isinstance(envs.single_action_space, gym.spaces.Discrete)
        self.env_actions = EnvActions(envs.single_action_space)
        self.obs_dtype = stored_dtype(envs.single_observation_space)  # uint8 frames stay bytes in the rollout
        obs, _ = envs.reset(seed=seed)
        self.obs = self._to_tensor(obs)
        self.fresh = True  # envs were just reset: episode-mode collection need not reset again
        self.reset_pending = np.zeros(self.num_envs, dtype=bool)
        self.episode_start = np.ones(self.num_envs, dtype=bool)  # self.obs is an episode's first
        self.state = policy.initial_state(self.num_envs) if policy.recurrent else None  # the recurrent state
        self.episode_return = np.zeros(self.num_envs, dtype=np.float64)
        self.episode_length = np.zeros(self.num_envs, dtype=np.int64)

    def state_dict(self) -> dict:
        return {
            "obs": self.obs.cpu().clone(),
            "reset_pending": torch.from_numpy(self.reset_pending.copy()),
            "episode_return": torch.from_numpy(self.episode_return.copy()),
            "episode_length": torch.from_numpy(self.episode_length.copy()),
            "fresh": self.fresh,
            "episode_start": torch.from_numpy(self.episode_start.copy()),
            "state": None if self.state is None else self.state.cpu().clone(),
            "lives": None if self.lives is None else torch.from_numpy(self.lives.copy()),
        }

    def load_state_dict(self, state: dict, env_restored: bool) -> None:
        """Continue mid-episode when the env state was restored; otherwise start new episodes."""
        if env_restored:
            self.obs = state["obs"].to(self.device)
            self.reset_pending = state["reset_pending"].numpy().copy()
            self.episode_return = state["episode_return"].numpy().copy()
            self.episode_length = state["episode_length"].numpy().copy()
            self.fresh = state["fresh"]
            if state.get("episode_start") is not None:  # (absent in checkpoints of feed-forward runs before it)
                self.episode_start = state["episode_start"].numpy().copy()
            if self.state is not None and state.get("state") is not None:  # the episodes in progress go on
                self.state = state["state"].to(self.device)
            if state.get("lives") is not None:
                self.lives = state["lives"].numpy().copy()
        else:
            obs, _ = self.envs.reset()
            self.obs = self._to_tensor(obs)
            self.reset_pending[:] = False
            self.episode_return[:] = 0.0
            self.episode_length[:] = 0
            self.fresh = True
            self.episode_start[:] = True
            self.lives = None
            if self.state is not None:
                self.state = self.policy.initial_state(self.num_envs)

    def _to_tensor(self, obs: np.ndarray) -> Tensor:
        return as_observation(obs, self.obs_dtype, self.device)

    def _env_step(self, actions: Tensor, obs_out: Tensor | None = None):
        """Step the envs; the next observation is copied into ``obs_out`` when given. Returns the raw
        reward, terminated, done (terminated | truncated) and where a life was lost."""
        next_obs, reward, terminated, truncated, info = self.envs.step(self.env_actions(actions))
        if obs_out is None:
            self.obs = self._to_tensor(next_obs)
        else:
            obs_out.copy_(torch.from_numpy(next_obs))
            self.obs = obs_out
        done = terminated | truncated
        lost = None
        if self.terminal_on_life_loss:
            lives = info.get("lives")
            lost = life_lost(self.lives, lives, done)
            self.lives = None if lives is None else np.asarray(lives).copy()
        return reward, terminated, done, lost

    def learning_reward(self, reward: np.ndarray) -> np.ndarray:
        """What the update learns from: the reward, or its sign with ``clip_reward``."""
        return np.sign(reward) if self.clip_reward else reward

    def collect(self, n_steps: int, record_terms: bool = False) -> Rollout:
        """``n_steps`` vector steps into fresh ``[T, N]`` tensors (A2C / n-step / PPO).
        ``record_terms`` (a feed-forward actor-critic): keep each step's log-probability of its
        action and value, and the value of the last observation (``Rollout.log_probs``, ``values``)."""
        T, N = n_steps, self.num_envs
        obs = torch.empty((T + 1, N) + self.obs.shape[1:], dtype=self.obs_dtype, device=self.device)
        action_shape = (T, N) if self.discrete else (T, N) + cast(gym.spaces.Box, self.envs.single_action_space).shape
        actions = torch.empty(action_shape, dtype=torch.long if self.discrete else torch.float32, device=self.device)
        rewards = np.empty((T, N), dtype=np.float32)
        terminated = np.empty((T, N), dtype=bool)
        done = np.empty((T, N), dtype=bool)
        valid = np.empty((T, N), dtype=bool)
        starts = np.empty((T + 1, N), dtype=bool)
        starts[0] = self.episode_start
        states = None if self.state is None else torch.empty((T,) + self.state.shape, dtype=self.state.dtype,
                                                               device=self.device)
        stats = EpisodeStats()
        obs[0] = self.obs
        record = record_terms and self.state is None
        log_probs = torch.empty((T, N), device=self.device) if record else None
        values = torch.empty((T + 1, N), device=self.device) if record else None
        with torch.inference_mode():
            # gSDE draws its noise weights at each rollout's start (and every sde_sample_freq steps); None otherwise.
            exploration = self.policy.exploration_noise(N)
            # None: torch acts (it must, to record the terms)
            fast = None if self.state is not None or record else NumpyActor.for_policy(self.policy, N)
            every = self.policy.sde_sample_freq  # > 0: new noise every that many steps (SB3's sde_sample_freq)
            for t in range(T):
                if every > 0 and t > 0 and t % every == 0:
                    exploration = self.policy.exploration_noise(N)
                if self.state is not None:
                    assert states is not None  # kept with the state
                    states[t] = self.state
                    actions[t], self.state = self.policy.act_with_state(
                        obs[t], self.state, torch.from_numpy(starts[t]).to(self.device), exploration=exploration)
                elif record:
                    assert log_probs is not None and values is not None  # allocated with record
                    dist, value = self.policy(obs[t])  # the actor's draw as act's, and the critic's value
                    actions[t] = draw(dist, exploration)
                    log_probs[t], values[t] = dist.log_prob(actions[t]), value
                else:
                    actions[t] = self.policy.act(obs[t], exploration=exploration) if fast is None else fast.act(obs[t])
                reward, terminated[t], done[t], lost = self._env_step(actions[t], obs_out=obs[t + 1])
                valid[t] = ~self.reset_pending
                starts[t + 1] = ~valid[t]  # an autoreset row returns the new episode's first observation
                self._track_episodes(reward, done[t], valid[t], stats)  # the env's episodes, raw rewards
                rewards[t] = self.learning_reward(reward)
                if lost is not None:  # a lost life ends the episode for learning: no bootstrap across it
                    terminated[t] |= lost
                    done[t] |= lost
            if values is not None:
                values[T] = self.policy.predict_values(obs[T])
        self.obs = obs[T].clone()  # the next rollout must not write into this one's buffer
        self.episode_start = starts[T].copy()
        if self.state is not None:
            self.state = self.state.clone()  # out of inference mode: a checkpoint may hold it
        return Rollout(
            obs=obs,
            actions=actions,
            rewards=torch.from_numpy(rewards).to(self.device),
            terminated=torch.from_numpy(terminated).to(self.device),
            done=torch.from_numpy(done).to(self.device),
            valid=torch.from_numpy(valid).to(self.device),
            steps=int(valid.sum()),
            episodes=stats,
            starts=torch.from_numpy(starts).to(self.device),
            states=states,
            log_probs=log_probs,
            values=values,
        )

    def _track_episodes(self, reward: np.ndarray, done: np.ndarray, valid: np.ndarray, stats: EpisodeStats) -> None:
        self.episode_return += reward * valid
        self.episode_length += valid
        finished = np.flatnonzero(done & valid)
        if finished.size:
            stats.returns.extend(self.episode_return[finished].tolist())
            stats.lengths.extend(self.episode_length[finished].tolist())
            self.episode_return[finished] = 0.0
            self.episode_length[finished] = 0
        self.reset_pending = done.copy()

    def collect_episodes(self, min_episodes: int, max_episodes: int | None = None) -> EpisodeBatch:
        """Whole episodes (REINFORCE), in rounds: every env plays one episode from a fresh reset.

        Rounds run until at least ``min_episodes`` episodes are complete, so an update holds
        ``min_episodes`` rounded up to a multiple of ``num_envs``, but never more than
        ``max_episodes``: of a round that would pass it, the first envs' episodes are kept and the
        others are dropped (neither learned from nor counted).
        """
        batch = EpisodeBatch(obs_shape=tuple(self.obs.shape[1:]))
        while len(batch.rewards) < min_episodes:
            self._collect_round(batch, None if max_episodes is None else max_episodes - len(batch.rewards))
        return batch

    def _collect_round(self, batch: EpisodeBatch, keep: int | None = None) -> None:
        if not self.fresh:
            obs, _ = self.envs.reset()
            self.obs = self._to_tensor(obs)
        self.fresh = False
        active = np.ones(self.num_envs, dtype=bool)
        obs_steps, action_steps, reward_steps, active_steps = [], [], [], []
        with torch.inference_mode():
            exploration = self.policy.exploration_noise(self.num_envs)  # gSDE: held for the episode
            fast = NumpyActor.for_policy(self.policy, self.num_envs)  # None: torch acts
            while active.any():
                actions = self.policy.act(self.obs, exploration=exploration) if fast is None else fast.act(self.obs)
                obs_steps.append(self.obs)
                action_steps.append(actions)
                active_steps.append(active.copy())
                reward, _, done, _ = self._env_step(actions)  # (whole games: a lost life is not an end here)
                reward_steps.append(reward)
                active &= ~done
        obs_all = torch.stack(obs_steps)
        actions_all = torch.stack(action_steps)
        raw_all = torch.as_tensor(np.stack(reward_steps), dtype=torch.float32, device=self.device)
        rewards_all = torch.as_tensor(self.learning_reward(np.stack(reward_steps)), dtype=torch.float32,
                                      device=self.device) if self.clip_reward else raw_all
        lengths = np.stack(active_steps).sum(axis=0)
        for i, length in enumerate(lengths.tolist()[:keep]):
            batch.obs.append(obs_all[:length, i])
            batch.actions.append(actions_all[:length, i])
            batch.rewards.append(rewards_all[:length, i])
            batch.episodes.returns.append(float(raw_all[:length, i].sum()))
            batch.episodes.lengths.append(length)
            batch.steps += length
        # The envs are mid-episode now; episode-mode collection resets them before the next round.
        self.episode_start[:] = False
        self.reset_pending[:] = False
        self.episode_return[:] = 0.0
        self.episode_length[:] = 0
