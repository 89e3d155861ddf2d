"""rlgrad's own env wrappers, which ``env.wrappers`` names beside gymnasium's (rlgrad's first).

:class:`MaskVelocity` makes the classic control tasks partially observable, as rl-zoo's ``NoVel``
envs (its ``MaskVelocityWrapper``): the velocity entries of the observation are set to 0, so a
policy must infer them from the observations it has seen (``model.recurrent``).
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np

# The velocity entries of each env's observation (rl-zoo's indices).
VELOCITY_INDICES: dict[str, tuple[int, ...]] = {
    "CartPole-v1": (1, 3),  # cart velocity, pole angular velocity
    "Pendulum-v1": (2,),  # angular velocity
    "MountainCar-v0": (1,),  # velocity
    "MountainCarContinuous-v0": (1,),  # velocity
    "LunarLander-v3": (2, 3, 5),  # linear velocities, angular velocity
}


class MaskVelocity(gym.ObservationWrapper):
    """Observation entries ``indices`` (default: the env's velocities, :data:`VELOCITY_INDICES`) set to 0.
    The observation space is unchanged (the entries stay, always 0)."""

    def __init__(self, env: gym.Env, indices: Sequence[int] | None = None):
        super().__init__(env)
        env_id = env.spec.id if env.spec is not None else None
        if indices is None:
            if env_id not in VELOCITY_INDICES:
                raise ValueError(f"MaskVelocity knows the velocities of {', '.join(VELOCITY_INDICES)}; for {env_id} "
                                 "name them: {MaskVelocity: {indices: [1, 3]}}")
            indices = VELOCITY_INDICES[env_id]
        size = int(np.prod(env.observation_space.shape or (0,)))
        if not indices or any(not 0 <= int(i) < size for i in indices):
            raise ValueError(f"MaskVelocity indices {list(indices)} must be positions of the observation's {size} entries")
        self.indices = np.asarray([int(i) for i in indices], dtype=np.int64)

    def observation(self, observation):
        masked = np.array(observation, copy=True)
        masked[self.indices] = 0
        return masked


WRAPPERS: dict[str, type[gym.Wrapper]] = {"MaskVelocity": MaskVelocity}  # env.wrappers' names for rlgrad's own
