"""``rlgrad export RUN_DIR format=torchscript|onnx``: a self-contained policy file.

Keys: ``format=torchscript|onnx`` (default torchscript), ``checkpoint=best|last|PATH`` (default
best), ``out=FILE`` (default ``RUN_DIR/export/policy_<checkpoint>.pt`` or ``.onnx``).

The exported module takes a batch of observations ``obs`` (float32, ``[batch, obs_dim]``; the
TorchScript module also takes one unbatched observation ``[obs_dim]``; image frames as the env
gives them, uint8 ``[batch, *frame_shape]``, scaled inside) and returns the deterministic action (argmax / mean, clipped to the action bounds) and, for discrete
actions, the action probabilities:

- discrete: ``(action int64 [batch], probs float32 [batch, n])``
- continuous: ``(action float32 [batch, act_dim],)``

A recurrent policy (``model.recurrent``) is exported with its state: it takes ``(obs, state)``
(``state`` float32 ``[batch, state_size]``, the actor's recurrent state; the critic is not
exported) and returns its outputs above followed by ``new_state``. Give it the initial state (zeros:
``initial_state(batch)`` of the TorchScript module; ONNX's ``state`` input names its size) for each
env's first observation of an episode, and the ``new_state`` it returned otherwise
(docs/recurrent.md).

It needs only torch (TorchScript: ``torch.jit.load``) or onnxruntime (ONNX, one file, weights
inside), not rlgrad. Exporting needs no env (nor the packages of ``env.imports``): the policy is
rebuilt from the checkpoint, which holds the spaces it was trained on. After writing, the file is
loaded back and checked against the checkpoint's policy on random observations; a mismatch is an
error, not a silent bad export.
"""

from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, cast

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn

from rlgrad.artifacts import load_trained_policy
from rlgrad.commands import CommandSpec, Key, parse_key_values
from rlgrad.commands.export_recurrent import (
    RecurrentContinuousPolicy,
    RecurrentDiscretePolicy,
    StatefulCell,
    check_sequences,
    exported_state_size,
)
from rlgrad.distributions import CategoricalHead
from rlgrad.encoders import stored_dtype
from rlgrad.errors import UserError
from rlgrad.normalization import EPS
from rlgrad.policies import PolicyNetwork

FORMATS = {"torchscript": ".pt", "onnx": ".onnx"}
SPEC = CommandSpec(
    name="export", usage="RUN_DIR [key=value ...]",
    summary="Write a run's policy as a self-contained file (needs only torch or onnxruntime), checked "
            "against the checkpoint on random observations.",
    keys={
        "format": Key(str, "torchscript", "torchscript | onnx"),
        "checkpoint": Key(str, "best", "best | last | a file in RUN_DIR/checkpoints | any .pt path"),
        "out": Key(str, "RUN_DIR/export/policy_<checkpoint>.pt or .onnx", "where the file goes"),
    },
    examples=["outputs/a2c-cartpole/2026-01-01_12-00-00-000000",
              "outputs/a2c-cartpole/2026-01-01_12-00-00-000000 format=onnx out=cartpole.onnx"],
)
CHECK_BATCH = 64
CHECK_STEPS = 16  # a recurrent export is checked over sequences this long, with episode starts among them
ATOL = 1e-5


class ObservationNormalization(nn.Module):
    """The policy's frozen ``model.normalize_obs`` statistics as constants (identity without them):
    an exported policy takes raw observations, as the env gives them."""

    if TYPE_CHECKING:  # buffers, registered in __init__ (TorchScript cannot read postponed class annotations)
        mean: Tensor
        inv_std: Tensor

    def __init__(self, policy):
        super().__init__()
        norm = policy.obs_norm
        size = policy.memory.layer.input_size if policy.recurrent else policy.trunk[0].in_features
        mean = norm.mean.detach().clone() if norm is not None else torch.zeros(size)
        inv_std = torch.rsqrt(norm.var.detach() + EPS) if norm is not None else torch.ones(size)
        self.clip = float(norm.clip) if norm is not None else float("inf")
        self.scale = float(policy.obs_scale) if policy.obs_scale is not None else 1.0  # flattened bytes to [0, 1]
        self.register_buffer("mean", mean.float())
        self.register_buffer("inv_std", inv_std.float())

    def forward(self, obs: Tensor) -> Tensor:
        return torch.clamp((obs.float() * self.scale - self.mean) * self.inv_std, -self.clip, self.clip)


