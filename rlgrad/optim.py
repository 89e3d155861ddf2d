"""Adam and RMSprop for small policies: torch.optim's arithmetic over one flat gradient buffer.

Two reasons for a class of our own:

- ``torch.optim.Adam`` / ``RMSprop`` import ``torch._dynamo`` when built (about a second of
  start-up, for every run and every sweep job); the arithmetic itself needs none of it.
- A policy of a few thousand parameters in ten tensors spends more time in per-tensor Python and
  kernel overhead than in arithmetic. Here every parameter's ``.grad`` is a view into ONE buffer
  (backward accumulates into it in place), so the norm, the clipping, the exchange between workers
  and the optimizer's moving averages are a handful of operations on one vector.

The update is ``torch.optim``'s, element for element (Adam: ``fused=True``'s kernel, one pass over
the parameters; RMSprop: ``_multi_tensor_rmsprop``'s operations in the same order), and
``tests/test_layout.py`` checks it against ``torch.optim`` bit for bit. ``state_dict()`` has
torch's layout, so a checkpoint loads into either. The state is made at once (zeros, step 0:
what the first lazy step of ``torch.optim`` makes), so a Hogwild run can move it to shared memory
before any step; a worker given such ``state`` (per-parameter tensors) steps them with torch's
functional foreach kernels instead.
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np
import torch
from torch import Tensor
from torch.optim import adam, rmsprop


class Hyperparameters(TypedDict, total=False):
    """An optimizer's hyperparameters besides ``lr``: RMSprop's ``alpha``, Adam's ``betas``, and ``eps``."""

    alpha: float
    betas: tuple[float, float]
    eps: float


# Stable-Baselines3's A2C RMSprop (alpha 0.99, eps 1e-5); torch's Adam defaults.
RMSPROP: Hyperparameters = {"alpha": 0.99, "eps": 1e-5}
ADAM: Hyperparameters = {"betas": (0.9, 0.999), "eps": 1e-8}
BUFFERS = {"adam": ("exp_avg", "exp_avg_sq"), "rmsprop": ("square_avg",)}


def _views(flat: Tensor, like: list[Tensor]) -> list[Tensor]:
    """``flat`` cut into views shaped as ``like``."""
    return [part.view_as(p) for part, p in zip(flat.split([p.numel() for p in like]), like, strict=True)]


