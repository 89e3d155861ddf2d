"""``env=atari`` on envpool (``env.vectorization=envpool``) against gymnasium's wrappers (``sync``).

Without sticky actions and with exactly one no-op at each reset (envpool cannot run zero), both
backends are deterministic, and stepped with the same actions they must give the same frames,
rewards, flags and lives at every step. With the standard settings (sticky actions, up to 30
no-ops) each backend is checked for what ``env=atari`` promises: raw game rewards, ``info["lives"]``,
whole games ended at game over only, a reset row after each end.
"""

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("ale_py")
pytest.importorskip("envpool")

from rlgrad.config.validate import load_config  # noqa: E402
from rlgrad.envs import envpool_backend, make_vec_env, resolve_vectorization  # noqa: E402
from rlgrad.errors import ConfigError  # noqa: E402

BACKENDS = ("sync", "envpool")
EXACT = {"noop_max": 1, "repeat_action_probability": 0.0}  # both backends deterministic
NOOP = 0
BREAKOUT_POINTS = {0.0, 1.0, 4.0, 7.0}  # a brick of the bottom, middle or top rows
INVADERS_POINTS = {0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 200.0}  # the alien rows, the mothership


def atari_env(vectorization: str, atari: dict | None = None, **env):
    return load_config({"env": {"name": "atari", "vectorization": vectorization, "atari": atari or {}, **env}}).env


@pytest.fixture
def make():
    made = []

    def make(vectorization: str, num_envs: int = 2, **kwargs) -> gym.vector.VectorEnv:
        envs = make_vec_env(atari_env(vectorization, **kwargs), num_envs)
        made.append(envs)
        return envs

    yield make
    for envs in made:
        envs.close()


def play(envs, actions: np.ndarray, seed: int = 0) -> list[tuple]:
    """The reset and each step's ``(obs, reward, terminated, truncated, lives)``."""
    obs, info = envs.reset(seed=seed)
    rows = [(obs, np.zeros(envs.num_envs), np.zeros(envs.num_envs, bool), np.zeros(envs.num_envs, bool),
             info["lives"])]
    for action in actions:
        obs, reward, terminated, truncated, info = envs.step(action)
        rows.append((obs, reward, terminated, truncated, info["lives"]))
    return rows


@pytest.mark.parametrize(("frame_stack", "screen_size"), [(4, 84), (2, 64)])
def test_both_backends_give_the_same_uint8_frames_channels_first(make, frame_stack, screen_size):
    atari = {**EXACT, "frame_stack": frame_stack, "screen_size": screen_size}
    sync, pool = make("sync", atari=atari), make("envpool", atari=atari)
    space = gym.spaces.Box(0, 255, (frame_stack, screen_size, screen_size), np.uint8)
    assert sync.single_observation_space == pool.single_observation_space == space
    assert pool.single_observation_space.dtype == np.uint8
    assert sync.single_action_space == pool.single_action_space == gym.spaces.Discrete(4)
    assert pool.observation_space == sync.observation_space
    (sync_obs, sync_info), (pool_obs, pool_info) = sync.reset(seed=0), pool.reset(seed=0)
    assert pool_obs.shape == sync_obs.shape == (2, frame_stack, screen_size, screen_size)
    assert pool_obs.dtype == sync_obs.dtype == np.uint8
    np.testing.assert_array_equal(pool_obs, sync_obs)  # the same picture, the same layout
    assert (pool_obs == pool_obs[:, :1]).all()  # a reset repeats its frame over the stack
    assert pool_info["lives"].tolist() == sync_info["lives"].tolist() == [5, 5]
    for _ in range(3):  # the newest frame last
        (sync_obs, *_), (pool_obs, *_) = sync.step(np.array([2, 3])), pool.step(np.array([2, 3]))
    np.testing.assert_array_equal(pool_obs, sync_obs)
    assert not (pool_obs[:, -1] == pool_obs[:, 0]).all()  # the paddles moved


LOCKSTEP = {  # game, env.max_episode_steps, steps, actions (None: random, "mixed": NOOP in env 0, random in 1)
    # Random play loses both games (at 169 and 246 steps) and starts new ones.
    "breakout": ("ALE/Breakout-v5", None, 300, None),
    "breakout-v4": ("BreakoutNoFrameskip-v4", None, 60, None),
    "pong": ("ALE/Pong-v5", None, 150, None),
    "breakout-limit": ("ALE/Breakout-v5", 20, 70, None),
    # Standing still (FIRE served by the backends) loses the game at step 124: with that limit the
    # last step is terminated and truncated both, as gymnasium's TimeLimit says.
    "game-over-at-the-limit": ("ALE/Breakout-v5", 124, 130, NOOP),
    # Env 0 loses at step 124 and starts again; env 1 is cut at 150 mid-game of env 0: the step after
    # resets env 1 alone.
    "one-env-cut": ("ALE/Breakout-v5", 150, 160, "mixed"),
}