class DiscretePolicy(nn.Module):
    """obs -> (argmax action, softmax probabilities); plain modules, so TorchScript and ONNX take it."""

    def __init__(self, normalize: nn.Module, trunk: nn.Module, logits: nn.Linear):
        super().__init__()
        self.normalize = normalize
        self.trunk = trunk
        self.logits = logits

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        logits = self.logits(self.trunk(self.normalize(obs)))
        return torch.argmax(logits, dim=-1), torch.softmax(logits, dim=-1)


class ContinuousPolicy(nn.Module):
    """obs -> (Gaussian mean clipped to the action bounds,)."""

    if TYPE_CHECKING:  # buffers, registered in __init__ (TorchScript cannot read postponed class annotations)
        low: Tensor
        high: Tensor

    def __init__(self, normalize: nn.Module, trunk: nn.Module, mean: nn.Linear, low: np.ndarray, high: np.ndarray):
        super().__init__()
        self.normalize = normalize
        self.trunk = trunk
        self.mean = mean
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))

    def forward(self, obs: Tensor) -> tuple[Tensor]:
        return (torch.clamp(self.mean(self.trunk(self.normalize(obs))), self.low, self.high),)


def exportable(policy, action_space: gym.Space) -> nn.Module:
    """The inference part of a :class:`~rlgrad.policies.PolicyNetwork` (no critic, observation
    normalization folded in), as an nn.Module."""
    # What reads the raw observation: the CNN (which scales uint8 frames itself) or the frozen statistics.
    normalize = policy.encoder if policy.encoder is not None else ObservationNormalization(policy)
    module: nn.Module
    if policy.recurrent:
        memory, size = StatefulCell(policy.memory), exported_state_size(policy)
        if isinstance(policy.actor, CategoricalHead):
            module = RecurrentDiscretePolicy(normalize, memory, policy.trunk, policy.actor.logits, size)
        else:
            box = cast(gym.spaces.Box, action_space)
            module = RecurrentContinuousPolicy(normalize, memory, policy.trunk, policy.actor.mean, box.low, box.high,
                                               size)
    elif isinstance(policy.actor, CategoricalHead):
        module = DiscretePolicy(normalize, policy.trunk, policy.actor.logits)
    else:
        box = cast(gym.spaces.Box, action_space)  # a Gaussian head's
        module = ContinuousPolicy(normalize, policy.trunk, policy.actor.mean, box.low, box.high)
    # An inference module: its outputs carry no autograd graph (no grad_fn) for users to drop.
    return module.eval().requires_grad_(False)


def reference_outputs(policy, action_space: gym.Space, obs: Tensor) -> tuple[Tensor, ...]:
    """What the checkpoint's own policy says for ``obs``: the values an export must reproduce."""
    with torch.inference_mode():
        dist, _ = policy(obs)
        if isinstance(action_space, gym.spaces.Discrete):
            return dist.mode(), dist.probs
        box = cast(gym.spaces.Box, action_space)  # not Discrete: the policies take no other action space
        low = torch.as_tensor(box.low, dtype=torch.float32)
        high = torch.as_tensor(box.high, dtype=torch.float32)
        return (torch.clamp(dist.mode(), low, high),)


