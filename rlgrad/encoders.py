"""Observation encoders (``model.encoder``): what turns one raw observation into the feature vector
the recurrent layer or the MLP trunk reads.

- ``mlp``: a flat 1-D Box, read as it is (after ``model.normalize_obs``): no encoder.
- ``cnn``: an image Box, ``[H, W]``, ``[H, W, C]`` (gymnasium's layout) or ``[C, H, W]`` (a frame
  stack, envpool's layout). Integer and bool frames arrive as they are stored (uint8, never a float
  copy of the rollout) and are scaled to [0, 1] here, by ``1 / high`` (255 for ALE's frames, 1 for
  MinAtar's bool planes), so an exported policy takes the env's raw frames. Two shapes of network,
  picked by the frame size unless ``model.encoder_kwargs`` says otherwise:

  - frames of at least 36 x 36 (Atari's 84 x 84): the Nature CNN (Mnih et al. 2015), 32 8x8/4,
    64 4x4/2 and 64 3x3/1 convolutions, then a 512-unit linear layer, each with a ReLU;
  - smaller ones (MinAtar's 10 x 10): the MinAtar paper's network (Young & Tian 2019), one 16-channel
    3x3/1 convolution, then 128 units.

``auto`` (the default) is ``cnn`` for 2-D and 3-D Boxes and ``mlp`` for 1-D ones.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F

from rlgrad.errors import ConfigError

LAYOUTS = ("auto", "hwc", "chw")
NATURE = {"channels": [32, 64, 64], "kernels": [8, 4, 3], "strides": [4, 2, 1], "features": 512}
MINATAR = {"channels": [16], "kernels": [3], "strides": [1], "features": 128}
NATURE_MIN_SIDE = 36  # the Nature CNN's three convolutions need frames at least this wide
KWARGS = ("channels", "kernels", "strides", "features", "layout")


def stored_dtype(space: gym.Space) -> torch.dtype:
    """How observations of ``space`` are kept in rollouts: uint8 for integer and bool frames (a
    quarter of float32's memory, and what the env gave), float32 for everything else."""
    if isinstance(space, gym.spaces.Box) and (space.dtype == np.uint8 or space.dtype == np.bool_):
        return torch.uint8
    return torch.float32


def integer_scale(space: gym.spaces.Box) -> float:
    """What integer and bool observations are multiplied by to lie in [0, 1]: ``1 / high`` (255 for
    bytes of pixels, 1 for bool planes); 1 for float observations or unbounded ones."""
    high = np.asarray(space.high, dtype=np.float64)
    if stored_dtype(space) == torch.uint8 and np.isfinite(high).all() and high.max() > 0:
        return float(1.0 / high.max())
    return 1.0


def as_observation(obs, dtype: torch.dtype, device: torch.device | str | None = None) -> Tensor:
    """A copy of the env's ``obs`` (some vector envs reuse their buffer) as a tensor of ``dtype``."""
    return torch.tensor(np.asarray(obs), dtype=dtype, device=device)


def image_layout(shape: tuple[int, ...], layout: str = "auto") -> str:
    """``hwc`` or ``chw`` for a 3-D frame shape (``hw`` for a 2-D one). ``auto``: channels first
    when the first dimension is strictly the smallest (a frame stack, (4, 84, 84)); otherwise
    channels last, gymnasium's convention ((96, 96, 3); MinAtar's (10, 10, C), even C = 10).

    >>> image_layout((4, 84, 84)), image_layout((10, 10, 10)), image_layout((84, 84))
    ('chw', 'hwc', 'hw')
    """
    if len(shape) == 2:
        return "hw"
    if layout != "auto":
        return layout
    return "chw" if shape[0] < shape[1] and shape[0] < shape[2] else "hwc"


def choose_encoder(space: gym.Space, encoder: str) -> str:
    """``model.encoder`` resolved for ``space``, or a one-line ConfigError naming the fix."""
    if not isinstance(space, gym.spaces.Box):  # Discrete, Dict, Tuple...: FlattenObservation makes a Box of them
        shown = " ".join(str(space).split())
        raise ConfigError(f"unsupported observation space {shown}: rlgrad takes Box observations; train on it with "
                          "'env.wrappers=[FlattenObservation]' (a one-hot / concatenated Box)")
    rank = len(space.shape)
    shown = f"Box(shape={space.shape}, {space.dtype})"  # its bounds would fill the screen
    if rank not in (1, 2, 3):
        raise ConfigError(f"unsupported observation space {shown}: rlgrad takes 1-D vectors and 2-D or 3-D images; "
                          "flatten it with 'env.wrappers=[FlattenObservation]'")
    frames = stored_dtype(space) == torch.uint8
    if rank == 2 and not frames and encoder != "cnn":  # (stack, n) floats: FrameStackObservation over a vector
        raise ConfigError(f"the observations {shown} look like a stack of vectors (FrameStackObservation over a 1-D "
                          "observation), not an image: add FlattenObservation after the stack ('env.wrappers=["
                          "{FrameStackObservation:{stack_size:4}},FlattenObservation]'), or use model.recurrent=lstm "
                          "for memory")
    if encoder == "auto":
        return "mlp" if rank == 1 else "cnn"
    if encoder == "mlp" and rank > 1:
        raise ConfigError(f"model.encoder=mlp cannot read the image observations {shown}: use model.encoder=cnn "
                          "(or auto), or flatten them with 'env.wrappers=[FlattenObservation]'")
    if encoder == "cnn" and rank == 1:
        raise ConfigError(f"model.encoder=cnn needs image observations, and this env gives a vector {shown}: "
                          "use model.encoder=mlp (or auto)")
    return encoder


def cnn_settings(shape: tuple[int, ...], kwargs: dict[str, Any]) -> dict[str, Any]:
    """The CNN's channels, kernels, strides, features and layout: the Nature CNN or MinAtar's by the
    frame size, then ``model.encoder_kwargs`` over them (checked, one-line errors)."""
    unknown = sorted(set(kwargs) - set(KWARGS))
    if unknown:
        raise ConfigError(f"unknown model.encoder_kwargs key '{unknown[0]}': choose from {', '.join(KWARGS)}")
    layout = str(kwargs.get("layout", "auto"))
    if layout not in LAYOUTS:
        raise ConfigError(f"model.encoder_kwargs.layout={layout!r} is invalid: choose from {', '.join(LAYOUTS)}")
    height, width = frame_size(shape, image_layout(shape, layout))
    settings: dict[str, Any] = dict(NATURE if min(height, width) >= NATURE_MIN_SIDE else MINATAR)
    settings.update({k: v for k, v in kwargs.items() if k != "layout"})
    settings["layout"] = layout
    lists = [list(settings[k]) if isinstance(settings[k], list | tuple) else None
             for k in ("channels", "kernels", "strides")]
    if any(v is None or not v or not all(isinstance(x, int) and x >= 1 for x in v) for v in lists) \
            or len({len(v) for v in lists if v is not None}) != 1:
        raise ConfigError("model.encoder_kwargs: channels, kernels and strides must be lists of positive integers of "
                          "one length, one entry per convolution (for example 'model.encoder_kwargs={channels:[16],"
                          "kernels:[3],strides:[1]}')")
    features = settings["features"]
    if not isinstance(features, int) or features < 1:
        raise ConfigError(f"model.encoder_kwargs.features={features!r} is invalid: it must be a positive integer "
                          "(the linear layer after the convolutions, for example 512)")
    side_h, side_w = height, width
    for kernel, stride in zip(settings["kernels"], settings["strides"], strict=True):
        side_h, side_w = (side_h - kernel) // stride + 1, (side_w - kernel) // stride + 1
    if side_h < 1 or side_w < 1:
        raise ConfigError(f"model.encoder_kwargs: the convolutions (kernels {settings['kernels']}, strides "
                          f"{settings['strides']}) do not fit frames of {height}x{width}: use smaller kernels or "
                          "strides")
    return settings


def frame_size(shape: tuple[int, ...], layout: str) -> tuple[int, int]:
    if layout == "hw":
        return shape[0], shape[1]
    return (shape[1], shape[2]) if layout == "chw" else (shape[0], shape[1])


class ConvEncoder(nn.Module):
    """Frames ``[..., *frame_shape]`` (any leading batch dimensions) -> features ``[..., features]``:
    scaled to [0, 1], put channels first, convolutions and a linear layer, each with a ReLU."""

    def __init__(self, space: gym.spaces.Box, settings: dict[str, Any]):
        super().__init__()
        shape = tuple(int(s) for s in space.shape)
        self.layout = image_layout(shape, settings["layout"])
        self.frame_rank = len(shape)
        channels_in = 1 if self.layout == "hw" else (shape[0] if self.layout == "chw" else shape[2])
        height, width = frame_size(shape, self.layout)
        self.frame_chw = [channels_in, height, width]
        self.scale = integer_scale(space)  # integer frames by their top value; float frames as they are
        convs: list[nn.Module] = []
        for out, kernel, stride in zip(settings["channels"], settings["kernels"], settings["strides"], strict=True):
            convs += [nn.Conv2d(channels_in, out, kernel, stride), nn.ReLU()]
            channels_in = out
        self.convs = nn.Sequential(*convs)
        with torch.no_grad():
            flat = int(self.convs(torch.zeros(1, *self.frame_chw)).numel())
        self.linear = nn.Linear(flat, int(settings["features"]))
        self.features = int(settings["features"])

    def forward(self, obs: Tensor) -> Tensor:
        lead = obs.shape[:obs.dim() - self.frame_rank]
        x = obs.reshape([-1] + list(obs.shape[obs.dim() - self.frame_rank:]))
        if self.layout == "hwc":
            x = x.permute(0, 3, 1, 2)
        elif self.layout == "hw":
            x = x.unsqueeze(1)
        # Channels first in memory too, copied as bytes: on the CPU, conv2d on the permuted view
        # (channels-last strides) took 1.8x as long in the forward on MinAtar's frames.
        x = x.contiguous().float() * self.scale
        x = self.convs(x).flatten(1)
        return F.relu(self.linear(x)).reshape(list(lead) + [self.features])


def make_encoder(space: gym.Space, encoder: str, kwargs: dict[str, Any]) -> ConvEncoder | None:
    """The CNN ``model.encoder`` names for ``space``; None for a vector observation, which the
    trunk reads as it is (after ``model.normalize_obs``, which the policy applies)."""
    kind = choose_encoder(space, encoder)
    assert isinstance(space, gym.spaces.Box)  # choose_encoder refuses every other space
    if kind == "mlp":
        return None
    return ConvEncoder(space, cnn_settings(tuple(space.shape), dict(kwargs)))
