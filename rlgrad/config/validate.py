"""Validation: a composed config merged into the typed schemas, its values checked, and what to
say about a key that does not exist.

- :func:`load_config` validates a composed config (or a plain mapping, completed from the packaged
  configs exactly as the CLI would complete it) into typed dataclasses; :func:`validate` takes a
  complete one.
- Every failure is a :class:`ConfigError` with one line naming the key, the bad value and the fix.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Mapping
from typing import Any, cast

from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException, ValidationError

from rlgrad.algos import ALGORITHMS
from rlgrad.config.compose import compose_config, group_options
from rlgrad.config.schema import GROUP_KEYS, GROUPS, SUMMARY_METRICS, TrainConfig, need, schema_keys
from rlgrad.envs.spec import SOLVED_RETURNS, env_slug, env_spec, env_wrappers, import_env_modules, split_env_id
from rlgrad.errors import ConfigError


def _is_complete(node: DictConfig) -> bool:
    """Composed configs (and the configs saved in runs) have every section of the schema (a run
    saved before a top-level key existed lacks only that key, which gets its default)."""
    sections = [f.name for f in dataclasses.fields(TrainConfig)
                if f.name == "algo" or dataclasses.is_dataclass(f.default_factory)]
    return all(name in node for name in sections)


def _choices_of(node: DictConfig) -> list[str]:
    """``group=option`` for each group a plain mapping names (``{"algo": {"name": "nstep"}}``)."""
    choices = []
    for group, key in GROUP_KEYS.items():
        value = OmegaConf.select(node, f"{group}.{key}", default=None)
        if value is None:
            continue
        if str(value) not in group_options(group):
            raise ConfigError(f"unknown {group} '{value}': choose one of {', '.join(group_options(group))}")
        choices.append(f"{group}={value}")
    return choices


def load_config(cfg: DictConfig | Mapping | None = None, *, look_up_env: bool = True) -> TrainConfig:
    """Validate a config and return it as typed dataclasses.

    A complete config (composed by Hydra, or saved in a run) is validated as it is. A partial
    mapping is a set of choices and values: the group options it names (``algo.name``,
    ``env.name``, ``model.name``, ``parallel.mode``) are composed from the packaged configs, and
    its values override the result, so it gives exactly the config of the same ``rlgrad train``
    command. ``look_up_env``: see :func:`validate`.

    >>> load_config({"algo": {"name": "a2c"}}).algo.optimizer
    'rmsprop'
    """
    node = OmegaConf.create(dict(cfg or {})) if not isinstance(cfg, DictConfig) else cfg
    if not _is_complete(node):
        base = compose_config(*_choices_of(node))
        OmegaConf.set_struct(base, False)
        node = cast(DictConfig, OmegaConf.merge(base, node))  # a DictConfig merged into: a DictConfig
    return validate(node, look_up_env=look_up_env)


def validate(cfg: DictConfig, *, look_up_env: bool = True) -> TrainConfig:
    """Merge a complete config into the schemas (unknown keys and wrong types fail) and check values.

    The values derived from the env (``env.name``, ``env.solved``; ``module:id`` split into
    ``env.imports`` and the id) are filled in before the config's interpolations resolve, so
    ``wandb.group=${algo.name}-${env.name}`` sees what the run records. ``look_up_env=False``
    (``rlgrad export``, which needs no env) imports nothing and looks no id up: a run's saved config
    already holds what the id gives."""
    raw = cfg.copy()
    OmegaConf.set_struct(raw, False)
    raw.pop("hydra", None)
    _fill_env(raw, look_up_env)
    try:  # plain containers: merged into the schemas, an unknown key (even one added with +) fails
        raw = cast(DictConfig, OmegaConf.create(OmegaConf.to_container(raw, resolve=True)))  # of a dict: a DictConfig
    except OmegaConfBaseException as exc:
        raise ConfigError(f"bad config: {_one_line(exc)}") from None
    algo_node = raw.pop("algo", None) or {}
    algo_name = algo_node.get("name")
    if algo_name not in ALGORITHMS:
        raise ConfigError(f"unknown algo '{algo_name}': choose one of {', '.join(sorted(ALGORITHMS))}")
    merged = _merge(TrainConfig, raw, "")
    merged.algo = _merge(ALGORITHMS[algo_name].config, algo_node, "algo.")
    try:
        config = cast(TrainConfig, OmegaConf.to_object(merged))  # of a structured config: its dataclass
    except OmegaConfBaseException as exc:
        raise ConfigError(f"bad config: {_one_line(exc)}") from None
    config.algo.settle(config)
    env_wrappers(config.env)
    check_values(config)
    return config


def _fill_env(raw: DictConfig, look_up: bool) -> None:
    """The env's derived values, written into the (unresolved) config where it leaves them null:
    ``env.id=module:id`` becomes ``env.imports=[..., module]`` and ``env.id=id``; the imports are
    imported (they register the id); name and solved return follow the id, so
    ``env.id=LunarLander-v3`` is LunarLander's run. Wrong types are left to the schema to report."""
    if not isinstance(raw.get("env"), DictConfig):
        return
    try:
        env_id = OmegaConf.select(raw, "env.id", throw_on_missing=False)
        imports = OmegaConf.select(raw, "env.imports", default=[])
        imports = list(cast(list, OmegaConf.to_container(imports, resolve=True))) if isinstance(imports, ListConfig) else imports
        name = OmegaConf.select(raw, "env.name")
        solved = OmegaConf.select(raw, "env.solved")
    except OmegaConfBaseException as exc:
        raise ConfigError(f"bad config: {_one_line(exc)}") from None
    if not isinstance(env_id, str):
        return
    if not isinstance(imports, list) or not all(isinstance(m, str) and m for m in imports):
        raise ConfigError(f"env.imports={imports!r} is invalid: give a list of module names, for example "
                          "env.imports=[myenvs]")
    module, env_id = split_env_id(env_id)
    if module is not None:
        if not module or not env_id:
            raise ConfigError(f"env.id={module}:{env_id} is invalid: write module:id, for example "
                              "env.id=myenvs:myenvs/Corridor-v0")
        raw.env.id = env_id
        if look_up:
            import_env_modules(imports)
            import_env_modules([module], key=f"env.id={module}:{env_id}")
        if module not in imports:
            imports = [*imports, module]
        raw.env.imports = imports
    if name is None:
        raw.env.name = env_slug(env_id)
    if look_up:
        spec = env_spec(env_id, imports)
        if solved is None:
            raw.env.solved = spec.reward_threshold if spec.reward_threshold is not None else SOLVED_RETURNS.get(env_id)


