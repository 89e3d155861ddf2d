"""``env=atari``: ALE games with the standard preprocessing (Machado et al. 2018; SB3's ``AtariWrapper``,
CleanRL's ``ppo_atari``), the same on both backends:

- gymnasium's (``env.vectorization=sync|async``): the id made with ``frameskip=1``, then
  ``AtariPreprocessing`` (up to ``noop_max`` no-ops at reset, ``frame_skip`` with the max of the
  last two frames, ``screen_size`` grayscale), :class:`FireReset` where the game needs FIRE to start,
  ``FrameStackObservation`` (channels first: ``[frame_stack, H, W]`` uint8);
- envpool's (``env.vectorization=envpool``, picked by ``auto`` when the fast extra is installed): its
  C++ equivalent, the same layout (:mod:`rlgrad.envs.envpool_backend`).

Both give the game's raw rewards and end an episode at game over (or ALE's 108,000-frame limit) only;
both report ``info["lives"]``. What learning sees differently is the collector's business
(:class:`rlgrad.rollout.Collector`): ``clip_reward`` (the sign of each reward) and
``terminal_on_life_loss`` (a lost life ends the episode for the returns' bootstrap, not for the env
or the logged return), so a logged return is always the game's score.

Where a game needs FIRE to serve (:func:`needs_fire`, with ``fire_reset``) FIRE is pressed after
each reset and is the action after each lost life on both backends: a deterministic policy that has
not learned to serve would otherwise stand still until ALE's frame limit.
"""

from __future__ import annotations

import gymnasium as gym

from rlgrad.config.schema import AtariConfig
from rlgrad.errors import ConfigError

try:
    import ale_py
except ModuleNotFoundError as exc:  # the extra is not installed
    raise ConfigError(f"env=atari needs the {exc.name} package: pip install 'rlgrad[atari]'") from None

gym.register_envs(ale_py)
FIRE = 1  # the action index of FIRE in the games that need it (needs_fire)


def is_atari(spec: gym.envs.registration.EnvSpec) -> bool:
    return isinstance(spec.entry_point, str) and spec.entry_point.startswith("ale_py")


def check_atari_id(env_id: str, spec: gym.envs.registration.EnvSpec) -> None:
    if not is_atari(spec):
        raise ConfigError(f"env.atari.preprocess is the ALE games' preprocessing and env.id={env_id} is not one: "
                          "use env.id=ALE/Breakout-v5 (or any ALE/<Game>-v5, <Game>NoFrameskip-v4), or drop env=atari")


def sticky_actions(cfg: AtariConfig, spec: gym.envs.registration.EnvSpec) -> float:
    """The repeat-action probability the env plays with: the key's, else the id's own."""
    if cfg.repeat_action_probability is not None:
        return float(cfg.repeat_action_probability)
    return float(spec.kwargs.get("repeat_action_probability", 0.0))


def make_kwargs(cfg: AtariConfig, spec: gym.envs.registration.EnvSpec) -> dict:
    """gymnasium.make's kwargs: raw frames (the preprocessing skips them), the chosen sticky actions."""
    return {"frameskip": 1, "repeat_action_probability": sticky_actions(cfg, spec)}


class FireReset(gym.Wrapper):
    """Games like Breakout wait for FIRE to serve: press it once after each reset, and make the action
    after each lost life FIRE (SB3's FireResetEnv fires there too, through its EpisodicLifeEnv reset).
    The envpool backend does the same (:mod:`rlgrad.envs.envpool_backend`)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.lives = 0
        self.fire_next = False

    def reset(self, **kwargs):
        self.env.reset(**kwargs)
        obs, _, terminated, truncated, info = self.env.step(FIRE)
        if terminated or truncated:
            obs, info = self.env.reset(**kwargs)
        self.lives, self.fire_next = int(info.get("lives", 0)), False
        return obs, info

    def step(self, action):
        if self.fire_next:
            action, self.fire_next = FIRE, False
        obs, reward, terminated, truncated, info = self.env.step(action)
        lives = int(info.get("lives", 0))
        self.fire_next = lives < self.lives and not (terminated or truncated)
        self.lives = lives
        return obs, reward, terminated, truncated, info


def needs_fire(env: gym.Env) -> bool:
    meanings = env.unwrapped.get_action_meanings()  # type: ignore[attr-defined]
    return len(meanings) >= 3 and meanings[1] == "FIRE"


def wrappers(cfg: AtariConfig, max_episode_steps: int | None = None):
    """The preprocessing, one callable per wrapper, for gymnasium's vector env (``wrappers=``).
    ``max_episode_steps`` (``env.max_episode_steps``) counts agent steps, so its ``TimeLimit`` wraps the
    preprocessing: ``gymnasium.make``'s would count the raw frames, no-ops at reset included."""
    def preprocess(env: gym.Env) -> gym.Env:
        env = gym.wrappers.AtariPreprocessing(env, noop_max=cfg.noop_max, frame_skip=cfg.frame_skip,
                                              screen_size=cfg.screen_size, terminal_on_life_loss=False,
                                              grayscale_obs=True, scale_obs=False)
        if cfg.fire_reset and needs_fire(env):
            env = FireReset(env)
        env = gym.wrappers.FrameStackObservation(env, cfg.frame_stack)
        return env if max_episode_steps is None else gym.wrappers.TimeLimit(env, max_episode_steps)
    return [preprocess]


def envpool_task(env_id: str) -> str:
    """envpool's name of an ALE id: ``ALE/Breakout-v5`` and ``BreakoutNoFrameskip-v4`` -> ``Breakout-v5``."""
    name = env_id.split("/", 1)[-1]
    for suffix in ("NoFrameskip-v4", "Deterministic-v4", "-v5", "-v4"):
        if name.endswith(suffix):
            return name[: -len(suffix)] + "-v5"
    return name
