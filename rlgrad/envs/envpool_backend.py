"""``env.vectorization=envpool``: EnvPool's C++ batched envs behind the gymnasium 1.x vector API.

EnvPool already autoresets on the next step as gymnasium does: the step that ends an episode
returns the real final observation, and the next one ignores its action and returns the reset
observation with reward 0 and both flags false. What differs, and what the adapter does about it:

- the time limit: envpool reports the step that reaches ``max_episode_steps`` as truncated and *not*
  terminated, even when the env terminated there too (gymnasium says both, and a terminal state
  must not be bootstrapped). The pool runs with a limit one step past the real one, so its flags
  are the env's own, and the adapter applies the limit itself; it resets the envs it cut on their
  next step, which then looks exactly like envpool's own reset step.
- seeds: envpool fixes them when a pool is made (env ``i`` gets ``seed + i``, as gymnasium's
  ``reset(seed=...)`` gives), so ``reset(seed=s)`` makes a new pool (about a millisecond);
  ``reset()`` resets the envs of the current pool and their generators go on.
- spaces are gymnasium's own (``gym.make(id)``): envpool's differ in places (LunarLander's
  observation bounds, int64 Discrete while its C++ side takes int32 actions).
- dtypes: actions go in as the C++ side's dtype, observations come out float32, rewards float64
  (as gymnasium's sync vector env gives them). ``info`` is empty: rlgrad reads none of it (the
  Atari games, below, keep their uint8 frames and report ``info["lives"]``).

``env=atari`` (``env.atari.preprocess``) runs envpool's C++ preprocessing of the game
(``ALE/Breakout-v5`` and ``BreakoutNoFrameskip-v4`` are its ``Breakout-v5``) set up as
:mod:`rlgrad.envs.atari` sets up gymnasium's wrappers: 1 to ``noop_max`` no-op frames at reset,
``frame_skip`` with the max of the last two frames, grayscale ``screen_size`` frames stacked
channels first (``[frame_stack, H, W]``, kept uint8), the id's sticky actions; raw rewards and
whole games (no reward clipping, no episode end at a lost life: the collector does both for
learning); ``info["lives"]`` at every step. envpool ends an episode at game over (terminated) only;
the adapter applies the time limit, ``env.max_episode_steps`` agent steps or ALE's 108,000 frames
(27,000 steps at frame skip 4), whichever is smaller. Where the game needs FIRE the adapter does
what ``FireReset`` does: a step of FIRE after each reset (envpool's own FIRE lasts one frame, and
with sticky actions at 0.25 a quarter to a third of Breakout's resets then never serve) and FIRE as
the action after a lost life. Spaces are built directly (``gym.make`` would give the raw 210 x 160
frames). What still differs from gymnasium: envpool cannot run zero no-ops (``noop_max=0`` crashes
it) and runs one; gymnasium's ALE counts the reset's no-op and FIRE frames into its 108,000, so its
cut comes a few steps earlier (at most 9 with the defaults). With sticky actions off and
``noop_max=1`` both backends give the same frames, rewards, flags and lives step for step
(tests/test_atari_envpool.py).

The envs' state lives in C++ and cannot be saved: a resumed envpool run starts new episodes.
Importing this module does not import envpool (its import loads every suite: about a second).
"""

from __future__ import annotations

import difflib
import functools
import importlib.util
import inspect
import warnings
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from rlgrad.config.schema import EnvConfig
from rlgrad.errors import ConfigError

if TYPE_CHECKING:
    from envpool.python.protocol import GymnasiumEnvPool

NOT_INSTALLED = "env.vectorization=envpool needs envpool: pip install 'rlgrad[fast]'"
# envpool options the adapter sets itself (env.num_envs, the seeds, env.max_episode_steps).
_MANAGED_OPTIONS = {"num_envs", "batch_size", "seed", "env_seed", "max_episode_steps", "base_path",
                    "gym_reset_return_info", "max_num_players"}
# Measured: for classic control and Box2D at 16 envs one thread steps fastest; it also keeps
# parallel workers and sweeps from oversubscribing the cores. env.kwargs.num_threads overrides it.
_DEFAULT_OPTIONS = {"num_threads": 1}
_NO_LIMIT = 2**31 - 1
_MAX_SEED = 2**31  # envpool's seeds are int32
FIRE = 1  # the action index of FIRE in the Atari games that need it (rlgrad.envs.atari.FIRE)


