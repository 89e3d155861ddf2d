"""Typed config schemas, the one source of defaults, and value checks.

The dataclasses below hold the default of every key (one comment per field says what it means).
A YAML option file under ``rlgrad/configs/`` (``algo/nstep.yaml``, ``env/acrobot.yaml``...) states
only what choosing that option changes. Hydra composes ``train.yaml``'s defaults list; the schema
is its first entry, so every key exists in the composed config and can be overridden.

- :func:`compose_config` composes the packaged configs with Hydra overrides, as ``rlgrad train``
  does; :func:`load_config` validates the result (or a plain mapping, completed from the packaged
  configs exactly as the CLI would complete it) into typed dataclasses.
- Every failure is a :class:`ConfigError` with one line naming the key, the bad value and the fix.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException, ValidationError

from rlgrad.errors import ConfigError

CONFIG_DIR = Path(__file__).resolve().parent / "configs"


@dataclass
class EnvConfig:
    # any registered gymnasium id (an env option sets it); module:id imports the module first, as
    # gymnasium.make does (recorded as env.imports=[module] and the id)
    id: str = MISSING
    # modules imported before env.id is looked up: packages that register envs of their own (rl-zoo's
    # --gym-packages); recorded in the run's config, so rlgrad eval and resume= import them again
    imports: list[str] = field(default_factory=list)
    name: str | None = None  # short name in the run directory's path; null: from the id (CartPole-v1: cartpole)
    num_envs: int = 16  # parallel copies stepped together (one batched forward per step)
    # auto (recorded as what it picked) | vector (the env's own numpy-vectorized version) | envpool
    # (C++ batched envs, the fast extra) | sync (one process) | async (a process per env)
    vectorization: str = "auto"
    max_episode_steps: int | None = None  # time limit; null keeps the env's registered limit
    # The return that counts as solving it (stop_return=solved); null: the gymnasium spec's
    # reward_threshold, or rlgrad's own for ids whose spec has none (SOLVED_RETURNS).
    solved: float | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)  # passed to gymnasium.make
    # gymnasium wrappers applied to each env copy, in order: names (FlattenObservation) or
    # {name: {kwarg: value}} (ClipReward: {min_reward: -1, max_reward: 1}); rlgrad eval applies them too
    wrappers: list[Any] = field(default_factory=list)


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
    log_std_init: float = 0.0  # Gaussian policies: initial log standard deviation (with sde: of each noise weight)
    # Box actions: generalized state-dependent exploration (gSDE): the noise is features @ W, W drawn
    # per env at each rollout and held through it (SB3's use_sde with sde_sample_freq=-1).
    sde: bool = False
    # Standardize observations with running statistics kept inside the policy (saved with the
    # weights, frozen in evaluation, folded into exports), clipped to +-obs_clip.
    normalize_obs: bool = False
    obs_clip: float = 10.0


@dataclass
class AlgoConfig:
    name: str = MISSING  # reinforce | a2c | nstep | da2c
    lr: float = 2e-3
    lr_schedule: str = "constant"  # constant | linear (from lr down to 0 at total_steps: the zoo's lin_<lr>)
    gamma: float = 0.99
    optimizer: str = "rmsprop"  # adam | rmsprop (alpha 0.99, eps 1e-5: Stable-Baselines3's A2C)
    max_grad_norm: float | None = 0.5  # null: no clipping


@dataclass
class ReinforceConfig(AlgoConfig):
    # The book's CartPole settings.
    lr: float = 0.0009
    optimizer: str = "adam"
    max_grad_norm: float | None = None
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
    # Divide rewards (for learning) by the running std of the discounted return, clipped to
    # +-reward_clip: SB3's VecNormalize(norm_reward=True). The statistics live in the policy.
    normalize_reward: bool = False
    reward_clip: float = 10.0


@dataclass
class DA2CConfig(ActorCriticConfig):
    """``algo=da2c``: A2C with a parallel layout. ``algo.workers`` / ``algo.mode`` are the first
    version's names of ``parallel.workers`` / ``parallel.mode``, kept so its commands still work."""

    workers: int | None = None  # alias of parallel.workers
    mode: str | None = None  # alias of parallel.mode