def random_observations(space: gym.spaces.Box, batch: int, seed: int = 0) -> Tensor:
    """Observations to compare on: uniform inside finite bounds, standard normal where unbounded;
    frames (uint8, bool) as the env gives them, random bytes in their bounds."""
    rng = np.random.default_rng(seed)
    if stored_dtype(space) == torch.uint8:
        top = int(np.max(space.high))
        return torch.as_tensor(rng.integers(0, top + 1, size=(batch, *space.shape)), dtype=torch.uint8)
    low = np.broadcast_to(np.asarray(space.low, dtype=np.float64), space.shape)
    high = np.broadcast_to(np.asarray(space.high, dtype=np.float64), space.shape)
    finite = np.isfinite(low) & np.isfinite(high)
    normal = rng.standard_normal((batch, *space.shape))
    uniform = rng.uniform(np.where(finite, low, 0.0), np.where(finite, high, 1.0), size=(batch, *space.shape))
    return torch.as_tensor(np.where(finite, uniform, normal), dtype=torch.float32)


def output_names(action_space: gym.Space) -> list[str]:
    return ["action", "probs"] if isinstance(action_space, gym.spaces.Discrete) else ["action"]


def export_torchscript(module: nn.Module, path: Path, metadata: dict) -> None:
    """TorchScript via ``torch.jit.script``; the metadata rides along as the extra file rlgrad.json."""
    with warnings.catch_warnings():
        # torch 2.10+ marks TorchScript deprecated in favour of torch.export; it still loads everywhere.
        warnings.filterwarnings("ignore", category=DeprecationWarning, message=".*torch.jit")
        scripted = torch.jit.script(module)
        scripted.save(str(path), _extra_files={"rlgrad.json": json.dumps(metadata)})


def export_onnx(module: nn.Module, example: tuple[Tensor, ...], path: Path, metadata: dict) -> None:
    """ONNX through the dynamo exporter, batch dimension dynamic, weights inside the one file."""
    import onnx

    names, inputs = metadata["outputs"], metadata["inputs"]
    # The exporter logs warnings about optional packages (torchvision) and deprecations: not ours to fix.
    loggers = [logging.getLogger(name) for name in ("torch.onnx", "torch._dynamo", "torch.export")]
    levels = [logger.level for logger in loggers]
    batch = torch.export.Dim("batch")  # every input's first dimension: the same batch
    try:
        for logger in loggers:
            logger.setLevel(logging.ERROR)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(
                module, example, str(path), dynamo=True, external_data=False, verbose=False,
                input_names=inputs, output_names=names,
                dynamic_shapes={name: {0: batch} for name in inputs},
            )
    finally:
        for logger, level in zip(loggers, levels, strict=True):
            logger.setLevel(level)
    model = onnx.load(str(path))
    onnx.helper.set_model_props(model, {"rlgrad": json.dumps(metadata)})
    onnx.save(model, str(path))


def load_exported(path: Path, fmt: str):
    """An exported file loaded the way a user would (no rlgrad): ``run(*inputs) -> numpy outputs``."""
    if fmt == "torchscript":
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=DeprecationWarning, message=".*torch.jit")
            loaded = torch.jit.load(str(path))

        def run_torchscript(*inputs: Tensor) -> tuple[np.ndarray, ...]:
            with torch.inference_mode():
                return tuple(t.numpy() for t in loaded(*inputs))
        return run_torchscript
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    names = [i.name for i in session.get_inputs()]

    def run_onnx(*inputs: Tensor) -> tuple[np.ndarray, ...]:
        return tuple(session.run(None, {name: t.numpy() for name, t in zip(names, inputs, strict=True)}))
    return run_onnx


def run_exported(path: Path, fmt: str, obs: Tensor) -> tuple[np.ndarray, ...]:
    """Load an exported file the way a user would (no rlgrad) and run it on ``obs``."""
    return load_exported(path, fmt)(obs)


def max_difference(expected: tuple[Tensor, ...], actual: tuple[np.ndarray, ...]) -> float:
    """Largest absolute difference over all outputs (inf when shapes or counts differ)."""
    if len(expected) != len(actual):
        return float("inf")
    worst = 0.0
    for t, a in zip(expected, actual, strict=True):
        e = t.numpy()
        if e.shape != a.shape:
            return float("inf")
        worst = max(worst, float(np.max(np.abs(e.astype(np.float64) - a.astype(np.float64)))) if e.size else 0.0)
    return worst