@functools.cache
def installed() -> bool:
    return importlib.util.find_spec("envpool") is not None


@functools.cache
def task_ids() -> frozenset[str]:
    """The ids envpool registers (imports envpool, once per process)."""
    try:
        import envpool
    except ImportError as exc:
        raise ConfigError(f"envpool is installed but cannot be imported ({exc}): "
                          "reinstall it (pip install 'rlgrad[fast]') or use env.vectorization=sync") from None
    return frozenset(envpool.list_all_envs())


def can_step(cfg: EnvConfig, spec: gym.envs.registration.EnvSpec) -> bool:
    """Whether ``env.vectorization=auto`` may pick envpool for this env."""
    # envpool reimplements envs that gymnasium ships: an env registered from elsewhere (rlgrad's
    # Gridworld) is never one of them, whatever its name, and is ruled out without importing envpool.
    if not (isinstance(spec.entry_point, str) and spec.entry_point.startswith("gymnasium.envs.")):
        return False
    if not installed():
        return False
    try:
        task_id, options, gym_kwargs = pool_options(cfg)
        import envpool

        observation_space, _ = _spaces(cfg, gym_kwargs, envpool.make_spec(task_id, **options))
    except ConfigError:  # an id envpool lacks, env.kwargs only gymnasium takes, other observation shapes
        return False
    # Only flat Box observations (what rlgrad's policies take): others go to sync, which says what to do.
    return isinstance(observation_space, gym.spaces.Box) and len(observation_space.shape) == 1


def can_step_atari(cfg: EnvConfig) -> bool:
    """Whether ``env.vectorization=auto`` may pick envpool for an ``env=atari`` config: envpool is
    installed, has the game and takes every ``env.kwargs``, and no ``env.wrappers`` are set."""
    if cfg.wrappers or not installed():
        return False
    try:
        atari_pool_options(cfg)
    except ConfigError:
        return False
    return True


# ALE's gymnasium kwargs that envpool's Atari games take under the same name and meaning.
_ATARI_SHARED = {"mode", "difficulty", "full_action_space"}
# envpool's Atari options that env.atari.* sets (and those fixed by the preprocessing's semantics).
_ATARI_MANAGED = {"stack_num", "frame_skip", "noop_max", "zero_discount_on_life_loss", "episodic_life",
                  "reward_clip", "use_fire_reset", "img_height", "img_width", "task",
                  "repeat_action_probability", "gray_scale"}


@functools.cache
def _option_names(task_id: str) -> frozenset[str]:
    """envpool's option names for a task (its spec loads the game's ROM: a fifth of a second)."""
    import envpool

    return frozenset(envpool.make_spec(task_id).config._fields)


