"""Environment construction: gymnasium ids checked up front, vector envs built one way everywhere."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from rlgrad.config.schema import EnvConfig
from rlgrad.envs import envpool_backend
from rlgrad.envs.spec import env_spec, env_wrappers
from rlgrad.errors import ConfigError

_VECTORIZATION_MODES = {"sync": "sync", "async": "async", "vector": "vector_entry_point"}


# envpool steps its envs on threads of its own: with fewer envs than this, handing each step over
# and back costs more than the step (one HalfCheetah-v5 env: about 230 µs a step through envpool
# against 75 through gymnasium's sync; two envs about even; four, envpool 80 against 100).
ENVPOOL_MIN_ENVS = 4


def resolve_vectorization(cfg: EnvConfig) -> str:
    """The backend ``env.vectorization=auto`` stands for with this env, fastest first: the env's own
    numpy-vectorized implementation where it has one (CartPole's beats envpool), else envpool where
    it is installed, has the env, takes every ``env.kwargs`` and steps at least
    ``ENVPOOL_MIN_ENVS`` envs, else sync. Other values are kept.

    Cheap: envpool is imported (once) only when the env is one of gymnasium's own without a
    numpy-vectorized implementation, or an ALE game under ``env=atari``.
    """
    if cfg.vectorization != "auto":
        return cfg.vectorization
    if cfg.wrappers:  # gymnasium wrappers wrap each env copy: only the per-env backends take them
        return "sync"
    spec = env_spec(cfg.id, cfg.imports)
    if cfg.atari.preprocess:  # envpool's C++ preprocessing where it has the game, else gymnasium's wrappers
        return "envpool" if envpool_backend.can_step_atari(cfg) else "sync"
    if spec.vector_entry_point is not None:
        return "vector"
    if cfg.num_envs < ENVPOOL_MIN_ENVS:
        return "sync"
    return "envpool" if envpool_backend.can_step(cfg, spec) else "sync"


def make_kwargs(cfg: EnvConfig) -> dict:
    kwargs = dict(cfg.kwargs)
    if cfg.max_episode_steps is not None:
        kwargs["max_episode_steps"] = cfg.max_episode_steps
    return kwargs


def make_vec_env(cfg: EnvConfig, num_envs: int, render_mode: str | None = None) -> gym.vector.VectorEnv:
    """``num_envs`` copies of ``cfg.id`` behind gymnasium's vector API, in next-step autoreset mode.

    ``vectorization=vector`` uses the env's own numpy-vectorized implementation (CartPole ships
    one) and fails clearly for envs that have none; ``envpool`` builds
    :class:`~rlgrad.envs.envpool_backend.EnvPoolVectorEnv`.
    """
    spec = env_spec(cfg.id, cfg.imports)
    mode = resolve_vectorization(cfg)
    wrappers = env_wrappers(cfg)
    if cfg.atari.preprocess:
        atari = _atari()
        atari.check_atari_id(cfg.id, spec)
        if mode == "vector":
            raise ConfigError("env.vectorization=vector: the ALE games have no numpy-vectorized version; use "
                              "env.vectorization=auto, envpool or sync")
    if wrappers and mode in ("vector", "envpool"):
        raise ConfigError(f"env.wrappers wrap each env copy, which env.vectorization={mode} does not have: "
                          "use env.vectorization=sync (or auto)")
    if mode == "envpool":
        if render_mode is not None:
            raise ConfigError("env.vectorization=envpool cannot render: use env.vectorization=sync")
        return envpool_backend.make_vec_env(cfg, num_envs)
    if mode == "vector" and spec.vector_entry_point is None:
        raise ConfigError(
            f"env.vectorization=vector but '{cfg.id}' has no numpy-vectorized implementation: "
            "use env.vectorization=sync or async"
        )
    kwargs = make_kwargs(cfg)
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    makers = [_wrapper_maker(cls, options) for cls, options in wrappers]
    if cfg.atari.preprocess:  # the preprocessing first (its time limit in agent steps), then env.wrappers over it
        kwargs.pop("max_episode_steps", None)
        kwargs.update(_atari().make_kwargs(cfg.atari, spec))
        makers = [*_atari().wrappers(cfg.atari, cfg.max_episode_steps), *makers]
    if makers:
        kwargs["wrappers"] = makers
    try:
        envs = gym.make_vec(cfg.id, num_envs=num_envs, vectorization_mode=_VECTORIZATION_MODES[mode], **kwargs)
    except WrapperRejected as exc:
        raise ConfigError(str(exc)) from None
    except TypeError as exc:
        raise ConfigError(f"env '{cfg.id}' rejected its arguments (env.kwargs={kwargs}): {exc}") from None
    except gym.error.DependencyNotInstalled as exc:
        raise ConfigError(f"env '{cfg.id}' needs a package that is not installed: {exc}") from None
    autoreset = envs.metadata.get("autoreset_mode")
    if autoreset is not None and getattr(autoreset, "value", autoreset) != "NextStep":
        envs.close()
        raise ConfigError(f"env '{cfg.id}' uses autoreset mode {autoreset}; rlgrad needs next-step autoreset")
    if mode == "vector" and isinstance(envs.action_space, gym.spaces.MultiDiscrete):
        envs.action_space = PolicyActions(envs.action_space.nvec, dtype=envs.action_space.dtype)
    return envs


def _atari():
    """rlgrad.envs.atari, imported when used (it imports ale_py, or says which extra installs it)."""
    from rlgrad.envs import atari

    return atari


class PolicyActions(gym.spaces.MultiDiscrete):
    """A numpy-vectorized env's batched discrete action space, checked by shape and dtype only.

    gymnasium's vector CartPole asserts ``action_space.contains(actions)`` at every step: four
    array reductions, about a third of its step time at 16 envs. rlgrad's actions come from its
    policy (an argmax or a sample over ``n`` logits), so they are in range by construction.
    """

    def contains(self, x) -> bool:
        return isinstance(x, np.ndarray) and x.shape == self.shape and x.dtype.kind in "iu"


def env_spaces(cfg: EnvConfig) -> tuple[gym.Space, gym.Space]:
    """The single-env observation and action spaces of ``cfg``'s env, as training sees them."""
    envs = make_vec_env(cfg, 1)
    try:
        return envs.single_observation_space, envs.single_action_space
    finally:
        envs.close()


