"""Saving and restoring the inner state of vector envs, for exact resume.

Supported: gymnasium's numpy-vectorized CartPole, and sync vector envs whose copies are classic
control envs, rlgrad's Gridworld (their physical state, step counters and ``np_random``
generators) or MinAtar's games (the game's fields and its RandomState). Anything else returns ``None`` and a resumed run restarts its episodes: envpool's
envs among them, whose state lives in C++.
Every value is a tensor, number, string, list or dict, so checkpoints stay loadable with
``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium.vector import SyncVectorEnv

from rlgrad.envs.envpool_backend import EnvPoolVectorEnv

# Attributes of the unwrapped env that make up its dynamic state.
_ENV_ATTRS = ("state", "steps_beyond_terminated", "last_u", "steps", "prev_done", "positions")


def _encode(value):
    if isinstance(value, np.ndarray):
        if value.dtype in (np.uint16, np.uint32):  # (RandomState keys) torch's tensors of these do not pickle
            return {"__ndarray__": torch.from_numpy(value.astype(np.int64)), "dtype": str(value.dtype)}
        return {"__ndarray__": torch.from_numpy(value.copy()), "dtype": str(value.dtype)}
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, dict):
        return {"__dict__": [[_encode(k), _encode(v)] for k, v in value.items()]}
    if isinstance(value, (list, tuple)):
        return {"__tuple__" if isinstance(value, tuple) else "__list__": [_encode(v) for v in value]}
    return value


def _decode(value):
    if isinstance(value, dict):
        if "__ndarray__" in value:
            return value["__ndarray__"].numpy().astype(value["dtype"])
        if "__dict__" in value:
            return {_decode(k): _decode(v) for k, v in value["__dict__"]}
        if "__tuple__" in value:
            return tuple(_decode(v) for v in value["__tuple__"])
        if "__list__" in value:
            return [_decode(v) for v in value["__list__"]]
    return value


# Wrappers whose state is saved (the attributes named), and wrappers that have none. An env
# wrapped in anything else (NormalizeObservation's statistics, ...) cannot be saved.
WRAPPER_STATE = {"TimeLimit": ("_elapsed_steps",), "TimeAwareObservation": ("timesteps",),
                 "FrameStackObservation": ("obs_queue",)}
STATELESS_WRAPPERS = {"OrderEnforcing", "PassiveEnvChecker", "FlattenObservation", "ClipReward", "ClipAction",
                      "RescaleAction", "TransformObservation", "TransformReward", "TransformAction",
                      "DtypeObservation", "ReshapeObservation", "RescaleObservation", "DiscretizeObservation",
                      "DiscretizeAction", "MaskVelocity"}


def _wrappers(env) -> list:
    chain = []
    while hasattr(env, "env"):
        chain.append(env)
        env = env.env
    return chain


def _supported(env) -> bool:
    module = type(env.unwrapped).__module__
    if not module.startswith(("gymnasium.envs.classic_control", "rlgrad.envs", "minatar")):
        return False
    return all(type(w).__name__ in WRAPPER_STATE or type(w).__name__ in STATELESS_WRAPPERS for w in _wrappers(env))


def _single_state(env) -> dict:
    inner = env.unwrapped
    state = {"attrs": {k: _encode(getattr(inner, k)) for k in _ENV_ATTRS if hasattr(inner, k)},
             "np_random": inner.np_random.bit_generator.state}
    wrappers = []
    for wrapper in _wrappers(env):
        names = WRAPPER_STATE.get(type(wrapper).__name__, ())
        wrappers.append({name: _encode(list(getattr(wrapper, name)) if name == "obs_queue" else getattr(wrapper, name))
                         for name in names if hasattr(wrapper, name)})
    state["wrappers"] = wrappers
    if type(inner).__module__.startswith("minatar"):
        state["minatar"] = _minatar_state(inner.game)
    return state


# A MinAtar game's fields that are constants of the game (its channel map, action map) or its generator.
_MINATAR_SKIP = ("channels", "action_map", "random")


def _minatar_state(game) -> dict:
    """A MinAtar ``Environment``: its own fields, its game's, and their RandomStates (one object, shared)."""
    return {"last_action": game.last_action, "random": _encode(game.random.get_state()),
            "game_random": _encode(game.env.random.get_state()),
            "game": {k: _encode(v) for k, v in vars(game.env).items() if k not in _MINATAR_SKIP}}


def _set_minatar_state(game, state: dict) -> None:
    game.last_action = state["last_action"]
    for key, value in state["game"].items():
        setattr(game.env, key, _decode(value))
    game.random.set_state(_decode(state["random"]))
    game.env.random.set_state(_decode(state["game_random"]))


def _set_single_state(env, state: dict) -> None:
    inner = env.unwrapped
    for key, value in state["attrs"].items():
        setattr(inner, key, _decode(value))
    inner.np_random.bit_generator.state = state["np_random"]
    saved = state.get("wrappers")
    if saved is None:  # a checkpoint from before wrapper states: the time limit's steps only
        saved = [{"_elapsed_steps": state.get("elapsed_steps")} if hasattr(w, "_elapsed_steps") else {}
                 for w in _wrappers(env)]
    for wrapper, attrs in zip(_wrappers(env), saved, strict=True):
        for name, value in attrs.items():
            value = _decode(value)
            if name == "obs_queue":
                getattr(wrapper, name).clear()
                getattr(wrapper, name).extend(value)
            else:
                setattr(wrapper, name, value)
        if hasattr(wrapper, "_has_reset"):
            wrapper._has_reset = True
    if "minatar" in state:
        _set_minatar_state(inner.game, state["minatar"])


def get_env_state(envs) -> dict | None:
    if isinstance(envs, EnvPoolVectorEnv):  # first: as an rlgrad.envs class it passes _supported
        return None
    if isinstance(envs, SyncVectorEnv):
        if not all(_supported(e) for e in envs.envs):
            return None
        return {"kind": "sync", "envs": [_single_state(e) for e in envs.envs],
                "autoreset": _encode(envs._autoreset_envs)}
    if _supported(envs) and hasattr(envs.unwrapped, "np_random"):
        return {"kind": "vector", "env": _single_state(envs)}
    return None


def set_env_state(envs, state: dict | None) -> bool:
    """Restore a state from :func:`get_env_state`; False when there is none for this env."""
    if state is None:
        return False
    if state["kind"] == "sync" and isinstance(envs, SyncVectorEnv) and len(state["envs"]) == envs.num_envs:
        for env, env_state in zip(envs.envs, state["envs"], strict=True):
            _set_single_state(env, env_state)
        envs._autoreset_envs = _decode(state["autoreset"])
        return True
    if state["kind"] == "vector" and not isinstance(envs, (SyncVectorEnv, EnvPoolVectorEnv)):
        _set_single_state(envs, state["env"])
        return True
    return False
