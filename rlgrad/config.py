"""Typed config schemas and value checks.

Hydra composes ``configs/train.yaml``; :func:`load_config` then merges the result into these
dataclasses (unknown keys and wrong types fail here) and checks the values (ranges, choices).
Every failure is a :class:`ConfigError` with one line naming the key, the bad value and the fix.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException, ValidationError

from rlgrad.errors import ConfigError


@dataclass
class EnvConfig:
    name: str = "cartpole"  # short name used in the run directory
    id: str = "CartPole-v1"  # any registered gymnasium id
    num_envs: int = 16  # parallel copies stepped together (one batched forward per step)
    vectorization: str = "sync"  # sync | async | vector (the env's own numpy-vectorized version)
    max_episode_steps: int | None = None  # time limit; null keeps the env's registered limit
    solved: float | None = None  # return that counts as solving it (stop_return=solved)
    kwargs: dict[str, Any] = field(default_factory=dict)  # passed to gymnasium.make


@dataclass
class ModelConfig:
    name: str = "actor_critic"
    hidden: list[int] = field(default_factory=lambda: [64, 64])  # trunk layer widths
    activation: str = "tanh"  # tanh | relu | leaky_relu | elu | gelu
    critic: bool = True  # add a value head (actor-critic); false: policy only
    shared: bool = True  # actor and critic share the trunk; false: two separate networks
    critic_hidden: list[int] = field(default_factory=lambda: [64])  # the critic head's own layers
    critic_activation: str = "none"  # none | tanh (the book squashes V(s) with tanh)
    detach_critic: bool = False  # stop the critic's gradient at the shared trunk
    init: str = "orthogonal"  # orthogonal | default (torch's)
    log_std_init: float = 0.0  # Gaussian policies: initial log standard deviation


@dataclass
class AlgoConfig:
    name: str = "a2c"
    lr: float = 2e-3
    gamma: float = 0.99
    optimizer: str = "adam"  # adam | rmsprop
    max_grad_norm: float | None = 0.5  # null: no clipping


@dataclass
class ReinforceConfig(AlgoConfig):
    name: str = "reinforce"
    episodes_per_update: int = 1
    returns: str = "reward_to_go"  # reward_to_go | book
    normalize_returns: bool = False  # standardize G_t over the update's batch


@dataclass
class ActorCriticConfig(AlgoConfig):
    n_steps: int = 5  # steps per env between updates (1: fully online)
    gae_lambda: float = 0.95  # 1: plain n-step returns, 0: one-step TD
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    normalize_advantages: bool = False
    reward_scale: float = 0.1  # rewards are multiplied by it for learning (logged returns stay raw)


@dataclass
class DA2CConfig(ActorCriticConfig):
    name: str = "da2c"
    workers: int = 2
    mode: str = "sync"  # sync (all-reduce gradients) | async (shared model, Hogwild)


ALGO_SCHEMAS = {
    "reinforce": ReinforceConfig,
    "a2c": ActorCriticConfig,
    "nstep": ActorCriticConfig,
    "da2c": DA2CConfig,
}


@dataclass
class EvalConfig:
    every_steps: int = 5000  # env steps between evaluations (0: only at the end)
    episodes: int = 20
    deterministic: bool = True  # argmax / mean action; false samples like training


@dataclass
class CheckpointConfig:
    every_steps: int = 50_000  # env steps between periodic checkpoints (0: only at the end)
    keep: int = 3  # periodic step_<n>.pt files kept beside last.pt and best.pt


@dataclass
class TrainConfig:
    algo: Any = None  # one of ALGO_SCHEMAS, picked by algo.name
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    seed: int = 0
    total_steps: int = 200_000
    stop_return: Any = None  # a number, "solved" (env.solved) or null (never stop early)
    log_every_steps: int = 2000  # env steps between rows of metrics.csv
    torch_threads: int = 1  # small nets run fastest on one thread; also keeps sweeps from oversubscribing
    device: str = "cpu"  # cpu | cuda | auto
    resume: str | None = None  # a run directory to continue
    optimized_metric: str | None = None  # summary field returned to sweepers (Optuna)
    progress: str = "auto"  # auto (bar on a terminal, log lines otherwise) | bar | log | none


CHOICES = {
    "env.vectorization": ("sync", "async", "vector"),
    "model.activation": ("tanh", "relu", "leaky_relu", "elu", "gelu"),
    "model.critic_activation": ("none", "tanh"),
    "model.init": ("orthogonal", "default"),
    "algo.optimizer": ("adam", "rmsprop"),
    "algo.returns": ("reward_to_go", "book"),
    "algo.mode": ("sync", "async"),
    "device": ("cpu", "cuda", "auto"),
    "progress": ("auto", "bar", "log", "none"),
}

def register_schema() -> None:
    """The schema as the first entry of train.yaml's defaults list: every key exists (and is typed,
    algo aside) in the composed config, so any key can be overridden and ``--cfg job`` shows all."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="train_schema", node=TrainConfig)


