"""The policy network's function evaluated with fixed cell selections and matrix products.

On a CPU this network's cost is per-operation overhead more than arithmetic: a oneDNN convolution
of these tiny boards costs about 0.1 ms forward and 0.27 ms backward whatever its size, four of
them per epoch. A 3x3 convolution without stride over a board of fixed size is a fixed linear map:
each output cell reads a fixed 3x3 window of input cells (zeros where the window leaves the padded
board). So a constant 0/1 *selection* matrix gathers every window with one batched matrix
product, and one more product with the weights (viewed as ``(out, in * 9)``) gives the output.
Both have cheap backward passes and the network's parameters are used as they are, so this
computes the same function as ``PolicyNetwork.forward`` up to floating-point summation order.

Activations are laid out ``(channels, cells, batch)`` and the selection's rows ``(tap, cell)``,
so the windows come out as ``(channels * 9, cells * batch)`` and no layer copies or permutes.
Only the published 7x9 network (fixed paddings) is laid out this way; other board shapes use the
module's own forward. The layers, their paddings and their names come from
``app.core.network_plan``, as ``PolicyNetwork``'s do.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import NamedTuple

import torch

from app.core.gridworld import CELL_KINDS
from app.core.network_plan import (
    CONVOLUTIONS,
    GLOBAL_HEAD,
    GLOBAL_OUT,
    KERNEL,
    LOCAL_IN,
    LOCAL_OUT,
    Convolution,
    Linear,
    Padding,
    PlannedNetwork,
    fixed_input_sizes,
)
from app.core.torch_kernels import relu_backward

TAPS = KERNEL * KERNEL


def selection_matrix(height: int, width: int, top: int, bottom: int, left: int, right: int) -> torch.Tensor:
    """0/1 matrix ``(9 * out_cells, height * width)``: row (tap, cell) picks that tap's input cell.

    The input is padded by the given rows/columns of zeros first; a tap on padding is a zero row.
    """
    out_height, out_width = height + top + bottom - KERNEL + 1, width + left + right - KERNEL + 1
    selection = torch.zeros(TAPS, out_height * out_width, height * width)
    for i in range(out_height):
        for j in range(out_width):
            for di in range(KERNEL):
                for dj in range(KERNEL):
                    r, c = i + di - top, j + dj - left
                    if 0 <= r < height and 0 <= c < width:
                        selection[di * KERNEL + dj, i * out_width + j, r * width + c] = 1.0
    return selection.reshape(TAPS * out_height * out_width, height * width)


@lru_cache(maxsize=16)
def _padded_selection(size: tuple[int, int], padding: Padding) -> torch.Tensor:
    """One shared matrix per layer geometry (every network of a run reads it; nothing writes it):
    building it is a Python loop of ~3 ms, paid by every agent and every lockstep slot move."""
    return selection_matrix(*size, padding.top, padding.bottom, padding.left, padding.right)


class _Affine(NamedTuple):
    """A layer's parameters and the matrix views the products use (views stay valid: the
    optimiser updates parameters in place)."""

    weight: torch.Tensor
    bias: torch.Tensor
    matrix: torch.Tensor  # weight as (out, in)
    bias_column: torch.Tensor  # bias as (out, 1)

    @classmethod
    def of(cls, network: PlannedNetwork, planned: Convolution | Linear) -> _Affine:
        layer = network.layer(planned)
        weight, bias = layer.weight, layer.bias
        assert bias is not None  # every layer of the network has one
        return cls(weight, bias, weight.view(weight.shape[0], -1), bias.unsqueeze(1))

    def relu_columns(self, x: torch.Tensor) -> torch.Tensor:
        return torch.addmm(self.bias_column, self.matrix, x).relu_()

    def column_gradients(self, grad_out: torch.Tensor, inputs: torch.Tensor) -> None:
        """Gradients of y = W x + b for column inputs x."""
        self.weight.grad = (grad_out @ inputs.t()).view_as(self.weight)
        self.bias.grad = grad_out.sum(1)

    def row_gradients(self, grad_out: torch.Tensor, inputs: torch.Tensor) -> None:
        """Gradients of y = x W^T + b for row inputs x."""
        self.weight.grad = grad_out.t() @ inputs
        self.bias.grad = grad_out.sum(0)


class MatmulNetwork:
    """``PolicyNetwork.forward`` for the 7x9 board as selections and matrix products.

    The first layer's windows depend only on the (constant) boards, so ``first_layer_input`` is
    computed once per batch of states and reused by every epoch.
    """

    def __init__(self, network: PlannedNetwork) -> None:
        self.network = network
        dtype = network.layer(CONVOLUTIONS[0]).weight.dtype
        # each convolution's input size and fixed padding on the 7x9 board, from the plan
        selections = [
            _padded_selection(size, planned.fixed_padding).to(dtype)
            for size, planned in zip(fixed_input_sizes(), CONVOLUTIONS, strict=True)
        ]
        affines = [_Affine.of(network, planned) for planned in CONVOLUTIONS]
        self.first, self.first_affine = selections[0], affines[0]
        self.convolutions = list(zip(selections[1:], affines[1:], strict=True))
        self.hidden = _Affine.of(network, GLOBAL_HEAD)
        self.out = _Affine.of(network, GLOBAL_OUT)
        self.local_in = _Affine.of(network, LOCAL_IN)
        self.local_out = _Affine.of(network, LOCAL_OUT)

    def first_layer_input(self, boards: torch.Tensor) -> torch.Tensor:
        """conv1's windows ``(5 * 9, cells * batch)`` of one-hot boards ``(batch, 5, 7, 9)``."""
        batch = boards.shape[0]
        cells = boards.reshape(batch, CELL_KINDS, -1).permute(1, 2, 0)
        return self._windows(self.first, cells.contiguous(), batch)

    def __call__(self, first_input: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        """Logits ``(batch, 4)`` from ``first_layer_input(boards)`` and neighbours ``(batch, 4)``."""
        return self._forward_pass(first_input, local).logits

    def _forward_pass(self, first_input: torch.Tensor, local: torch.Tensor) -> _Activations:
        batch = local.shape[0]
        inputs, outputs = [first_input], [self.first_affine.relu_columns(first_input)]
        for selection, affine in self.convolutions:
            inputs.append(self._windows(selection, outputs[-1], batch))
            outputs.append(affine.relu_columns(inputs[-1]))
        # (64, 4 cells, batch) viewed (256, batch): rows in torch's flatten order of (C, H, W)
        hidden_in = outputs[-1].view(-1, batch)
        hidden = self.hidden.relu_columns(hidden_in)
        global_logits = torch.addmm(self.out.bias_column, self.out.matrix, hidden)
        # the local branch: no activation between its two layers, as published
        local_hidden = torch.addmm(self.local_in.bias, local, self.local_in.matrix.t())
        local_logits = torch.addmm(self.local_out.bias, local_hidden, self.local_out.matrix.t())
        logits = (global_logits.t() + local_logits) / 2
        return _Activations(inputs, outputs, hidden_in, hidden, local_hidden, logits)

    @staticmethod
    def _windows(selection: torch.Tensor, x: torch.Tensor, batch: int) -> torch.Tensor:
        """Every output cell's 3x3 window: ``(channels * 9, out_cells * batch)``."""
        channels = x.shape[0]
        picked = torch.bmm(selection.expand(channels, -1, -1), x.view(channels, -1, batch))
        return picked.view(channels * TAPS, -1)


LossGradient = Callable[[torch.Tensor], torch.Tensor]


class _Activations(NamedTuple):
    """What a forward pass computed, kept for the backward pass."""

    inputs: list[torch.Tensor]  # each convolution's columns (the first one's: the board windows)
    outputs: list[torch.Tensor]  # each convolution's output after its ReLU
    hidden_in: torch.Tensor
    hidden: torch.Tensor
    local_hidden: torch.Tensor
    logits: torch.Tensor


class HandDifferentiatedNetwork(MatmulNetwork):
    """``MatmulNetwork`` with its gradients written out by hand.

    Autograd records a node per operation and replays them one by one; for a network this small
    that bookkeeping costs as much as the products themselves. ``gradients`` runs the forward
    pass, takes the gradient with respect to the logits from a callback, and writes every
    parameter's ``.grad`` by the chain rule. tests/core/test_convolution.py checks it against
    autograd.
    """

    def __init__(self, network: PlannedNetwork) -> None:
        super().__init__(network)
        self.selections_t = [selection.t() for selection, _ in self.convolutions]

    @torch.no_grad()
    def gradients(self, first_input: torch.Tensor, local: torch.Tensor, logit_gradient: LossGradient) -> None:
        """Set ``.grad`` of every parameter, given ``logit_gradient(logits)`` = d loss / d logits."""
        batch = local.shape[0]
        inputs, outputs, hidden_in, hidden, local_hidden, logits = self._forward_pass(first_input, local)
        half = logit_gradient(logits) / 2  # each branch counts 1/2
        self.local_out.row_gradients(half, local_hidden)
        self.local_in.row_gradients(half @ self.local_out.matrix, local)
        grad_global = half.t()
        self.out.column_gradients(grad_global, hidden)
        grad_hidden = relu_backward(self.out.matrix.t() @ grad_global, hidden)
        self.hidden.column_gradients(grad_hidden, hidden_in)
        grad = (self.hidden.matrix.t() @ grad_hidden).view_as(outputs[-1])
        for layer in range(len(self.convolutions) - 1, -1, -1):
            _, affine = self.convolutions[layer]
            grad_pre = relu_backward(grad, outputs[layer + 1])
            affine.column_gradients(grad_pre, inputs[layer + 1])
            channels = affine.weight.shape[1]
            grad_windows = (affine.matrix.t() @ grad_pre).view(channels, -1, batch)
            grad = torch.bmm(self.selections_t[layer].expand(channels, -1, -1), grad_windows).view_as(outputs[layer])
        self.first_affine.column_gradients(relu_backward(grad, outputs[0]), first_input)  # boards need none
