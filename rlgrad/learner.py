"""The one update step: collect, then per minibatch losses -> backward -> exchange -> clip -> check -> step
(PPO's covered policies compute losses and gradients in one, rlgrad.analytic).

A single process, every sync rank and every Hogwild worker run this same :meth:`Learner.update`;
they differ only in their world (what ``exchange`` does with the gradients) and, for Hogwild, in
an optimizer whose state lives in shared memory.

The interface a :class:`~rlgrad.trainer.Trainer` drives (``start``, ``update``, ``eval_policy``,
``stop``, ``state_dict``, ``load_state_dict``, ``close``, ``policy``, ``workers``,
``restores_envs``) is small on purpose: the Hogwild launcher implements it too, over its workers'
reports.
"""

from __future__ import annotations

import contextlib
import math

import torch

from rlgrad import checkpoint
from rlgrad.build import Agent
from rlgrad.envs.state import get_env_state, set_env_state
from rlgrad.errors import Diverged
from rlgrad.normalization import moments
from rlgrad.optim import Optimizer
from rlgrad.stats import UpdateStats
from rlgrad.world import LocalWorld, World

# Terms that may be NaN in a healthy run (explained variance of a constant return).
MAY_BE_NAN = ("explained_variance",)


def check_finite(values: dict[str, float], where: str) -> None:
    """Raise :class:`Diverged` naming the first NaN or infinite term (before it reaches the weights)."""
    for name, value in values.items():
        if not math.isfinite(value) and name not in MAY_BE_NAN:
            raise Diverged(f"losses/{name} became {value} {where}: lower algo.lr or set algo.max_grad_norm; "
                           "the last good checkpoint is kept")


def episode_share(left: int, size: int, rank: int) -> int:
    """Rank ``rank``'s part of ``left`` episodes among ``size`` ranks: as even as possible, the
    lower ranks taking one more (rank 0, which logs, has one whenever any is left).

    >>> [episode_share(5, 2, r) for r in range(2)], [episode_share(1, 3, r) for r in range(3)]
    ([3, 2], [1, 0, 0])
    """
    return left // size + (rank < left % size)


