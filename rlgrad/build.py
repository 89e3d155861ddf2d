"""Builders: the device, the seeds, the optimizer and the agent (envs + policy + collector + algorithm).

Every process of a run builds through here, so a single process, each sync rank and each Hogwild
worker get their parts (and their seeds) the same way.

Seeds: every process seeds python, numpy and torch with ``seed`` before building the policy, so
every replica starts from the same weights; env ``i`` of rank ``r`` is seeded ``base + r * N + i``
(N envs per rank, ``base`` mixed from the seed by :func:`env_seed`); rank ``r > 0`` then samples
its actions from its own stream (:func:`rank_seed`); evaluation ``k`` reseeds its envs from
:func:`eval_seed`, mixed from the seed and ``k``.
"""

from __future__ import annotations

import math
import os
import random
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch

from rlgrad.algos import Algorithm, make_algorithm
from rlgrad.config.schema import AlgoConfig, ModelConfig, TrainConfig
from rlgrad.envs import make_vec_env
from rlgrad.errors import ConfigError
from rlgrad.optim import Optimizer, lr_schedule
from rlgrad.policies import PolicyNetwork
from rlgrad.rollout import Collector

SEED_STRIDE = 7919  # a prime: the action streams of ranks never meet for small seeds
ENV_STREAM, EVAL_STREAM = 1, 2  # the two derived seed streams, apart from each other


def _derived_seed(*words: int) -> int:
    """A seed mixed from ``words``, so runs with seeds 0, 1, 2 ... get unrelated env seeds.

    30 bits leave room for the rank and env offsets within int32 (envpool's seed type).
    ``seed + i`` alone would give run seed 1's env 0 the start states of seed 0's env 1, so
    adjacent seeds would train (and be evaluated) on mostly the same episodes.
    """
    return int(np.random.SeedSequence([int(w) for w in words]).generate_state(1)[0] >> 2)


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda but torch sees no CUDA device: use device=cpu or device=auto")
    return torch.device(name)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def rank_seed(seed: int, rank: int) -> int:
    """The action-sampling seed of rank ``rank`` (rank 0 keeps the run's own stream)."""
    return seed + SEED_STRIDE * rank


def env_seed(seed: int, rank: int, num_envs: int) -> int:
    """The seed of rank ``rank``'s first env; its env ``i`` gets this plus ``i``."""
    return _derived_seed(ENV_STREAM, seed) + rank * num_envs


def eval_seed(seed: int, index: int) -> int:
    """The seed of evaluation number ``index`` (its env ``i`` gets this plus ``i``)."""
    return _derived_seed(EVAL_STREAM, seed, index)


def torch_threads(config: TrainConfig) -> int:
    """``torch_threads``, with 0 resolved: the machine's cores shared among the run's processes."""
    if config.torch_threads:
        return config.torch_threads
    processes = config.parallel.workers if config.parallel.mode != "none" else 1
    return max(1, (os.cpu_count() or 1) // processes)


def build_optimizer(cfg: AlgoConfig, params, state=None, lr: float | None = None) -> Optimizer:
    """``lr``: the base rate if not ``cfg.lr`` (a sync run's :func:`scaled_lr`)."""
    return Optimizer(params, cfg.optimizer, cfg.lr if lr is None else lr, state=state, eps=cfg.optimizer_eps)


def scaled_lr(config: TrainConfig, replicas: int) -> float:
    """``algo.lr`` for ``replicas`` sync replicas averaging their gradients (``parallel.lr_scaling``).

    >>> from types import SimpleNamespace as NS
    >>> config = NS(algo=NS(lr=0.002), parallel=NS(lr_scaling="sqrt"))
    >>> round(scaled_lr(config, 2), 6), scaled_lr(config, 1)
    (0.002828, 0.002)
    """
    factor = {"none": 1.0, "sqrt": math.sqrt(replicas), "linear": float(replicas)}[config.parallel.lr_scaling]
    return config.algo.lr * factor


def describe_scaled_lr(config: TrainConfig, replicas: int) -> str:
    """How :func:`scaled_lr` changed ``algo.lr``, for the run's first log line ("" if it did not).

    >>> from types import SimpleNamespace as NS
    >>> describe_scaled_lr(NS(algo=NS(lr=0.002), parallel=NS(lr_scaling="sqrt")), 2)
    'lr 0.00283 = algo.lr 0.002 x sqrt(2)'
    """
    lr = scaled_lr(config, replicas)
    if lr == config.algo.lr:
        return ""
    factor = f"sqrt({replicas})" if config.parallel.lr_scaling == "sqrt" else str(replicas)
    return f"lr {lr:.3g} = algo.lr {config.algo.lr:g} x {factor}"


def build_policy(cfg: ModelConfig, observation_space: gym.Space, action_space: gym.Space,
                 algo: AlgoConfig | None = None) -> PolicyNetwork:
    """The policy of ``cfg``; with ``algo.normalize_reward`` it also keeps the return statistics."""
    reward_clip = algo.reward_normalization() if algo is not None else None
    return PolicyNetwork(observation_space, action_space, cfg, reward_clip=reward_clip)


def build_lr_schedule(config: TrainConfig, lr: float | None = None):
    """``lr_at(global step)`` for ``algo.lr_schedule``, from ``lr`` (default ``algo.lr``)."""
    return lr_schedule(config.algo.lr_schedule, config.algo.lr if lr is None else lr, config.total_steps)


@dataclass
class Agent:
    """What one process learns with: its envs, the policy, the collector stepping them, the algorithm."""

    envs: gym.vector.VectorEnv
    policy: PolicyNetwork
    collector: Collector
    algorithm: Algorithm  # rlgrad.algos: collect() and losses(batch)

    def close(self) -> None:
        self.envs.close()


def build_agent(config: TrainConfig, rank: int = 0, device: torch.device | None = None,
                policy: PolicyNetwork | None = None) -> Agent:
    """Rank ``rank``'s agent. ``policy``: an existing policy to learn with (Hogwild's shared one);
    otherwise a new one, initialized from ``config.seed`` (the same on every rank)."""
    device = device or resolve_device(config.device)
    seed_everything(config.seed)
    envs = make_vec_env(config.env, config.env.num_envs)
    try:
        if policy is None:
            policy = build_policy(config.model, envs.single_observation_space, envs.single_action_space,
                                  config.algo).to(device)
        atari = config.env.atari
        collector = Collector(envs, policy, env_seed(config.seed, rank, config.env.num_envs), device,
                              clip_reward=atari.preprocess and atari.clip_reward,
                              terminal_on_life_loss=atari.preprocess and atari.terminal_on_life_loss)
        algorithm = make_algorithm(config.algo, policy, collector, config)
    except BaseException:
        envs.close()
        raise
    if rank:
        torch.manual_seed(rank_seed(config.seed, rank))  # the same weights, its own actions
    return Agent(envs, policy, collector, algorithm)
