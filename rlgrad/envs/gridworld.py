"""The book's Gridworld as a gymnasium env: a 4x4 board with a player, a goal, a pit and a wall.

Actions ``0 up, 1 down, 2 left, 3 right``; a move off the board or into the wall leaves the player
where it is. Reward +10 on the goal, -10 in the pit (both end the episode), -1 for any other step.
Modes: ``static`` (every piece at the book's fixed square), ``player`` (the player starts on a
random free square), ``random`` (every piece random; the goal is always reachable).
The observation is the book's 4 x 4 x 4 one-hot board (layers player, goal, pit, wall), flattened.
"""

from __future__ import annotations

from collections import deque

import gymnasium as gym
import numpy as np

SIZE = 4
PLAYER, GOAL, PIT, WALL = range(4)
MOVES = {0: (-1, 0), 1: (1, 0), 2: (0, -1), 3: (0, 1)}
# The book's static layout (row, column).
STATIC = {PLAYER: (0, 3), GOAL: (0, 0), PIT: (0, 1), WALL: (1, 1)}
COLOURS = {PLAYER: (40, 110, 230), GOAL: (40, 180, 80), PIT: (220, 50, 50), WALL: (90, 90, 90)}
CELL = 32


class GridworldEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}

    def __init__(self, mode: str = "static", render_mode: str | None = None):
        if mode not in ("static", "player", "random"):
            raise ValueError(f"Gridworld mode {mode!r} is not one of static, player, random")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"Gridworld render_mode {render_mode!r} is not one of rgb_array, ansi")
        self.mode = mode
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(SIZE * SIZE * 4,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(4)
        self.positions: dict[int, tuple[int, int]] = dict(STATIC)

    def _observation(self) -> np.ndarray:
        board = np.zeros((4, SIZE, SIZE), dtype=np.float32)
        for piece, (row, col) in self.positions.items():
            board[piece, row, col] = 1.0
        return board.reshape(-1)

    def _random_square(self, taken: set) -> tuple[int, int]:
        free = [(r, c) for r in range(SIZE) for c in range(SIZE) if (r, c) not in taken]
        return free[int(self.np_random.integers(len(free)))]

    def _goal_reachable(self) -> bool:
        blocked = {self.positions[PIT], self.positions[WALL]}
        start, goal = self.positions[PLAYER], self.positions[GOAL]
        seen, queue = {start}, deque([start])
        while queue:
            square = queue.popleft()
            if square == goal:
                return True
            for d_row, d_col in MOVES.values():
                nxt = (square[0] + d_row, square[1] + d_col)
                if 0 <= nxt[0] < SIZE and 0 <= nxt[1] < SIZE and nxt not in blocked and nxt not in seen:
                    seen.add(nxt)
                    queue.append(nxt)
        return False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.positions = dict(STATIC)
        if self.mode == "player":
            others = {STATIC[GOAL], STATIC[PIT], STATIC[WALL]}
            self.positions[PLAYER] = self._random_square(others)
        elif self.mode == "random":
            while True:
                taken: set = set()
                for piece in (GOAL, PIT, WALL, PLAYER):
                    self.positions[piece] = self._random_square(taken)
                    taken.add(self.positions[piece])
                if self._goal_reachable():
                    break
        return self._observation(), {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"Gridworld action {action!r} is not in {self.action_space}")
        d_row, d_col = MOVES[int(action)]
        row, col = self.positions[PLAYER]
        target = (row + d_row, col + d_col)
        if 0 <= target[0] < SIZE and 0 <= target[1] < SIZE and target != self.positions[WALL]:
            self.positions[PLAYER] = target
        square = self.positions[PLAYER]
        if square == self.positions[GOAL]:
            reward, terminated = 10.0, True
        elif square == self.positions[PIT]:
            reward, terminated = -10.0, True
        else:
            reward, terminated = -1.0, False
        return self._observation(), reward, terminated, False, {}

    def render(self):
        if self.render_mode == "ansi":
            grid = [["." for _ in range(SIZE)] for _ in range(SIZE)]
            for piece, char in ((GOAL, "+"), (PIT, "-"), (WALL, "W"), (PLAYER, "P")):
                row, col = self.positions[piece]
                grid[row][col] = char
            return "\n".join(" ".join(row) for row in grid) + "\n"
        if self.render_mode == "rgb_array":
            image = np.full((SIZE * CELL, SIZE * CELL, 3), 235, dtype=np.uint8)
            for piece in (GOAL, PIT, WALL, PLAYER):
                row, col = self.positions[piece]
                pad = 6 if piece == PLAYER else 1
                image[row * CELL + pad:(row + 1) * CELL - pad, col * CELL + pad:(col + 1) * CELL - pad] = COLOURS[piece]
            return image
        return None
