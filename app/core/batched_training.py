"""One training epoch of many independent policy networks at once (the ``batched`` numerics).

Each network keeps its own parameters, Adam state, step count and learning rate; they are stacked
as rows of ``(networks, PARAMETER_STRIDE)`` tensors, and every layer's product is one ``bmm`` /
``baddbmm`` over the networks of a group, so the per-operation overhead of an epoch (most of its
cost at these sizes) is paid once per group instead of once per network.

What makes a network's result independent of the others it shares a computation with:

* a group holds networks of one *padded state count* (``padded_states``: the distinct states of X
  rounded up to a multiple of ``STATE_BUCKET``); the padding is a function of the network's own
  X, never of the group, and padded states have no entries, so their gradient is exactly zero;
* every batched product computes each network's matrices on their own (torch's CPU ``bmm`` runs
  one product per batch item), the softmax is over the last dimension of a contiguous tensor, and
  the entries of X are gathered and scattered per row (padded entries go to a discarded column);
* Adam (``RowAdam``) updates each row on its own: torch.optim.Adam(fused=True)'s kernel takes a
  list of tensors and updates each with its own step count, so one call serves every row of a
  learning rate. (A hand-written Adam over the stacked rows, nine passes over ``networks x
  78,088`` floats, measured 5-10x slower than the kernel's one pass per row, which stays in cache.)

tests/core/test_lockstep.py checks all three: the gradients against the fast numerics', Adam
against ``torch.optim.Adam(fused=True)`` bit for bit, and a network's bits alone against the same
network in groups.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from app.core import torch_kernels
from app.core.convolution import TAPS, selection_matrix
from app.core.gridworld import ACTIONS, CELL_KINDS
from app.core.network_plan import (
    CONVOLUTIONS,
    GLOBAL_HEAD,
    GLOBAL_OUT,
    LINEARS,
    LOCAL_IN,
    LOCAL_OUT,
    Convolution,
    Linear,
    fixed_input_sizes,
    output_size,
)
from app.core.policy import PROBABILITY_EPSILON, PreferenceBatch
from app.core.torch_kernels import relu_backward

STATE_BUCKET = 4  # distinct states are padded to a multiple of this (part of the numerics' definition)
ROW_ALIGNMENT = 64  # floats; a row starting on a multiple keeps every element on the same vector lane
ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8
PAIR_SIGNS = torch.tensor([1.0, -1.0])
ENTRY_ALIGNMENT = 8  # a group's entry count is rounded up to this (padding entries are discarded)


def padded_states(distinct_states: int) -> int:
    """The state count a network with this many distinct states in X trains with."""
    return max(1, math.ceil(distinct_states / STATE_BUCKET)) * STATE_BUCKET


@dataclass(frozen=True)
class ParameterSlice:
    """Where one parameter lives in a row: its offset and shape, in ``PolicyNetwork.parameters()`` order."""

    offset: int
    shape: tuple[int, ...]

    @property
    def size(self) -> int:
        return math.prod(self.shape)


def _layer_shapes(planned: Convolution | Linear) -> tuple[tuple[int, ...], tuple[int, ...]]:
    if isinstance(planned, Convolution):
        return (planned.out_channels, planned.in_channels, 3, 3), (planned.out_channels,)
    return (planned.out_features, planned.in_features), (planned.out_features,)


def _parameter_layout() -> dict[str, tuple[ParameterSlice, ParameterSlice]]:
    layout: dict[str, tuple[ParameterSlice, ParameterSlice]] = {}
    offset = 0
    layers: tuple[Convolution | Linear, ...] = (*CONVOLUTIONS, *LINEARS)
    for planned in layers:  # PolicyNetwork's registration order
        weight_shape, bias_shape = _layer_shapes(planned)
        weight = ParameterSlice(offset, weight_shape)
        bias = ParameterSlice(offset + weight.size, bias_shape)
        layout[planned.name] = (weight, bias)
        offset = bias.offset + bias.size
    return layout


LAYOUT = _parameter_layout()
PARAMETERS = sum(w.size + b.size for w, b in LAYOUT.values())  # 78,088
PARAMETER_STRIDE = math.ceil(PARAMETERS / ROW_ALIGNMENT) * ROW_ALIGNMENT


def _weight(rows: torch.Tensor, planned: Convolution | Linear) -> torch.Tensor:
    """The layer's weights of every row as ``(rows, out, in)`` (a view)."""
    weight, _ = LAYOUT[planned.name]
    return rows[:, weight.offset : weight.offset + weight.size].view(len(rows), weight.shape[0], -1)