register_schema()

SUMMARY_METRICS = ("best_eval_return", "final_eval_return", "solved_at_step", "env_steps", "wall_seconds")


def _one_line(exc: OmegaConfBaseException, prefix: str = "") -> str:
    """OmegaConf messages span lines (full_key, object_type): keep the first and name the key."""
    first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    key = getattr(exc, "full_key", None)
    return f"{prefix}{key}: {first}" if key else first


def known_keys() -> list[str]:
    """Every dotted config key of the schemas (any algorithm's), for suggestions."""
    import dataclasses

    def walk(schema: type, prefix: str) -> list[str]:
        keys = []
        for f in dataclasses.fields(schema):
            nested = f.default_factory if f.default_factory is not dataclasses.MISSING else None
            if nested is not None and dataclasses.is_dataclass(nested):
                keys += walk(nested, f"{prefix}{f.name}.")
            elif f.name != "algo":
                keys.append(prefix + f.name)
        return keys

    algo_keys = {k for schema in ALGO_SCHEMAS.values() for k in walk(schema, "algo.")}
    return walk(TrainConfig, "") + sorted(algo_keys)


def suggest_key(key: str) -> str:
    close = difflib.get_close_matches(key, known_keys(), n=2, cutoff=0.6)
    return f"did you mean {' or '.join(close)}?" if close else "see README.md for every key"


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


def load_config(cfg: DictConfig | dict) -> TrainConfig:
    """Validate a composed config and return it as typed dataclasses.

    >>> load_config({"algo": {"name": "a2c"}}).algo.n_steps
    5
    """
    raw = OmegaConf.create(cfg) if not isinstance(cfg, DictConfig) else cfg.copy()
    OmegaConf.set_struct(raw, False)
    raw.pop("hydra", None)
    algo_node = raw.pop("algo", None) or {"name": "a2c"}
    algo_name = algo_node.get("name", "a2c")
    if algo_name not in ALGO_SCHEMAS:
        raise ConfigError(f"unknown algo.name '{algo_name}': choose one of {', '.join(ALGO_SCHEMAS)}")
    merged = _merge(TrainConfig, raw, "")
    merged.algo = _merge(ALGO_SCHEMAS[algo_name], algo_node, "algo.")
    try:
        config: TrainConfig = OmegaConf.to_object(merged)
    except OmegaConfBaseException as exc:
        raise ConfigError(f"bad config: {_one_line(exc)}") from None
    check_values(config)
    return config


def _get(config: TrainConfig, dotted: str) -> Any:
    node: Any = config
    for part in dotted.split("."):
        node = getattr(node, part, None)
    return node


