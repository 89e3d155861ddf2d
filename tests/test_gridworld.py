"""The book's Gridworld: board rules, modes, and gymnasium's env checker."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rlgrad  # noqa: F401  (registers rlgrad/Gridworld-v0)
from rlgrad.envs.gridworld import GOAL, PIT, PLAYER, WALL, GridworldEnv

UP, DOWN, LEFT, RIGHT = range(4)


@pytest.mark.parametrize("mode", ["static", "player", "random"])
def test_env_checker(mode):
    check_env(GridworldEnv(mode), skip_render_check=True)


def test_static_board_is_the_books():
    env = GridworldEnv("static")
    obs, _ = env.reset(seed=0)
    assert env.positions == {PLAYER: (0, 3), GOAL: (0, 0), PIT: (0, 1), WALL: (1, 1)}
    board = obs.reshape(4, 4, 4)
    assert board[PLAYER, 0, 3] == 1 and board[GOAL, 0, 0] == 1 and board[PIT, 0, 1] == 1 and board[WALL, 1, 1] == 1
    assert obs.sum() == 4


def test_moves_rewards_and_endings():
    env = GridworldEnv("static")
    env.reset(seed=0)
    _, reward, terminated, _, _ = env.step(UP)  # off the board: stays
    assert env.positions[PLAYER] == (0, 3) and reward == -1 and not terminated
    env.step(LEFT)  # (0, 2)
    _, reward, terminated, _, _ = env.step(LEFT)  # into the pit at (0, 1)
    assert reward == -10 and terminated


def test_wall_blocks_and_goal_ends_with_plus_ten():
    env = GridworldEnv("static")
    env.reset(seed=0)
    env.positions[PLAYER] = (1, 2)
    env.step(LEFT)  # the wall is at (1, 1)
    assert env.positions[PLAYER] == (1, 2)
    env.positions[PLAYER] = (1, 0)
    _, reward, terminated, _, _ = env.step(UP)
    assert reward == 10 and terminated


def test_best_static_return_is_four():
    env = GridworldEnv("static")
    env.reset(seed=0)
    total = 0.0
    for action in (DOWN, LEFT, DOWN, LEFT, LEFT, UP, UP):  # around the wall and the pit
        _, reward, terminated, _, _ = env.step(action)
        total += reward
    assert terminated and total == 4


def test_random_mode_places_pieces_apart_and_differs_by_seed():
    env = GridworldEnv("random")
    layouts = set()
    for seed in range(20):
        env.reset(seed=seed)
        assert len(set(env.positions.values())) == 4
        assert env._goal_reachable()
        layouts.add(tuple(sorted(env.positions.items())))
    assert len(layouts) > 10


def test_player_mode_moves_only_the_player():
    env = GridworldEnv("player")
    starts = set()
    for seed in range(20):
        env.reset(seed=seed)
        assert env.positions[GOAL] == (0, 0) and env.positions[PIT] == (0, 1) and env.positions[WALL] == (1, 1)
        starts.add(env.positions[PLAYER])
    assert len(starts) > 5


def test_registered_with_a_step_limit():
    env = gym.make("rlgrad/Gridworld-v0", mode="static")
    env.reset(seed=0)
    for _ in range(49):
        _, _, terminated, truncated, _ = env.step(UP)
        assert not terminated and not truncated
    _, _, terminated, truncated, _ = env.step(UP)
    assert truncated and not terminated


def test_rgb_render():
    env = GridworldEnv("static", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