class WrapperRejected(ValueError):
    """A wrapper that refused its kwargs or its env (raised inside gymnasium's make_vec)."""


def _wrapper_maker(cls: type, options: dict):
    def wrap(env: gym.Env) -> gym.Env:
        try:
            return cls(env, **options)
        except (TypeError, ValueError, AssertionError, gym.error.Error) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise WrapperRejected(f"env.wrappers: {cls.__name__}({', '.join(f'{k}={v!r}' for k, v in options.items())})"
                                  f" failed on {env.spec.id if env.spec else env}: {first}") from None
    return wrap


def make_env(cfg: EnvConfig, render_mode: str | None = None) -> gym.Env:
    """One (non-vector) env with the configured wrappers (and Atari preprocessing), for rendering videos."""
    spec = env_spec(cfg.id, cfg.imports)
    kwargs = make_kwargs(cfg)
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    if cfg.atari.preprocess:
        _atari().check_atari_id(cfg.id, spec)
        kwargs.pop("max_episode_steps", None)  # counted in agent steps, around the preprocessing
        kwargs.update(_atari().make_kwargs(cfg.atari, spec))
    env = gym.make(cfg.id, **kwargs)
    if cfg.atari.preprocess:
        (preprocess,) = _atari().wrappers(cfg.atari, cfg.max_episode_steps)
        env = preprocess(env)
    for cls, options in env_wrappers(cfg):
        env = _wrapper_maker(cls, options)(env)
    return env
