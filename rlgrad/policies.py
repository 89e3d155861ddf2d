"""Policy networks: an MLP trunk, an actor head (a distribution) and, optionally, a critic head V(s).

One class covers the three shapes the configs name:

- ``model=mlp`` (``critic=false``): policy only, the book's REINFORCE network.
- ``model=actor_critic`` (``shared=true``): one trunk, two heads; ``detach_critic`` stops the
  critic's gradient at the trunk (the book's dotted line).
- ``model=actor_critic model.shared=false``: separate actor and critic networks.

``model.encoder=cnn`` (:mod:`rlgrad.encoders`, chosen for image observations) reads the frames
first: the trunk (or the recurrent layer) takes its features; with ``model.shared=false`` the
critic has an encoder of its own.

``model.recurrent=lstm|gru`` puts a recurrent layer (:mod:`rlgrad.recurrent`) before the trunk; its
per-env state goes in and out of :meth:`PolicyNetwork.act_with_state`, and an update replays a
rollout's sequences with :meth:`PolicyNetwork.evaluate_sequences`.

The interface follows Stable-Baselines3: ``forward(obs) -> (distribution, value)``,
``act(obs, deterministic)`` and ``predict_values(obs)``.
"""

from __future__ import annotations

import logging
import math
from typing import cast

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F

from rlgrad.config.schema import ModelConfig
from rlgrad.distributions import CategoricalHead, StateDependentGaussianHead, make_action_head
from rlgrad.encoders import ConvEncoder, integer_scale, make_encoder, stored_dtype
from rlgrad.errors import ConfigError
from rlgrad.normalization import RunningNorm
from rlgrad.recurrent import RecurrentCell, reset_where

log = logging.getLogger("rlgrad")

# Each of the schema's model.activation choices (rlgrad.config.schema.ACTIVATIONS), as a module.
ACTIVATIONS = {
    "tanh": nn.Tanh,
    "relu": nn.ReLU,
    "leaky_relu": nn.LeakyReLU,
    "elu": nn.ELU,
    "gelu": nn.GELU,
}


def cpu_has_bfloat16() -> bool:
    """Whether this CPU runs bfloat16 matrix products natively (oneDNN's AVX512-BF16 or AMX)."""
    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def tanh_(y: Tensor) -> Tensor:
    """``y.tanh_()``, on the CPU by numpy's vectorized tanh on the same memory: torch's CPU tanh
    takes 4-8x as long on a 256 x 64 batch (x86-64 with AVX-512), the largest cost of a CartPole
    PPO step after the matrix products. Agrees with torch's to float32 rounding. Only for a tensor
    no gradient flows through (``tests/test_analytic.py`` checks the gradient by hand that uses it)."""
    if y.device.type != "cpu" or y.requires_grad or y.dtype not in (torch.float32, torch.float64):
        return y.tanh_()
    np.tanh(y.numpy(), out=y.numpy())
    return y


# The activations' functions, for run_mlp.
FUNCTIONS = {nn.Tanh: torch.tanh, nn.ReLU: torch.relu, nn.LeakyReLU: F.leaky_relu, nn.ELU: F.elu, nn.GELU: F.gelu}


def draw(dist, exploration: Tensor | None = None, generator: torch.Generator | None = None) -> Tensor:
    """A training action from ``dist``: a sample, or with gSDE's held noise weights
    (``exploration``) the mean moved by them. The one rule every acting path follows."""
    return dist.sample(generator) if exploration is None else dist.perturb(exploration)


def run_mlp(layers: nn.Sequential, x: Tensor) -> Tensor:
    """``layers(x)`` without nn.Module's per-call machinery (a few µs a layer, paid at every env
    step of the rollout): the same parameters, the same arithmetic."""
    fresh = False  # x is a linear layer's own output, which a tanh may overwrite
    for layer in layers:
        if isinstance(layer, nn.Linear):
            x, fresh = F.linear(x, layer.weight, layer.bias), True
        elif fresh and type(layer) is nn.Tanh and not x.requires_grad:  # acting, evaluating: no graph
            x, fresh = tanh_(x), False
        else:
            x, fresh = FUNCTIONS[type(layer)](x), False
    return x


def linear_pairs(modules: nn.Sequential) -> list[tuple[nn.Linear, nn.Module | None]] | None:
    """An MLP's ``Linear [activation]`` pairs: each linear layer (with a bias) and the module right
    after it, or None after the last one (a head); None where the modules are anything else. What
    the paths that run an MLP without torch's modules (the gradient by hand, the numpy actor) read."""
    pairs: list[tuple[nn.Linear, nn.Module | None]] = []
    for module in modules:
        if type(module) is nn.Linear and module.bias is not None:
            pairs.append((module, None))
        elif pairs and pairs[-1][1] is None and type(module) is not nn.Linear:
            pairs[-1] = (pairs[-1][0], module)
        else:  # two activations in a row, a linear layer without a bias
            return None
    return pairs


