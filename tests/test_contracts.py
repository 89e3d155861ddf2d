"""Learning contracts, each checked through the code a training run uses.

Every test builds its agent with ``build_agent`` from a composed config, wraps nothing but the
algorithm's ``collect`` (to keep the batch it returned), and runs the real ``Learner.update``:
collect -> losses -> backward -> exchange -> clip -> step. So breaking a contract anywhere on that
path (the Collector, the env backend, the returns, the losses, the policy, the learner) is seen.

Most tests use the *tape*: a tiny env whose every observation is a fresh cell of a one-hot tape
(each reset and each step moves to the next cell), with scripted rewards and episode ends. The
policy is set by hand to read it exactly: an identity ReLU trunk, so the features are the one-hot
observation; a zero actor head (a uniform policy); a critic head whose weight ``w[c]`` is
``V(cell c)``. Then the gradient the learner applies is a per-sample readout:

- critic head: ``dL/dw[c_t] = -2 * value_coef * (G_t - V_t) / N`` (N: the valid rows)
- actor head:  ``dL/dW[:, c_t] = -(A_t / N) * (onehot(a_t) - pi)`` (REINFORCE: ``G_t / episodes``)

and the cell of a reset row gets no gradient at all if that row is masked.

The A2C / n-step scenario (one env, ``n_steps=7``, gamma 0.5, reward_scale 1; V = 0 except
V(cell 2) = 6, V(cell 6) = 4, V(cell 7) = 10)::

    row t     0    1      2      3    4    5      6
    obs cell  0    1      2      3    4    5      6     (obs[7] = cell 7)
    reward    1    1      0      1    1    1      0
    flags          term   reset            trunc  reset

Episode 0 terminates at row 1 (its final observation is cell 2, V=6: never bootstrapped);
episode 1 is truncated at row 5 (final observation cell 6, V=4: bootstrapped; the reset
observation after it is cell 7, V=10: a wrong bootstrap would use it; the reset row 6 has
A = 0 + .5 * 10 - 4 = 1, which must not flow back into row 5).
"""

from __future__ import annotations

import copy
import functools
import math
import random
import signal
from datetime import timedelta

import gymnasium as gym
import numpy as np
import pytest
import torch
import torch.distributed as dist

from conftest import FixedBatch, compose_config, read_csv
from rlgrad.build import build_agent, build_optimizer
from rlgrad.config.validate import load_config
from rlgrad.envs.state import get_env_state
from rlgrad.learner import Learner
from rlgrad.parallel import hogwild
from rlgrad.parallel.sync_world import init_local
from rlgrad.parallel.workers import READY, WorkerGroup
from rlgrad.rollout import EpisodeStats, Rollout
from rlgrad.run import train
from rlgrad.sinks import build_sinks
from rlgrad.stats import UpdateStats
from rlgrad.trainer import build_trainer

CELLS = 16


class TapeEnv(gym.Env):
    """Observation: one-hot of a counter that every reset and every step advance (cell 0 first).

    ``episodes`` is a cycle of ``(rewards, end)``: episode k gets the rewards of entry k (one per
    step, whatever the action) and ends with its last step, ``terminated`` or ``truncated``.
    """

    observation_space = gym.spaces.Box(0.0, 1.0, (CELLS,), dtype=np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, episodes):
        self.episodes = episodes
        self.cell, self.episode, self.t = -1, -1, 0

    def _observe(self) -> np.ndarray:
        self.cell += 1
        obs = np.zeros(CELLS, dtype=np.float32)
        obs[self.cell % CELLS] = 1.0
        return obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode, self.t = self.episode + 1, 0
        return self._observe(), {}

    def step(self, action):
        rewards, end = self.episodes[self.episode % len(self.episodes)]
        reward = float(rewards[self.t])
        self.t += 1
        last = self.t == len(rewards)
        return self._observe(), reward, last and end == "terminated", last and end == "truncated", {}


# Terminated after 2 steps, then truncated after 3, again and again (the module docstring's table).
A2C_EPISODES = (((1, 1), "terminated"), ((1, 1, 1), "truncated"))
# REINFORCE: two different episodes, so a per-episode and a per-batch normalization differ.
REINFORCE_EPISODES = (((4, 2), "terminated"), ((1, 1, 1), "terminated"))
for env_id, episodes in (("ContractTape-v0", A2C_EPISODES), ("ContractTapeReinforce-v0", REINFORCE_EPISODES)):
    if env_id not in gym.registry:
        gym.register(env_id, entry_point=TapeEnv, kwargs={"episodes": episodes})

