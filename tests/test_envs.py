"""The envpool backend against gymnasium's sync one, what ``env.vectorization=auto`` picks, and the errors.

envpool's envs draw their start states from other generators than gymnasium's, so the comparisons
put each gymnasium env in envpool's start state whenever envpool starts an episode; from there the
physics of both are the same up to float32 rounding, and the flags and rewards must be equal.
"""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch

from conftest import ROOT, compose_config
from rlgrad.config.schema import EnvConfig
from rlgrad.envs import envpool_backend, make_vec_env, resolve_vectorization
from rlgrad.envs.state import get_env_state, set_env_state
from rlgrad.errors import ConfigError
from rlgrad.rollout import Collector
from rlgrad.run import train


def env_cfg(env_id: str, vectorization: str = "auto", **kwargs) -> EnvConfig:
    return EnvConfig(id=env_id, name="test", vectorization=vectorization, **kwargs)


def physical_state(env_id: str, obs: np.ndarray) -> np.ndarray:
    """The gymnasium env's ``state`` that gives this observation."""
    obs = obs.astype(np.float64)
    if env_id == "Acrobot-v1":  # [cos t1, sin t1, cos t2, sin t2, dt1, dt2] -> [t1, t2, dt1, dt2]
        return np.array([np.arctan2(obs[1], obs[0]), np.arctan2(obs[3], obs[2]), obs[4], obs[5]])
    return obs  # CartPole's observation is its state


class Lockstep:
    """envpool and gymnasium's sync backend stepped together, the sync envs started where envpool's start.

    Returns the sync backend's results (reset observations replaced by envpool's, which they were
    set to); the last step of both is in ``last``. ``follow``: put the sync envs in envpool's state
    before every step, for dynamics that amplify float32 rounding (a swinging Acrobot doubles it
    every few steps).
    """

    def __init__(self, env_id: str, num_envs: int, max_episode_steps: int | None = None, follow: bool = False):
        self.env_id, self.follow = env_id, follow
        self.pool = make_vec_env(env_cfg(env_id, "envpool", max_episode_steps=max_episode_steps), num_envs)
        self.sync = make_vec_env(env_cfg(env_id, "sync", max_episode_steps=max_episode_steps), num_envs)
        self.num_envs = num_envs
        self.single_observation_space = self.sync.single_observation_space
        self.single_action_space = self.sync.single_action_space
        self.ended = np.zeros(num_envs, dtype=bool)

    def _start_like_pool(self, obs: np.ndarray, which: np.ndarray) -> None:
        for i in np.flatnonzero(which):
            self.sync.envs[i].unwrapped.state = physical_state(self.env_id, obs[i])

    def reset(self, seed=None):
        obs, _ = self.pool.reset(seed=seed)
        self.sync.reset(seed=seed)
        self._start_like_pool(obs, np.ones(self.num_envs, dtype=bool))
        self.ended[:] = False
        self.pool_obs = obs
        return obs, {}

    def step(self, actions):
        if self.follow:
            self._start_like_pool(self.pool_obs, ~self.ended)
        pool, sync = self.pool.step(actions), self.sync.step(actions)
        self.pool_obs = pool[0]
        self._start_like_pool(pool[0], self.ended)  # both just reset these
        obs = np.where(self.ended[:, None], pool[0], sync[0])
        self.last = pool, (obs,) + sync[1:]
        self.ended = pool[2] | pool[3]
        return self.last[1]


def random_actions(n_actions: int, steps: int, num_envs: int) -> np.ndarray:
    return np.random.default_rng(0).integers(0, n_actions, (steps, num_envs))


def swing_up(obs: np.ndarray) -> np.ndarray:
    """Acrobot: torque along the second joint's velocity; ends episodes in about 80 steps."""
    return np.where(obs[:, 5] > 0, 2, 0)


CASES = {  # env id, time limit, actions: [steps, envs], or (a function of the observations, steps)
    "cartpole": ("CartPole-v1", None, random_actions(2, 250, 3)),
    # A pole pushed one way falls in 8 to 11 steps: ended before, at, and by the limit.
    "cartpole-limit": ("CartPole-v1", 9, np.zeros((100, 3), dtype=np.int64)),
    "acrobot": ("Acrobot-v1", None, (swing_up, 400)),  # followed step by step: it swings chaotically
    "acrobot-limit": ("Acrobot-v1", 30, random_actions(3, 100, 3)),
}