ALGO_SCHEMAS = {
    "reinforce": ReinforceConfig,
    "a2c": ActorCriticConfig,
    "nstep": ActorCriticConfig,
    "da2c": DA2CConfig,
}


# The algorithm schemas as the algo option files name them (configs/algo/*.yaml).
ALGO_SCHEMA_NODES = {"reinforce": ReinforceConfig, "actor_critic": ActorCriticConfig, "da2c": DA2CConfig}


@dataclass
class ParallelConfig:
    mode: str = "none"  # none (one process) | sync (averaged gradients) | async (Hogwild, shared model)
    workers: int = 1  # learning processes, each with env.num_envs envs; torchrun's world size wins
    # How this machine's workers start: auto (fork for CPU workers on Linux: they inherit the
    # imported torch instead of importing it again, about a second; spawn otherwise) | fork | spawn
    start_method: str = "auto"
    # Sync runs average the gradients of W times the samples: algo.lr is multiplied by sqrt(W)
    # (the square-root rule for adaptive optimizers; parallel=sync sets it), W (linear) or 1 (none).
    lr_scaling: str = "none"


@dataclass
class LoggerConfig:
    # Each is switched on by choosing it: logger=[csv,tensorboard] (the default), logger=[csv,mlflow].
    csv: bool = False  # metrics.csv, eval.csv, episodes.csv
    tensorboard: bool = False  # tb/
    mlflow: bool = False  # an MLflow run (the mlflow extra); settings under mlflow.*
    wandb: bool = False  # a Weights & Biases run (the wandb extra); settings under wandb.*
    strict: bool = False  # a tracker that fails stops the run (default: one warning, the other sinks go on)


@dataclass
class MlflowConfig:
    # Each key's null lets MLflow decide: its own variables (MLFLOW_TRACKING_URI, MLFLOW_EXPERIMENT_NAME),
    # else its defaults (tracking URI: mlflow's default store; experiment: rlgrad). A value here wins.
    tracking_uri: str | None = None
    experiment: str | None = None


