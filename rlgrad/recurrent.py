"""Recurrent layers for ``model.recurrent=lstm|gru``: the cells' arithmetic, the per-env state and
the unroll of a rollout with its episode resets, as functions testable without an env.

Where the layer sits (SB3's RecurrentPPO layout): the (normalized) observation goes into the cell
of ``model.recurrent_hidden`` units, the cell's output into the MLP trunk (``model.hidden``, which
may be ``[]``: the heads then read the cell's output), the trunk's into the heads. With
``model.shared=false`` the critic has a cell and trunk of its own (SB3's ``enable_critic_lstm``).

The state of one env is one flat row, ``[actor h | actor c | critic h | critic c]`` (a GRU has no
``c``; a shared critic no critic part): what the collector carries, a checkpoint saves and an
export takes. The initial state is all zeros, and :func:`reset_where` puts it back at every
episode start.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional as F

KINDS = ("lstm", "gru")


def lstm_cell(gates_x: Tensor, state: Tensor, weight_hh: Tensor, bias_hh: Tensor) -> Tensor:
    """One LSTM step (torch.nn.LSTMCell's arithmetic, gates i, f, g, o). ``gates_x``: the input's
    projection ``x @ W_ih^T + b_ih``; ``state``: ``[h | c]``; returns the new ``[h | c]``."""
    hidden = weight_hh.shape[1]
    h, c = state[..., :hidden], state[..., hidden:]
    i, f, g, o = (gates_x + F.linear(h, weight_hh, bias_hh)).chunk(4, dim=-1)
    c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
    h = torch.sigmoid(o) * torch.tanh(c)
    return torch.cat([h, c], dim=-1)


def gru_cell(gates_x: Tensor, state: Tensor, weight_hh: Tensor, bias_hh: Tensor) -> Tensor:
    """One GRU step (torch.nn.GRUCell's arithmetic, gates r, z, n); ``state`` is ``h``."""
    x_r, x_z, x_n = gates_x.chunk(3, dim=-1)
    h_r, h_z, h_n = F.linear(state, weight_hh, bias_hh).chunk(3, dim=-1)
    r = torch.sigmoid(x_r + h_r)
    z = torch.sigmoid(x_z + h_z)
    n = torch.tanh(x_n + r * h_n)
    return (1 - z) * n + z * state


def reset_where(state: Tensor, starts: Tensor) -> Tensor:
    """``state`` with the rows of ``starts`` (bool ``[B]``) set to the initial state (zeros).

    >>> reset_where(torch.ones(3, 2), torch.tensor([False, True, False])).tolist()
    [[1.0, 1.0], [0.0, 0.0], [1.0, 1.0]]
    """
    return torch.where(starts.unsqueeze(-1), torch.zeros_like(state), state)


def stretches(starts: Tensor) -> list[tuple[int, int]]:
    """The spans ``[t0, t1)`` of a sequence that run as one fused layer call: a span ends before
    every step at which some row (bool ``starts`` ``[L, B]``) begins an episode, so that its state
    can be reset there. (A packed call over episode segments would be one call, but its backward is
    several times slower on the CPU than these few plain ones.)

    >>> stretches(torch.tensor([[True, False], [False, False], [False, True], [False, False]]))
    [(0, 2), (2, 4)]
    """
    cuts = (torch.nonzero(starts[1:].any(dim=1)).flatten() + 1).tolist()
    bounds = [0, *cuts, starts.shape[0]]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


class RecurrentCell(nn.Module):
    """One LSTM or GRU layer: a torch.nn.LSTM / GRU (its parameters, names and initialization),
    stepped by :func:`lstm_cell` / :func:`gru_cell` while acting, and run fused over the stretches
    of a rollout between episode starts when an update replays it (:meth:`replay`)."""

    def __init__(self, kind: str, in_dim: int, hidden: int):
        super().__init__()
        if kind not in KINDS:
            raise ValueError(f"unknown recurrent kind {kind!r}: choose one of {', '.join(KINDS)}")
        self.lstm = kind == "lstm"
        self.hidden = hidden
        self.state_size = 2 * hidden if self.lstm else hidden
        self.layer = nn.LSTM(in_dim, hidden) if self.lstm else nn.GRU(in_dim, hidden)

    def weights(self) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(W_ih, W_hh, b_ih, b_hh)``, torch.nn.LSTMCell's / GRUCell's layout."""
        layer = self.layer
        return layer.weight_ih_l0, layer.weight_hh_l0, layer.bias_ih_l0, layer.bias_hh_l0

    def step(self, x: Tensor, state: Tensor) -> Tensor:
        """One step for a batch ``x`` ``[B, in_dim]`` from ``state`` ``[B, state_size]``: the new state."""
        weight_ih, weight_hh, bias_ih, bias_hh = self.weights()
        cell = lstm_cell if self.lstm else gru_cell
        return cell(F.linear(x, weight_ih, bias_ih), state, weight_hh, bias_hh)

    def output(self, state: Tensor) -> Tensor:
        """What the layer passes on: ``h``."""
        return state[..., :self.hidden]

    def replay(self, x: Tensor, starts: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        """A sequence ``x`` ``[L, B, in_dim]`` from ``state`` ``[B, state_size]``, reset to the
        initial state where ``starts`` ``[L, B]`` begins an episode: ``(h of every step
        [L, B, hidden], the last state)``, what :meth:`step` after step gives (up to float
        rounding), in one fused layer call per :func:`stretches` span."""
        outputs = []
        for t0, t1 in stretches(starts):
            state = reset_where(state, starts[t0])
            h0 = state[:, :self.hidden].unsqueeze(0).contiguous()
            if self.lstm:
                out, (h, c) = self.layer(x[t0:t1], (h0, state[:, self.hidden:].unsqueeze(0).contiguous()))
                state = torch.cat([h[0], c[0]], dim=-1)
            else:
                out, h = self.layer(x[t0:t1], h0)
                state = h[0]
            outputs.append(out)
        return torch.cat(outputs) if outputs else x.new_zeros((0, x.shape[1], self.hidden)), state