@pytest.mark.parametrize("case", CASES)
def test_envpool_steps_like_gymnasium(case):
    pytest.importorskip("envpool")
    env_id, limit, actions = CASES[case]
    envs = Lockstep(env_id, 3, limit, follow=case == "acrobot")
    obs, _ = envs.reset(seed=3)
    policy, steps = (None, len(actions)) if isinstance(actions, np.ndarray) else actions
    terminated, truncated, reset_steps = [], [], []
    for t in range(steps):
        reset_steps.append(envs.ended.copy())
        envs.step(actions[t] if policy is None else policy(obs))
        pool, sync = envs.last
        obs = pool[0]
        assert obs.dtype == np.float32 and obs.shape == sync[0].shape
        np.testing.assert_allclose(pool[0], sync[0], atol=1e-5)  # the final observations too
        np.testing.assert_array_equal(pool[1], sync[1])  # 0 on the reset steps
        np.testing.assert_array_equal(pool[2], sync[2])
        np.testing.assert_array_equal(pool[3], sync[3])
        terminated.append(pool[2])
        truncated.append(pool[3])
    terminated, truncated, reset_steps = np.array(terminated), np.array(truncated), np.array(reset_steps)
    assert not (terminated | truncated)[reset_steps].any()
    if limit is None:
        assert terminated.sum() >= 6 and not truncated.any()
    else:
        assert truncated.sum() >= 6
    if case == "cartpole-limit":  # gymnasium's TimeLimit says both flags where the env ended at the limit
        assert (terminated & truncated).any() and (truncated & ~terminated).any() and (terminated & ~truncated).any()


class FixedActions:
    """A policy that plays a given action sequence."""

    sde_sample_freq = -1  # no gSDE
    recurrent = False  # no state to carry

    def __init__(self, actions: np.ndarray):
        self.actions, self.t = torch.as_tensor(actions), 0

    def act(self, obs, deterministic=False, exploration=None):
        self.t += 1
        return self.actions[self.t - 1]

    def exploration_noise(self, num_envs):
        return None  # no gSDE


@pytest.mark.parametrize("case", ["cartpole", "cartpole-limit", "acrobot-limit"])
def test_collector_bookkeeping_matches_gymnasium(case):
    """Masks, flags, rewards, episode returns and lengths, and the truncation bootstrap."""
    pytest.importorskip("envpool")
    env_id, limit, actions = CASES[case]
    steps = len(actions)

    def rollout(envs):
        return Collector(envs, FixedActions(actions), seed=3, device=torch.device("cpu")).collect(steps)

    pool_cfg = env_cfg(env_id, "envpool", max_episode_steps=limit)
    ours, theirs = rollout(make_vec_env(pool_cfg, 3)), rollout(Lockstep(env_id, 3, limit))
    np.testing.assert_allclose(ours.obs, theirs.obs, atol=1e-5)
    for field in ("actions", "rewards", "terminated", "done", "valid"):
        assert torch.equal(getattr(ours, field), getattr(theirs, field)), field
    assert ours.steps == theirs.steps
    assert ours.episodes == theirs.episodes and len(ours.episodes.lengths) >= 6
    cut = ours.done & ~ours.terminated & ours.valid
    assert cut.any() == (limit is not None)
    for t, i in cut[:-1].nonzero().tolist():
        # obs[t + 1] is the episode's real last observation (the bootstrap), obs[t + 2] the reset one.
        assert not ours.valid[t + 1, i]
        assert not torch.equal(ours.obs[t + 1, i], ours.obs[t + 2, i])
        np.testing.assert_allclose(ours.obs[t + 1, i], theirs.obs[t + 1, i], atol=1e-5)


def test_seeded_resets_repeat_their_episodes_and_unseeded_ones_go_on():
    pytest.importorskip("envpool")
    envs = make_vec_env(env_cfg("CartPole-v1", "envpool"), 2)
    actions = np.zeros((30, 2), dtype=np.int64)

    def episodes(seed):
        first, _ = envs.reset(seed=seed)
        return [first] + [envs.step(a)[0] for a in actions]

    assert np.array_equal(episodes(5), episodes(5))
    assert not np.array_equal(episodes(5)[0], episodes(None)[0])
    # env i is seeded with seed + i, as gymnasium's reset(seed=...) seeds it
    single = make_vec_env(env_cfg("CartPole-v1", "envpool"), 1)
    assert np.array_equal(envs.reset(seed=5)[0][1], single.reset(seed=6)[0][0])