def check_values(config: TrainConfig) -> None:
    """Range and choice checks that types alone cannot express."""
    for key, allowed in CHOICES.items():
        value = _get(config, key)
        if value is not None:  # None: a key this algorithm does not have
            if value not in allowed:
                raise ConfigError(f"{key}={value!r} is not allowed: choose one of {', '.join(allowed)}")

    algo = config.algo

    def need(ok: bool, key: str, value: Any, rule: str) -> None:
        if not ok:
            raise ConfigError(f"{key}={value!r} is invalid: it must be {rule}")

    need(algo.lr > 0, "algo.lr", algo.lr, "> 0 (for example algo.lr=3e-4)")
    need(0 < algo.gamma <= 1, "algo.gamma", algo.gamma, "in (0, 1] (for example algo.gamma=0.99)")
    if algo.max_grad_norm is not None:
        need(algo.max_grad_norm > 0, "algo.max_grad_norm", algo.max_grad_norm, "> 0, or null for no clipping")
    if isinstance(algo, ReinforceConfig):
        need(algo.episodes_per_update >= 1, "algo.episodes_per_update", algo.episodes_per_update, ">= 1")
    if isinstance(algo, ActorCriticConfig):
        need(algo.n_steps >= 1, "algo.n_steps", algo.n_steps, ">= 1 (1 is fully online)")
        need(0 <= algo.gae_lambda <= 1, "algo.gae_lambda", algo.gae_lambda, "in [0, 1]")
        need(algo.value_coef >= 0, "algo.value_coef", algo.value_coef, ">= 0")
        need(algo.entropy_coef >= 0, "algo.entropy_coef", algo.entropy_coef, ">= 0")
        need(algo.reward_scale > 0, "algo.reward_scale", algo.reward_scale, "> 0")
    if isinstance(algo, DA2CConfig):
        need(algo.workers >= 1, "algo.workers", algo.workers, ">= 1")

    env = config.env
    need(env.num_envs >= 1, "env.num_envs", env.num_envs, ">= 1")
    if env.max_episode_steps is not None:
        need(env.max_episode_steps >= 1, "env.max_episode_steps", env.max_episode_steps, ">= 1 or null")
    model = config.model
    need(len(model.hidden) >= 1 and all(h >= 1 for h in model.hidden), "model.hidden", model.hidden,
         "a non-empty list of positive widths, for example model.hidden=[64,64]")
    need(all(h >= 1 for h in model.critic_hidden), "model.critic_hidden", model.critic_hidden,
         "a list of positive widths")
    need(config.total_steps >= 1, "total_steps", config.total_steps, ">= 1 (a budget in env steps)")
    need(config.seed >= 0, "seed", config.seed, ">= 0")
    need(config.log_every_steps >= 1, "log_every_steps", config.log_every_steps, ">= 1")
    need(config.torch_threads >= 1, "torch_threads", config.torch_threads, ">= 1")
    need(config.eval.every_steps >= 0, "eval.every_steps", config.eval.every_steps, ">= 0 (0: only at the end)")
    need(config.eval.episodes >= 1, "eval.episodes", config.eval.episodes, ">= 1")
    need(config.checkpoint.every_steps >= 0, "checkpoint.every_steps", config.checkpoint.every_steps,
         ">= 0 (0: only at the end)")
    need(config.checkpoint.keep >= 0, "checkpoint.keep", config.checkpoint.keep, ">= 0")
    resolve_stop_return(config)
    if config.optimized_metric is not None and config.optimized_metric not in SUMMARY_METRICS:
        raise ConfigError(
            f"optimized_metric={config.optimized_metric!r} is not a summary metric: "
            f"choose one of {', '.join(SUMMARY_METRICS)}"
        )


def resolve_stop_return(config: TrainConfig) -> float | None:
    """``stop_return``: null (never stop early), a number, or ``solved`` (the env's threshold)."""
    value = config.stop_return
    if value is None:
        return None
    if value == "solved":
        if config.env.solved is None:
            raise ConfigError(
                f"stop_return=solved but env '{config.env.name}' has no env.solved threshold: "
                "set env.solved=<return> or give stop_return a number"
            )
        return float(config.env.solved)
    if isinstance(value, bool):
        raise ConfigError(f"stop_return={value!r} is invalid: give a number, 'solved' or null")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"stop_return={value!r} is invalid: give a number, 'solved' or null") from None


def to_container(config: TrainConfig) -> dict:
    """Plain dict (str, int, float, list, dict, None): what checkpoints and summaries store."""
    return OmegaConf.to_container(OmegaConf.structured(config), resolve=True)