TAPE_MODEL = (f"model.hidden=[{CELLS}]", "model.activation=relu", "model.critic_hidden=[]")
TAPE = ("env.id=ContractTape-v0", "env.vectorization=sync", "env.num_envs=1", "algo.n_steps=7", "algo.gamma=0.5",
        "algo.reward_scale=1", "algo.max_grad_norm=null", *TAPE_MODEL)
VALUES = {2: 6.0, 6: 4.0, 7: 10.0}  # V(cell); every other cell 0
VALID_ROWS = [0, 1, 3, 4, 5]
RESET_ROWS = [2, 6]
# n-step returns (gae_lambda 1), G = A (V = 0 on valid rows):
#   row 5 truncated: 1 + .5 * V(cell 6) = 3;  row 4: 1 + .5 * 3 = 2.5;  row 3: 1 + .5 * 2.5 = 2.25
#   row 1 terminated: 1 (no bootstrap);        row 0: 1 + .5 * 1 = 1.5
NSTEP_RETURNS = {0: 1.5, 1: 1.0, 3: 2.25, 4: 2.5, 5: 3.0}
# GAE(0.95) (algo=a2c): A_t = delta_t + gamma * lambda * A_{t+1}, gamma * lambda = .475; the deltas
# are 1 everywhere but row 5's 1 + .5 * 4 = 3:  A5 = 3, A4 = 1 + .475 * 3 = 2.425,
# A3 = 1 + .475 * 2.425 = 2.151875, A1 = 1, A0 = 1 + .475 * 1 = 1.475
A2C_RETURNS = {0: 1.475, 1: 1.0, 3: 2.151875, 4: 2.425, 5: 3.0}


@functools.cache
def _config(overrides: tuple):
    return load_config(compose_config(*overrides))


def config_for(*overrides: str):
    """A validated config of ``rlgrad train OVERRIDES`` (a fresh copy: tests may change it)."""
    return copy.deepcopy(_config(overrides))


class Recorded:
    """The agent's own algorithm, keeping the batches it collected (everything else is the algorithm's)."""

    def __init__(self, algorithm):
        self.algorithm, self.batches = algorithm, []

    def collect(self, max_episodes=None):
        self.batches.append(self.algorithm.collect(max_episodes))
        return self.batches[-1]

    def __getattr__(self, name):
        if name == "algorithm":  # not set yet (copy, pickle)
            raise AttributeError(name)
        return getattr(self.algorithm, name)


def set_tape_policy(policy, values: dict | None = None, logits=(0.0, 0.0)) -> None:
    """Features = the one-hot observation; actor logits ``logits`` everywhere; V(cell c) = values[c]."""
    with torch.no_grad():
        policy.trunk[0].weight.copy_(torch.eye(CELLS))
        policy.trunk[0].bias.zero_()
        policy.actor.logits.weight.zero_()
        policy.actor.logits.bias.copy_(torch.tensor(logits))
        if policy.has_critic:
            policy.critic[-1].weight.zero_()
            policy.critic[-1].bias.zero_()
            for cell, value in (values or {}).items():
                policy.critic[-1].weight[0, cell] = value


def make_learner(config, set_policy=None) -> Learner:
    """The learner ``build_trainer`` makes for ``config``, its policy set by ``set_policy``."""
    agent = build_agent(config)
    if set_policy is not None:
        set_policy(agent.policy)
    agent.algorithm = Recorded(agent.algorithm)
    return Learner(agent, build_optimizer(config.algo, agent.policy.parameters()), config.algo.max_grad_norm)


def one_update(config, set_policy=None):
    """One real update; returns (stats, the batch it learned from, {parameter: the gradient it applied})."""
    learner = make_learner(config, set_policy)
    try:
        stats = learner.update()
    finally:
        learner.close()
    grads = {name: p.grad.clone() for name, p in learner.policy.named_parameters() if p.grad is not None}
    return stats, learner.agent.algorithm.batches[-1], grads


def tape_update(*overrides: str, values=VALUES, logits=(0.0, 0.0)):
    return one_update(config_for(*TAPE, *overrides), lambda p: set_tape_policy(p, values, logits))


def critic_gradient(targets: dict, value_coef: float, values=VALUES, n_valid: int = 5) -> torch.Tensor:
    """The critic head's weight gradient when row t (= cell t) has target ``targets[t]``."""
    grad = torch.zeros(1, CELLS)
    for cell, target in targets.items():
        grad[0, cell] = -2 * value_coef * (target - values.get(cell, 0.0)) / n_valid
    return grad


def actor_gradient(weights: dict, actions: dict, probs=(0.5, 0.5)) -> torch.Tensor:
    """The actor head's weight gradient of ``-sum_t weights[c_t] * log pi(actions[c_t] | cell c_t)``
    (``weights[c]``: A_t / N for actor-critic, G_t / episodes for REINFORCE)."""
    grad = torch.zeros(2, CELLS)
    for cell, weight in weights.items():
        grad[:, cell] = -weight * (torch.nn.functional.one_hot(torch.tensor(actions[cell]), 2) - torch.tensor(probs))
    return grad