@pytest.mark.parametrize("case", LOCKSTEP)
def test_envpool_steps_exactly_like_gymnasiums_wrappers(make, case):
    game, limit, steps, action = LOCKSTEP[case]
    sync, pool = (make(backend, id=game, max_episode_steps=limit, atari=EXACT) for backend in BACKENDS)
    n = sync.single_action_space.n
    actions = (np.random.default_rng(0).integers(0, n, (steps, 2)) if action in (None, "mixed")
               else np.full((steps, 2), action))
    if action == "mixed":
        actions[:, 0] = NOOP
    sync_rows, pool_rows = play(sync, actions), play(pool, actions)
    for t, (theirs, ours) in enumerate(zip(sync_rows, pool_rows, strict=True)):
        for what, a, b in zip(("obs", "reward", "terminated", "truncated", "lives"), theirs, ours, strict=True):
            assert a.dtype == b.dtype, (what, a.dtype, b.dtype)
            np.testing.assert_array_equal(b, a, err_msg=f"{what} at step {t}")
    truncated = np.array([row[3] for row in pool_rows])
    terminated = np.array([row[2] for row in pool_rows])
    if case == "breakout":
        assert terminated.any(axis=0).all()  # both games ended, and went on
    if case == "breakout-limit":  # 20 steps, the reset row, 20 steps...
        assert np.flatnonzero(truncated[:, 0]).tolist() == [20, 41, 62] and not terminated.any()
    if case == "game-over-at-the-limit":
        assert terminated[124].all() and truncated[124].all() and truncated.sum() == 2
    if case == "one-env-cut":
        assert np.flatnonzero(terminated[:, 0]).tolist() == [124] and not truncated[:, 0].any()
        assert np.flatnonzero(truncated[:, 1]).tolist() == [150] and not terminated[:, 1].any()


@pytest.mark.parametrize("backend", BACKENDS)
def test_whole_games_with_raw_rewards_and_lives(make, backend):
    """The standard settings: sticky actions, random no-ops; random play until each env lost a game."""
    envs = make(backend)
    rows = play(envs, np.random.default_rng(1).integers(0, 4, (700, 2)), seed=1)
    obs, reward, terminated, truncated, lives = (np.array([row[i] for row in rows]) for i in range(5))
    assert obs.dtype == np.uint8 and reward.dtype == np.float64
    assert set(reward.ravel().tolist()) <= BREAKOUT_POINTS and reward.max() >= 1  # raw points, and some
    assert not truncated.any()
    for i in range(2):
        ends = np.flatnonzero(terminated[:, i])
        assert ends.size >= 1, "random play loses a game of Breakout in a few hundred steps"
        assert (lives[ends, i] == 0).all()  # terminated at game over only
        for t in ends[ends + 1 < len(rows)] + 1:  # the row after an end: the reset
            assert reward[t, i] == 0 and not terminated[t, i] and lives[t, i] == 5
            assert (obs[t, i] == obs[t, i, :1]).all()
        episode = np.arange(1, ends[0] + 1)  # the first game: lives run 5 to 0, one at a time
        drops = lives[episode - 1, i] - lives[episode, i]
        assert set(drops.tolist()) == {0, 1} and drops.sum() == 5
        lost = episode[drops == 1]
        assert not terminated[lost[:-1], i].any()  # a lost life before the last ends nothing
        assert terminated[lost[-1], i]


@pytest.mark.parametrize("backend", BACKENDS)
def test_rewards_are_not_clipped(make, backend):
    envs = make(backend, id="ALE/SpaceInvaders-v5")
    rows = play(envs, np.random.default_rng(0).integers(0, 6, (200, 2)))
    reward = np.array([row[1] for row in rows])
    assert set(reward.ravel().tolist()) <= INVADERS_POINTS and reward.max() >= 10


@pytest.mark.parametrize("backend", BACKENDS)
def test_fire_serves_after_the_reset_and_after_each_lost_life(make, backend):
    # Standing still loses all five lives only if each serve is FIRE'd by the backend.
    rows = play(make(backend, atari=EXACT), np.full((124, 2), NOOP))
    lives = np.array([row[4] for row in rows])
    assert np.flatnonzero(np.diff(lives[:, 0])).tolist() == [23, 48, 73, 98, 123]  # a life lost every 25 steps
    assert (lives[-1] == 0).all() and rows[-1][2].all()  # and the game
    rows = play(make(backend, atari={**EXACT, "fire_reset": False}), np.full((150, 2), NOOP))
    assert all((row[4] == 5).all() for row in rows)  # never served: no life lost


def test_envpool_leaves_the_actions_it_replaces_by_fire_alone(make):
    envs = make("envpool", atari=EXACT)
    envs.reset(seed=0)
    actions = np.zeros(2, dtype=np.int32)  # the C++ side's dtype: no copy on the way in
    for _ in range(30):  # a life lost at step 24: the next action is FIRE, the caller's stays NOOP
        envs.step(actions)
    assert (actions == 0).all()


def test_noop_max_zero_runs_on_envpool(make):
    envs = make("envpool", atari={"noop_max": 0})  # envpool itself crashes on noop_max=0
    obs, info = envs.reset(seed=0)
    assert obs.shape == (2, 4, 84, 84) and info["lives"].tolist() == [5, 5]


def test_auto_picks_envpool_where_it_has_the_game():
    assert envpool_backend.can_step_atari(atari_env("auto"))
    assert resolve_vectorization(atari_env("auto")) == "envpool"
    assert resolve_vectorization(atari_env("auto", id="BreakoutNoFrameskip-v4")) == "envpool"
    assert not envpool_backend.can_step_atari(atari_env("auto", wrappers=["RecordEpisodeStatistics"]))
    assert resolve_vectorization(atari_env("auto", id="ALE/TicTacToe3D-v5")) == "sync"  # not in envpool
    gym_only = atari_env("auto", kwargs={"max_num_frames_per_episode": 1000})
    assert resolve_vectorization(gym_only) == "sync"


@pytest.mark.parametrize(("env", "message"), [
    ({"id": "ALE/TicTacToe3D-v5"}, "envpool has no Atari game 'TicTacToe3D-v5'"),
    ({"kwargs": {"max_num_frames_per_episode": 1000}}, "env.kwargs.max_num_frames_per_episode=1000: envpool's Atari"),
])
def test_what_envpool_cannot_do_for_atari_is_a_config_error(env, message):
    with pytest.raises(ConfigError, match=message):
        make_vec_env(atari_env("envpool", **env), 2)
