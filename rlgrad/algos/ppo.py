"""Proximal policy optimization (Schulman et al. 2017) on the one update step.

One rollout of ``n_steps`` from each env (A2C's collection), GAE once over it with the policy
that collected it, then ``n_epochs`` passes over shuffled minibatches of ``batch_size`` rows, each
a full gradient step of the learner (``losses -> backward -> exchange -> clip -> step``) on
:func:`rlgrad.losses.ppo_loss`; for a feed-forward MLP policy the loss and its gradient come from
:mod:`rlgrad.analytic` in one (no autograd graph), unless ``algo.analytic_gradients=false``.

The minibatches are cut from the *global* rollout: the rows of every rank's envs, in the order one
process would hold them if it stepped all ``W x N`` envs (row ``t * W*N + rank * N + n``). The
permutation comes from a generator seeded by the run's seed, the same on every rank; each rank
computes the loss of its own rows of the minibatch, weighted by the minibatch's global count of
valid rows, so the averaged gradient is the gradient of the whole minibatch: W sync workers take
the steps one process takes on the concatenated rollout. Per-minibatch advantage normalization
uses the global minibatch too (the ranks share their advantages once per update).

With a recurrent policy (``model.recurrent``) a minibatch holds whole sequences: each env's
column of the rollout is cut into pieces of ``sequence_length`` steps (``n_steps`` unless set:
the whole column), the permutation is over the ``W x N x n_steps / sequence_length`` global
pieces, and a minibatch of ``batch_size`` rows is ``batch_size / sequence_length`` of them (so
``batch_size`` must be a multiple of it). Each piece is replayed as one sequence from the state
its env had before the piece's first step, as the collector recorded it (for a whole column, the
state at the rollout's start), reset at the episode starts inside. Each rank replays its own
pieces of the minibatch.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from rlgrad.algos.a2c import ActorCritic, ActorCriticConfig
from rlgrad.algos.registry import AlgorithmSpec, register
from rlgrad.config.schema import key, need
from rlgrad.errors import ConfigError
from rlgrad.lazy import lazy_import

if TYPE_CHECKING:
    import torch
    from torch import Tensor

    from rlgrad import analytic, losses, optim, returns
    from rlgrad.rollout import Rollout
else:  # composing a config imports this module: torch comes with the first update
    torch, losses, returns = lazy_import("torch"), lazy_import("rlgrad.losses"), lazy_import("rlgrad.returns")
    optim, analytic = lazy_import("rlgrad.optim"), lazy_import("rlgrad.analytic")

MINIBATCH_STREAM = 3  # the minibatch order's seed stream, apart from rlgrad.build's env and eval streams


@dataclass
class PPOConfig(ActorCriticConfig):
    """PPO's keys, named as Stable-Baselines3 names them; defaults are SB3's PPO defaults."""

    lr: float = key(3e-4, "learning rate")
    optimizer: str = key("adam", "adam | rmsprop", choices=("adam", "rmsprop"))
    optimizer_eps: float | None = key(1e-5, "the optimizer's eps (1e-5: SB3's and CleanRL's PPO)")
    n_steps: int = key(256, "steps per env in each rollout")
    reward_scale: float = key(1.0, "rewards are multiplied by it for learning (logged returns stay raw)")
    normalize_advantages: bool = key(True, "standardize the advantages over each minibatch's valid rows")
    n_epochs: int = key(10, "passes over the rollout per update")
    batch_size: int = key(64, "rows of the global rollout (n_steps x env.num_envs x workers) per minibatch; "
                          "it must divide the rollout (with model.recurrent, whole sequences: batch_size / "
                          "sequence_length of them, so a multiple of sequence_length)")
    sequence_length: int | None = key(None, "model.recurrent: the steps of each replayed sequence; env columns are "
                                      "cut into pieces of this length, each replayed from the state recorded before "
                                      "its first step (it must divide n_steps); null: n_steps, whole columns",
                                      example="algo=ppo model.recurrent=lstm algo.n_steps=1024 "
                                              "algo.sequence_length=64 algo.batch_size=64")
    clip_range: float = key(0.2, "the probability ratio is clipped to [1 - clip_range, 1 + clip_range]")
    clip_range_schedule: str = key("constant", "constant | linear (from clip_range down to 0 at total_steps, "
                                   "the zoo's lin_<clip>)", choices=("constant", "linear"))
    clip_range_vf: float | None = key(None, "clip the value prediction to V_old +- clip_range_vf; null: no value "
                                      "clipping")
    analytic_gradients: bool = key(True, "a feed-forward MLP policy (tanh or relu, Categorical or Gaussian head): "
                                   "the gradient by the chain rule, without autograd (rlgrad/analytic.py: the "
                                   "same loss, 30-50 % less time per step on the CPU); false: autograd for every policy",
                                   example="algo=ppo algo.analytic_gradients=false")
    target_kl: float | None = key(None, "stop the update's epochs at the first minibatch whose approx_kl exceeds "
                                  "1.5 x target_kl (SB3's rule; that step is not taken); null: never")

    def check(self, config) -> None:
        super().check(config)
        need(self.n_epochs >= 1, "algo.n_epochs", self.n_epochs, ">= 1 (for example algo.n_epochs=10)")
        need(self.clip_range > 0, "algo.clip_range", self.clip_range, "> 0 (for example algo.clip_range=0.2)")
        if self.clip_range_vf is not None:
            need(self.clip_range_vf > 0, "algo.clip_range_vf", self.clip_range_vf, "> 0, or null for no value clipping")
        if self.target_kl is not None:
            need(self.target_kl > 0, "algo.target_kl", self.target_kl, "> 0, or null to run every epoch")
        recurrent = config.model.recurrent != "none"
        if self.sequence_length is not None:
            if not recurrent:
                raise ConfigError(f"algo.sequence_length={self.sequence_length} is for recurrent policies: set "
                                  "model.recurrent=lstm|gru, or drop algo.sequence_length")
            length = self.sequence_length
            if length < 1 or self.n_steps % length:
                fits = [d for d in (8, 16, 32, 64, 128) if d < self.n_steps and self.n_steps % d == 0]
                raise ConfigError(f"algo.sequence_length={length} is invalid: it must divide algo.n_steps={self.n_steps}"
                                  f" (for example algo.sequence_length={fits[-1] if fits else self.n_steps}, or null)")
        check_batch_size(self.batch_size, self.n_steps * config.env.num_envs * config.parallel.workers,
                         self.replayed_length(self.n_steps) if recurrent else None)

    def replayed_length(self, n_steps: int) -> int:
        """The steps of each sequence a recurrent minibatch replays."""
        return n_steps if self.sequence_length is None else self.sequence_length


def check_batch_size(batch_size: int, rollout: int, sequence: int | None = None) -> None:
    """``batch_size`` cuts the global rollout of ``rollout`` rows into whole minibatches; of whole
    sequences of ``sequence`` rows (algo.sequence_length, else n_steps) for a recurrent policy."""
    if sequence is not None and batch_size % sequence:
        example = f" (for example algo.batch_size={max(sequence, rollout // 8 // sequence * sequence)})"
        raise ConfigError(f"algo.batch_size={batch_size} is invalid with model.recurrent: a minibatch holds whole "
                          f"sequences of {sequence} rows (algo.sequence_length, else algo.n_steps), so it must be a "
                          f"multiple of {sequence}{example}")
    if batch_size < 1 or batch_size > rollout or rollout % batch_size:
        example = f" (for example algo.batch_size={suggested_batch_size(rollout)})" if rollout > 0 else ""
        raise ConfigError(f"algo.batch_size={batch_size} is invalid: it must divide the rollout of {rollout} rows "
                          f"(algo.n_steps x env.num_envs x workers){example}")


def suggested_batch_size(rollout: int) -> int:
    """A minibatch size for a rollout of ``rollout`` rows: the divisor nearest SB3's 64 (a quarter
    of a small rollout), so an epoch is several minibatches.

    >>> suggested_batch_size(2048), suggested_batch_size(64), suggested_batch_size(100), suggested_batch_size(7)
    (64, 16, 25, 1)
    """
    target = 64 if rollout >= 256 else max(1, rollout // 4)
    return min((d for d in range(1, rollout + 1) if rollout % d == 0), key=lambda d: (abs(d - target), -d))


def global_rows(num_steps: int, world_envs: int, rank: int, num_envs: int) -> Tensor:
    """Each local row's index in the global rollout: local row ``t * N + n`` of rank ``rank`` is
    global row ``t * W*N + rank * N + n`` (one process's order over all ``W*N`` envs).

    >>> global_rows(2, 4, 1, 2).tolist()
    [2, 3, 6, 7]
    """
    t = torch.arange(num_steps).repeat_interleave(num_envs)
    n = torch.arange(num_envs).repeat(num_steps)
    return t * world_envs + rank * num_envs + n


def piece_rows(pieces: Tensor, length: int, per_column: int, world_envs: int) -> Tensor:
    """The global rows of sequence pieces (a recurrent minibatch), time-major: step ``i`` of every
    piece, then step ``i + 1``. Piece ``u`` is the ``u % per_column``-th stretch of ``length`` steps
    of global env column ``u // per_column``.

    >>> piece_rows(torch.tensor([3, 0]), 2, 1, 4).tolist()  # whole columns 3 and 0 of 2 steps
    [3, 0, 7, 4]
    >>> piece_rows(torch.tensor([1, 2]), 2, 2, 2).tolist()  # column 0's steps 2-3, column 1's steps 0-1
    [4, 1, 6, 3]
    """
    column, piece = pieces // per_column, pieces % per_column
    steps = piece.unsqueeze(0) * length + torch.arange(length).unsqueeze(1)
    return (steps * world_envs + column.unsqueeze(0)).flatten()


def local_pieces(values: Tensor, length: int) -> Tensor:
    """``[T, N, ...]`` rollout rows as ``[length, N * T / length, ...]`` sequence pieces: piece
    ``n * (T / length) + k`` holds env ``n``'s steps ``k * length`` to ``(k + 1) * length - 1``.

    >>> local_pieces(torch.arange(8).view(4, 2), 2).tolist()  # 4 steps of 2 envs (row t * 2 + n)
    [[0, 4, 1, 5], [2, 6, 3, 7]]
    """
    T, N = values.shape[:2]
    per_column = T // length
    pieces = values.reshape((per_column, length, N) + values.shape[2:]).transpose(0, 1).transpose(1, 2)
    return pieces.reshape((length, N * per_column) + values.shape[2:])


@dataclass
class Minibatch:
    obs: Tensor  # this rank's rows of the minibatch
    actions: Tensor
    old_log_probs: Tensor
    old_values: Tensor
    advantages: Tensor  # normalized over the global minibatch when algo.normalize_advantages
    targets: Tensor
    weights: Tensor  # valid / (global valid rows of the minibatch) x world size: the world's mean
    # A recurrent policy's minibatch: obs are [sequence_length, pieces, obs_dim] (the other fields
    # their rows, time-major), replayed from the state each piece's env held before its first step.
    starts: Tensor | None = None  # [sequence_length, pieces] bool: the rows that begin an episode
    state: Tensor | None = None  # [pieces, state_size]


class PPO(ActorCritic):
    shared_terms = ("approx_kl",)  # target_kl's decision: the same on every rank

    def __init__(self, cfg: PPOConfig, policy, collector, run=None):
        super().__init__(cfg, policy, collector)
        self.cfg: PPOConfig = cfg
        seed = 0 if run is None else run.seed
        self.clip_at = optim.lr_schedule(cfg.clip_range_schedule, cfg.clip_range,
                                         1 if run is None else run.total_steps)
        self.generator = torch.Generator().manual_seed(
            int(np.random.SeedSequence([MINIBATCH_STREAM, seed]).generate_state(1)[0]))
        self.clip = cfg.clip_range
        # A CNN's old log-probs and values come from the acting passes: the update's own pass over
        # the whole rollout cost about a tenth of a MinAtar update. An MLP acts through numpy, with
        # no values, and its pass over the rollout is one cheap call; a recurrent one replays it.
        self.record_terms = policy.encoder is not None and not policy.recurrent
        # The covered policies' gradients by hand (rlgrad.analytic); None: autograd's.
        self.analytic = analytic.AnalyticPPO.for_policy(policy) if cfg.analytic_gradients else None
        self._reset_counts()

    def _reset_counts(self) -> None:
        self.epochs = self.gradient_steps = 0
        self.explained_variance = float("nan")

    def state_dict(self) -> dict:
        return {**super().state_dict(), "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict | None, env_restored: bool) -> None:
        super().load_state_dict(state, env_restored)
        if state and state.get("generator") is not None:  # the minibatch order goes on as it would have
            self.generator.set_state(state["generator"])

    def minibatches(self, batch: Rollout, at_step: int = 0, world: Any = None) -> Iterator[Minibatch]:
        cfg = self.cfg
        size, rank = (1, 0) if world is None else (world.size, world.rank)
        T, N = batch.rewards.shape
        rows = T * N * size
        recurrent = self.policy.recurrent
        length = cfg.replayed_length(T)
        # torchrun's world size may differ from parallel.workers
        check_batch_size(cfg.batch_size, rows, length if recurrent else None)
        self._reset_counts()
        self.clip = self.clip_at(at_step)
        with torch.no_grad():  # the policy that collected the rollout: old log-probs, values, GAE
            if batch.log_probs is not None and batch.values is not None:  # recorded while it acted
                all_values, old_log_probs = batch.values, batch.log_probs.flatten()
            else:
                dist, all_values = self.evaluate(batch)
                all_values = all_values.view(T + 1, N)
                old_log_probs = dist.log_prob(batch.actions.flatten(0, 1))
            advantages, targets = returns.gae(self.learning_rewards(batch), all_values[:T], all_values[1:],
                                              batch.terminated, batch.done, cfg.gamma, cfg.gae_lambda)
            self.explained_variance = float(losses.explained_variance(all_values[:T], targets, mask=batch.valid))
        flat = {"obs": batch.obs[:T].flatten(0, 1), "actions": batch.actions.flatten(0, 1),
                "old_log_probs": old_log_probs, "old_values": all_values[:T].flatten(),
                "advantages": advantages.flatten(), "targets": targets.flatten(), "valid": batch.valid.flatten()}
        if size == 1 and not recurrent:  # one process: an epoch is one permutation, its minibatches slices of it
            yield from self._local_minibatches(flat, T * N, advantages.dtype)
            return
        mine = global_rows(T, N * size, rank, N)
        # Every rank's advantages and valid flags, in global order: one sum over the world per update.
        shared = torch.zeros(2, rows, dtype=torch.float64)
        shared[0, mine] = advantages.flatten().double()
        shared[1, mine] = batch.valid.flatten().double()
        if size > 1:
            shared = world.all_sum(shared)
        all_advantages, all_valid = shared[0].to(advantages.dtype), shared[1] > 0.5
        owner = torch.full((rows,), -1, dtype=torch.long)
        owner[mine] = torch.arange(T * N)  # global row -> this rank's local row (-1: another rank's)
        if recurrent:  # this rank's sequence pieces: piece n * T/length + k is env n's k-th stretch
            assert batch.starts is not None and batch.initial_state is not None  # a recurrent rollout's
            piece_obs, piece_starts = local_pieces(batch.obs[:T], length), local_pieces(batch.starts[:T], length)
            piece_state = batch.initial_state  # whole columns: the state at the rollout's start
            if length < T:  # the state before each piece's first step
                assert batch.states is not None
                piece_state = batch.states[::length].transpose(0, 1).flatten(0, 1)
        for _ in range(cfg.n_epochs):
            self.epochs += 1
            for chosen, pieces in self._cuts(T, N * size, length if recurrent else None):
                local = owner[chosen]
                local = local[local >= 0]
                valid = flat["valid"][local]
                count = all_valid[chosen].sum().clamp_min(1).to(advantages.dtype)
                adv = flat["advantages"][local]
                if cfg.normalize_advantages:  # over the global minibatch's valid rows
                    mean, std = returns.masked_moments(all_advantages[chosen], all_valid[chosen])
                    adv = (adv - mean) / (std + 1e-8)
                obs, starts, state = flat["obs"][local], None, None
                if pieces is not None:  # this rank's pieces of the minibatch, as whole sequences
                    per_rank = N * (T // length)
                    own = pieces[(pieces >= rank * per_rank) & (pieces < (rank + 1) * per_rank)] - rank * per_rank
                    obs, starts, state = piece_obs[:, own], piece_starts[:, own], piece_state[own]
                yield Minibatch(obs, flat["actions"][local], flat["old_log_probs"][local],
                                flat["old_values"][local], adv, flat["targets"][local],
                                valid.to(advantages.dtype) * (size / count), starts, state)

    def _local_minibatches(self, flat: dict[str, Tensor], rows: int, dtype: torch.dtype) -> Iterator[Minibatch]:
        """A single process's minibatches: each epoch's rows gathered once in the permutation's
        order, then cut into contiguous slices (views). The same rows, values and order as the
        general path's per-minibatch gathers, so the same steps, at a fraction of the indexing.
        A minibatch of the whole rollout (the zoo's CartPole) is the rollout as it is, every epoch."""
        cfg = self.cfg
        if cfg.batch_size == rows:  # one minibatch holds the rollout: an order would change only the rounding
            valid = flat["valid"]
            adv = returns.masked_standardize(flat["advantages"], valid) if cfg.normalize_advantages \
                else flat["advantages"]
            whole = Minibatch(flat["obs"], flat["actions"], flat["old_log_probs"], flat["old_values"], adv,
                              flat["targets"], valid.to(dtype) * (1 / valid.sum().clamp_min(1).to(dtype)))
            for _ in range(cfg.n_epochs):
                self.epochs += 1
                yield whole
            return
        for _ in range(cfg.n_epochs):
            self.epochs += 1
            order = torch.randperm(rows, generator=self.generator)
            epoch = {name: value[order] for name, value in flat.items()}
            for start in range(0, rows, cfg.batch_size):
                cut = slice(start, start + cfg.batch_size)
                valid = epoch["valid"][cut]
                count = valid.sum().clamp_min(1).to(dtype)
                adv = epoch["advantages"][cut]
                if cfg.normalize_advantages:  # the whole minibatch is local: its own moments
                    adv = returns.masked_standardize(adv, valid)
                yield Minibatch(epoch["obs"][cut], epoch["actions"][cut], epoch["old_log_probs"][cut],
                                epoch["old_values"][cut], adv, epoch["targets"][cut], valid.to(dtype) * (1 / count))

    def _cuts(self, T: int, world_envs: int, length: int | None) -> Iterator[tuple[Tensor, Tensor | None]]:
        """One epoch's minibatches as (global rows, global sequence pieces or None): shuffled rows,
        or for a recurrent policy (``length``: the sequence length) shuffled pieces of the env
        columns (``batch_size / length`` per minibatch)."""
        size = self.cfg.batch_size
        if length is None:
            order = torch.randperm(T * world_envs, generator=self.generator)
            for start in range(0, T * world_envs, size):
                yield order[start:start + size], None
            return
        per, per_column = size // length, T // length
        order = torch.randperm(world_envs * per_column, generator=self.generator)
        for start in range(0, world_envs * per_column, per):
            pieces = order[start:start + per]
            yield piece_rows(pieces, length, per_column, world_envs), pieces

    def losses(self, batch: Minibatch) -> dict[str, Tensor]:  # type: ignore[override]  # a minibatch
        if batch.state is not None:
            dist, values = self.policy.evaluate_sequences(batch.obs, batch.starts, batch.state, batch.obs.shape[0])
        else:
            dist, values = self.policy(batch.obs)
        return losses.ppo_loss(dist.log_prob(batch.actions), batch.old_log_probs, dist.entropy(), values,
                               batch.old_values, batch.targets, batch.advantages, batch.weights, self.clip,
                               self.cfg.clip_range_vf, self.cfg.value_coef, self.cfg.entropy_coef)

    def analytic_losses(self, batch: Minibatch) -> dict[str, float] | None:
        """:meth:`losses` with the gradient of ``loss`` already in the parameters' ``.grad``
        (no graph to backpropagate); None where autograd must do it (an uncovered policy)."""
        if self.analytic is None or batch.state is not None:
            return None
        return self.analytic(batch.obs, batch.actions, batch.old_log_probs, batch.old_values, batch.targets,
                             batch.advantages, batch.weights, self.clip, self.cfg.clip_range_vf,
                             self.cfg.value_coef, self.cfg.entropy_coef)

    def keep_going(self, shared: dict[str, float]) -> bool:
        target = self.cfg.target_kl
        if target is not None and shared.get("approx_kl", 0.0) > 1.5 * target:
            return False
        self.gradient_steps += 1
        return True

    def update_terms(self) -> dict[str, float]:
        return {"epochs": float(self.epochs), "gradient_steps": float(self.gradient_steps),
                "clip_range": float(self.clip), "explained_variance": self.explained_variance}


register(AlgorithmSpec(
    "ppo", PPOConfig, PPO, critic=True, layouts=("none", "sync"), recurrent=True,
    summary="proximal policy optimization: n_epochs of clipped minibatch steps per rollout (SB3's keys)",
    async_refusal="PPO's clipped ratio compares the policy with the one that collected the rollout, and Hogwild "
                  "workers change the shared weights meanwhile: use parallel=sync (averaged gradients)"))