def tape_actions(batch) -> dict:
    """{cell: action} of a one-env rollout (row t observes cell t)."""
    return {int(batch.obs[t, 0].argmax()): int(batch.actions[t, 0]) for t in range(batch.actions.shape[0])}


def close(actual, expected, atol=1e-6):
    torch.testing.assert_close(actual, expected, atol=atol, rtol=1e-5)


# ---- 1. reset rows ---------------------------------------------------------------------------------
def test_reset_rows_reach_no_loss_no_return_and_no_step_count():
    # A non-uniform policy and an entropy bonus: an unmasked reset row would get actor, entropy
    # and critic gradient on its own cell (the final observation it starts from).
    stats, batch, grads = tape_update("algo=nstep", "algo.entropy_coef=0.1", logits=(0.0, math.log(3)))
    assert batch.valid[:, 0].tolist() == [True, True, False, True, True, True, False]  # the scenario
    for cell in RESET_ROWS:
        assert not grads["critic.0.weight"][:, cell].any()
        assert not grads["actor.logits.weight"][:, cell].any()
        assert not grads["trunk.0.weight"][:, cell].any()
    assert stats.steps == 5  # 7 vector steps, 2 of them resets
    assert stats.returns == [2.0, 3.0] and stats.lengths == [2, 3]  # no reset row in a length
    # value loss: the mean over the 5 valid rows of (G - 0)^2 = (1.5^2 + 1 + 2.25^2 + 2.5^2 + 3^2) / 5
    assert stats.terms["value_loss"] == pytest.approx(23.5625 / 5, rel=1e-6)
    # the critic's gradient is divided by the 5 valid rows, not the 7 rows
    close(grads["critic.0.weight"], critic_gradient(NSTEP_RETURNS, 0.5))


# ---- 2. detach_critic ------------------------------------------------------------------------------
@pytest.mark.parametrize("detach", [True, False])
def test_detach_critic_keeps_the_critic_gradient_off_the_shared_trunk(detach):
    # A zero actor head sends no gradient into the trunk: whatever the trunk gets is the critic's.
    # V = 1 on every cell (a zero critic weight would stop the gradient at the head).
    values = {cell: 1.0 for cell in range(CELLS)}
    stats, _, grads = tape_update("algo=nstep", f"model.detach_critic={str(detach).lower()}", values=values)
    # G: row 5 truncated 1 + .5 * 1 = 1.5, row 4 1.75, row 3 1.875; row 1 terminated 1; row 0 1.5
    targets = {0: 1.5, 1: 1.0, 3: 1.875, 4: 1.75, 5: 1.5}
    close(grads["critic.0.weight"], critic_gradient(targets, 0.5, values))  # the critic learns either way
    if detach:
        assert not grads["trunk.0.weight"].any() and not grads["trunk.0.bias"].any()
    else:  # through w[c] = 1 and the identity trunk: the critic head's own gradient, on the diagonal
        close(grads["trunk.0.weight"], torch.diag(critic_gradient(targets, 0.5, values)[0]))
        close(grads["trunk.0.bias"], critic_gradient(targets, 0.5, values)[0])


# ---- 3. bootstrapping ------------------------------------------------------------------------------
@pytest.mark.parametrize("algo, returns", [("a2c", A2C_RETURNS), ("nstep", NSTEP_RETURNS)])
def test_truncation_bootstraps_from_the_final_observation_and_termination_does_not(algo, returns):
    stats, batch, grads = tape_update(f"algo={algo}")
    assert batch.terminated[:, 0].tolist() == [False, True] + [False] * 5
    assert batch.done[:, 0].tolist() == [False, True, False, False, False, True, False]
    # row 5 bootstraps from V(cell 6) = 4 (not V(cell 7) = 10 of the reset, nor 0); row 1 from nothing (not 6)
    close(grads["critic.0.weight"], critic_gradient(returns, 0.5))  # the critic's targets
    close(grads["actor.logits.weight"], actor_gradient({c: a / 5 for c, a in returns.items()}, tape_actions(batch)))


OFFSET = 10.0  # keeps CartPole's observations on the identity ReLU trunk's linear side


def set_cartpole_policy(policy) -> None:
    """Always push right (action 1); V(s) = 10 * cart velocity + 5, exactly."""
    with torch.no_grad():
        policy.trunk[0].weight.copy_(torch.eye(4))
        policy.trunk[0].bias.fill_(OFFSET)  # features s + 10
        policy.actor.logits.weight.zero_()
        policy.actor.logits.bias.copy_(torch.tensor([0.0, 30.0]))
        policy.critic[-1].weight.copy_(torch.tensor([[0.0, 10.0, 0.0, 0.0]]))
        policy.critic[-1].bias.fill_(5.0 - 10.0 * OFFSET)


