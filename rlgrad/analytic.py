"""PPO's gradient by the chain rule, for small feed-forward MLP policies: no autograd graph.

A 64-64 policy on a minibatch of 64-256 rows spends much of a gradient step in autograd's
per-node bookkeeping, not in arithmetic: its backward (a handful of small matrix products) costs
1.2-1.5x its forward on a 2-core machine. Here the forward runs without a graph
and each parameter's gradient is written straight into its ``.grad`` (a view of the optimizer's
one buffer, :mod:`rlgrad.optim`), from the closed forms below. The loss and the terms returned
follow :func:`rlgrad.losses.ppo_loss`'s formulas (the function autograd's path calls), computed
here beside the per-row intermediates the gradient starts from. The matrix products and the
activations run in torch (its threads, MKL); the per-row terms (vectors of a minibatch's 64-256
numbers) in numpy on the same memory, where a call costs about 1 µs against torch's 3-5 µs of
dispatch.

With ``g`` the gradient of the loss with respect to each row's log-probability (the surrogate's
``-A * ratio`` where the unclipped term is the one taken, else 0, times the row's weight):

- Categorical logits ``z``, ``p = softmax(z)``: ``dL/dz = g (onehot(a) - p) + c_ent w p (log p + H)``
  (the entropy term's own gradient, ``dH/dz = -p (log p + H)``);
- a diagonal Gaussian's mean ``mu`` and state-independent ``log_std``, ``u = (a - mu) / std``:
  ``dL/dmu = g u / std``, ``dL/dlog_std = sum over rows of g (u^2 - 1) - c_ent sum(w)``;
- the value ``V``: ``2 c_v w (V_pred - G)``, zero where ``clip_range_vf`` holds the prediction;
- each linear layer ``y = x W^T + b``: ``dW = dy^T x``, ``db = sum(dy)``, ``dx = dy W``; tanh
  ``dy (1 - y^2)``, ReLU ``dy [y > 0]``.

Covered: ``algo=ppo`` with a vector observation (as it is, normalized, or bytes scaled to [0, 1]),
a trunk of linear layers with tanh or ReLU, shared or separate actor and critic networks (any
``critic_hidden``, with or without ``detach_critic``), a Categorical or Gaussian head (not gSDE),
no value squashing, on the CPU. Any other policy (CNN, recurrent, gSDE, another activation, a
GPU) goes through autograd; so does every policy with ``algo.analytic_gradients=false``. ``tests/test_analytic.py``
checks every covered shape against autograd.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from rlgrad.distributions import CategoricalHead, GaussianHead
from rlgrad.policies import PolicyNetwork, linear_pairs, tanh_

ACTIVATIONS = {nn.Tanh: "tanh", nn.ReLU: "relu"}
HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


@dataclass
class Layer:
    linear: nn.Linear
    activation: str | None  # applied after the linear layer; None: none (a head)


def layers_of(modules: nn.Sequential | None) -> list[Layer] | None:
    """``Linear [activation]`` pairs of an MLP, or None where a module or activation is another."""
    if modules is None:
        return []
    pairs = linear_pairs(modules)
    if pairs is None or any(act is not None and type(act) not in ACTIVATIONS for _, act in pairs):
        return None
    return [Layer(linear, None if act is None else ACTIVATIONS[type(act)]) for linear, act in pairs]


def run_layers(layers: list[Layer], x: Tensor) -> list[Tensor]:
    """The input and every layer's output (after its activation): ``[x, y1, y2, ...]``."""
    outputs = [x]
    for layer in layers:
        y = torch.addmm(layer.linear.bias, outputs[-1], layer.linear.weight.t())  # F.linear's own call
        if layer.activation == "tanh":
            y = tanh_(y)
        elif layer.activation == "relu":
            y = y.relu_()
        outputs.append(y)
    return outputs