def _bias(rows: torch.Tensor, planned: Convolution | Linear) -> torch.Tensor:
    _, bias = LAYOUT[planned.name]
    return rows[:, bias.offset : bias.offset + bias.size]


_SELECTIONS = [
    selection_matrix(*size, *planned.fixed_padding)
    for size, planned in zip(fixed_input_sizes(), CONVOLUTIONS, strict=True)
]
_SELECTIONS_T = [selection.t().contiguous() for selection in _SELECTIONS]
_OUT_CELLS = [
    output_size(*size, planned.fixed_padding) for size, planned in zip(fixed_input_sizes(), CONVOLUTIONS, strict=True)
]


@dataclass(frozen=True)
class NetworkInputs:
    """One network's X, padded to ``states`` (``padded_states``), as a group epoch reads it."""

    states: int
    first_input: torch.Tensor  # conv1's windows (5 * 9, cells * states)
    local: torch.Tensor  # (states, 4)
    read: torch.Tensor  # (entries * 2,) positions of p(first), p(second) in (states * 4)
    mu: torch.Tensor  # (entries,)
    entries: int

    @classmethod
    def of(cls, batch: PreferenceBatch) -> NetworkInputs:
        distinct = batch.boards.shape[0]
        states = padded_states(distinct)
        boards = F.pad(batch.boards, (0, 0, 0, 0, 0, 0, 0, states - distinct))
        cells = boards.reshape(states, CELL_KINDS, -1).permute(1, 2, 0).contiguous()
        windows = torch.bmm(_SELECTIONS[0].expand(CELL_KINDS, -1, -1), cells).view(CELL_KINDS * TAPS, -1)
        local = F.pad(batch.local, (0, 0, 0, states - distinct))
        return cls(states, windows, local, batch.flat_pairs.reshape(-1), batch.mu, len(batch.mu))

    def padded_entries(self, entries: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(read, write, mu) padded to ``entries``; padding reads p at 0 and writes to the
        discarded column ``states * 4``."""
        extra = entries - self.entries
        discard = self.states * len(ACTIONS)
        read = F.pad(self.read, (0, 2 * extra))
        write = F.pad(self.read, (0, 2 * extra), value=discard)
        return read, write, F.pad(self.mu, (0, extra), value=0.5)


@dataclass(frozen=True)
class GroupInputs:
    """The stacked inputs of a group of networks with one padded state count."""

    states: int
    first_input: torch.Tensor  # (networks, 45, 35 * states)
    local: torch.Tensor  # (networks, states, 4)
    read: torch.Tensor  # (networks, 2 * entries)
    write: torch.Tensor
    mu: torch.Tensor  # (networks, entries)
    counts: torch.Tensor  # (networks, 1): each network's real entry count

    @classmethod
    def stack(cls, members: Sequence[NetworkInputs]) -> GroupInputs:
        states = members[0].states
        if any(m.states != states for m in members):
            raise ValueError("a group holds networks of one padded state count")
        entries = math.ceil(max(m.entries for m in members) / ENTRY_ALIGNMENT) * ENTRY_ALIGNMENT
        padded = [m.padded_entries(entries) for m in members]
        return cls(
            states,
            torch.stack([m.first_input for m in members]),
            torch.stack([m.local for m in members]),
            torch.stack([p[0] for p in padded]),
            torch.stack([p[1] for p in padded]),
            torch.stack([p[2] for p in padded]),
            torch.tensor([[float(m.entries)] for m in members]),
        )


def _window_cells(selection: torch.Tensor) -> torch.Tensor:
    """Per row (tap, out cell) of a 0/1 selection, the input cell it picks, or the number of
    input cells (a zero cell appended) where the tap is on padding."""
    picks = selection.argmax(1)
    return torch.where(selection.sum(1) > 0, picks, selection.shape[1])


_WINDOW_CELLS = [_window_cells(selection) for selection in _SELECTIONS]


def _windows(layer: int, x: torch.Tensor, states: int) -> torch.Tensor:
    """Convolution ``layer``'s 3x3 windows of ``x`` (rows, channels, cells * states):
    ``(rows, channels * 9, out_cells * states)``. Gathered, not multiplied: the selection
    product sums one ``1 * x`` with zeros, which is ``x`` exactly, so the bits are the same."""
    rows, channels = x.shape[0], x.shape[1]
    cells = F.pad(x.view(rows, channels, -1, states), (0, 0, 0, 1))  # one zero cell for the padding taps
    return cells.index_select(2, _WINDOW_CELLS[layer]).view(rows, channels * TAPS, -1)


def _affine_relu(rows: torch.Tensor, planned: Convolution | Linear, x: torch.Tensor) -> torch.Tensor:
    return torch.baddbmm(_bias(rows, planned).unsqueeze(2), _weight(rows, planned), x).relu_()


def group_logits(rows: torch.Tensor, inputs: GroupInputs) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Logits ``(networks, states, 4)`` of each row's network on its own states, and the
    activations the backward pass needs."""
    states = inputs.states
    columns = [inputs.first_input]
    outputs = [_affine_relu(rows, CONVOLUTIONS[0], inputs.first_input)]
    for layer, planned in enumerate(CONVOLUTIONS[1:], start=1):
        columns.append(_windows(layer, outputs[-1], states))
        outputs.append(_affine_relu(rows, planned, columns[-1]))
    hidden_in = outputs[-1].view(len(rows), -1, states)  # (rows, 256, states), torch's flatten order
    hidden = _affine_relu(rows, GLOBAL_HEAD, hidden_in)
    global_logits = torch.baddbmm(_bias(rows, GLOBAL_OUT).unsqueeze(2), _weight(rows, GLOBAL_OUT), hidden)
    # the local branch: no activation between its two layers, as published
    local_hidden = torch.baddbmm(
        _bias(rows, LOCAL_IN).unsqueeze(1), inputs.local, _weight(rows, LOCAL_IN).transpose(1, 2)
    )
    local_logits = torch.baddbmm(
        _bias(rows, LOCAL_OUT).unsqueeze(1), local_hidden, _weight(rows, LOCAL_OUT).transpose(1, 2)
    )
    logits = ((global_logits.transpose(1, 2) + local_logits) / 2).contiguous()
    return logits, [*columns, *outputs, hidden_in, hidden, local_hidden]


def preference_logit_gradients(logits: torch.Tensor, inputs: GroupInputs) -> torch.Tensor:
    """d (eq. 1 loss of each network on its own X) / d logits, by hand (as
    ``app.core.policy.preference_logit_gradient``, per row)."""
    networks, states, actions = logits.shape
    probabilities = torch.softmax(logits, dim=2)
    flat = probabilities.view(networks, states * actions)
    picked = (flat.gather(1, inputs.read) + PROBABILITY_EPSILON).view(networks, -1, 2)
    rho = picked[:, :, 0] / picked.sum(2)
    scale = ((rho - inputs.mu) / inputs.counts).unsqueeze(2)
    grad_picked = scale * PAIR_SIGNS / picked
    grad = logits.new_zeros(networks, states * actions + 1)  # the last column takes the padding
    grad.scatter_add_(1, inputs.write, grad_picked.view(networks, -1))
    grad = grad[:, : states * actions].view(networks, states, actions)
    return probabilities * (grad - (grad * probabilities).sum(2, keepdim=True))


def group_gradients(rows: torch.Tensor, inputs: GroupInputs, out: torch.Tensor | None = None) -> torch.Tensor:
    """Each row's gradient of its network's loss, laid out as the rows ``(networks, PARAMETER_STRIDE)``:
    written into ``out`` (a tensor of that shape, or a view of one) when given, so that no
    gradient is stacked or copied after it is computed."""
    networks, states = len(rows), inputs.states
    if out is None:
        out = rows.new_zeros(networks, PARAMETER_STRIDE)
    logits, saved = group_logits(rows, inputs)
    layers = len(CONVOLUTIONS)
    columns, outputs = saved[:layers], saved[layers : 2 * layers]
    hidden_in, hidden, local_hidden = saved[2 * layers :]
    half = preference_logit_gradients(logits, inputs) / 2  # (rows, states, 4); each branch counts 1/2
    torch.bmm(half.transpose(1, 2), local_hidden, out=_weight(out, LOCAL_OUT))
    torch.sum(half, 1, out=_bias(out, LOCAL_OUT))
    grad_local_hidden = torch.bmm(half, _weight(rows, LOCAL_OUT))
    torch.bmm(grad_local_hidden.transpose(1, 2), inputs.local, out=_weight(out, LOCAL_IN))
    torch.sum(grad_local_hidden, 1, out=_bias(out, LOCAL_IN))
    grad_global = half.transpose(1, 2)  # (rows, 4, states)
    torch.bmm(grad_global, hidden.transpose(1, 2), out=_weight(out, GLOBAL_OUT))
    torch.sum(grad_global, 2, out=_bias(out, GLOBAL_OUT))
    grad_hidden = relu_backward(torch.bmm(_weight(rows, GLOBAL_OUT).transpose(1, 2), grad_global), hidden)
    torch.bmm(grad_hidden, hidden_in.transpose(1, 2), out=_weight(out, GLOBAL_HEAD))
    torch.sum(grad_hidden, 2, out=_bias(out, GLOBAL_HEAD))
    grad = torch.bmm(_weight(rows, GLOBAL_HEAD).transpose(1, 2), grad_hidden).view_as(outputs[-1])
    for layer in range(layers - 1, -1, -1):
        planned = CONVOLUTIONS[layer]
        grad_pre = relu_backward(grad, outputs[layer])
        torch.bmm(grad_pre, columns[layer].transpose(1, 2), out=_weight(out, planned))
        torch.sum(grad_pre, 2, out=_bias(out, planned))
        if layer == 0:
            break  # the boards need no gradient
        grad_windows = torch.bmm(_weight(rows, planned).transpose(1, 2), grad_pre)
        channels = planned.in_channels
        grad_windows = grad_windows.view(networks * channels, -1, states)
        cells = _SELECTIONS[layer].shape[1]
        scattered = grad_windows.new_zeros(networks * channels, cells + 1, states)
        scattered.index_add_(1, _WINDOW_CELLS[layer], grad_windows)
        grad = scattered[:, :cells].reshape(outputs[layer - 1].shape)
    return out


class RowAdam:
    """Adam for rows of independent parameters, each row with its own moments, step count and
    learning rate: per row exactly ``torch.optim.Adam(fused=True)``'s update (default betas and
    eps, no weight decay), as ``DirectAdam`` calls it, one kernel call per learning rate for all
    the rows of a group. Without torch's private kernel each row gets a ``torch.optim.Adam(fused=True)``
    of its own (the same bits, slower)."""

    def __init__(self, parameters: torch.Tensor) -> None:
        self.parameters = parameters[:, :PARAMETERS]
        self.exp_avgs = torch.zeros_like(self.parameters)
        self.exp_avg_sqs = torch.zeros_like(self.parameters)
        self.steps = [torch.zeros((), dtype=torch.float32) for _ in range(len(parameters))]
        self._fallback: dict[int, tuple[torch.Tensor, torch.optim.Adam]] = {}

    def reset(self, row: int, learning_rate: float) -> None:
        """A fresh optimiser state for a new network in ``row``."""
        self.exp_avgs[row].zero_()
        self.exp_avg_sqs[row].zero_()
        self.steps[row].zero_()
        if not torch_kernels.has_fused_adam():
            view = self.parameters[row]  # the optimiser knows this view object: its .grad is read
            self._fallback[row] = (view, torch.optim.Adam([view], lr=learning_rate, fused=True))

    @property
    def can_reorder(self) -> bool:
        """Whether ``reorder`` may move rows (not with the fallback's per-row torch optimisers)."""
        return torch_kernels.has_fused_adam()

    @torch.no_grad()
    def reorder(self, order: Sequence[int]) -> list[int]:
        """Move row ``order[i]`` to row ``i`` (parameters, moments and step count; a row's values
        are copied unchanged); returns the rows that changed."""
        if not self.can_reorder:
            raise RuntimeError("rows cannot move while the fallback's optimisers hold them")
        moved = [row for row, source in enumerate(order) if row != source]
        if moved:
            targets, sources = torch.tensor(moved), torch.tensor([order[row] for row in moved])
            for tensor in (self.parameters, self.exp_avgs, self.exp_avg_sqs):
                tensor[targets] = tensor[sources]
            self.steps = [self.steps[source] for source in order]
        return moved

    @torch.no_grad()
    def step(self, rows: Sequence[int], grads: Sequence[torch.Tensor], learning_rates: Sequence[float]) -> None:
        """One update of ``rows`` from their gradients ``grads`` (one row each, in that order: rows
        of a ``(networks, PARAMETER_STRIDE)`` tensor, or of several)."""
        if not torch_kernels.has_fused_adam():
            for row, grad, learning_rate in zip(rows, grads, learning_rates, strict=True):
                view, optimizer = self._fallback[row]
                optimizer.param_groups[0]["lr"] = learning_rate
                view.grad = grad[:PARAMETERS]
                optimizer.step()
            return
        by_rate: defaultdict[float, list[int]] = defaultdict(list)
        for position, learning_rate in enumerate(learning_rates):
            by_rate[learning_rate].append(position)
        for learning_rate, positions in by_rate.items():
            chosen = [rows[p] for p in positions]
            for row in chosen:
                self.steps[row] += 1
            torch_kernels.fused_adam_step(
                [self.parameters[row] for row in chosen],
                [grads[p][:PARAMETERS] for p in positions],
                [self.exp_avgs[row] for row in chosen],
                [self.exp_avg_sqs[row] for row in chosen],
                [self.steps[row] for row in chosen],
                lr=learning_rate,
                betas=ADAM_BETAS,
                eps=ADAM_EPS,
            )