@dataclass
class WandbConfig:
    # Each key's null lets W&B decide: its own variables (WANDB_PROJECT, WANDB_ENTITY, WANDB_MODE,
    # WANDB_DIR), else its defaults (project: rlgrad; files: under the run directory). A value here wins.
    project: str | None = None
    entity: str | None = None  # a team or user
    group: str | None = None  # W&B's run group (a sweep, a set of seeds)
    tags: list[str] = field(default_factory=list)
    mode: str | None = None  # online | offline (files kept, synced later with wandb sync) | disabled
    dir: str | None = None  # where W&B writes its files (a wandb/ folder in it)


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
    parallel: ParallelConfig = field(default_factory=ParallelConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    mlflow: MlflowConfig = field(default_factory=MlflowConfig)
    wandb: WandbConfig = field(default_factory=WandbConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    seed: int = 0  # seeds python, numpy, torch and the envs (0 is a valid seed)
    total_steps: int = 500_000  # budget in env steps (all workers together)
    total_episodes: int | None = None  # budget in training episodes (all workers together); null: none
    stop_return: Any = None  # a number, "solved" (env.solved) or null (never stop early)
    log_every_steps: int = 2000  # env steps between rows of metrics.csv
    torch_threads: int = 1  # small nets run fastest on one thread; also keeps sweeps from oversubscribing
    device: str = "cpu"  # cpu | cuda | auto
    resume: str | None = None  # a run directory to continue
    # resume= of a run whose envs could not be saved (envpool, Box2D): continue with new episodes
    # instead of refusing (the resumed run then differs from an uninterrupted one)
    resume_new_episodes: bool = False
    # train into a directory that already holds a run, replacing it (that run's files are removed
    # first); false: refused, naming the run and resume= to continue it
    overwrite: bool = False
    optimized_metric: str | None = None  # summary field returned to sweepers (Optuna)
    # Seeds per job: trial_seeds=N runs seeds seed..seed+N-1 (each a run directory seed_<s>/ in the
    # job's directory) and returns their trial_aggregate (mean | iqm | min) of optimized_metric.
    trial_seeds: int = 1
    trial_aggregate: str = "mean"
    progress: str = "auto"  # auto (bar on a terminal, log lines otherwise) | bar | log | none


CHOICES = {
    "algo.mode": ("none", "sync", "async"),  # algo=da2c's alias of parallel.mode: named as the user wrote it
    "env.vectorization": ("auto", "vector", "envpool", "sync", "async"),
    "model.activation": ("tanh", "relu", "leaky_relu", "elu", "gelu"),
    "model.critic_activation": ("none", "tanh"),
    "model.init": ("orthogonal", "default"),
    "algo.optimizer": ("adam", "rmsprop"),
    "algo.lr_schedule": ("constant", "linear"),
    "algo.returns": ("reward_to_go", "book"),
    "parallel.mode": ("none", "sync", "async"),
    "parallel.start_method": ("auto", "fork", "spawn"),
    "parallel.lr_scaling": ("none", "sqrt", "linear"),
    "wandb.mode": ("online", "offline", "disabled"),  # null: WANDB_MODE
    "trial_aggregate": ("mean", "iqm", "min"),
    "device": ("cpu", "cuda", "auto"),
    "progress": ("auto", "bar", "log", "none"),
}
SUMMARY_METRICS = ("best_eval_return", "final_eval_return", "solved_at_step", "env_steps", "wall_seconds")
# Solved returns for ids whose gymnasium spec has no reward_threshold.
SOLVED_RETURNS = {"Pendulum-v1": -200.0}
# Config groups whose option a plain mapping names through one of its keys (load_config).
GROUP_KEYS = {"algo": "name", "env": "name", "model": "name", "parallel": "mode"}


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
        except Exception as exc:  # noqa: BLE001 - the module's own code raised: the user's to fix
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise ConfigError(f"{key}: importing '{module}' failed: {type(exc).__name__}"
                              f"{': ' + first if first else ''}") from None


def env_slug(env_id: str) -> str:
    """The short name of an env id: ``CartPole-v1`` -> ``cartpole``, ``rlgrad/Gridworld-v0`` -> ``gridworld``,
    ``myenvs:myenvs/Corridor-v0`` -> ``corridor``."""
    base = split_env_id(env_id)[1].rsplit("/", 1)[-1]
    return re.sub(r"-v\d+$", "", base).lower() or "env"


OPEN_KEYS = ("env.kwargs", "env.wrappers")  # mappings of the user's own keys (see register_schema)


def _output_subdir(run_dir: str, overwrite: bool) -> str | None:
    """Where Hydra writes a job's ``.hydra/`` files: nowhere in a directory that holds a run the job
    is about to refuse (``overwrite=false``), so the refused command leaves that run as it was."""
    from rlgrad.rundir import holds_run

    return ".hydra" if overwrite or not holds_run(run_dir) else None


def register_schema() -> None:
    """The schema as the first entry of train.yaml's defaults list, and each algorithm's schema as
    the first entry of its option file (``/schema/algo/<kind>@algo``): every key exists, typed, in
    the composed config, so any key can be overridden and ``--cfg job`` shows all.

    The keys whose values are mappings of the user's own keys (``env.kwargs``, the kwargs of
    ``env.wrappers`` entries) are open: ``env.kwargs.continuous=true`` adds a key there as Hydra's
    ``+env.kwargs.continuous=true`` would, and sets it where an option file already has it."""
    from hydra.core.config_store import ConfigStore

    store = ConfigStore.instance()
    schema = OmegaConf.structured(TrainConfig)
    for key in OPEN_KEYS:
        OmegaConf.set_struct(OmegaConf.select(schema, key), False)
    store.store(name="train_schema", node=schema)
    if not OmegaConf.has_resolver("rlgrad.env_name"):  # the run directory's name: hydra.run.dir
        OmegaConf.register_new_resolver("rlgrad.env_name", lambda name, env_id: name or env_slug(env_id))
    if not OmegaConf.has_resolver("rlgrad.config_groups"):  # rlgrad train --help: hydra.help.template
        OmegaConf.register_new_resolver("rlgrad.config_groups", lambda: config_groups_help())
    if not OmegaConf.has_resolver("rlgrad.output_subdir"):  # hydra.output_subdir
        OmegaConf.register_new_resolver("rlgrad.output_subdir", _output_subdir)
    for name, schema in ALGO_SCHEMA_NODES.items():
        store.store(group="schema/algo", name=name, node=schema)


register_schema()


# ---- composition -------------------------------------------------------------------------------
def group_options(group: str) -> list[str]:
    """The options of a config group: the YAML files in its directory."""
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


def config_groups_help() -> str:
    """``group: option, option, ...`` per line for the groups a user chooses from (:data:`GROUPS`):
    ``rlgrad train --help`` lists these, not the internal ones (``schema/algo``, the ``tuned``
    files that the algo and env options pick by themselves)."""
    return "\n".join(f"{group}: {', '.join(group_options(group))}" for group in sorted(GROUPS))


def compose_config(*overrides: str) -> DictConfig:
    """The packaged ``train.yaml`` composed with Hydra overrides, as ``rlgrad train`` composes it.

    >>> compose_config("algo=nstep").algo.n_steps
    10
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():  # inside a Hydra app or another compose
        from hydra import compose as compose_now

        return compose_now(config_name="train", overrides=list(overrides))
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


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
    if algo_name not in ALGO_SCHEMAS:
        raise ConfigError(f"unknown algo '{algo_name}': choose one of {', '.join(ALGO_SCHEMAS)}")
    merged = _merge(TrainConfig, raw, "")
    merged.algo = _merge(ALGO_SCHEMAS[algo_name], algo_node, "algo.")
    try:
        config = cast(TrainConfig, OmegaConf.to_object(merged))  # of a structured config: its dataclass
    except OmegaConfBaseException as exc:
        raise ConfigError(f"bad config: {_one_line(exc)}") from None
    _apply_da2c_aliases(config)
    env_wrappers(config.env)
    check_values(config)
    return config


def env_wrappers(env: EnvConfig) -> list[tuple[type, dict]]:
    """``env.wrappers`` as (gymnasium wrapper class, kwargs), checked: an unknown name or a
    malformed entry is a one-line ConfigError with the closest names."""
    if not env.wrappers:
        return []
    import gymnasium.wrappers

    known = [name for name in gymnasium.wrappers.__all__ if name[0].isupper()]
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
            hint = f"did you mean {', '.join(close)}?" if close else f"choose from gymnasium.wrappers: {', '.join(known)}"
            raise ConfigError(f"unknown env.wrappers entry '{name}': {hint}")
        out.append((getattr(gymnasium.wrappers, name), kwargs))
    return out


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


def _apply_da2c_aliases(config: TrainConfig) -> None:
    algo = config.algo
    if isinstance(algo, DA2CConfig):
        if algo.workers is not None and algo.workers < 1:
            raise ConfigError(f"algo.workers={algo.workers} is invalid: it must be >= 1 (for example algo.workers=2)")
        if algo.workers is not None:
            config.parallel.workers = algo.workers
        if algo.mode is not None and algo.mode != config.parallel.mode:
            config.parallel.mode = algo.mode
            if algo.mode != "sync":  # the layout's own setting, as parallel=async would have brought it
                config.parallel.lr_scaling = "none"
        algo.workers, algo.mode = config.parallel.workers, config.parallel.mode


def _one_line(exc: OmegaConfBaseException, prefix: str = "") -> str:
    """OmegaConf messages span lines (full_key, object_type): keep the first and name the key."""
    first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    key = getattr(exc, "full_key", None)
    return f"{prefix}{key}: {first}" if key else first


def schema_keys(schema: type, prefix: str = "") -> list[str]:
    """Every dotted key of a schema dataclass (nested dataclasses walked; ``algo`` left out)."""
    keys = []
    for f in dataclasses.fields(schema):
        nested = f.default_factory if f.default_factory is not dataclasses.MISSING else None
        if nested is not None and dataclasses.is_dataclass(nested):
            keys += schema_keys(nested, f"{prefix}{f.name}.")
        elif f.name != "algo":
            keys.append(prefix + f.name)
    return keys


GROUPS = ("algo", "env", "model", "parallel", "logger", "experiment", "hparams_search")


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
        return [algo for algo, schema in ALGO_SCHEMAS.items() if name in {f.name for f in dataclasses.fields(schema)}]

    if key.startswith("algo.") and algo_name is not None and owners(key[len("algo."):]):
        found = owners(key[len("algo."):])
        return f"{key} is a key of {' and '.join(f'algo={o}' for o in found)}, not of algo={algo_name}: add algo={found[0]}"
    close = difflib.get_close_matches(key, keys, n=2, cutoff=0.75)
    if not close and key.startswith("algo.") and algo_name is not None:  # a typo of another algorithm's key
        other = difflib.get_close_matches(key, [f"algo.{f.name}" for schema in set(ALGO_SCHEMAS.values())
                                                for f in dataclasses.fields(schema)], n=1, cutoff=0.75)
        if other:
            found = owners(other[0][len("algo."):])
            return f"did you mean {other[0]}? it is a key of algo={found[0]}, not of algo={algo_name}"
    close = close or difflib.get_close_matches(key, keys, n=2, cutoff=0.6)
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


# ---- values ------------------------------------------------------------------------------------
def _get(config: TrainConfig, dotted: str) -> Any:
    node: Any = config
    for part in dotted.split("."):
        node = getattr(node, part, None)
    return node


def check_values(config: TrainConfig) -> None:
    """Range and choice checks that types alone cannot express."""
    for key, allowed in CHOICES.items():
        value = _get(config, key)
        if value is not None and value not in allowed:  # None: a key this algorithm does not have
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
        need(algo.reward_clip > 0, "algo.reward_clip", algo.reward_clip, "> 0")

    parallel = config.parallel
    need(parallel.workers >= 1, "parallel.workers", parallel.workers, ">= 1")
    if parallel.mode == "none" and parallel.workers != 1:
        raise ConfigError(f"parallel.workers={parallel.workers} needs a parallel layout: "
                          f"add parallel=sync or parallel=async")
    if parallel.mode == "async" and parallel.lr_scaling != "none":
        raise ConfigError(f"parallel.lr_scaling={parallel.lr_scaling} scales the rate of averaged gradients (parallel=sync); "
                          f"async workers each apply their own: drop it or use parallel.lr_scaling=none")

    env = config.env
    need(env.num_envs >= 1, "env.num_envs", env.num_envs, ">= 1")
    if env.max_episode_steps is not None:
        need(env.max_episode_steps >= 1, "env.max_episode_steps", env.max_episode_steps, ">= 1 or null")
    model = config.model
    need(len(model.hidden) >= 1 and all(h >= 1 for h in model.hidden), "model.hidden", model.hidden,
         "a non-empty list of positive widths, for example model.hidden=[64,64]")
    need(all(h >= 1 for h in model.critic_hidden), "model.critic_hidden", model.critic_hidden,
         "a list of positive widths")
    need(model.obs_clip > 0, "model.obs_clip", model.obs_clip, "> 0")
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


def to_container(config: TrainConfig) -> dict:
    """Plain dict (str, int, float, list, dict, None): what checkpoints and summaries store."""
    return dataclasses.asdict(config)