def cartpole_value(obs: torch.Tensor) -> np.ndarray:
    return 10.0 * obs[..., 1].double().numpy() + 5.0


def reference_value_loss(batch, gamma, lam, scale, bootstrap_truncations=True, bootstrap_terminations=False):
    """mean over valid rows of A_t^2 (= (G_t - V_t)^2), from the returns module's definitions, in float64."""
    v = cartpole_value(batch.obs[:, 0])
    rewards, terminated, done = batch.rewards[:, 0].tolist(), batch.terminated[:, 0].tolist(), batch.done[:, 0].tolist()
    advantage, squares = 0.0, []
    for t in reversed(range(len(rewards))):
        truncated = done[t] and not terminated[t]
        bootstrap = (bootstrap_terminations if terminated[t] else bootstrap_truncations if truncated else True)
        delta = scale * rewards[t] + (gamma * v[t + 1] if bootstrap else 0.0) - v[t]
        advantage = delta + (0.0 if done[t] else gamma * lam * advantage)
        if batch.valid[t, 0]:
            squares.append(advantage ** 2)
    return float(np.mean(squares))


@pytest.mark.parametrize("algo", ["a2c", "nstep"])
@pytest.mark.parametrize("backend", ["sync", "vector", "envpool"])
def test_every_backend_bootstraps_truncations_from_the_final_observation_only(backend, algo):
    if backend == "envpool":
        pytest.importorskip("envpool")
    base = ("env=cartpole", f"env.vectorization={backend}", "env.num_envs=1", f"algo={algo}", "algo.n_steps=16",
            "algo.max_grad_norm=null", "model.hidden=[4]", "model.activation=relu", "model.critic_hidden=[]")
    for limit in (5, None):  # pushing right: cut at 5 steps; without the cut the pole falls at step 8 to 10
        config = config_for(*base, f"env.max_episode_steps={limit if limit else 'null'}")
        stats, batch, _ = one_update(config, set_cartpole_policy)
        ends = [t for t in range(16) if batch.done[t, 0]]
        if limit:
            assert len(ends) >= 2 and not batch.terminated.any()
            for t in ends:  # the bootstrap observation is the final one (velocity ~1), then a reset (|v| < .05)
                assert abs(float(batch.obs[t + 1, 0, 1])) > 0.5
                assert not batch.valid[t + 1, 0] and abs(float(batch.obs[t + 2, 0, 1])) < 0.05
        else:
            assert ends and all(batch.terminated[t, 0] for t in ends)
        a = config.algo
        expected = reference_value_loss(batch, a.gamma, a.gae_lambda, a.reward_scale)
        assert stats.terms["value_loss"] == pytest.approx(expected, rel=1e-4)
        # the check can tell the right bootstrap from the wrong one (no bootstrap / a bootstrapped termination)
        wrong_way = {"bootstrap_truncations": False} if limit else {"bootstrap_terminations": True}
        wrong = reference_value_loss(batch, a.gamma, a.gae_lambda, a.reward_scale, **wrong_way)
        assert abs(wrong - expected) > 0.05 * expected


# ---- 4. sign and weight of every term --------------------------------------------------------------
# The defaults' value_coef and a 0.01 entropy bonus, then each coefficient doubled: its term's share doubles.
@pytest.mark.parametrize("value_coef, entropy_coef", [(0.5, 0.01), (1.0, 0.01), (0.5, 0.02)])
def test_the_minimized_loss_is_policy_plus_value_coef_value_minus_entropy_coef_entropy(value_coef, entropy_coef):
    # pi = (.25, .75) everywhere: the entropy has a gradient (at a uniform policy it has none).
    config = config_for(*TAPE, "algo=nstep", f"algo.value_coef={value_coef}", f"algo.entropy_coef={entropy_coef}")
    learner = make_learner(config, lambda p: set_tape_policy(p, VALUES, (0.0, math.log(3))))
    initial = copy.deepcopy(learner.policy)
    try:
        stats = learner.update()
    finally:
        learner.close()
    batch = learner.agent.algorithm.batches[-1]
    # The three terms by their definitions, on the initial weights, with the hand-worked returns.
    dist, values = initial(batch.obs[VALID_ROWS, 0])
    returns = torch.tensor([NSTEP_RETURNS[t] for t in VALID_ROWS])
    advantages = returns - torch.tensor([VALUES.get(t, 0.0) for t in VALID_ROWS])
    terms = {"policy": (-dist.log_prob(batch.actions[VALID_ROWS, 0]) * advantages).mean(),
             "value": ((returns - values) ** 2).mean(), "entropy": dist.entropy().mean()}
    params = list(initial.parameters())
    g = {name: torch.autograd.grad(term, params, allow_unused=True, retain_graph=True) for name, term in terms.items()}
    for i, p in enumerate(learner.policy.parameters()):
        parts = [torch.zeros_like(p) if g[name][i] is None else g[name][i] for name in terms]
        close(p.grad, parts[0] + value_coef * parts[1] - entropy_coef * parts[2])
    # The logged terms: H(.25, .75) = .5623; the value loss of test 1; the loss is their combination.
    assert stats.terms["entropy"] == pytest.approx(-(0.25 * math.log(0.25) + 0.75 * math.log(0.75)), rel=1e-6)
    assert stats.terms["value_loss"] == pytest.approx(23.5625 / 5, rel=1e-6)
    assert stats.terms["loss"] == pytest.approx(stats.terms["policy_loss"] + value_coef * stats.terms["value_loss"]
                                                - entropy_coef * stats.terms["entropy"], rel=1e-6)