class Learner:
    """Updates ``agent.policy`` from the agent's own experience."""

    restores_envs = True  # a checkpoint holds its envs' state (where the backend can save it)

    def __init__(self, agent: Agent, optimizer: Optimizer, max_grad_norm: float | None,
                 world: World | None = None, rank: int = 0, lr_at=None, stats_lock=None):
        """``lr_at(step)``: the learning rate at a global step (default: the optimizer's, constant);
        ``stats_lock``: held while the normalization statistics change (Hogwild: shared ones)."""
        self.agent = agent
        self.policy = agent.policy
        self.optimizer = optimizer
        self.max_norm = math.inf if max_grad_norm is None else max_grad_norm
        self.world = world or LocalWorld()
        self.rank = rank
        self.workers = self.world.size
        base_lr = optimizer.lr
        self.lr_at = lr_at or (lambda step: base_lr)
        self.stats_lock = stats_lock or contextlib.nullcontext()

    def start(self) -> None:
        """Called once before the first update (the Hogwild launcher starts its workers here)."""

    def update(self, at_step: int = 0, stop: bool = False, episodes_left: int | None = None) -> UpdateStats:
        """One update: collect a batch, then one gradient step per minibatch the algorithm gives
        (one for REINFORCE and A2C; PPO's epochs of minibatches), each ``losses -> backward ->
        exchange -> clip -> check -> step``.

        ``stop``: this process asks to stop (the returned ``stop`` is the world's);
        ``episodes_left``: the run's episode budget left, over the world (None: no such budget).
        This rank collects at most its :func:`episode_share` of it (an algorithm that collects
        whole episodes stops there; one that collects n steps cannot, and ignores it)."""
        algorithm = self.agent.algorithm
        self.optimizer.lr = self.lr_at(at_step)
        most = None if episodes_left is None else episode_share(episodes_left, self.world.size, self.world.rank)
        batch = algorithm.collect(max_episodes=most)
        local = UpdateStats(steps=batch.steps, updates=1, returns=list(batch.episodes.returns),
                            lengths=list(batch.episodes.lengths), workers=[self.rank] * len(batch.episodes.returns),
                            stop=stop)
        data = algorithm.statistics(batch)  # for the normalization statistics: added after the last step
        leading = sorted(name for name in algorithm.statistics_first if name in data)
        if leading:  # algo.reward_stats_first: this batch's rewards are scaled by statistics that include them
            self._add_statistics(leading, self.world.all_sum(torch.cat([moments(data.pop(name)) for name in leading])))
        names = sorted(data)
        packed = [moments(data[name]) for name in names]
        moments_size = sum(p.numel() for p in packed)
        where = f"at step {at_step}" + (f" in worker {self.rank}" if self.rank else "")
        stats, summed_moments = local, None
        totals: dict[str, float] = {}
        evaluated = 0
        for minibatch in algorithm.minibatches(batch, at_step, self.world):
            self.optimizer.zero_grad(set_to_none=True)
            terms = algorithm.analytic_losses(minibatch)  # gradients written by hand, or None: autograd's
            if terms is None:
                terms = algorithm.losses(minibatch)
                terms["loss"].backward()
            loss = terms.pop("loss")
            # Terms a decision needs from every rank (PPO's approx_kl); one process's are the world's as they are.
            shared_names = [name for name in algorithm.shared_terms if name in terms] if self.workers > 1 else []
            # The batch's steps, episodes and moments cross with the first step's gradients only.
            first = evaluated == 0
            extra = [*(packed if first else []), *([torch.tensor([float(terms[n]) for n in shared_names],
                                                                 dtype=torch.float64)] if shared_names else [])]
            exchanged, summed = self.world.exchange(self.optimizer.grad, local if first else UpdateStats(),
                                                    torch.cat(extra) if extra else None)
            if first:
                stats = exchanged
                summed_moments = summed[:moments_size] if packed and summed is not None else None
            grad_norm = self.optimizer.clip_grad_norm(self.max_norm)
            values = {"loss": float(loss.detach() if isinstance(loss, torch.Tensor) else loss),  # by hand: a number
                      **{k: float(v) for k, v in terms.items()},
                      "grad_norm": float(grad_norm)}
            if self.workers == 1:
                shared = {name: values[name] for name in algorithm.shared_terms if name in values}
            else:
                shared = {} if summed is None else dict(zip(
                    shared_names, (summed[moments_size if first else 0:] / self.world.size).tolist(), strict=True))
            check_finite(values, where)
            evaluated += 1
            for name, value in values.items():
                totals[name] = totals.get(name, 0.0) + value
            if not algorithm.keep_going(shared):  # PPO's target_kl: this step is not taken, the epochs end
                break
            self.optimizer.step()
        if summed_moments is not None:  # the update learned with the statistics it acted with: now add its data
            self._add_statistics(names, summed_moments)
        # One step logs its own terms; several log their means (x / 1 is x: one step's are unchanged).
        stats.terms = {**{name: total / evaluated for name, total in totals.items()}, "lr": self.optimizer.lr,
                       **algorithm.update_terms()}
        return stats

    def _add_statistics(self, names: list[str], summed: torch.Tensor) -> None:
        """Add the world's data to the policy's statistics ``names``: ``summed`` is their
        :func:`moments`, concatenated in that order and summed over the ranks."""
        sizes = [getattr(self.policy, name).moments_size for name in names]
        with self.stats_lock:
            for name, part in zip(names, torch.split(summed, sizes), strict=True):
                getattr(self.policy, name).add(part)

    def eval_policy(self) -> torch.nn.Module:
        """The weights to evaluate now: the live policy (nothing changes it during an evaluation)."""
        return self.policy

    def stop(self) -> UpdateStats:
        """Stop learning; returns what arrived meanwhile (nothing: this learner stops between updates)."""
        return UpdateStats()

    def rank_state(self) -> dict:
        """What is this process's own (the replicas share the rest): RNG, envs, collector, algorithm."""
        return {
            "rng": checkpoint.rng_state(),
            "collector": self.agent.collector.state_dict(),
            "algorithm": self.agent.algorithm.state_dict(),
            "env_state": get_env_state(self.agent.envs),
        }

    def state_dict(self) -> dict:
        envs = self.agent.envs
        return {
            "model": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            **self.rank_state(),
            "spaces": checkpoint.spaces_entry(envs.single_observation_space, envs.single_action_space),
        }

    def load_state_dict(self, payload: dict) -> bool:
        """Restore a checkpoint; returns whether the envs were restored (if not, they start new episodes).
        Without ``rng`` (a rank whose own state the checkpoint lacks) the RNG keeps its seeded stream."""
        self.policy.load_state_dict(payload["model"])
        self.optimizer.load_state_dict(payload["optimizer"])
        if payload.get("rng") is not None:
            checkpoint.set_rng_state(payload["rng"])
        restored = set_env_state(self.agent.envs, payload.get("env_state"))
        self.agent.collector.load_state_dict(payload["collector"], env_restored=restored)
        self.agent.algorithm.load_state_dict(payload.get("algorithm"), env_restored=restored)
        return restored

    def close(self) -> None:
        self.agent.close()