def _one_line(exc: OmegaConfBaseException, prefix: str = "") -> str:
    """OmegaConf messages span lines (full_key, object_type): keep the first and name the key."""
    first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    key = getattr(exc, "full_key", None)
    return f"{prefix}{key}: {first}" if key else first


def suggest_key(key: str, value: str | None = None, overrides: list[str] | tuple = ()) -> str:
    """What to say about an unknown ``key``: a config group it is close to (``alg=a2c`` ->
    ``algo=a2c``), the algorithm that has it (``algo.episodes_per_update`` is REINFORCE's), or
    the closest keys of the config these ``overrides`` compose (never a key it does not have)."""
    if "." not in key:
        close_groups = difflib.get_close_matches(key, GROUPS, n=1, cutoff=0.6)
        if close_groups:
            return f"did you mean the config group {close_groups[0]}={value if value is not None else '...'}?"
    try:
        composed = compose_config(*overrides)
        algo_name = str(composed.algo.name)
        keys = schema_keys(TrainConfig) + [f"algo.{k}" for k in composed.algo]
    except Exception:  # noqa: BLE001 - the other overrides may be broken too: fall back on the schemas
        algo_name, keys = None, schema_keys(TrainConfig)
    def owners(name: str) -> list[str]:
        return [algo for algo, spec in ALGORITHMS.items() if name in {f.name for f in dataclasses.fields(spec.config)}]

    if key.startswith("algo.") and algo_name is not None and owners(key[len("algo."):]):
        found = owners(key[len("algo."):])
        return f"{key} is a key of {' and '.join(f'algo={o}' for o in found)}, not of algo={algo_name}: add algo={found[0]}"
    close = difflib.get_close_matches(key, keys, n=2, cutoff=0.75)
    if not close and key.startswith("algo.") and algo_name is not None:  # a typo of another algorithm's key
        other = difflib.get_close_matches(key, [f"algo.{f.name}" for schema in {spec.config for spec in ALGORITHMS.values()}
                                                for f in dataclasses.fields(schema)], n=1, cutoff=0.75)
        if other:
            found = owners(other[0][len("algo."):])
            return f"did you mean {other[0]}? it is a key of algo={found[0]}, not of algo={algo_name}"
    close = close or difflib.get_close_matches(key, keys, n=2, cutoff=0.6)
    return f"did you mean {' or '.join(close)}?" if close else "rlgrad train --help lists every key"


def _merge(schema: type, node: Any, prefix: str) -> Any:
    base = OmegaConf.structured(schema)
    try:
        return OmegaConf.merge(base, node)
    except ConfigKeyError as exc:
        key = str(getattr(exc, "key", "") or "")
        valid = [k for k in base.keys()]
        close = difflib.get_close_matches(key, valid, n=1)
        hint = f"did you mean '{prefix}{close[0]}'?" if close else f"valid keys: {', '.join(valid)}"
        raise ConfigError(f"unknown config key '{prefix}{key}': {hint}") from None
    except ValidationError as exc:
        raise ConfigError(f"wrong type for {_one_line(exc, prefix)}") from None


