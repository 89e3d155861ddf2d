"""PPO's gradient by the chain rule, for small feed-forward MLP policies: no autograd graph.

A 64-64 policy on a minibatch of 64-256 rows spends much of a gradient step in autograd's
per-node bookkeeping, not in arithmetic: its backward (a handful of small matrix products) costs
1.2-1.5x its forward on a 2-core machine. Here the forward runs without a graph
and each parameter's gradient is written straight into its ``.grad`` (a view of the optimizer's
one buffer, :mod:`rlgrad.optim`), from the closed forms below. The loss and the terms returned are
:func:`rlgrad.losses.ppo_loss_parts`' (the function autograd's path calls), with the per-row
intermediates the gradient starts from.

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
no value squashing. Any other policy (CNN, recurrent, gSDE, another activation) goes through
autograd; so does every policy with ``algo.analytic_gradients=false``. ``tests/test_analytic.py``
checks every covered shape against autograd.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from rlgrad import losses
from rlgrad.distributions import CategoricalHead, GaussianHead
from rlgrad.policies import PolicyNetwork, tanh_

ACTIVATIONS = {nn.Tanh: "tanh", nn.ReLU: "relu"}


@dataclass
class Layer:
    linear: nn.Linear
    activation: str | None  # applied after the linear layer; None: none (a head)


def layers_of(modules: nn.Sequential | None) -> list[Layer] | None:
    """``Linear [activation]`` pairs of an MLP, or None where a module is anything else."""
    if modules is None:
        return []
    layers: list[Layer] = []
    for module in modules:
        if type(module) is nn.Linear and module.bias is not None:
            layers.append(Layer(module, None))
        elif type(module) in ACTIVATIONS and layers and layers[-1].activation is None:
            layers[-1].activation = ACTIVATIONS[type(module)]
        else:
            return None
    return layers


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
                 value_coef: float, entropy_coef: float) -> dict[str, Tensor]:
        """:func:`rlgrad.losses.ppo_loss`'s terms for the minibatch; every covered parameter's
        ``.grad`` holds its gradient of ``terms["loss"]`` (overwritten, not added to)."""
        policy = self.policy
        x = policy._observe(obs)
        actor = run_layers(self.trunk, x)
        features = actor[-1]
        dist = policy.actor.forward(features)  # the policy's own distribution: its log-probs and entropy
        critic_trunk = run_layers(self.critic_trunk, x) if self.critic_trunk is not None else None
        critic = run_layers(self.critic, features if critic_trunk is None else critic_trunk[-1])
        values = critic[-1].squeeze(-1)

        entropy = dist.entropy()
        terms, parts = losses.ppo_loss_parts(dist.log_prob(actions), old_log_probs, entropy, values, old_values,
                                             targets, advantages, weights, clip_range, clip_range_vf, value_coef,
                                             entropy_coef)

        # dL/dlog_prob: the unclipped term carries the gradient where it is the one taken (where
        # the two are equal, the ratio is inside the clip range and both carry the same one).
        grad_log_probs = torch.where(parts.unclipped >= parts.clipped, parts.unclipped * weights, 0.0)
        if self.gaussian:
            log_std = policy.actor.log_std
            inv_std = torch.exp(-log_std)
            u = (actions - dist.mean) * inv_std  # the standardized action DiagGaussian.log_prob reads
            grad_u = grad_log_probs.unsqueeze(-1) * u
            grad_head = grad_u * inv_std
            log_std.grad.copy_((grad_u * u).sum(0) - grad_log_probs.sum() - entropy_coef * weights.sum())
        else:
            grad_rows = grad_log_probs.unsqueeze(-1)
            if entropy_coef:  # log_softmax and its exp, kept by the distribution
                grad_head = dist.probs * (entropy_coef * weights.unsqueeze(-1)
                                          * (dist.log_probs + entropy.unsqueeze(-1)) - grad_rows)
            else:  # no entropy bonus (the zoo's CartPole): its term is 0
                grad_head = dist.probs * -grad_rows
            grad_head.scatter_add_(-1, actions.long().unsqueeze(-1), grad_rows)
        grad_values = (-2.0 * value_coef) * parts.residual * weights
        if clip_range_vf is not None:  # zero where the clip holds the prediction
            grad_values = grad_values * ((values - old_values).abs() <= clip_range_vf)

        torch.mm(grad_head.t(), features, out=self.head.weight.grad)
        torch.sum(grad_head, 0, out=self.head.bias.grad)
        grad_features = grad_head @ self.head.weight
        grad_value_out = grad_values.unsqueeze(-1)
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
        return terms