@pytest.mark.parametrize("env_id, kwargs", [
    ("CartPole-v1", {}), ("Acrobot-v1", {}), ("Pendulum-v1", {}),
    ("LunarLander-v3", {}), ("LunarLander-v3", {"continuous": True}),
])
def test_spaces_are_gymnasiums_and_actions_of_either_kind_step(env_id, kwargs):
    pytest.importorskip("envpool")
    if env_id.startswith("LunarLander"):
        pytest.importorskip("Box2D")
    envs = make_vec_env(env_cfg(env_id, "envpool", kwargs=kwargs), 2)
    reference = gym.make(env_id, **kwargs)
    assert str(envs.single_observation_space) == str(reference.observation_space)  # what checkpoints save
    assert str(envs.single_action_space) == str(reference.action_space)
    assert envs.single_observation_space.dtype == reference.observation_space.dtype
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    envs.reset(seed=0)
    obs, reward, terminated, truncated, _ = envs.step(np.stack([reference.action_space.sample()] * 2))
    assert obs.dtype == np.float32 and obs.shape == (2,) + reference.observation_space.shape
    assert reward.shape == terminated.shape == truncated.shape == (2,)
    envs.close()


def test_envpool_state_is_not_saved_so_resume_starts_new_episodes():
    pytest.importorskip("envpool")
    envs = make_vec_env(env_cfg("CartPole-v1", "envpool"), 2)
    envs.reset(seed=0)
    assert get_env_state(envs) is None
    assert not set_env_state(envs, {"kind": "vector", "env": {}})


def test_training_on_envpool_records_it(tmp_path):
    pytest.importorskip("envpool")
    summary = train(compose_config("env.vectorization=envpool", "experiment=smoke", "progress=none"), tmp_path)
    assert summary["status"] == "completed"
    payload = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)
    assert payload["config"]["env"]["vectorization"] == "envpool"


def test_auto_picks_the_fastest_backend_the_env_has(monkeypatch):
    assert resolve_vectorization(env_cfg("CartPole-v1")) == "vector"  # faster than envpool's
    assert resolve_vectorization(env_cfg("rlgrad/Gridworld-v0", kwargs={"mode": "static"})) == "sync"
    assert resolve_vectorization(env_cfg("Acrobot-v1", "sync")) == "sync"  # an explicit choice is kept
    if envpool_backend.installed():
        assert resolve_vectorization(env_cfg("Acrobot-v1")) == "envpool"
        assert resolve_vectorization(env_cfg("Pendulum-v1")) == "envpool"
        # too few envs for envpool's threads to pay: one or two envs step faster in sync
        assert resolve_vectorization(env_cfg("Pendulum-v1", num_envs=2)) == "sync"
        assert resolve_vectorization(env_cfg("Pendulum-v1", num_envs=4)) == "envpool"
        # gymnasium-only kwargs keep it on gymnasium
        assert resolve_vectorization(env_cfg("Pendulum-v1", kwargs={"g": 9.81})) == "sync"
    monkeypatch.setattr(envpool_backend, "installed", lambda: False)
    assert resolve_vectorization(env_cfg("Acrobot-v1")) == "sync"


def test_auto_imports_envpool_only_when_it_may_pick_it():
    code = ("import sys; from rlgrad.config.schema import EnvConfig; from rlgrad.envs import resolve_vectorization; "
            "picks = [resolve_vectorization(EnvConfig(id=i, name='x')) for i in ('CartPole-v1', 'rlgrad/Gridworld-v0')]; "
            "print(picks, 'envpool' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "['vector', 'sync'] False", out.stderr


@pytest.mark.parametrize("env_id, kwargs, message", [
    ("rlgrad/Gridworld-v0", {}, "envpool has no env 'rlgrad/Gridworld-v0'"),
    ("Pendulum-v1", {"g": 9.81}, "env.kwargs.g=9.81: envpool's 'Pendulum-v1' has no such option"),
])
def test_what_envpool_cannot_do_is_a_one_line_config_error(env_id, kwargs, message):
    pytest.importorskip("envpool")
    with pytest.raises(ConfigError, match="use env.vectorization=sync") as error:
        make_vec_env(env_cfg(env_id, "envpool", kwargs=kwargs), 2)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_envpool_missing_is_a_config_error_naming_the_extra(monkeypatch):
    monkeypatch.setattr(envpool_backend, "installed", lambda: False)
    with pytest.raises(ConfigError) as error:
        make_vec_env(env_cfg("Acrobot-v1", "envpool"), 2)
    assert str(error.value) == "env.vectorization=envpool needs envpool: pip install 'rlgrad[fast]'"
