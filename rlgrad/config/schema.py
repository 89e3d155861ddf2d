"""The schema: every key of a run's config, typed, with its default, help text and allowed values.

Each key is stated once, here (or, for an algorithm's own keys, in its module under
``rlgrad/algos/``) with :func:`key`: the default, one line of help and, where the key takes named
values, its choices. ``rlgrad train --help``, the documentation's configuration reference,
validation and the suggestions for a misspelled key all read this metadata. (OmegaConf's
structured configs take no ``Literal`` types, so the choices live in the metadata.)

A YAML option file under ``rlgrad/configs/`` states only what choosing that option changes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import MISSING

from rlgrad.errors import ConfigError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


def key(default: Any = MISSING, help: str = "", choices: tuple = (), factory: Any = None,  # noqa: A002
        example: str = "") -> Any:
    """A schema field: ``default`` (or ``factory()`` for lists and dicts), its ``help``, for a key
    that takes named values its ``choices``, and an ``example`` of the key on the command line
    (``rlgrad train`` arguments, as the configuration reference shows them)."""
    metadata = {"help": help, "choices": tuple(choices), "example": example}
    if factory is not None:
        return field(default_factory=factory, metadata=metadata)
    return field(default=default, metadata=metadata)


def need(ok: bool, name: str, value: Any, rule: str) -> None:
    """A value check: a one-line ConfigError naming the key, the value and the rule."""
    if not ok:
        raise ConfigError(f"{name}={value!r} is invalid: it must be {rule}")


@dataclass
class AtariConfig:
    """``env=atari``: the standard preprocessing (Machado et al. 2018; SB3's AtariWrapper), as gymnasium's
    wrappers over ALE or envpool's built-in equivalent (rlgrad/envs/atari.py)."""

    preprocess: bool = key(False, "apply the Atari preprocessing below (env=atari sets it)", example="env=atari")
    noop_max: int = key(30, "up to this many no-op actions at each reset (random starts)",
                        example="env=atari env.atari.noop_max=0")
    frame_skip: int = key(4, "each action repeats this many frames; the observation is the max of the last two",
                          example="env=atari env.atari.frame_skip=4")
    screen_size: int = key(84, "frames are grayscale, resized to screen_size x screen_size",
                           example="env=atari env.atari.screen_size=64")
    frame_stack: int = key(4, "observations stack this many last frames (channels first: [stack, H, W])",
                           example="env=atari env.atari.frame_stack=4")
    repeat_action_probability: float | None = key(None, "sticky actions; null: the id's own (ALE/*-v5: 0.25, "
                                                  "*NoFrameskip-v4: 0)",
                                                  example="env=atari env.atari.repeat_action_probability=0")
    fire_reset: bool = key(True, "press FIRE after each reset in games that need it to start (Breakout)",
                           example="env=atari env.atari.fire_reset=false")
    clip_reward: bool = key(True, "learn from the sign of each reward; the logged returns stay the game's score",
                            example="env=atari env.atari.clip_reward=false")
    terminal_on_life_loss: bool = key(True, "a lost life ends the episode for learning only (no bootstrap across "
                                      "it); the env plays on and the logged episode is the whole game",
                                      example="env=atari env.atari.terminal_on_life_loss=false")

    def check(self) -> None:
        need(self.noop_max >= 0, "env.atari.noop_max", self.noop_max, ">= 0")
        need(self.frame_skip >= 1, "env.atari.frame_skip", self.frame_skip, ">= 1 (4: the standard)")
        need(self.screen_size >= 8, "env.atari.screen_size", self.screen_size, ">= 8 (84: the standard)")
        need(self.frame_stack >= 1, "env.atari.frame_stack", self.frame_stack, ">= 1 (4: the standard)")
        if self.repeat_action_probability is not None:
            need(0 <= self.repeat_action_probability < 1, "env.atari.repeat_action_probability",
                 self.repeat_action_probability, "in [0, 1), or null for the id's own")


@dataclass
class EnvConfig:
    id: str = key(help="any registered gymnasium id (an env option sets it); module:id imports the module first, "
                       "as gymnasium.make does (recorded as env.imports=[module] and the id); 1-D Box observations "
                       "or 2-D / 3-D image Boxes (model.encoder), any other through env.wrappers; Discrete or 1-D "
                       "Box actions",
                  example="env.id=Acrobot-v1")
    imports: list[str] = key(factory=list, help="modules imported before env.id is looked up: packages that register "
                             "envs of their own (rl-zoo's --gym-packages); recorded, so rlgrad eval and resume= "
                             "import them again", example="'env.imports=[myenvs]' env.id=myenvs/Corridor-v0")
    name: str | None = key(None, "short name in the run directory's path; null: from the id (CartPole-v1: cartpole)",
                           example="env.name=acro")
    num_envs: int = key(16, "parallel copies stepped together (one batched forward per step)",
                        example="env.num_envs=32")
    vectorization: str = key("auto", "auto (recorded as what it picked) | vector (the env's own numpy-vectorized "
                             "version) | envpool (C++ batched envs, the fast extra) | sync (one process) | async "
                             "(a process per env)", choices=("auto", "vector", "envpool", "sync", "async"),
                             example="env.vectorization=async")
    max_episode_steps: int | None = key(None, "time limit; null keeps the env's registered limit",
                                        example="env.max_episode_steps=200")
    solved: float | None = key(None, "the return that counts as solving it (stop_return=solved); null: the "
                               "gymnasium spec's reward_threshold, or rlgrad's own for ids whose spec has none",
                               example="env.solved=-150")
    kwargs: dict[str, Any] = key(factory=dict, help="passed to gymnasium.make; a key of your own needs no + "
                                 "(env.kwargs.continuous=true adds one), nor do the kwargs of env.wrappers entries",
                                 example="env=gridworld env.kwargs.mode=random")
    wrappers: list[Any] = key(factory=list, help="gymnasium wrappers applied to each env copy, in order: names "
                              "(FlattenObservation) or {name: {kwarg: value}}; rlgrad eval applies them too",
                              example="'env.wrappers=[{FrameStackObservation:{stack_size:4}},FlattenObservation]'")
    atari: AtariConfig = key(factory=AtariConfig, help="Atari preprocessing (env=atari)")


ACTIVATIONS = ("tanh", "relu", "leaky_relu", "elu", "gelu")  # rlgrad.policies maps each to its module
ENCODERS = ("auto", "mlp", "cnn")  # model.encoder (rlgrad.encoders.choose_encoder)
RECURRENT = ("none", "lstm", "gru")  # model.recurrent (rlgrad.recurrent.KINDS, and none)
PRECISIONS = ("float32", "bfloat16")  # model.precision (rlgrad.policies.PolicyNetwork._encode)


@dataclass
class ModelConfig:
    name: str = key("actor_critic", "the model option this config came from (model=mlp | actor_critic)",
                    example="model=mlp")
    encoder: str = key("auto", "what reads the observation: mlp (a 1-D vector, as it is) | cnn (image frames: the "
                       "Nature CNN for frames >= 36x36, MinAtar's small CNN below; uint8 frames scaled to [0, 1] "
                       "inside) | auto (cnn for 2-D / 3-D Boxes, mlp for 1-D ones); model.hidden follows it",
                       choices=ENCODERS, example="env=minatar model.encoder=cnn")
    encoder_kwargs: dict[str, Any] = key(factory=dict, help="the CNN's shape over its default: channels, kernels, "
                                         "strides (lists, one entry per convolution), features (the linear layer "
                                         "after them), layout (auto | hwc | chw: where the channels are)",
                                         example="'model.encoder_kwargs={channels:[32],kernels:[3],strides:[1],"
                                         "features:256}'")
    precision: str = key("float32", "the CNN encoder's arithmetic: float32 | bfloat16 (its convolutions and linear "
                         "layer under torch.autocast, about 2x faster on a CPU with AVX512-BF16 or AMX; weights, "
                         "gradients, the optimizer, the heads, checkpoints and exports stay float32)",
                         choices=PRECISIONS, example="env=minatar model.precision=bfloat16")
    hidden: list[int] = key(factory=lambda: [64, 64], help="trunk layer widths ([] with a CNN or a recurrent layer: "
                            "the heads read its features)", example="model.hidden=[128,128]")
    activation: str = key("tanh", "the trunk's activation", choices=ACTIVATIONS, example="model.activation=relu")
    critic: bool = key(True, "add a value head (actor-critic); false: policy only",
                       example="algo=reinforce model=actor_critic model.critic=false")
    shared: bool = key(True, "actor and critic share the trunk; false: two separate networks",
                       example="model.shared=false")
    critic_hidden: list[int] = key(factory=lambda: [64], help="the critic head's own layers",
                                   example="model.critic_hidden=[25]")
    critic_activation: str = key("none", "none | tanh (the book squashes V(s) with tanh)", choices=("none", "tanh"),
                                 example="model.critic_activation=tanh")
    detach_critic: bool = key(False, "stop the critic's gradient at the shared trunk",
                              example="model.detach_critic=true")
    init: str = key("orthogonal", "orthogonal (CleanRL's and SB3's gains) | default (torch's)",
                    choices=("orthogonal", "default"), example="model.init=default")
    log_std_init: float = key(0.0, "Gaussian policies: initial log standard deviation (with sde: of each noise "
                              "weight)", example="env=pendulum model.log_std_init=-1")
    sde: bool = key(False, "Box actions: generalized state-dependent exploration (gSDE): the noise is features @ W, "
                    "W drawn per env at each rollout and held through it (SB3's use_sde, sde_sample_freq=-1)",
                    example="env.id=MountainCarContinuous-v0 model.sde=true model.log_std_init=-2")
    sde_sample_freq: int = key(-1, "gSDE: draw new noise weights every this many steps within a rollout; -1: once "
                               "per rollout (SB3's sde_sample_freq)",
                               example="env=pendulum model.sde=true model.sde_sample_freq=4")
    normalize_obs: bool = key(False, "standardize observations with running statistics kept inside the policy "
                              "(saved with the weights, frozen in evaluation, folded into exports)",
                              example="model.normalize_obs=true")
    obs_clip: float = key(10.0, "normalized observations are clipped to +-obs_clip",
                          example="model.normalize_obs=true model.obs_clip=5")
    recurrent: str = key("none", "none | lstm | gru: a recurrent layer between the observation and the trunk, its "
                         "state carried per env through the rollout and reset at every episode start "
                         "(docs/recurrent.md; algo=a2c, nstep, da2c and ppo)", choices=RECURRENT,
                         example="algo=ppo env=cartpole_novel model.recurrent=lstm")
    recurrent_hidden: int = key(64, "units of the model.recurrent layer (the critic has its own with "
                                "model.shared=false)", example="model.recurrent=gru model.recurrent_hidden=128")

    def check(self) -> None:
        if self.precision != "float32" and self.encoder == "mlp":
            raise ConfigError(f"model.precision={self.precision} applies to the CNN encoder, and model.encoder=mlp has "
                              "none: drop model.precision (or use model.encoder=cnn on image observations)")
        if self.recurrent == "none" and self.encoder == "mlp":
            need(len(self.hidden) >= 1 and all(h >= 1 for h in self.hidden), "model.hidden", self.hidden,
                 "a non-empty list of positive widths, for example model.hidden=[64,64]")
        else:  # the heads may read a CNN's or recurrent layer's features directly (SB3's CnnPolicy, the zoo's net_arch [])
            need(all(h >= 1 for h in self.hidden), "model.hidden", self.hidden,
                 "a list of positive widths ([] with a CNN or model.recurrent: the heads read their features)")
        need(self.recurrent_hidden >= 1, "model.recurrent_hidden", self.recurrent_hidden,
             ">= 1 (for example model.recurrent_hidden=64)")
        need(all(h >= 1 for h in self.critic_hidden), "model.critic_hidden", self.critic_hidden,
             "a list of positive widths")
        need(self.obs_clip > 0, "model.obs_clip", self.obs_clip, "> 0")
        need(self.sde_sample_freq == -1 or self.sde_sample_freq >= 1, "model.sde_sample_freq", self.sde_sample_freq,
             "-1 (once per rollout) or >= 1 (every that many steps)")


@dataclass
class AlgoConfig:
    """The keys every algorithm has; each algorithm's module subclasses it with its own."""

    name: str = key(help="the algorithm, chosen with algo=<name> (rlgrad/algos/: one module each); names the "
                         "run directory", example="algo=nstep")
    lr: float = key(2e-3, "learning rate (> 0)", example="algo.lr=3e-4")
    lr_schedule: str = key("constant", "constant | linear (from lr down to 0 at total_steps: the zoo's lin_<lr>; "
                           "a function of the step count, so a resumed run follows it)",
                           choices=("constant", "linear"), example="algo.lr_schedule=linear")
    gamma: float = key(0.99, "discount factor, in (0, 1]", example="algo.gamma=0.98")
    optimizer: str = key("rmsprop", "adam | rmsprop (alpha 0.99, eps 1e-5: Stable-Baselines3's A2C)",
                         choices=("adam", "rmsprop"), example="algo.optimizer=adam")
    max_grad_norm: float | None = key(0.5, "clip the global gradient norm to this; null: no clipping",
                                      example="algo.max_grad_norm=null")
    optimizer_eps: float | None = key(None, "the optimizer's eps; null: its default (rmsprop 1e-5, adam 1e-8)",
                                      example="algo.optimizer=adam algo.optimizer_eps=1e-5")

    def check(self, config: TrainConfig) -> None:
        """Range checks that types cannot express; an algorithm adds its own keys' checks (``config``:
        the whole run's, for checks across sections)."""
        need(self.lr > 0, "algo.lr", self.lr, "> 0 (for example algo.lr=3e-4)")
        if self.optimizer_eps is not None:
            need(self.optimizer_eps > 0, "algo.optimizer_eps", self.optimizer_eps, "> 0, or null for the default")
        need(0 < self.gamma <= 1, "algo.gamma", self.gamma, "in (0, 1] (for example algo.gamma=0.99)")
        if self.max_grad_norm is not None:
            need(self.max_grad_norm > 0, "algo.max_grad_norm", self.max_grad_norm, "> 0, or null for no clipping")

    def settle(self, config: TrainConfig) -> None:
        """Before the checks: what choosing this algorithm sets elsewhere in ``config`` (nothing here)."""

    def reward_normalization(self) -> float | None:
        """The clip of ``algo.normalize_reward``'s scaled rewards if the algorithm normalizes them, else None."""
        return None


@dataclass
class ParallelConfig:
    mode: str = key("none", "none (one process) | sync (averaged gradients) | async (Hogwild, shared model)",
                    choices=("none", "sync", "async"), example="parallel=sync")
    workers: int = key(1, "learning processes, each with env.num_envs envs; torchrun's world size wins",
                       example="parallel=sync parallel.workers=4")
    start_method: str = key("auto", "how this machine's workers start: auto (fork for CPU workers on Linux: they "
                            "inherit the imported torch; spawn otherwise) | fork | spawn",
                            choices=("auto", "fork", "spawn"), example="parallel=sync parallel.start_method=spawn")
    lr_scaling: str = key("none", "sync runs average the gradients of W times the samples: algo.lr is multiplied by "
                          "sqrt(W) (parallel=sync sets it), W (linear) or 1 (none)",
                          choices=("none", "sqrt", "linear"), example="parallel=sync parallel.lr_scaling=none")


@dataclass
class LoggerConfig:
    csv: bool = key(False, "metrics.csv, eval.csv, episodes.csv (switched on by choosing it: logger=[csv,...])",
                    example="'logger=[csv,wandb]'")
    tensorboard: bool = key(False, "TensorBoard event files in tb/", example="'logger=[csv,tensorboard]'")
    mlflow: bool = key(False, "an MLflow run (the mlflow extra); settings under mlflow.*",
                       example="'logger=[csv,tensorboard,mlflow]'")
    wandb: bool = key(False, "a Weights & Biases run (the wandb extra); settings under wandb.*",
                      example="'logger=[csv,wandb]'")
    strict: bool = key(False, "a tracker that fails stops the run (default: one warning, the other sinks go on)",
                       example="'logger=[csv,mlflow]' logger.strict=true")


@dataclass
class MlflowConfig:
    tracking_uri: str | None = key(None, "null: MLFLOW_TRACKING_URI, else mlflow's default store",
                                   example="mlflow.tracking_uri=sqlite:///mlflow.db")
    experiment: str | None = key(None, "null: MLFLOW_EXPERIMENT_NAME, else rlgrad",
                                 example="mlflow.experiment=cartpole")


@dataclass
class WandbConfig:
    project: str | None = key(None, "null: WANDB_PROJECT, else rlgrad", example="wandb.project=a2c-study")
    entity: str | None = key(None, "a team or user; null: WANDB_ENTITY", example="wandb.entity=my-team")
    group: str | None = key(None, "W&B's run group; null: the sweep variant (algo, env and the swept values)",
                            example="wandb.group=a2c-seeds")
    tags: list[str] = key(factory=list, help="W&B run tags", example="'wandb.tags=[a2c,baseline]'")
    mode: str | None = key(None, "online | offline (files kept, synced later with wandb sync) | disabled; null: "
                           "WANDB_MODE", choices=("online", "offline", "disabled"), example="wandb.mode=offline")
    dir: str | None = key(None, "where W&B writes its files (a wandb/ folder in it); null: WANDB_DIR, else the run "
                          "directory", example="wandb.dir=/scratch/wandb")


@dataclass
class EvalConfig:
    every_steps: int = key(5000, "env steps between evaluations (0: only at the end)", example="eval.every_steps=10000")
    episodes: int = key(20, "episodes per evaluation, played at once on envs of their own", example="eval.episodes=50")
    deterministic: bool = key(True, "argmax / mean action; false samples like training (from a generator of the "
                              "evaluation's own: how often a run evaluates never changes its training)",
                              example="eval.deterministic=false")


@dataclass
class CheckpointConfig:
    every_steps: int = key(50_000, "env steps between periodic checkpoints (0: only at the end)",
                           example="checkpoint.every_steps=10000")
    keep: int = key(3, "periodic step_<n>.pt files kept beside last.pt and best.pt", example="checkpoint.keep=0")


SUMMARY_METRICS = ("best_eval_return", "final_eval_return", "solved_at_step", "env_steps", "wall_seconds")


@dataclass
class TrainConfig:
    algo: Any = key(None, "the algorithm's keys (one schema per algorithm, picked by algo.name)",
                    example="algo=reinforce")
    env: EnvConfig = key(factory=EnvConfig, help="the environment")
    model: ModelConfig = key(factory=ModelConfig, help="the policy network")
    parallel: ParallelConfig = key(factory=ParallelConfig, help="the process layout")
    logger: LoggerConfig = key(factory=LoggerConfig, help="where metrics go")
    mlflow: MlflowConfig = key(factory=MlflowConfig, help="MLflow settings (logger=[...,mlflow])")
    wandb: WandbConfig = key(factory=WandbConfig, help="Weights & Biases settings (logger=[...,wandb])")
    eval: EvalConfig = key(factory=EvalConfig, help="periodic evaluation")
    checkpoint: CheckpointConfig = key(factory=CheckpointConfig, help="checkpoints")
    seed: int = key(0, "seeds python, numpy, torch and the envs (0 is a valid seed)", example="seed=3")
    total_steps: int = key(500_000, "budget in env steps (all workers together); an integer: 1e6 is a float and is "
                           "refused", example="total_steps=1000000")
    total_episodes: int | None = key(None, "budget in training episodes (all workers together), beside "
                                     "total_steps: whichever is reached first ends the run; null: none",
                                     example="algo=reinforce total_episodes=500")
    stop_return: Any = key(None, "stop early at this evaluation return: a number, solved (env.solved) or null (never)",
                           example="stop_return=solved")
    log_every_steps: int = key(2000, "env steps between rows of metrics.csv (and TensorBoard points)",
                               example="log_every_steps=500")
    torch_threads: int = key(1, "torch's CPU threads per process: small nets run fastest on one (it also keeps "
                             "sweeps from oversubscribing); 0: the machine's cores shared among the run's processes "
                             "(CNN presets: their convolutions gain from them)", example="torch_threads=2")
    device: str = key("cpu", "cpu | cuda | auto", choices=("cpu", "cuda", "auto"), example="device=auto")
    resume: str | None = key(None, "a run directory to continue",
                             example="resume=outputs/a2c-cartpole/2026-01-01_12-00-00-000000")
    resume_new_episodes: bool = key(False, "resume= of a run whose envs could not be saved (envpool, Box2D): "
                                    "continue with new episodes instead of refusing",
                                    example="resume=RUN_DIR resume_new_episodes=true")
    overwrite: bool = key(False, "train into a directory that already holds a run, replacing it; false: refused, "
                          "naming the run and resume= to continue it", example="hydra.run.dir=runs/a overwrite=true")
    optimized_metric: str | None = key(None, "summary field returned to sweepers (Optuna)", choices=SUMMARY_METRICS,
                                       example="hparams_search=a2c_cartpole optimized_metric=final_eval_return")
    trial_seeds: int = key(1, "seeds per sweep job: seed..seed+N-1, each a run directory seed_<s>/, aggregated by "
                           "trial_aggregate", example="hparams_search=a2c_cartpole trial_seeds=3")
    trial_aggregate: str = key("mean", "how a trial's seeds combine into optimized_metric",
                               choices=("mean", "iqm", "min"),
                               example="hparams_search=a2c_cartpole trial_seeds=3 trial_aggregate=iqm")
    progress: str = key("auto", "auto (bar on a terminal, log lines otherwise) | bar | log | none",
                        choices=("auto", "bar", "log", "none"), example="progress=log")


# Config groups a user chooses from (rlgrad train --help lists these, not the internal ones).
GROUPS = ("algo", "env", "model", "parallel", "logger", "experiment", "hparams_search")
# Config groups whose option a plain mapping names through one of its keys (load_config).
GROUP_KEYS = {"algo": "name", "env": "name", "model": "name", "parallel": "mode"}
OPEN_KEYS = ("env.kwargs", "env.wrappers", "model.encoder_kwargs")  # mappings of the user's own keys (see compose.register_schema)


@dataclass(frozen=True)
class KeyDoc:
    """One key as ``--help`` and the configuration reference show it."""

    key: str
    type: str
    default: Any
    help: str
    choices: tuple
    example: str = ""


def _type_name(annotation: Any) -> str:
    return str(annotation).replace("typing.", "").replace("NoneType", "None")


def key_docs(schema: type, prefix: str = "") -> list[KeyDoc]:
    """Every leaf key of a schema dataclass (nested sections walked; ``algo`` left out: each
    algorithm's schema is documented on its own)."""
    docs = []
    for f in dataclasses.fields(schema):
        nested = f.default_factory if f.default_factory is not dataclasses.MISSING else None
        if nested is not None and dataclasses.is_dataclass(nested):
            docs += key_docs(nested, f"{prefix}{f.name}.")  # type: ignore[arg-type]  # a dataclass class
        elif f.name != "algo" or prefix:
            default = nested() if nested is not None else (None if f.default is MISSING else f.default)
            docs.append(KeyDoc(prefix + f.name, _type_name(f.type), default, f.metadata.get("help", ""),
                               f.metadata.get("choices", ()), f.metadata.get("example", "")))
    return docs


def schema_keys(schema: type, prefix: str = "") -> list[str]:
    """Every dotted key of a schema dataclass (nested dataclasses walked; ``algo`` left out)."""
    return [doc.key for doc in key_docs(schema, prefix)]


def to_container(config: TrainConfig) -> dict:
    """Plain dict (str, int, float, list, dict, None): what checkpoints and summaries store."""
    return dataclasses.asdict(config)