# ---- 5. REINFORCE returns --------------------------------------------------------------------------
REINFORCE = ("algo=reinforce", "env.id=ContractTapeReinforce-v0", "env.vectorization=sync", "env.num_envs=1",
             "algo.episodes_per_update=2", "algo.gamma=0.5", *TAPE_MODEL)
# Episode 0 (cells 0, 1) rewards 4, 2; episode 1 (cells 3, 4, 5, after the collector's reset) 1, 1, 1.
# reward_to_go (gamma .5): [4 + .5 * 2, 2] = [5, 2] and [1.75, 1.5, 1].
# book: undiscounted to-go [6, 2] * [1, .5] = [6, 1] / 6 and [3, 2, 1] * [1, .5, .25] = [3, 1, .25] / 3.
# normalized reward_to_go over the batch: mean 11.25 / 5 = 2.25; squared deviations 7.5625, .0625,
# .25, .5625, 1.5625 sum to 10, so the (unbiased) std is sqrt(10 / 4).
TO_GO = [5.0, 2.0, 1.75, 1.5, 1.0]
REINFORCE_CASES = {
    "reward_to_go": ("algo.returns=reward_to_go", TO_GO),
    "book": ("algo.returns=book", [1.0, 1 / 6, 1.0, 1 / 3, 1 / 12]),
    "normalized": ("algo.normalize_returns=true", [(g - 2.25) / math.sqrt(2.5) for g in TO_GO]),
}


@pytest.mark.parametrize("case", REINFORCE_CASES)
def test_reinforce_returns_are_the_configured_ones(case):
    override, expected = REINFORCE_CASES[case]
    stats, batch, grads = one_update(config_for(*REINFORCE, override), set_tape_policy)
    cells = [int(o.argmax()) for episode in batch.obs for o in episode]
    assert cells == [0, 1, 3, 4, 5]
    actions = dict(zip(cells, torch.cat(batch.actions).tolist(), strict=True))
    # -sum_t G_t log pi(a_t|s_t), averaged over the 2 episodes: the weight of cell c is G / 2
    weights = {c: g / 2 for c, g in zip(cells, expected, strict=True)}
    close(grads["actor.logits.weight"], actor_gradient(weights, actions))
    assert stats.returns == [6.0, 3.0] and stats.steps == 5


# ---- 6. reward_scale and reward normalization ------------------------------------------------------
def test_reward_scale_scales_targets_and_advantages_not_the_logged_returns():
    stats, batch, grads = tape_update("algo=nstep", "algo.reward_scale=0.1")
    # rows 5, 4, 3: .1 + .5 * 4 = 2.1, .1 + .5 * 2.1 = 1.15, .1 + .5 * 1.15 = .675; row 1: .1; row 0: .1 + .05
    scaled = {0: 0.15, 1: 0.1, 3: 0.675, 4: 1.15, 5: 2.1}
    close(grads["critic.0.weight"], critic_gradient(scaled, 0.5))
    close(grads["actor.logits.weight"], actor_gradient({c: a / 5 for c, a in scaled.items()}, tape_actions(batch)))
    assert stats.returns == [2.0, 3.0]  # raw: 1 + 1 and 1 + 1 + 1


def test_reward_scale_leaves_every_logged_episode_return_raw(tmp_path):
    # 2 updates of 5 steps; episodes return 2 and 3 in turn, whatever the policy does.
    summary = train(config_for(*TAPE, "algo=nstep", "algo.reward_scale=0.1", "logger=[csv]", "progress=none",
                               "total_steps=10", "log_every_steps=5", "eval.every_steps=0", "eval.episodes=1",
                               "checkpoint.every_steps=0"), tmp_path)
    assert summary["status"] == "completed"
    assert [float(r["return"]) for r in read_csv(tmp_path / "episodes.csv")] == [2.0, 3.0, 2.0, 3.0]
    assert [float(r["episode_return"]) for r in read_csv(tmp_path / "metrics.csv")] == [2.5, 2.5]
    assert [float(r["return_mean"]) for r in read_csv(tmp_path / "eval.csv")] == [2.0]  # the first episode


