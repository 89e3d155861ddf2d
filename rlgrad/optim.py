"""Adam and RMSprop as small classes over torch's functional kernels.

``torch.optim.adam.adam`` and ``torch.optim.rmsprop.rmsprop`` are the functions that
``torch.optim.Adam`` / ``RMSprop`` call in ``step()``; the classes themselves import
``torch._dynamo`` when built (about a second of start-up). Calling the kernels directly gives the
same arithmetic, bit for bit (tests compare with ``torch.optim``), with no compiler import.

The state is created at once (zeros, step 0: what the first lazy step of ``torch.optim`` creates),
so it can be moved to shared memory for Hogwild workers before any step, and ``state_dict()``
has torch's layout, so a checkpoint loads into either.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch.optim import adam, rmsprop

# Stable-Baselines3's A2C RMSprop (alpha 0.99, eps 1e-5); torch's Adam defaults.
RMSPROP = {"alpha": 0.99, "eps": 1e-5}
ADAM = {"betas": (0.9, 0.999), "eps": 1e-8}
BUFFERS = {"adam": ("exp_avg", "exp_avg_sq"), "rmsprop": ("square_avg",)}


class Optimizer:
    """``kind`` adam | rmsprop over ``params``; foreach kernels (one batched op per step).

    ``state``: per-parameter state dicts to use instead of fresh ones, for example the
    shared-memory tensors of a Hogwild run (steps then update them in place).
    """

    def __init__(self, params, kind: str, lr: float, state: list[dict[str, Tensor]] | None = None):
        if kind not in BUFFERS:
            raise ValueError(f"unknown optimizer {kind!r}")
        self.params = list(params)
        self.kind = kind
        self.lr = float(lr)
        self.hyper = dict(ADAM if kind == "adam" else RMSPROP)
        if state is None:
            state = [{"step": torch.zeros((), dtype=torch.float32),
                      **{name: torch.zeros_like(p, memory_format=torch.preserve_format) for name in BUFFERS[kind]}}
                     for p in self.params]
        if len(state) != len(self.params):
            raise ValueError(f"{len(state)} state entries for {len(self.params)} parameters")
        self.state = state

    def zero_grad(self, set_to_none: bool = True) -> None:
        for p in self.params:
            if set_to_none:
                p.grad = None
            elif p.grad is not None:
                p.grad.zero_()

    @torch.no_grad()
    def step(self) -> None:
        live = [i for i, p in enumerate(self.params) if p.grad is not None]
        if not live:
            return
        params = [self.params[i] for i in live]
        grads = [p.grad for p in params]
        steps = [self.state[i]["step"] for i in live]
        if self.kind == "adam":
            beta1, beta2 = self.hyper["betas"]
            adam.adam(params, grads, [self.state[i]["exp_avg"] for i in live],
                      [self.state[i]["exp_avg_sq"] for i in live], [], steps, foreach=True,
                      amsgrad=False, beta1=beta1, beta2=beta2, lr=self.lr, weight_decay=0.0,
                      eps=self.hyper["eps"], maximize=False)
        else:
            rmsprop.rmsprop(params, grads, [self.state[i]["square_avg"] for i in live], [], [], steps,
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

