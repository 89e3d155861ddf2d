"""Env ids as rlgrad takes them: looked up (with the packages that register them imported first),
gymnasium's ``module:id`` split, short names, and ``env.wrappers`` resolved to gymnasium's classes.

Everything here fails with a one-line :class:`~rlgrad.errors.ConfigError`: the config layer calls it
while it validates, the env builders when they make envs.
"""

from __future__ import annotations

import difflib
import importlib
import re
import sys
from collections.abc import Sequence
from typing import Any

from rlgrad.config.schema import EnvConfig
from rlgrad.errors import ConfigError

# Solved returns for ids whose gymnasium spec has no reward_threshold.
SOLVED_RETURNS = {"Pendulum-v1": -200.0}


def env_spec(env_id: str, imports: Sequence[str] = ()):
    """The gymnasium spec of a registered id, after importing ``imports`` (the packages that
    register ids of their own) and, for ``module:id``, the module; or a ConfigError saying what
    registers nothing, or suggesting the closest registered names."""
    import gymnasium as gym

    import_env_modules(imports)
    module, name = split_env_id(env_id)
    if module:
        import_env_modules([module], key=f"env.id={env_id}")
    try:
        return gym.spec(name)
    except gym.error.Error:
        raise ConfigError(f"unknown env.id '{name}': {_unknown_env_hint(name, [*imports, *([module] if module else [])])}") \
            from None


def _unknown_env_hint(env_id: str, imported: list[str]) -> str:
    import gymnasium as gym

    namespace = env_id.split("/", 1)[0] if "/" in env_id else None
    if imported:
        return f"{' and '.join(imported)} imported, and none of them registers it (gymnasium.register(id='{env_id}', ...))"
    if namespace and not any(str(known).startswith(f"{namespace}/") for known in gym.registry):
        return (f"nothing registers the namespace '{namespace}': name the package that registers it in "
                f"env.imports=[<package>], or write env.id=<package>:{env_id}")
    close = difflib.get_close_matches(env_id, list(gym.registry), n=3, cutoff=0.5)
    if close:
        return f"did you mean {', '.join(close)}?"
    return ("see gymnasium.pprint_registry() for the ids; an env of your own: env.imports=[<package that registers it>]")


def split_env_id(env_id: str) -> tuple[str | None, str]:
    """gymnasium's ``module:id`` -> (module, id); a plain id -> (None, id)."""
    module, colon, name = str(env_id).partition(":")
    return (module, name) if colon else (None, str(env_id))


def import_env_modules(modules: Sequence[str], key: str = "env.imports") -> None:
    """Import the modules that register envs (each once: an imported module is not run again).
    A module that cannot be imported is a one-line ConfigError naming it and ``key``."""
    for module in modules:
        if module in sys.modules:
            continue
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name is not None and (module == exc.name or module.startswith(f"{exc.name}.")):
                raise ConfigError(f"{key}: no module named '{module}': install the package that has it, or add "
                                  "the folder holding it to PYTHONPATH") from None
            raise ConfigError(f"{key}: importing '{module}' failed: {exc}") from None
        except ConfigError:  # a module of rlgrad's saying what it needs (rlgrad.envs.minatar: its extra)
            raise
        except Exception as exc:  # noqa: BLE001 - the module's own code raised: the user's to fix
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise ConfigError(f"{key}: importing '{module}' failed: {type(exc).__name__}"
                              f"{': ' + first if first else ''}") from None


def env_slug(env_id: str) -> str:
    """The short name of an env id: ``CartPole-v1`` -> ``cartpole``, ``rlgrad/Gridworld-v0`` -> ``gridworld``,
    ``myenvs:myenvs/Corridor-v0`` -> ``corridor``."""
    base = split_env_id(env_id)[1].rsplit("/", 1)[-1]
    return re.sub(r"-v\d+$", "", base).lower() or "env"



def env_wrappers(env: EnvConfig) -> list[tuple[type, dict]]:
    """``env.wrappers`` as (wrapper class, kwargs), checked: rlgrad's own wrappers
    (:mod:`rlgrad.envs.wrappers`, ``MaskVelocity``) first, then gymnasium's; an unknown name or a
    malformed entry is a one-line ConfigError with the closest names."""
    if not env.wrappers:
        return []
    import gymnasium.wrappers

    from rlgrad.envs.wrappers import WRAPPERS

    known = [*WRAPPERS, *(name for name in gymnasium.wrappers.__all__ if name[0].isupper() and name not in WRAPPERS)]
    out = []
    kwargs: dict[str, Any]
    for entry in env.wrappers:
        if isinstance(entry, str):
            name, kwargs = entry, {}
        elif isinstance(entry, dict) and len(entry) == 1 and isinstance(next(iter(entry.values())) or {}, dict):
            name, kwargs = next(iter(entry.items()))
            kwargs = dict(kwargs or {})
        else:
            raise ConfigError(f"env.wrappers entry {entry!r} is invalid: give a wrapper name (FlattenObservation) "
                              "or {Name: {kwarg: value}}, for example 'env.wrappers=[{ClipReward:{max_reward:1}}]'")
        if name not in known:
            close = difflib.get_close_matches(str(name), known, n=3, cutoff=0.5)
            hint = (f"did you mean {', '.join(close)}?" if close
                    else f"choose from rlgrad's and gymnasium.wrappers: {', '.join(known)}")
            raise ConfigError(f"unknown env.wrappers entry '{name}': {hint}")
        out.append((WRAPPERS[name] if name in WRAPPERS else getattr(gymnasium.wrappers, name), kwargs))
    return out
