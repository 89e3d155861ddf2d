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

from dataclasses import dataclass
from typing import cast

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


@dataclass(frozen=True)
class Segments:
    """A rollout's columns cut into episode segments, to run side by side in one layer call.

    Column ``b``'s steps ``[0, L)`` are cut before every step where ``starts[t, b]`` (``t > 0``);
    segment ``s`` holds the steps ``first[s] .. first[s] + lengths[s] - 1`` of column ``column[s]``,
    and step ``(t, b)`` is step ``offset[t, b]`` of segment ``segment[t, b]``."""

    segment: Tensor  # [L, B] long
    offset: Tensor  # [L, B] long
    lengths: Tensor  # [S] long
    column: Tensor  # [S] long
    first: Tensor  # [S] long

    def padded_rows(self) -> Tensor:
        """``[longest, S]``: each segment's ``i``-th step as its flat row ``t * B + b`` in the rollout,
        or ``L * B`` (a padding row, one past the last) beyond the segment's length."""
        L, B = self.segment.shape
        steps = torch.arange(int(self.lengths.max()), device=self.lengths.device).unsqueeze(1)
        rows = (self.first.unsqueeze(0) + steps) * B + self.column.unsqueeze(0)
        return torch.where(steps < self.lengths.unsqueeze(0), rows, torch.full_like(rows, L * B))


def segments(starts: Tensor) -> Segments:
    """Cut ``[L, B]`` columns at their episode starts (bool ``starts``; ``starts[0]`` cuts nothing:
    a column's first segment begins at 0 either way).

    >>> cut = segments(torch.tensor([[True, False], [False, True], [True, False]]))
    >>> cut.segment.tolist(), cut.offset.tolist(), cut.lengths.tolist(), cut.column.tolist(), cut.first.tolist()
    ([[0, 2], [0, 3], [1, 3]], [[0, 0], [1, 0], [0, 1]], [2, 1, 1, 2], [0, 0, 1, 1], [0, 2, 0, 1])
    """
    L, B = starts.shape
    new = starts.clone()
    new[0] = True
    within = torch.cumsum(new.long(), dim=0) - 1  # each step's segment within its column
    counts = within[-1] + 1
    segment = within + (torch.cumsum(counts, dim=0) - counts).unsqueeze(0)
    steps = torch.arange(L, device=starts.device).unsqueeze(1).expand(L, B)
    columns = torch.arange(B, device=starts.device).unsqueeze(0).expand(L, B)
    first = torch.empty(int(counts.sum()), dtype=torch.long, device=starts.device)
    column = torch.empty_like(first)
    first[segment[new]] = steps[new]
    column[segment[new]] = columns[new]
    lengths = torch.bincount(segment.flatten(), minlength=first.numel())
    return Segments(segment, steps - first[segment], lengths, column, first)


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
        return cast(tuple[Tensor, Tensor, Tensor, Tensor],  # nn.Module's attributes are typed Tensor | Module
                    (layer.weight_ih_l0, layer.weight_hh_l0, layer.bias_ih_l0, layer.bias_hh_l0))

    def step(self, x: Tensor, state: Tensor) -> Tensor:
        """One step for a batch ``x`` ``[B, in_dim]`` from ``state`` ``[B, state_size]``: the new state."""
        weight_ih, weight_hh, bias_ih, bias_hh = self.weights()
        cell = lstm_cell if self.lstm else gru_cell
        return cell(F.linear(x, weight_ih, bias_ih), state, weight_hh, bias_hh)

    def output(self, state: Tensor) -> Tensor:
        """What the layer passes on: ``h``."""
        return state[..., :self.hidden]

    def replay(self, x: Tensor, starts: Tensor, state: Tensor) -> Tensor:
        """``h`` of every step ``[L, B, hidden]`` of a sequence ``x`` ``[L, B, in_dim]`` from
        ``state`` ``[B, state_size]``, reset to the initial state where ``starts`` ``[L, B]`` begins
        an episode: what :meth:`step` after step gives, up to float rounding.

        One call of the fused layer: the columns' episode :func:`segments` run side by side, each
        from its own first state and padded to the longest (the padding's outputs are dropped).
        On the CPU this is several times faster than a call per stretch between resets, or a
        packed sequence, or a loop of steps."""
        if x.shape[1] == 0:  # a rank with no column in a minibatch
            return x.new_zeros((x.shape[0], 0, self.hidden))
        cut = segments(starts)
        # Every segment starts from the initial state, but a column's first one when it goes on with an episode.
        first = torch.zeros((cut.lengths.numel(), self.state_size), dtype=state.dtype, device=state.device)
        first[cut.segment[0]] = reset_where(state, starts[0])
        rows = torch.cat([x.flatten(0, 1), x.new_zeros((1, x.shape[-1]))])  # the last row pads
        h0 = first[:, :self.hidden].unsqueeze(0).contiguous()
        if self.lstm:
            out, _ = self.layer(rows[cut.padded_rows()], (h0, first[:, self.hidden:].unsqueeze(0).contiguous()))
        else:
            out, _ = self.layer(rows[cut.padded_rows()], h0)
        return out[cut.offset, cut.segment]
