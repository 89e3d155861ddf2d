"""rlgrad: a command-line experiment runner for policy-gradient reinforcement learning.

Importing rlgrad registers its built-in envs with gymnasium, so ``gym.make("rlgrad/Gridworld-v0")``
works in any script that imported rlgrad.
"""

from typing import Any

__version__ = "0.1.0"

BUILTIN_ENVS: dict[str, dict[str, Any]] = {
    # The static board's best return: 6 steps at -1, then +10.
    "rlgrad/Gridworld-v0": {"entry_point": "rlgrad.envs.gridworld:GridworldEnv", "max_episode_steps": 50,
                            "reward_threshold": 4.0},
}


def register_envs() -> None:
    import gymnasium as gym

    for env_id, spec in BUILTIN_ENVS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, **spec)


register_envs()