# ---- values ------------------------------------------------------------------------------------
def check_choices(section: Any, prefix: str) -> None:
    """Every key with named values (its schema field's ``choices``) holds one of them; None is a
    key left to a library's default (wandb.mode) or an alias not used (algo.mode)."""
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        if dataclasses.is_dataclass(value):
            check_choices(value, f"{prefix}{f.name}.")
        elif f.metadata.get("choices") and value is not None and value not in f.metadata["choices"]:
            if f.name == "optimized_metric":
                raise ConfigError(f"optimized_metric={value!r} is not a summary metric: "
                                  f"choose one of {', '.join(SUMMARY_METRICS)}")
            raise ConfigError(f"{prefix}{f.name}={value!r} is not allowed: choose one of "
                              f"{', '.join(f.metadata['choices'])}")


def check_values(config: TrainConfig) -> None:
    """Choice and range checks that types alone cannot express: the algorithm's own first."""
    check_choices(config.algo, "algo.")
    check_choices(config, "")
    config.algo.check(config)
    config.model.check()
    spec = ALGORITHMS[config.algo.name]
    parallel = config.parallel
    if parallel.mode not in spec.layouts:
        raise ConfigError(f"algo={config.algo.name} with parallel={parallel.mode}: {spec.async_refusal or 'not supported'}")
    need(parallel.workers >= 1, "parallel.workers", parallel.workers, ">= 1")
    if config.model.recurrent != "none" and not spec.recurrent:
        able = [name for name, other in ALGORITHMS.items() if other.recurrent]
        raise ConfigError(f"model.recurrent={config.model.recurrent} needs an algorithm that replays n-step rollouts as "
                          f"sequences, and algo={config.algo.name} does not: use algo={', '.join(able[:-1])} or "
                          f"{able[-1]}, or model.recurrent=none")
    if parallel.mode == "none" and parallel.workers != 1:
        raise ConfigError(f"parallel.workers={parallel.workers} needs a parallel layout: "
                          f"add parallel=sync or parallel=async")
    if parallel.mode == "async" and parallel.lr_scaling != "none":
        raise ConfigError(f"parallel.lr_scaling={parallel.lr_scaling} scales the rate of averaged gradients (parallel=sync); "
                          f"async workers each apply their own: drop it or use parallel.lr_scaling=none")

    env = config.env
    need(env.num_envs >= 1, "env.num_envs", env.num_envs, ">= 1")
    env.atari.check()
    if env.max_episode_steps is not None:
        need(env.max_episode_steps >= 1, "env.max_episode_steps", env.max_episode_steps, ">= 1 or null")
    need(config.total_steps >= 1, "total_steps", config.total_steps, ">= 1 (a budget in env steps)")
    if config.total_episodes is not None:
        need(config.total_episodes >= 1, "total_episodes", config.total_episodes,
             ">= 1 (a budget in training episodes, for example total_episodes=500), or null for none")
    need(config.seed >= 0, "seed", config.seed, ">= 0")
    need(config.trial_seeds >= 1, "trial_seeds", config.trial_seeds, ">= 1 (seeds each sweep job runs)")
    if config.trial_seeds > 1 and config.resume:
        raise ConfigError(f"resume= continues one run, not a trial of trial_seeds={config.trial_seeds}: "
                          "resume each of its seed_<s> directories")
    need(config.log_every_steps >= 1, "log_every_steps", config.log_every_steps, ">= 1")
    need(config.torch_threads >= 0, "torch_threads", config.torch_threads, ">= 1, or 0 for the machine's cores")
    need(config.eval.every_steps >= 0, "eval.every_steps", config.eval.every_steps, ">= 0 (0: only at the end)")
    need(config.eval.episodes >= 1, "eval.episodes", config.eval.episodes, ">= 1")
    need(config.checkpoint.every_steps >= 0, "checkpoint.every_steps", config.checkpoint.every_steps,
         ">= 0 (0: only at the end)")
    need(config.checkpoint.keep >= 0, "checkpoint.keep", config.checkpoint.keep, ">= 0")
    resolve_stop_return(config)


def resolve_stop_return(config: TrainConfig) -> float | None:
    """``stop_return``: null (never stop early), a number, or ``solved`` (the env's threshold)."""
    value = config.stop_return
    if value is None:
        return None
    if value == "solved":
        if config.env.solved is None:
            raise ConfigError(
                f"stop_return=solved but env.id={config.env.id} has no known solved return (its gymnasium spec "
                "has no reward_threshold): set env.solved=<return> or give stop_return a number"
            )
        return float(config.env.solved)
    if isinstance(value, bool):
        raise ConfigError(f"stop_return={value!r} is invalid: give a number, 'solved' or null")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"stop_return={value!r} is invalid: give a number, 'solved' or null") from None