def atari_pool_options(cfg: EnvConfig) -> tuple[str, dict, dict, int | None]:
    """``(envpool task id, envpool options, gymnasium kwargs, time limit in agent steps)`` for an
    ``env=atari`` config, or a ConfigError."""
    if not installed():
        raise ConfigError(NOT_INSTALLED)
    from rlgrad.envs import atari

    task_id = atari.envpool_task(cfg.id)
    if task_id not in task_ids():
        raise ConfigError(f"env.vectorization=envpool: envpool has no Atari game '{task_id}' (for env.id={cfg.id}); "
                          "use env.vectorization=sync")
    known = _option_names(task_id) - _MANAGED_OPTIONS - _ATARI_MANAGED
    spec = gym.spec(cfg.id)
    a = cfg.atari
    options: dict[str, Any] = {
        **_DEFAULT_OPTIONS, "episodic_life": False, "reward_clip": False, "zero_discount_on_life_loss": False,
        # envpool runs 1 to noop_max no-op frames and crashes with noop_max=0: 1 is the nearest it has
        "noop_max": max(a.noop_max, 1), "frame_skip": a.frame_skip, "img_height": a.screen_size,
        # One frame per step: the adapter stacks them, so the FIRE step of a reset fills the stack
        # as FrameStackObservation around FireReset does.
        "img_width": a.screen_size, "stack_num": 1, "gray_scale": True,
        "repeat_action_probability": atari.sticky_actions(a, spec),
        # envpool's own FIRE at reset lasts one frame: with sticky actions at 0.25 the ball was never
        # served after 27-34% of Breakout's resets (64 envs). The adapter presses it for a whole step.
        "use_fire_reset": False,
    }
    gym_kwargs: dict[str, Any] = {}
    for key, value in cfg.kwargs.items():
        if key in _ATARI_SHARED:
            options[key] = gym_kwargs[key] = value
        elif key in known:
            options[key] = value
        else:
            raise ConfigError(f"env.kwargs.{key}={value!r}: envpool's Atari games have no such option (they take "
                              f"{', '.join(sorted(known | _ATARI_SHARED))}); use env.vectorization=sync")
    frames = spec.kwargs.get("max_num_frames_per_episode")  # ALE's own limit (108,000 frames), in agent steps
    limits = [x for x in (cfg.max_episode_steps, frames // a.frame_skip if frames else None) if x]
    limit = min(limits) if limits else None
    # The adapter cuts episodes (envpool's count would include the FIRE step of each reset).
    options["max_episode_steps"] = _NO_LIMIT
    return task_id, options, gym_kwargs, limit


def pool_options(cfg: EnvConfig) -> tuple[str, dict, dict]:
    """``(envpool task id, envpool options, gymnasium kwargs)`` for ``cfg``, or a ConfigError.

    A key of ``env.kwargs`` that is an envpool option of the task goes to envpool; the others are
    gymnasium's and must name one of gymnasium's registered variants that envpool has too
    (``continuous: true`` on LunarLander-v3 is LunarLanderContinuous-v3).
    """
    if not installed():
        raise ConfigError(NOT_INSTALLED)
    ids = task_ids()
    if cfg.id not in ids:
        close = difflib.get_close_matches(cfg.id, sorted(ids), n=3, cutoff=0.5)
        hint = f"closest: {', '.join(close)}" if close else "see envpool.list_all_envs()"
        raise ConfigError(f"env.vectorization=envpool: envpool has no env '{cfg.id}' ({hint}); "
                          "use env.vectorization=sync")
    import envpool

    known = set(envpool.make_spec(cfg.id).config._fields) - _MANAGED_OPTIONS
    options: dict[str, Any] = dict(_DEFAULT_OPTIONS)
    gym_kwargs: dict[str, Any] = {}
    for key, value in cfg.kwargs.items():
        (options if key in known else gym_kwargs)[key] = value
    task_id = _variant(cfg.id, gym_kwargs, ids)
    if task_id is None:
        given = ", ".join(f"env.kwargs.{k}={v!r}" for k, v in gym_kwargs.items())
        raise ConfigError(f"{given}: envpool's '{cfg.id}' has no such option (it takes "
                          f"{', '.join(sorted(known))}); use env.vectorization=sync")
    limit = time_limit(cfg)
    options["max_episode_steps"] = _NO_LIMIT if limit is None else limit + 1  # the adapter cuts episodes
    return task_id, options, gym_kwargs


def time_limit(cfg: EnvConfig) -> int | None:
    """The limit gymnasium would apply: ``env.max_episode_steps``, else the id's registered one."""
    return cfg.max_episode_steps if cfg.max_episode_steps is not None else gym.spec(cfg.id).max_episode_steps


def _variant(env_id: str, gym_kwargs: dict, ids: frozenset[str]) -> str | None:
    """The id gymnasium registers for ``env_id`` with these kwargs, if envpool has it; None if none."""
    spec = gym.spec(env_id)
    if not gym_kwargs:
        return env_id
    if not isinstance(spec.entry_point, str):  # a callable: it cannot be loaded by name, no variant is known
        return None
    try:
        params = inspect.signature(gym.envs.registration.load_env_creator(spec.entry_point)).parameters
    except Exception:  # an entry point that cannot be loaded or inspected: no variant is known
        return None
    defaults = {name: p.default for name, p in params.items() if p.default is not inspect.Parameter.empty}

    def meaning(kwargs: dict) -> dict:  # kwargs equal to the constructor's defaults change nothing
        return {k: v for k, v in kwargs.items() if k not in defaults or defaults[k] != v}

    wanted = meaning({**spec.kwargs, **gym_kwargs})
    for other in [spec, *gym.registry.values()]:  # the id itself first, before its other versions
        if other.entry_point == spec.entry_point and other.id in ids and meaning(other.kwargs) == wanted:
            return other.id
    return None


def _spaces(cfg: EnvConfig, gym_kwargs: dict, pool_spec) -> tuple[gym.Space, gym.Space]:
    """gymnasium's spaces for this env, so checkpoints and policies match the other backends."""
    try:
        env = gym.make(cfg.id, disable_env_checker=True, **gym_kwargs)
    except (gym.error.DependencyNotInstalled, ImportError):  # envpool without gymnasium's extra (Box2D)
        with warnings.catch_warnings():  # envpool casts float64 bounds to float32 and gymnasium says so
            warnings.simplefilter("ignore")
            observation_space = pool_spec.gymnasium_observation_space
        if isinstance(observation_space, gym.spaces.Box):
            observation_space = gym.spaces.Box(observation_space.low, observation_space.high,
                                               observation_space.shape, np.float32)
        return observation_space, pool_spec.gymnasium_action_space
    try:
        observation_space, action_space = env.observation_space, env.action_space
    finally:
        env.close()
    theirs = tuple(pool_spec.state_array_spec["obs"].shape) if "obs" in pool_spec.state_array_spec else None
    if theirs is not None and observation_space.shape != theirs:
        raise ConfigError(f"envpool's '{cfg.id}' observations have shape {theirs}, gymnasium's "
                          f"{observation_space.shape}: use env.vectorization=sync")
    return observation_space, action_space


def make_vec_env(cfg: EnvConfig, num_envs: int) -> EnvPoolVectorEnv:
    if cfg.atari.preprocess:
        return _make_atari(cfg, num_envs)
    task_id, options, gym_kwargs = pool_options(cfg)  # first: it says when envpool is missing
    import envpool

    pool_spec = envpool.make_spec(task_id, **options)
    observation_space, action_space = _spaces(cfg, gym_kwargs, pool_spec)
    # Array actions are envpool's last action key (as envpool converts them itself).
    action_dtype = list(pool_spec.action_array_spec.values())[-1].dtype
    return EnvPoolVectorEnv(task_id, num_envs, options, time_limit(cfg), observation_space, action_space,
                            action_dtype)


def _make_atari(cfg: EnvConfig, num_envs: int) -> EnvPoolVectorEnv:
    task_id, options, gym_kwargs, limit = atari_pool_options(cfg)
    from rlgrad.envs import atari

    env = gym.make(cfg.id, disable_env_checker=True, **gym_kwargs)  # the action set (a ROM load, no frames)
    try:
        action_space, fire = env.action_space, cfg.atari.fire_reset and atari.needs_fire(env)
    finally:
        env.close()
    import envpool

    pool_spec = envpool.make_spec(task_id, **options)
    a = cfg.atari
    observation_space = gym.spaces.Box(0, 255, (a.frame_stack, a.screen_size, a.screen_size), np.uint8)
    frame = tuple(pool_spec.state_array_spec["obs"].shape)
    n_actions = int(pool_spec.action_array_spec["action"].maximum) + 1
    if frame != (1,) + observation_space.shape[1:] or n_actions != getattr(action_space, "n", None):
        raise ConfigError(f"envpool's '{task_id}' gives frames {frame} and {n_actions} actions, gymnasium's "
                          f"{observation_space.shape} and {action_space}: use env.vectorization=sync")
    return EnvPoolVectorEnv(task_id, num_envs, options, limit, observation_space, action_space,
                            pool_spec.action_array_spec["action"].dtype, observation_dtype=np.uint8, lives=True,
                            fire_reset=fire, frame_stack=a.frame_stack)


class EnvPoolVectorEnv(gym.vector.VectorEnv):
    """An envpool pool with gymnasium's next-step autoreset semantics (see the module docstring).

    ``observation_dtype``: what observations come out as; ``lives``: report ``info["lives"]`` (the
    Atari games); ``fire_reset``: as :class:`rlgrad.envs.atari.FireReset` (the Atari games that need
    FIRE to serve), each reset is followed by a step of FIRE whose observation is the reset's (its
    reward dropped, not counted by the time limit), and an env that lost a life at the last step
    without ending its episode gets FIRE as its next action. ``frame_stack``: the pool gives one
    ``[1, H, W]`` frame per env and step, and the adapter stacks the last ``frame_stack`` (channels
    first, a reset's frame repeated, as gymnasium's ``FrameStackObservation`` does).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, task_id: str, num_envs: int, options: dict, time_limit: int | None,
                 observation_space: gym.Space, action_space: gym.Space, action_dtype: np.dtype, *,
                 observation_dtype: type = np.float32, lives: bool = False, fire_reset: bool = False,
                 frame_stack: int | None = None):
        self.task_id = task_id
        self.num_envs = num_envs
        self.options = options
        self.time_limit = time_limit
        self.single_observation_space = observation_space
        self.single_action_space = action_space
        self.observation_space = batch_space(observation_space, num_envs)
        self.action_space = batch_space(action_space, num_envs)
        self.action_dtype = action_dtype
        self.observation_dtype = observation_dtype
        self.report_lives = lives
        self.fire_reset = fire_reset
        self.frame_stack = frame_stack
        shape = observation_space.shape or ()
        self._pool_shape = shape if frame_stack is None else (1,) + shape[1:]  # what the pool gives per env
        # The last stack of each env (with frame_stack).
        self._frames: np.ndarray = np.zeros((num_envs,) + shape if frame_stack else (0,), dtype=observation_dtype)
        self._lives = np.zeros(num_envs, dtype=np.int64)  # after the last step (with report_lives)
        self._fire = np.zeros(num_envs, dtype=bool)  # lost a life at the last step, still playing: FIRE next
        self._pool: GymnasiumEnvPool | None = None  # made by the first reset, with its seed
        self._ended = np.zeros(num_envs, dtype=bool)  # episode ended at the last step: this step resets it
        self._cut = np.zeros(num_envs, dtype=bool)  # ended by the adapter's time limit: the adapter resets it
        self._elapsed = np.zeros(num_envs, dtype=np.int64)

    def _make_pool(self, seed: int | None) -> None:
        import envpool

        if self._pool is not None:
            self._pool.close()
        if seed is None:  # unseeded, as gymnasium's first unseeded reset is
            seed = int(np.random.default_rng().integers(_MAX_SEED - self.num_envs))
        # Env i gets seed + i (envpool's rule and gymnasium's); folded into envpool's int32 range.
        seed = int(seed) % (_MAX_SEED - self.num_envs)
        self._pool = envpool.make(self.task_id, env_type="gymnasium", num_envs=self.num_envs, seed=seed,
                                  **self.options)
        with warnings.catch_warnings():  # envpool builds its own spaces once, casting float64 bounds
            warnings.simplefilter("ignore")  # to float32 (gymnasium warns); the adapter uses gymnasium's
            self._pool.observation_space  # noqa: B018

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None or self._pool is None:
            self._make_pool(seed)
        assert self._pool is not None  # _make_pool made it
        obs, info = self._pool.reset()
        self._ended[:] = False
        self._cut[:] = False
        self._elapsed[:] = 0
        self._fire[:] = False
        if self.report_lives:
            self._lives = np.asarray(info["lives"], dtype=np.int64).copy()
        obs = np.asarray(obs, dtype=self.observation_dtype)
        everyone = np.ones(self.num_envs, dtype=bool)
        if self.fire_reset:
            obs = self._fire_after_reset(np.flatnonzero(everyone), obs, self._lives)
        return self._stacked(obs, everyone), self._info()

    def _stacked(self, obs: np.ndarray, restarted: np.ndarray) -> np.ndarray:
        """The observations to return: with ``frame_stack``, the new frames pushed onto each env's
        stack, the stacks of the ``restarted`` envs filled with their first frame."""
        if self.frame_stack is None:
            return obs
        frames = np.concatenate([self._frames[:, 1:], obs], axis=1)
        frames[restarted] = obs[restarted]  # [k, 1, H, W] repeated over the stack
        self._frames = frames
        return frames.copy()  # the caller may write into it; the stack stays as it was

    def _fire_after_reset(self, ids: np.ndarray, obs: np.ndarray, lives: np.ndarray) -> np.ndarray:
        """FireReset's FIRE for the envs ``ids``, just reset: a step of FIRE whose observation (and
        lives) replace the reset's in ``obs`` (a copy is returned) and ``lives`` (updated in place)."""
        assert self._pool is not None
        obs = np.array(obs, dtype=self.observation_dtype)
        fire = np.full(len(ids), FIRE, dtype=self.action_dtype)
        fire_obs, _, terminated, truncated, info = self._pool.step(fire, ids)
        order = np.asarray(info["env_id"])
        obs[order], lives[order] = fire_obs, info["lives"]
        over = order[np.asarray(terminated) | np.asarray(truncated)]
        if over.size:  # the game ended on its FIRE: reset again, without FIRE (as FireReset does)
            reset_obs, info = self._pool.reset(over)
            obs[info["env_id"]], lives[info["env_id"]] = reset_obs, info["lives"]
        return obs

    def _info(self) -> dict:
        if not self.report_lives:
            return {}
        return {"lives": self._lives.copy(), "_lives": np.ones(self.num_envs, dtype=bool)}

    def step(self, actions):
        if self._pool is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        actions = np.asarray(actions, dtype=self.action_dtype)
        if self._fire.any():  # a new copy: the caller's actions stay as they were
            actions = np.where(self._fire, FIRE, actions).astype(self.action_dtype)
        ended, cut = self._ended, self._cut
        lives = self._lives.copy()
        if not cut.any():  # envpool resets the envs it ended itself
            obs, reward, terminated, _, info = self._pool.step(actions)
            if self.report_lives:
                lives[:] = info["lives"]
        elif cut.all():
            obs, info = self._pool.reset()
            reward, terminated = np.zeros(self.num_envs), np.zeros(self.num_envs, dtype=bool)
            if self.report_lives:
                lives[:] = info["lives"]
        else:  # step the others, reset the cut ones; results come back in envpool's env order
            obs = np.empty((self.num_envs,) + self._pool_shape, dtype=self.observation_dtype)
            reward, terminated = np.zeros(self.num_envs), np.zeros(self.num_envs, dtype=bool)
            stepped = np.flatnonzero(~cut)
            step_obs, step_reward, step_terminated, _, info = self._pool.step(actions[stepped], stepped)
            obs[info["env_id"]], reward[info["env_id"]] = step_obs, step_reward
            terminated[info["env_id"]] = step_terminated
            if self.report_lives:
                lives[info["env_id"]] = info["lives"]
            reset_obs, info = self._pool.reset(np.flatnonzero(cut))
            obs[info["env_id"]] = reset_obs
            if self.report_lives:
                lives[info["env_id"]] = info["lives"]
        # envpool's own limit is one step past ours and never fires: its terminated is the env's own.
        running = ~ended
        self._elapsed += 1
        self._elapsed[ended] = 0
        terminated = terminated & running
        if self.time_limit is None:
            truncated = np.zeros(self.num_envs, dtype=bool)
        else:  # both flags where the env terminated at the limit, as gymnasium's TimeLimit gives
            truncated = (self._elapsed >= self.time_limit) & running
        reward = np.multiply(reward, running, dtype=np.float64)
        self._ended = terminated | truncated
        self._cut = truncated & ~terminated
        obs = np.asarray(obs, dtype=self.observation_dtype)
        if self.fire_reset:
            if ended.any():  # these envs were just reset (by envpool or above): FIRE to serve
                obs = self._fire_after_reset(np.flatnonzero(ended), obs, lives)
            # A life lost in a game that goes on: the next action is FIRE (not at an episode's end).
            self._fire = (lives < self._lives) & running & ~self._ended
        self._lives = lives
        return self._stacked(obs, ended), reward, terminated, truncated, self._info()

    def close_extras(self, **kwargs) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __repr__(self) -> str:
        return f"EnvPoolVectorEnv({self.task_id}, num_envs={self.num_envs})"