def mlp(in_dim: int, widths: list[int], activation: str) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in widths:
        layers += [nn.Linear(in_dim, width), ACTIVATIONS[activation]()]
        in_dim = width
    return nn.Sequential(*layers)


class PolicyNetwork(nn.Module):
    """``reward_clip`` (not None): keep the running statistics of the discounted return here too
    (``return_norm``, see :mod:`rlgrad.normalization`), for ``algo.normalize_reward``."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space, cfg: ModelConfig,
                 reward_clip: float | None = None):
        super().__init__()
        self.has_critic = cfg.critic
        self.shared = cfg.shared or not cfg.critic
        # The actor's CNN (the critic's too when shared); None: a vector observation, read as it is.
        self.encoder: ConvEncoder | None = make_encoder(observation_space, cfg.encoder, dict(cfg.encoder_kwargs))
        self.critic_encoder: ConvEncoder | None = None
        if self.encoder is not None and self.has_critic and not self.shared:
            self.critic_encoder = make_encoder(observation_space, cfg.encoder, dict(cfg.encoder_kwargs))
        if self.encoder is None and cfg.precision != "float32":
            raise ConfigError(f"model.precision={cfg.precision} applies to the CNN encoder, and these observations are "
                              "a vector (no CNN): drop model.precision")
        # bfloat16: the CNN's arithmetic under autocast (the encoders' weights and outputs stay float32).
        self.encoder_dtype = torch.bfloat16 if cfg.precision == "bfloat16" else None
        if self.encoder_dtype is not None and not cpu_has_bfloat16():
            log.warning("model.precision=bfloat16 on a CPU without bfloat16 instructions (AVX512-BF16 or AMX): its "
                        "arithmetic is emulated and slower than float32's; set model.precision=float32 here")
        if self.encoder is None and not cfg.hidden and cfg.recurrent == "none":
            raise ConfigError("model.hidden=[] leaves a vector observation no layer to learn features: give the trunk "
                              "widths, for example model.hidden=[64,64]")
        obs_dim = self.encoder.features if self.encoder is not None else int(cast(gym.spaces.Box, observation_space).shape[0])
        self.obs_dtype = stored_dtype(observation_space)  # how the collector stores them: uint8 frames stay bytes
        if self.obs_dtype == torch.uint8 and cfg.normalize_obs:
            raise ConfigError("model.normalize_obs=true standardizes float observations; frames of bytes are scaled to "
                              "[0, 1] inside the model: drop model.normalize_obs")
        # A flat vector of bytes (flattened frames) reaches the trunk as floats in [0, 1], as a CNN's frames do.
        self.obs_scale = integer_scale(cast(gym.spaces.Box, observation_space)) \
            if self.encoder is None and self.obs_dtype == torch.uint8 \
            else None
        self.obs_norm = RunningNorm(obs_dim, cfg.obs_clip) if cfg.normalize_obs else None
        self.return_norm = RunningNorm((), reward_clip) if reward_clip is not None else None
        self.sde_sample_freq = cfg.sde_sample_freq if cfg.sde else -1
        self.detach_critic = cfg.detach_critic
        self.squash_value = cfg.critic_activation == "tanh"

        self.recurrent = cfg.recurrent != "none"
        self.memory: RecurrentCell | None = None  # the actor's recurrent layer (the critic's too when shared)
        self.critic_memory: RecurrentCell | None = None  # the critic's own (model.shared=false)
        trunk_in = obs_dim
        if self.recurrent:
            self.memory = RecurrentCell(cfg.recurrent, obs_dim, cfg.recurrent_hidden)
            if self.has_critic and not self.shared:
                self.critic_memory = RecurrentCell(cfg.recurrent, obs_dim, cfg.recurrent_hidden)
            trunk_in = cfg.recurrent_hidden
        self.trunk = mlp(trunk_in, list(cfg.hidden), cfg.activation)
        features = cfg.hidden[-1] if cfg.hidden else trunk_in  # hidden=[] (recurrent only): the cell's output
        self.actor = make_action_head(action_space, features, cfg.log_std_init, sde=cfg.sde)
        self.critic_trunk: nn.Sequential | None = None
        if self.has_critic:
            if not self.shared:  # the critic's own copy of the trunk's shape
                self.critic_trunk = mlp(trunk_in, list(cfg.hidden), cfg.activation)
            critic_layers = mlp(features, list(cfg.critic_hidden), cfg.activation)
            last = cfg.critic_hidden[-1] if cfg.critic_hidden else features
            self.critic = nn.Sequential(*critic_layers, nn.Linear(last, 1))
        if cfg.init == "orthogonal":
            self._orthogonal_init()

    @property
    def state_size(self) -> int:
        """The width of one env's recurrent state (0: a feed-forward policy)."""
        return sum(m.state_size for m in (self.memory, self.critic_memory) if m is not None)

    def initial_state(self, batch: int) -> Tensor:
        """The state of ``batch`` envs at an episode's first step: zeros ``[batch, state_size]``."""
        return torch.zeros((batch, self.state_size), device=next(self.parameters()).device)

    def _orthogonal_init(self) -> None:
        # CleanRL / SB3 defaults: sqrt(2) in the trunk, a near-uniform initial policy, unit critic.
        # (Linear and convolution layers: a recurrent cell keeps torch's initialization, as in SB3.)
        for module in self.modules():
            if isinstance(module, nn.Linear | nn.Conv2d):
                nn.init.orthogonal_(module.weight, gain=math.sqrt(2))
                if module.bias is not None:
                    nn.init.zeros_(module.bias)
        # make_action_head returns a CategoricalHead or a Gaussian head, whose mean is an nn.Linear
        head = self.actor.logits if isinstance(self.actor, CategoricalHead) else cast(nn.Linear, self.actor.mean)
        nn.init.orthogonal_(head.weight, gain=0.01)
        if self.has_critic:
            nn.init.orthogonal_(cast(nn.Linear, self.critic[-1]).weight, gain=1.0)

    def _encode(self, encoder: ConvEncoder, frames: Tensor) -> Tensor:
        """``encoder``'s float32 features of ``frames``, computed in ``model.precision``. Autocast
        here rather than inside the encoder keeps the module plain for TorchScript and ONNX."""
        if self.encoder_dtype is None:
            return encoder(frames)
        with torch.autocast(frames.device.type, dtype=self.encoder_dtype):
            features = encoder(frames)
        return features.float()

    def use_float32(self) -> None:
        """Compute the encoder in float32 from now on, whatever ``model.precision`` said (the
        weights are float32 either way): what an export computes, and its check."""
        self.encoder_dtype = None

    def _observe(self, obs: Tensor) -> Tensor:
        """The actor's input from raw observations: the CNN's features, or the (normalized) vector."""
        if self.encoder is not None:
            return self._encode(self.encoder, obs)
        if self.obs_scale is not None:
            obs = obs.float() * self.obs_scale
        return obs if self.obs_norm is None else self.obs_norm.normalize(obs)

    def _critic_input(self, raw: Tensor, observed: Tensor) -> Tensor:
        """What a critic of its own (``model.shared=false``) reads: its own CNN's features of the
        raw frames, else the actor's input (``observed``, a vector)."""
        return observed if self.critic_encoder is None else self._encode(self.critic_encoder, raw)

    def _value(self, critic_input: Tensor, actor_features: Tensor | None) -> Tensor:
        """V from the critic's input (the observation, or its own recurrent layer's output) or
        the actor's features when the trunk is shared."""
        if self.critic_trunk is not None:
            features = run_mlp(self.critic_trunk, critic_input)
        else:
            assert actor_features is not None  # given whenever the critic shares the trunk
            features = actor_features.detach() if self.detach_critic else actor_features
        value = run_mlp(self.critic, features).squeeze(-1)
        return torch.tanh(value) if self.squash_value else value

    def forward(self, obs: Tensor):
        """``(distribution, value)``; value is None for a policy-only network. ``obs`` are raw:
        the policy normalizes them itself when ``model.normalize_obs``. Feed-forward policies only
        (a recurrent one needs its state: :meth:`act_with_state`, :meth:`evaluate_sequences`)."""
        self._feed_forward_only("forward")
        observed = self._observe(obs)
        features = run_mlp(self.trunk, observed)
        dist = self.actor.forward(features)
        value = self._value(self._critic_input(obs, observed), features) if self.has_critic else None
        return dist, value

    def evaluate_rollout(self, obs: Tensor, acting_rows: int):
        """One forward for an update: ``(distribution of obs[:acting_rows], values of every obs)``,
        the last rows being the observations an actor-critic bootstraps from."""
        self._feed_forward_only("evaluate_rollout")
        observed = self._observe(obs)
        features = run_mlp(self.trunk, observed)
        return self.actor.forward(features[:acting_rows]), self._value(self._critic_input(obs, observed), features)

    def _feed_forward_only(self, method: str) -> None:
        if self.recurrent:
            raise RuntimeError(f"{method} is for feed-forward policies: a recurrent one (model.recurrent) needs its "
                               "state, see act_with_state and evaluate_sequences")

    # ---- recurrent policies (model.recurrent) ----------------------------------------------------
    def _split(self, state: Tensor) -> tuple[Tensor, Tensor]:
        """A state row's actor part and critic part (empty without a critic layer of its own)."""
        assert self.memory is not None  # a recurrent policy
        return state[..., :self.memory.state_size], state[..., self.memory.state_size:]

    def act_with_state(self, obs: Tensor, state: Tensor, starts: Tensor, deterministic: bool = False,
                       generator: torch.Generator | None = None,
                       exploration: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """A recurrent policy's :meth:`act`: ``(action, new state)`` from raw ``obs`` ``[B, obs_dim]``
        and each env's ``state`` ``[B, state_size]``; the rows where ``starts`` (bool ``[B]``) is
        true begin an episode and read the initial state instead. The critic's own layer steps
        too: its state must be known where the next rollout starts."""
        assert self.memory is not None  # a recurrent policy
        observed = self._observe(obs)
        actor_state, critic_state = self._split(reset_where(state, starts))
        actor_state = self.memory.step(observed, actor_state)
        if self.critic_memory is not None:
            critic_state = self.critic_memory.step(self._critic_input(obs, observed), critic_state)
        dist = self.actor.forward(run_mlp(self.trunk, self.memory.output(actor_state)))
        action = dist.mode() if deterministic else draw(dist, exploration, generator)
        return action, torch.cat([actor_state, critic_state], dim=-1)

    def evaluate_sequences(self, obs: Tensor, starts: Tensor, state: Tensor, acting_steps: int):
        """A recurrent policy's :meth:`evaluate_rollout`: ``obs`` ``[L, B, obs_dim]`` replayed from
        ``state`` ``[B, state_size]`` (the state before ``obs[0]``), reset where ``starts`` ``[L, B]``
        begins an episode; gradients flow through the whole sequence (truncated backpropagation
        through the rollout; none into ``state``). Returns the distribution of the first
        ``acting_steps x B`` rows and the values of all ``L x B`` rows (row ``t * B + b``), or None."""
        assert self.memory is not None  # a recurrent policy
        batch = obs.shape[1]
        raw, obs = obs, self._observe(obs)
        actor_state, critic_state = self._split(state.detach())
        actor_out = self.memory.replay(obs, starts, actor_state)
        features = run_mlp(self.trunk, actor_out.flatten(0, 1))
        dist = self.actor.forward(features[:acting_steps * batch])
        if not self.has_critic:
            return dist, None
        critic_in = features
        if self.critic_memory is not None:
            critic_in = self.critic_memory.replay(self._critic_input(raw, obs), starts, critic_state).flatten(0, 1)
        return dist, self._value(critic_in, features)

    def act(self, obs: Tensor, deterministic: bool = False, generator: torch.Generator | None = None,
            exploration: Tensor | None = None) -> Tensor:
        """``generator``: where sampled actions draw from (default torch's global one, training's).
        ``exploration``: gSDE's held noise from ``exploration_noise`` (a row of obs per env)."""
        self._feed_forward_only("act")
        dist = self.actor.forward(run_mlp(self.trunk, self._observe(obs)))
        if deterministic:
            return dist.mode()
        return draw(dist, exploration, generator)

    def exploration_noise(self, num_envs: int, generator: torch.Generator | None = None) -> Tensor | None:
        """gSDE (``model.sde``): new noise weights for ``num_envs`` envs, to hold while they act;
        None for every other policy, which draws no random numbers for it (their runs stay the same)."""
        if isinstance(self.actor, StateDependentGaussianHead):
            return self.actor.exploration_noise(num_envs, generator)
        return None

    def predict_values(self, obs: Tensor) -> Tensor:
        if not self.has_critic:
            raise RuntimeError("this policy has no critic (model.critic=false)")
        self._feed_forward_only("predict_values")
        if self.critic_trunk is None:  # the shared trunk's features
            return self._value(obs, run_mlp(self.trunk, self._observe(obs)))
        critic_in = self._encode(self.critic_encoder, obs) if self.critic_encoder is not None else self._observe(obs)
        return self._value(critic_in, None)