def test_reward_normalization_divides_by_the_running_return_std_and_does_not_shift():
    # The policy's return statistics before the update: 100 discounted returns of mean 3, variance 4.
    def set_policy(policy):
        set_tape_policy(policy, VALUES)
        norm = policy.return_norm
        norm.count.fill_(100.0)
        norm.mean.fill_(3.0)
        norm.var.fill_(4.0)

    learner = make_learner(config_for(*TAPE, "algo=nstep", "algo.normalize_reward=true"), set_policy)
    try:
        stats = learner.update()
    finally:
        learner.close()
    batch, grads = learner.agent.algorithm.batches[-1], {n: p.grad for n, p in learner.policy.named_parameters()}
    # Every reward 1 is learned as 1 / std = .5 (shifted by the mean it would be (1 - 3) / 2 = -1):
    # rows 5, 4, 3: .5 + .5 * 4 = 2.5, .5 + .5 * 2.5 = 1.75, .5 + .5 * 1.75 = 1.375; row 1: .5; row 0: .5 + .25
    scaled = {0: 0.75, 1: 0.5, 3: 1.375, 4: 1.75, 5: 2.5}
    close(grads["critic.0.weight"], critic_gradient(scaled, 0.5))
    close(grads["actor.logits.weight"], actor_gradient({c: a / 5 for c, a in scaled.items()}, tape_actions(batch)))
    assert stats.returns == [2.0, 3.0]  # logged raw
    # Then the update adds the discounted returns so far of its 5 transitions (gamma .5, raw rewards,
    # restarted after each episode end; reset rows add none): 1, 1.5 | 1, 1.5, 1.75.
    running = np.array([1.0, 1.5, 1.0, 1.5, 1.75])
    count = 100 + running.size
    mean = (100 * 3.0 + running.sum()) / count
    var = (100 * (4.0 + 3.0 ** 2) + (running ** 2).sum()) / count - mean ** 2
    norm = learner.policy.return_norm
    assert float(norm.count) == count
    assert float(norm.mean) == pytest.approx(mean, rel=1e-6) and float(norm.var) == pytest.approx(var, rel=1e-6)


# ---- 7. advantage normalization --------------------------------------------------------------------
def test_advantage_normalization_uses_only_valid_rows():
    stats, batch, grads = tape_update("algo=nstep", "algo.normalize_advantages=true")
    # valid advantages 1.5, 1, 2.25, 2.5, 3: mean 2.05; squared deviations .3025, 1.1025, .04, .2025,
    # .9025 sum to 2.55, std sqrt(2.55 / 5). (The reset rows' -4.875 and 1 must not take part.)
    normalized = {t: (a - 2.05) / math.sqrt(0.51) for t, a in NSTEP_RETURNS.items()}
    close(grads["actor.logits.weight"], actor_gradient({c: a / 5 for c, a in normalized.items()}, tape_actions(batch)),
          atol=1e-5)
    close(grads["critic.0.weight"], critic_gradient(NSTEP_RETURNS, 0.5))  # the targets are not normalized


# ---- 8. gradient clipping --------------------------------------------------------------------------
def test_gradient_clipping_uses_max_grad_norm_and_null_means_none():
    huge = ("algo=nstep", "algo.reward_scale=1000")  # targets in the thousands
    always_1 = (0.0, 30.0)  # the same actions in every run, whatever the generator
    flat = lambda grads: torch.cat([g.flatten() for g in grads.values()])  # noqa: E731
    raw_stats, _, raw = tape_update(*huge, "algo.max_grad_norm=null", logits=always_1)
    _, _, big = tape_update(*huge, "algo.max_grad_norm=1e12", logits=always_1)
    raw_norm = flat(raw).norm()
    assert raw_norm > 100
    close(flat(raw), flat(big))  # null: the whole gradient
    assert raw_stats.terms["grad_norm"] == pytest.approx(float(raw_norm), rel=1e-5)

    config = config_for(*TAPE, *huge, "algo.max_grad_norm=0.5")
    learner = make_learner(config, lambda p: set_tape_policy(p, VALUES, always_1))
    try:
        stats = learner.update()
    finally:
        learner.close()
    clipped = {name: p.grad for name, p in learner.policy.named_parameters()}
    assert float(flat(clipped).norm()) == pytest.approx(0.5, rel=1e-5)
    close(flat(clipped), flat(raw) * (0.5 / raw_norm))  # same direction
    assert stats.terms["grad_norm"] == pytest.approx(float(raw_norm), rel=1e-5)  # logged before the clip
    # RMSprop's first step keeps (1 - alpha) g^2: the optimizer stepped with the clipped gradient
    for p, state in zip(learner.policy.parameters(), learner.optimizer.state, strict=True):
        close(state["square_avg"], 0.01 * p.grad ** 2, atol=1e-9)