def weight_grad_into(out: Tensor, grad: Tensor, x: Tensor) -> None:
    """``out = grad^T x``, a linear layer's weight gradient. For a narrow input (CartPole's 4
    features) ``(x^T grad)^T`` is the faster product: MKL takes 3x as long over ``grad^T`` there."""
    if x.shape[1] <= 16 < grad.shape[1]:
        out.copy_(torch.mm(x.t(), grad).t())
    else:
        torch.mm(grad.t(), x, out=out)


def backprop_layers(layers: list[Layer], outputs: list[Tensor], grad: Tensor, need_input: bool) -> Tensor:
    """Writes each layer's ``weight.grad`` and ``bias.grad`` from ``grad`` (dL/d of the last
    output); returns dL/d of the input where ``need_input`` (else the first layer's output's:
    the input's is not computed)."""
    for i in range(len(layers) - 1, -1, -1):
        layer, y, x = layers[i], outputs[i + 1], outputs[i]
        if layer.activation == "tanh":  # autograd's own kernels: grad (1 - y^2), grad [y > 0]
            grad = torch.ops.aten.tanh_backward(grad, y)
        elif layer.activation == "relu":
            grad = torch.ops.aten.threshold_backward(grad, y, 0.0)
        assert layer.linear.weight.grad is not None  # the optimizer's view, attached before the step
        weight_grad_into(layer.linear.weight.grad, grad, x)
        torch.sum(grad, 0, out=layer.linear.bias.grad)
        if i > 0 or need_input:
            grad = grad @ layer.linear.weight
    return grad


class AnalyticPPO:
    """PPO's losses with their gradients already in the policy's ``.grad`` views; built by
    :meth:`for_policy`, which returns None for a policy it does not cover."""

    def __init__(self, policy, trunk: list[Layer], critic_trunk: list[Layer] | None, critic: list[Layer]):
        self.policy = policy
        self.trunk, self.critic_trunk, self.critic = trunk, critic_trunk, critic
        self.gaussian = isinstance(policy.actor, GaussianHead)
        self.head: nn.Linear = policy.actor.mean if self.gaussian else policy.actor.logits

    @classmethod
    def for_policy(cls, policy) -> AnalyticPPO | None:
        if not isinstance(policy, PolicyNetwork):  # another module with the policy's interface
            return None
        if any(p.device.type != "cpu" for p in policy.parameters()):  # on a GPU autograd's overhead is not the cost
            return None
        if (policy.recurrent or policy.encoder is not None or policy.critic_encoder is not None
                or not policy.has_critic or policy.squash_value
                or type(policy.actor) not in (CategoricalHead, GaussianHead)):
            return None
        trunk, critic = layers_of(policy.trunk), layers_of(policy.critic)
        critic_trunk = layers_of(policy.critic_trunk) if policy.critic_trunk is not None else None
        if not trunk or critic is None or (policy.critic_trunk is not None and not critic_trunk):
            return None
        if not critic or critic[-1].activation is not None:  # the value is the last linear layer's output
            return None
        analytic = cls(policy, trunk, critic_trunk, critic)
        covered = {id(p) for p in analytic.parameters()}
        if any(id(p) not in covered for p in policy.parameters()):  # a parameter this path would not train
            return None
        return analytic

    def parameters(self) -> list[Tensor]:
        layers = [*self.trunk, *(self.critic_trunk or []), *self.critic]
        found = [t for layer in layers for t in (layer.linear.weight, layer.linear.bias)]
        found += [self.head.weight, self.head.bias]
        if self.gaussian:
            found.append(self.policy.actor.log_std)
        return found

    @torch.no_grad()
    def __call__(self, obs: Tensor, actions: Tensor, old_log_probs: Tensor, old_values: Tensor, targets: Tensor,
                 advantages: Tensor, weights: Tensor, clip_range: float, clip_range_vf: float | None,
                 value_coef: float, entropy_coef: float) -> dict[str, float]:
        """:func:`rlgrad.losses.ppo_loss`'s terms for the minibatch, as numbers; every covered
        parameter's ``.grad`` holds its gradient of ``terms["loss"]`` (overwritten, not added to)."""
        policy = self.policy
        x = policy._observe(obs)
        actor = run_layers(self.trunk, x)
        features = actor[-1]
        head_out = torch.addmm(self.head.bias, features, self.head.weight.t())  # the logits, or the mean
        critic_trunk = run_layers(self.critic_trunk, x) if self.critic_trunk is not None else None
        critic = run_layers(self.critic, features if critic_trunk is None else critic_trunk[-1])

        # The per-row terms (a few numbers a row): numpy, on the tensors' memory.
        rows = RowData(actions.numpy(), old_log_probs.numpy(), old_values.numpy(), targets.numpy(),
                       advantages.numpy(), weights.numpy())
        if self.gaussian:
            log_std = policy.actor.log_std
            log_prob, entropy, head_grad = gaussian_rows(head_out.numpy(), log_std.detach().numpy(), rows.actions)
        else:
            log_prob, entropy, head_grad = categorical_rows(head_out.numpy(), rows.actions)
        terms, grad_log_probs, grad_values = ppo_rows(log_prob, entropy, critic[-1].numpy()[:, 0], rows, clip_range,
                                                      clip_range_vf, value_coef, entropy_coef)
        grad_head = torch.from_numpy(head_grad(grad_log_probs, entropy_coef * rows.weights))
        if self.gaussian:
            log_std.grad.numpy()[:] = head_grad.log_std_grad

        torch.mm(grad_head.t(), features, out=self.head.weight.grad)
        torch.sum(grad_head, 0, out=self.head.bias.grad)
        grad_features = grad_head @ self.head.weight
        grad_value_out = torch.from_numpy(grad_values[:, None])
        if critic_trunk is None:  # a shared trunk: the critic's gradient joins the actor's there
            if policy.detach_critic:
                backprop_layers(self.critic, critic, grad_value_out, need_input=False)
            else:
                grad_features = grad_features + backprop_layers(self.critic, critic, grad_value_out, need_input=True)
        else:
            assert self.critic_trunk is not None  # with its outputs
            backprop_layers(self.critic_trunk, critic_trunk,
                            backprop_layers(self.critic, critic, grad_value_out, need_input=True), need_input=False)
        backprop_layers(self.trunk, actor, grad_features, need_input=False)
        return dict(zip(TERMS, terms.tolist(), strict=True))