def export_command(args: list[str], debug: bool) -> Path:
    """Parse ``args``, export, check the export, print where it went; returns the file's path."""
    paths, options = parse_key_values(args, SPEC)
    if not paths:
        raise UserError("rlgrad export needs a run directory: rlgrad export RUN_DIR format=torchscript|onnx")
    return export_run(paths[0], **options)


def export_run(target: str | Path, format: str = "torchscript", checkpoint: str = "best",
               out: str | Path | None = None) -> Path:
    """Export the policy of ``target`` (a run directory or ``.pt`` file); see the module docstring."""
    if format not in FORMATS:
        raise UserError(f"format={format!r} is not supported: choose one of {', '.join(FORMATS)}")
    if format == "onnx":
        try:
            import onnx  # noqa: F401
            import onnxruntime  # noqa: F401
            import onnxscript  # noqa: F401
        except ImportError as exc:
            raise UserError(f"format=onnx needs {exc.name}: pip install 'rlgrad[export]'") from None
    trained = load_trained_policy(target, checkpoint, need_env=False)  # the checkpoint holds its spaces
    # An export computes in float32 (ONNX runtimes have few bfloat16 kernels); so does the check
    # against the checkpoint. A bfloat16-trained encoder's weights are float32 already.
    cast(PolicyNetwork, trained.policy).use_float32()
    path = Path(out) if out else trained.run_dir / "export" / f"policy_{trained.checkpoint_label}{FORMATS[format]}"
    path.parent.mkdir(parents=True, exist_ok=True)

    space = trained.action_space
    module = exportable(trained.policy, space)
    metadata = {
        "env": trained.config.env.id,
        "observation_space": str(trained.observation_space),
        "action_space": str(space),
        "inputs": ["obs", "state"] if trained.policy.recurrent else ["obs"],
        "outputs": output_names(space) + (["new_state"] if trained.policy.recurrent else []),
        "state_size": exported_state_size(trained.policy),
        "checkpoint": str(trained.checkpoint_path),
        "checkpoint_env_steps": trained.env_steps,
        "algo": trained.config.algo.name,
        "precision": "float32",  # the trained encoder's was model.precision
        "trained_precision": trained.config.model.precision,
    }
    observation_space = cast(gym.spaces.Box, trained.observation_space)  # the policy's: a Box (vector or frames)
    obs = random_observations(observation_space, CHECK_BATCH)
    size = metadata["state_size"]
    if format == "torchscript":
        export_torchscript(module, path, metadata)
    else:
        export_onnx(module, (obs[:2], torch.zeros(2, size)) if size else (obs[:2],), path, metadata)

    if size:  # whole sequences, with the state carried and reset at episode starts
        difference = check_sequences(trained.policy, space, path, format, observation_space)
        checked = f"{CHECK_BATCH} random sequences of {CHECK_STEPS} steps"
    else:
        difference = max_difference(reference_outputs(trained.policy, space, obs), run_exported(path, format, obs))
        checked = f"{CHECK_BATCH} random observations"
    if not difference <= ATOL:
        raise UserError(f"the exported policy {path} differs from the checkpoint by {difference:.3g} "
                        f"(> {ATOL}) on {checked}: please report this")
    print(f"exported {trained.checkpoint_path} ({trained.config.env.id}) as {format}: {path}")
    state = f", state float32 [batch, {size}] (zeros at an episode's first step)" if size else ""
    dtype = str(stored_dtype(observation_space)).removeprefix("torch.")
    print(f"inputs: obs {dtype} [batch, {', '.join(map(str, observation_space.shape))}]{state}; outputs: "
          f"{', '.join(metadata['outputs'])}; checked on {checked} (max difference {difference:.2g})")
    return path