# ---- 9. parallel workers ---------------------------------------------------------------------------
# tests/test_distributed.py::test_two_workers_compute_the_one_worker_update runs the real update in 2
# gloo ranks on the halves of a fixed batch against one process on the whole, but with
# algo.max_grad_norm=0.3, which hides a world that sums instead of averaging (clip(2g) = clip(g)).
# Here: no clipping, and each rank's batch is the one its own collector collected.
def _sync_rank(rank, nprocs, link, port, config):
    world = init_local(rank, nprocs, port)
    agent = build_agent(config, rank)
    set_tape_policy(agent.policy, VALUES)
    agent.algorithm = Recorded(agent.algorithm)
    learner = Learner(agent, build_optimizer(config.algo, agent.policy.parameters()), config.algo.max_grad_norm,
                      world, rank)
    try:
        stats = learner.update()
    finally:
        learner.close()
    batch = agent.algorithm.batches[-1]
    link.send({"steps": stats.steps, "batch": {f: getattr(batch, f).numpy() for f in ROLLOUT_TENSORS},
               "grads": {name: p.grad.numpy().copy() for name, p in learner.policy.named_parameters()}})


ROLLOUT_TENSORS = ("obs", "actions", "rewards", "terminated", "done", "valid")


def test_sync_workers_average_their_gradients_into_the_gradient_of_the_whole_batch():
    config = config_for(*TAPE, "algo=nstep", "parallel=sync", "parallel.workers=2")
    holder = dist.TCPStore("127.0.0.1", 0, 2, is_master=True, wait_for_workers=False, timeout=timedelta(seconds=60))
    group = WorkerGroup(_sync_rank, (holder.port, config), 2)
    group.start()
    try:
        ranks = dict(group.join(timeout=60))
    finally:
        group.close()
    assert ranks[0]["steps"] == ranks[1]["steps"] == 10  # 5 steps of each rank
    # One process, the real update on both ranks' batches side by side (env axis).
    whole = {f: torch.from_numpy(np.concatenate([ranks[r]["batch"][f] for r in (0, 1)], axis=1))
             for f in ROLLOUT_TENSORS}
    assert not torch.equal(whole["actions"][:, 0], whole["actions"][:, 1])  # the ranks acted differently
    learner = make_learner(config_for(*TAPE, "algo=nstep"), lambda p: set_tape_policy(p, VALUES))
    learner.agent.algorithm = FixedBatch(learner.agent.algorithm, Rollout(
        **whole, steps=int(whole["valid"].sum()), episodes=EpisodeStats()))
    try:
        learner.update()
    finally:
        learner.close()
    for name, p in learner.policy.named_parameters():
        for r in (0, 1):
            close(torch.from_numpy(ranks[r]["grads"][name]), p.grad)
    # both ranks' targets are the tape's: the critic's averaged gradient is one rank's (a sum would double it)
    close(torch.from_numpy(ranks[0]["grads"]["critic.0.weight"]), critic_gradient(NSTEP_RETURNS, 0.5))


class Link:
    def __init__(self):
        self.messages = []

    def send(self, message):
        self.messages.append(message)


def test_hogwild_worker_applies_its_own_gradient_to_the_shared_weights():
    config = config_for("algo=a2c", "parallel=async", "env.num_envs=2", "env.vectorization=sync", "total_steps=1")
    launcher = hogwild.HogwildLearner(config)  # the shared policy and optimizer state, as a run builds them
    before = [p.detach().clone() for p in launcher.policy.parameters()]  # (a deepcopy would share the memory)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    threads = torch.get_num_threads()
    link = Link()
    try:  # worker 1's whole life, in this process: one update (total_steps=1)
        hogwild._worker(1, 2, link, config, launcher.policy, launcher.optimizer.state, launcher.global_steps,
                        launcher.global_episodes, launcher.stop_event)
    finally:
        for s, handler in handlers.items():
            signal.signal(s, handler)
        torch.set_num_threads(threads)
    assert link.messages[0] == READY and isinstance(link.messages[-1], UpdateStats)
    assert sum(m.updates for m in link.messages[1:]) == 1
    assert launcher.global_steps.value == sum(m.steps for m in link.messages[1:]) > 0
    # one RMSprop step of the worker's gradient, by torch.optim, from the weights before
    expected = [torch.nn.Parameter(p.clone()) for p in before]
    for p, shared in zip(expected, launcher.policy.parameters(), strict=True):
        assert shared.grad is not None and shared.is_shared()
        p.grad = shared.grad.clone()
    torch.optim.RMSprop(expected, lr=config.algo.lr, alpha=0.99, eps=1e-5).step()
    for p, shared in zip(expected, launcher.policy.parameters(), strict=True):
        close(shared.detach(), p.detach(), atol=1e-7)
    assert all(float(state["step"]) == 1 for state in launcher.optimizer.state)  # the shared optimizer state too
    assert any(not torch.equal(a, b) for a, b in zip(before, launcher.policy.parameters(), strict=True))