TERMS = ("loss", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction")  # ppo_loss's, in its order


@dataclass
class RowData:
    """A minibatch's per-row inputs, as numpy views."""

    actions: np.ndarray
    old_log_probs: np.ndarray
    old_values: np.ndarray
    targets: np.ndarray
    advantages: np.ndarray
    weights: np.ndarray


def ppo_rows(log_prob: np.ndarray, entropy: np.ndarray, values: np.ndarray, rows: RowData, clip_range: float,
             clip_range_vf: float | None, value_coef: float, entropy_coef: float):
    """:func:`rlgrad.losses.ppo_loss`' formulas in numpy: ``(terms in TERMS' order,
    dL/dlog_prob, dL/dV)`` per row. ``tests/test_analytic.py`` checks them against that function."""
    w = rows.weights
    log_ratio = log_prob - rows.old_log_probs
    ratio = np.exp(log_ratio)
    unclipped = -rows.advantages * ratio
    clipped = -rows.advantages * np.clip(ratio, 1.0 - clip_range, 1.0 + clip_range)
    predicted = values
    if clip_range_vf is not None:
        predicted = rows.old_values + np.clip(values - rows.old_values, -clip_range_vf, clip_range_vf)
    residual = rows.targets - predicted
    policy_loss = np.dot(np.maximum(unclipped, clipped), w)
    value_loss = np.dot(residual * residual, w)
    mean_entropy = np.dot(entropy, w)
    terms = np.array([policy_loss + value_coef * value_loss - entropy_coef * mean_entropy, policy_loss, value_loss,
                      mean_entropy, np.dot((ratio - 1.0) - log_ratio, w),
                      np.dot((np.abs(ratio - 1.0) > clip_range).astype(w.dtype), w)], dtype=w.dtype)
    # dL/dlog_prob: the unclipped term carries the gradient where it is the one taken (where the
    # two are equal, the ratio is inside the clip range and both carry the same one).
    grad_log_probs = np.where(unclipped >= clipped, unclipped * w, 0.0)
    grad_values = (-2.0 * value_coef) * residual * w
    if clip_range_vf is not None:  # zero where the clip holds the prediction
        grad_values *= np.abs(values - rows.old_values) <= clip_range_vf
    return terms, grad_log_probs, grad_values


def row_reduce(op: np.ufunc, x: np.ndarray) -> np.ndarray:
    """``op.reduce(x, axis=1)`` for an ``[n, k]`` array of few columns (a Categorical's actions),
    as ``k - 1`` column-wise calls: numpy's reduction along a short last axis costs about 10 µs
    on 256 x 2, a call on two columns about 1 µs."""
    if x.shape[1] > 8:
        return op.reduce(x, axis=1)
    out = x[:, 0].copy()
    for j in range(1, x.shape[1]):
        op(out, x[:, j], out=out)
    return out


class CategoricalGrad:
    """dL/dlogits from dL/dlog_prob ``g`` and the entropy's weight ``c_ent w`` per row."""

    def __init__(self, probs: np.ndarray, log_probs: np.ndarray, entropy: np.ndarray, taken: np.ndarray):
        self.probs, self.log_probs, self.entropy, self.taken = probs, log_probs, entropy, taken

    def __call__(self, g: np.ndarray, entropy_weights: np.ndarray) -> np.ndarray:
        if entropy_weights.any():
            grad = self.probs * (entropy_weights[:, None] * (self.log_probs + self.entropy[:, None]) - g[:, None])
        else:  # no entropy bonus (the zoo's CartPole): its term is 0
            grad = self.probs * -g[:, None]
        grad.reshape(-1)[self.taken] += g  # one action per row: no index repeats
        return grad


def categorical_rows(logits: np.ndarray, actions: np.ndarray):
    """Categorical's log-prob of ``actions``, entropy and dL/dlogits (log_softmax over the last axis)."""
    n, k = logits.shape
    shifted = logits - row_reduce(np.maximum, logits)[:, None]
    exp = np.exp(shifted)
    total = row_reduce(np.add, exp)[:, None]
    log_probs = shifted - np.log(total)
    probs = exp / total
    entropy = -row_reduce(np.add, probs * log_probs)
    taken = np.arange(0, n * k, k) + actions  # each row's action, as an index into the flat [n, k] array
    return log_probs.reshape(-1)[taken], entropy, CategoricalGrad(probs, log_probs, entropy, taken)


class GaussianGrad:
    """dL/dmean from dL/dlog_prob ``g``; keeps dL/dlog_std (``log_std_grad``) for the caller."""

    def __init__(self, u: np.ndarray, inv_std: np.ndarray):
        self.u, self.inv_std = u, inv_std
        self.log_std_grad: np.ndarray | None = None

    def __call__(self, g: np.ndarray, entropy_weights: np.ndarray) -> np.ndarray:
        grad_u = g[:, None] * self.u
        self.log_std_grad = (grad_u * self.u).sum(axis=0) - g.sum() - entropy_weights.sum()
        return grad_u * self.inv_std


def gaussian_rows(mean: np.ndarray, log_std: np.ndarray, actions: np.ndarray):
    """A diagonal Gaussian's (state-independent ``log_std``) log-prob, entropy and dL/dmean."""
    inv_std = np.exp(-log_std)
    u = (actions - mean) * inv_std  # the standardized action DiagGaussian.log_prob reads
    log_prob = (-0.5 * u * u - log_std - HALF_LOG_2PI).sum(axis=1)
    entropy = np.full(len(mean), (0.5 + HALF_LOG_2PI + log_std).sum(), dtype=mean.dtype)
    return log_prob, entropy, GaussianGrad(u, inv_std)