class Optimizer:
    """``kind`` adam | rmsprop over ``params``; every gradient lives in ``self.grad``.

    ``state``: per-parameter state dicts to use instead of the optimizer's own flat buffers (the
    shared-memory tensors of a Hogwild run: steps then update them in place).
    """

    def __init__(self, params, kind: str, lr: float, state: list[dict[str, Tensor]] | None = None,
                 eps: float | None = None):
        if kind not in BUFFERS:
            raise ValueError(f"unknown optimizer {kind!r}")
        self.params = list(params)
        self.kind = kind
        self.lr = float(lr)
        self.hyper = (ADAM if kind == "adam" else RMSPROP).copy()
        if eps is not None:  # algo.optimizer_eps (PPO: 1e-5, as SB3 and CleanRL)
            self.hyper["eps"] = float(eps)
        first = self.params[0]
        total = sum(p.numel() for p in self.params)
        self.grad = torch.zeros(total, dtype=first.dtype, device=first.device)
        self.grad_views = _views(self.grad, self.params)
        self.flat: dict[str, Tensor] | None = None
        if state is None:  # our own state: flat buffers, with per-parameter views for the state dict
            self.flat = {name: torch.zeros_like(self.grad) for name in BUFFERS[kind]}
            self.scratch = torch.zeros_like(self.grad)
            self.scratch_views = _views(self.scratch, self.params)
            views = {name: _views(buffer, self.params) for name, buffer in self.flat.items()}
            self.flat_views = views
            # The parameters' step counts as views of one vector: one add per step, not one per parameter.
            self.step_counts = torch.zeros(len(self.params), dtype=torch.float32)
            state = [{"step": self.step_counts[i], **{name: views[name][i] for name in views}}
                     for i in range(len(self.params))]
        if len(state) != len(self.params):
            raise ValueError(f"{len(state)} state entries for {len(self.params)} parameters")
        self.state = state
        self.steps = [entry["step"] for entry in state]
        self.attach_grads()

    def attach_grads(self) -> None:
        """Make every parameter's ``.grad`` its view of ``self.grad`` (backward adds into it)."""
        for p, view in zip(self.params, self.grad_views, strict=True):
            if p.grad is not view:
                p.grad = view

    def zero_grad(self, set_to_none: bool = True) -> None:
        """Zero the one gradient buffer (``set_to_none`` is accepted for torch.optim's signature:
        the gradients stay views of the buffer)."""
        self.grad.zero_()
        self.attach_grads()

    def clip_grad_norm(self, max_norm: float) -> float:
        """Scale the gradient down to ``max_norm`` when it is longer (``math.inf``: never); returns
        its norm before clipping, as ``torch.nn.utils.clip_grad_norm_`` does (its factor
        ``max_norm / (norm + 1e-6)``, capped at 1)."""
        if self.grad.device.type == "cpu":  # numpy on the buffer's memory: 2 calls, not torch's 5
            flat = self.grad.numpy()
            norm = float(np.sqrt(np.dot(flat, flat)))
            factor = max_norm / (norm + 1e-6)
            if factor < 1.0:
                flat *= np.float32(factor) if flat.dtype == np.float32 else factor
            return norm
        norm_tensor = torch.linalg.vector_norm(self.grad)
        if max_norm != float("inf"):
            self.grad.mul_(torch.clamp(max_norm / (norm_tensor + 1e-6), max=1.0))
        return float(norm_tensor)

    @torch.no_grad()
    def step(self) -> None:
        if self.flat is None:
            self._step_shared()
            return
        self.step_counts.add_(1.0)
        g = self.grad
        if self.kind == "rmsprop":
            square_avg = self.flat["square_avg"]
            square_avg.mul_(self.hyper["alpha"]).addcmul_(g, g, value=1 - self.hyper["alpha"])
            torch.sqrt(square_avg, out=self.scratch).add_(self.hyper["eps"])
            torch._foreach_addcdiv_(self.params, self.grad_views, self.scratch_views, value=-self.lr)
            return
        beta1, beta2 = self.hyper["betas"]
        # torch.optim.Adam(fused=True)'s kernel: one pass over the parameters, not seven.
        torch._fused_adam_(self.params, self.grad_views, self.flat_views["exp_avg"], self.flat_views["exp_avg_sq"],
                           [], self.steps, amsgrad=False, lr=self.lr, beta1=beta1, beta2=beta2, weight_decay=0.0,
                           eps=self.hyper["eps"], maximize=False)

    def _step_shared(self) -> None:
        """Per-parameter state (a Hogwild run's shared tensors): torch's functional foreach kernels."""
        if self.kind == "adam":
            beta1, beta2 = self.hyper["betas"]
            adam.adam(self.params, self.grad_views, [s["exp_avg"] for s in self.state],
                      [s["exp_avg_sq"] for s in self.state], [], self.steps, foreach=True, amsgrad=False,
                      beta1=beta1, beta2=beta2, lr=self.lr, weight_decay=0.0, eps=self.hyper["eps"], maximize=False)
        else:
            rmsprop.rmsprop(self.params, self.grad_views, [s["square_avg"] for s in self.state], [], [], self.steps,
                            foreach=True, lr=self.lr, alpha=self.hyper["alpha"], eps=self.hyper["eps"],
                            weight_decay=0.0, momentum=0.0, centered=False)

    def share_memory(self) -> list[dict[str, Tensor]]:
        """Move the state to shared memory (in place); returns it, for the workers to build on."""
        for entry in self.state:
            for value in entry.values():
                value.share_memory_()
        return self.state

    # torch.optim's layout: {"state": {index: {...}}, "param_groups": [{hyperparameters, "params": [indices]}]}
    def state_dict(self) -> dict:
        group = {"lr": self.lr, **self.hyper, "weight_decay": 0.0, "foreach": True,
                 "params": list(range(len(self.params)))}
        return {"state": {i: {k: v.clone() for k, v in entry.items()} for i, entry in enumerate(self.state)},
                "param_groups": [group]}

    def load_state_dict(self, saved: dict) -> None:
        """Copy a saved state in place (shared tensors stay shared). Entries a lazy ``torch.optim``
        never created (no step yet) stay at their initial zeros."""
        (group,) = saved["param_groups"]
        if len(group["params"]) != len(self.params):
            raise ValueError(f"the saved optimizer has {len(group['params'])} parameters, this one {len(self.params)}")
        self.lr = float(group["lr"])
        for position, index in enumerate(group["params"]):
            entry = saved["state"].get(index, {})
            for name, value in entry.items():
                if name in self.state[position]:
                    self.state[position][name].copy_(torch.as_tensor(value))


def lr_schedule(kind: str, lr: float, total_steps: int):
    """``lr_at(step)``: ``constant``, or ``linear`` from ``lr`` at step 0 down to 0 at ``total_steps``
    (rl-zoo's ``lin_<lr>``). A function of the global step: a resumed run continues it exactly.

    >>> at = lr_schedule("linear", 1e-3, 1000)
    >>> at(0), at(250), at(1000), at(2000)
    (0.001, 0.00075, 0.0, 0.0)
    """
    if kind == "linear":
        return lambda step: lr * max(0.0, 1.0 - step / total_steps)
    return lambda step: lr