# ---- 10. evaluation --------------------------------------------------------------------------------
def rng_state():
    return torch.get_rng_state(), np.random.get_state(), random.getstate()


def assert_same(a, b, where=""):
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, np.ndarray):
        assert np.array_equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


@pytest.mark.parametrize("deterministic", [True, False])
def test_evaluation_changes_nothing_of_training(tmp_path, deterministic):
    # Normalized observations and rewards: the policy has statistics buffers, and one update fills them.
    config = config_for("env.vectorization=sync", "env.num_envs=2", "env.max_episode_steps=20", "logger=[csv]",
                        "model.normalize_obs=true", "algo.normalize_reward=true", "eval.episodes=2",
                        f"eval.deterministic={str(deterministic).lower()}")
    trainer = build_trainer(config, tmp_path)
    learner = trainer.learner
    try:
        learner.update()  # mid-episode envs, a non-zero optimizer state, statistics with data
        trainer.sinks = build_sinks(config, tmp_path)

        def snapshot():
            return {"model": copy.deepcopy(learner.policy.state_dict()),  # every parameter and buffer
                    "training": [m.training for m in learner.policy.modules()],
                    "optimizer": learner.optimizer.state_dict(), "algorithm": learner.agent.algorithm.state_dict(),
                    "rng": rng_state(), "envs": get_env_state(learner.agent.envs),
                    "collector": learner.agent.collector.state_dict()}

        before = snapshot()
        buffers = dict(learner.policy.named_buffers())
        assert {"obs_norm.count", "return_norm.count"} <= buffers.keys() and float(buffers["obs_norm.count"]) > 0
        assert before["envs"] is not None
        trainer.evaluate()
        assert trainer.counters.final_eval_return is not None  # it did evaluate
        assert_same(snapshot(), before, "state")
    finally:
        if trainer.evaluator is not None:
            trainer.evaluator.close()
        if trainer.sinks is not None:
            trainer.sinks.close()
        learner.close()


# ---- 11. seeds -------------------------------------------------------------------------------------
def test_same_seed_same_update_and_different_seed_different_actions():
    # The tape's observations do not depend on the seed: only the policy's own stream picks the actions.
    runs = {}
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        stats, batch, grads = one_update(config_for(*TAPE, "algo=nstep", "env.num_envs=4", f"seed={seed}"))
        runs[name] = stats, batch, grads
    (sa, ba, ga), (sb, bb, gb), (_, bc, _) = runs["a"], runs["b"], runs["c"]
    assert torch.equal(ba.actions, bb.actions) and torch.equal(ba.obs, bb.obs)
    assert sa.terms == sb.terms and sa.steps == sb.steps
    assert all(torch.equal(ga[k], gb[k]) for k in ga)
    assert not torch.equal(ba.actions, bc.actions)  # 28 actions of a near-uniform policy


def test_env_seeds_follow_the_seed():
    obs = {}
    for seed in (3, 3, 4):
        agent = build_agent(config_for("env.vectorization=sync", "env.num_envs=2", f"seed={seed}"))
        obs.setdefault(seed, []).append(agent.collector.obs.clone())
        agent.close()
    assert torch.equal(obs[3][0], obs[3][1])
    assert not torch.equal(obs[3][0], obs[4][0])
    assert not torch.equal(obs[3][0][0], obs[3][0][1])  # env i is seeded base + i
    # Adjacent run seeds share no start states (seed + i would give seed 4's env 0 = seed 3's env 1).
    assert not torch.equal(obs[3][0][1], obs[4][0][0])


def test_seed_streams_of_nearby_runs_never_overlap():
    from rlgrad.build import env_seed, eval_seed

    episodes, envs, ranks = 20, 16, 4
    used = set()
    for seed in range(20):
        streams = [range(env_seed(seed, r, envs), env_seed(seed, r, envs) + envs) for r in range(ranks)]
        streams += [range(eval_seed(seed, k), eval_seed(seed, k) + episodes) for k in range(20)]
        for stream in streams:
            assert used.isdisjoint(stream) and max(stream) < 2**31
            used.update(stream)
