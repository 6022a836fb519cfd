"""The 7x9 policy network's epoch with no selection products and no allocation: the ``lean`` numerics.

``HandDifferentiatedNetwork`` (``app.core.convolution``) spends most of an epoch on overhead, not
arithmetic: 116 torch calls an epoch, most of them allocating their output, and 0/1 selection
products that add about a fifth to the convolutions' arithmetic. This module computes the same
function another way:

- A convolution's 3x3 windows are *gathered* (``index_select``) from its input, which carries
  one extra all-zero cell that every tap on the padding points to; the backward pass scatters
  them back (``index_add_``). A gather copies values exactly, so the forward pass is the
  selection product's, value for value.
- Every intermediate lives in a workspace made once per batch size and written with ``out=``;
  the gradients are written straight into one flat buffer beside one flat parameter buffer, so
  Adam's update is one fused call over one tensor.
- The small products and elementwise steps (the local branch, the output layer, the loss's
  gradient) run in numpy on views of the same memory: a numpy call on a few hundred numbers
  costs about a microsecond, a torch call four to five.

Different kernels sum in different orders, so results differ from ``fast`` by floating-point
noise: this is a numerics of its own (``"lean"``, ``app.core.numerics``), never a silent
replacement. tests/core/test_lean_network.py checks its gradients against autograd.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from app.core.convolution import TAPS, MatmulNetwork, selection_matrix
from app.core.network_plan import (
    CONVOLUTIONS,
    GLOBAL_HEAD,
    GLOBAL_OUT,
    LOCAL_IN,
    LOCAL_OUT,
    Convolution,
    Linear,
    Padding,
    PlannedNetwork,
    fixed_input_sizes,
    output_size,
)

LogitGradient = Callable[[np.ndarray], np.ndarray]


@lru_cache(maxsize=16)
def window_index(height: int, width: int, padding: Padding) -> torch.Tensor:
    """For each (tap, output cell) of a 3x3 convolution over a ``height`` x ``width`` map padded
    by ``padding``, the input cell it reads; ``height * width`` (the extra zero cell) on padding.
    Read off ``selection_matrix``, the one statement of which cell a window's tap reads; one
    shared tensor per geometry (read only), since every network of a run asks for the same three."""
    selection = selection_matrix(height, width, *padding)
    return torch.where(selection.sum(1) > 0, selection.argmax(1), height * width)


@dataclass
class _Layer:
    """One layer's parameters as torch views (for products) and numpy views (for small steps),
    and its gradients' views into the flat gradient buffer."""

    matrix: torch.Tensor  # weight as (out, in)
    bias_column: torch.Tensor  # bias as (out, 1)
    grad_matrix: torch.Tensor
    grad_bias: torch.Tensor
    matrix_t: torch.Tensor  # the weight's transpose, a view made once
    # the same memory as numpy arrays (the optimiser updates in place, so the views stay true)
    matrix_array: np.ndarray
    bias_array: np.ndarray
    grad_matrix_array: np.ndarray
    grad_bias_array: np.ndarray


class FlatParameters:
    """The network's parameters moved into one flat buffer (each parameter a view of it), with a
    flat gradient buffer of the same layout: the optimiser sees one tensor."""

    def __init__(self, network: PlannedNetwork) -> None:
        parameters = list(network.parameters())
        total = sum(p.numel() for p in parameters)
        self.dtype = parameters[0].dtype
        self.values = torch.nn.Parameter(torch.empty(total, dtype=self.dtype), requires_grad=False)
        self.values.grad = torch.zeros(total, dtype=self.dtype)
        offset = 0
        self._grad_views: dict[int, torch.Tensor] = {}
        for parameter in parameters:
            size = parameter.numel()
            view = self.values.data[offset : offset + size].view_as(parameter)
            view.copy_(parameter.detach())
            parameter.data = view
            self._grad_views[id(parameter)] = self.values.grad[offset : offset + size].view_as(parameter)
            offset += size

    def layer(self, network: PlannedNetwork, planned: Convolution | Linear) -> _Layer:
        module = network.layer(planned)
        weight, bias = module.weight.detach(), module.bias
        assert bias is not None  # every layer of the network has one
        grad_weight, grad_bias = self._grad_views[id(module.weight)], self._grad_views[id(bias)]
        out = weight.shape[0]
        matrix, bias_column, grad_matrix = weight.view(out, -1), bias.detach().view(out, 1), grad_weight.view(out, -1)
        return _Layer(
            matrix, bias_column, grad_matrix, grad_bias, matrix.t(),
            matrix.numpy(), bias.detach().numpy(), grad_matrix.numpy(), grad_bias.numpy(),
        )  # fmt: skip


class _Stage:
    """One convolution's buffers at one batch size, with every view the epoch uses made once."""

    def __init__(self, layer: _Layer, batch: int, out_cells: int, padded: bool) -> None:
        channels = layer.matrix.shape[0]
        # the output map; with ``padded``, one more all-zero cell for the next layer's windows
        self.map = torch.zeros(channels, (out_cells + padded) * batch, dtype=layer.matrix.dtype)
        self.map_grad = torch.zeros_like(self.map)
        self.output = self.map[:, : out_cells * batch]  # the written part
        self.output_array = self.output.numpy()
        self.output_grad_array = self.map_grad[:, : out_cells * batch].numpy()
        self.map_cells = self.map.view(channels, -1, batch)  # what the next layer gathers from
        self.map_grad_cells = self.map_grad.view(channels, -1, batch)
        self.pre_grad = torch.empty_like(self.output)  # the gradient before the ReLU
        self.pre_grad_array = self.pre_grad.numpy()
        self.positive = np.empty(self.output_array.shape, dtype=bool)

    def relu_backward(self) -> None:
        """``pre_grad`` from the gradient written into ``map_grad``: zero where the ReLU was off."""
        np.greater(self.output_array, 0, out=self.positive)
        np.multiply(self.output_grad_array, self.positive, out=self.pre_grad_array)


class _Windows:
    """A convolution's gathered 3x3 windows ``(in * 9, out_cells * batch)`` and their gradient."""

    def __init__(self, in_channels: int, out_cells: int, batch: int, dtype: torch.dtype) -> None:
        self.matrix = torch.empty(in_channels * TAPS, out_cells * batch, dtype=dtype)
        self.matrix_t = self.matrix.t()
        self.cells = self.matrix.view(in_channels, -1, batch)
        self.grad = torch.empty_like(self.matrix)
        self.grad_cells = self.grad.view(in_channels, -1, batch)


class _Workspace:
    """Every intermediate of one epoch at one batch size, allocated once.

    A convolution's input map is stored ``(channels, cells + 1, batch)``; the last cell stays
    zero, so the layer before writes only the first ``cells * batch`` columns of each row.
    """

    def __init__(self, layers: list[_Layer], batch: int) -> None:
        sizes = fixed_input_sizes()  # 7x9, 5x7, 3x5, 2x3: what conv1..conv4 read
        out_cells = [
            h * w for h, w in (output_size(*s, c.fixed_padding) for s, c in zip(sizes, CONVOLUTIONS, strict=True))
        ]
        last = len(CONVOLUTIONS) - 1
        self.batch = batch
        self.stages = [_Stage(layer, batch, out_cells[k], k < last) for k, layer in enumerate(layers)]
        # windows[k]: what conv k+2 multiplies (conv1's come with the batch)
        dtype = layers[0].matrix.dtype
        self.windows = [_Windows(c.in_channels, out_cells[k + 1], batch, dtype) for k, c in enumerate(CONVOLUTIONS[1:])]
        self.features = self.stages[-1].output.view(-1, batch)  # (64, 4 cells, batch) as (256, batch)
        self.features_t = self.features.t()
        self.features_grad = self.stages[-1].map_grad.view(-1, batch)
        self.hidden = torch.empty(GLOBAL_HEAD.out_features, batch, dtype=dtype)
        self.hidden_grad = torch.empty_like(self.hidden)
        self.hidden_array, self.hidden_grad_array = self.hidden.numpy(), self.hidden_grad.numpy()


class LeanNetwork:
    """``PolicyNetwork.forward`` on the 7x9 board and its gradients, gathered and allocation-free.

    Built after ``FlatParameters`` moved the parameters; ``first_layer_input`` is
    ``MatmulNetwork``'s (computed once per batch of states, so its cost does not matter).
    """

    def __init__(self, network: PlannedNetwork, flat: FlatParameters) -> None:
        self._first = MatmulNetwork(network)  # only its first_layer_input
        self.convolutions = [flat.layer(network, planned) for planned in CONVOLUTIONS]
        self.hidden = flat.layer(network, GLOBAL_HEAD)
        self.out = flat.layer(network, GLOBAL_OUT)
        self.local_in = flat.layer(network, LOCAL_IN)
        self.local_out = flat.layer(network, LOCAL_OUT)
        sizes = fixed_input_sizes()
        self.indices = [
            window_index(*size, c.fixed_padding) for size, c in zip(sizes[1:], CONVOLUTIONS[1:], strict=True)
        ]
        self._workspaces: dict[int, _Workspace] = {}

    def first_layer_input(self, boards: torch.Tensor) -> torch.Tensor:
        """conv1's windows ``(5 * 9, cells * batch)`` of one-hot boards ``(batch, 5, 7, 9)``."""
        return self._first.first_layer_input(boards)

    def _workspace(self, batch: int) -> _Workspace:
        workspace = self._workspaces.get(batch)
        if workspace is None:
            workspace = self._workspaces[batch] = _Workspace(self.convolutions, batch)
        return workspace

    @torch.no_grad()
    def logits(self, first_input: torch.Tensor, local: torch.Tensor) -> np.ndarray:
        """Logits ``(batch, 4)`` as a new array, from ``first_layer_input`` and neighbours ``(batch, 4)``."""
        workspace = self._workspace(local.shape[0])
        return self._forward(workspace, first_input, local.numpy())[0].copy()

    def _forward(self, w: _Workspace, first_input: torch.Tensor, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(logits, the local branch's hidden layer); the global branch's maps stay in ``w``."""
        inputs = first_input
        for k, (layer, stage) in enumerate(zip(self.convolutions, w.stages, strict=True)):
            if k > 0:
                windows = w.windows[k - 1]
                torch.index_select(w.stages[k - 1].map_cells, 1, self.indices[k - 1], out=windows.cells)
                inputs = windows.matrix
            torch.addmm(layer.bias_column, layer.matrix, inputs, out=stage.output).relu_()
        torch.addmm(self.hidden.bias_column, self.hidden.matrix, w.features, out=w.hidden).relu_()
        out, local_in, local_out = self.out, self.local_in, self.local_out
        global_logits = out.matrix_array @ w.hidden_array
        global_logits += out.bias_array[:, None]
        local_hidden = local @ local_in.matrix_array.T
        local_hidden += local_in.bias_array
        logits = local_hidden @ local_out.matrix_array.T
        logits += local_out.bias_array
        logits += global_logits.T
        logits *= 0.5
        return logits, local_hidden

    @torch.no_grad()
    def gradients(self, first_input: torch.Tensor, local: torch.Tensor, logit_gradient: LogitGradient) -> None:
        """Write every parameter's gradient into the flat gradient buffer, given
        ``logit_gradient(logits)`` = d loss / d logits (numpy in, numpy out)."""
        w = self._workspace(local.shape[0])
        local_array = local.numpy()
        logits, local_hidden = self._forward(w, first_input, local_array)
        half = logit_gradient(logits)
        half *= 0.5  # each branch counts 1/2
        self._local_gradients(half, local_array, local_hidden)
        out, hidden = self.out, self.hidden
        grad_global = half.T  # (4, batch)
        np.matmul(grad_global, w.hidden_array.T, out=out.grad_matrix_array)
        np.sum(grad_global, axis=1, out=out.grad_bias_array)
        np.matmul(out.matrix_array.T, grad_global, out=w.hidden_grad_array)
        w.hidden_grad_array *= w.hidden_array > 0  # the ReLU's gradient
        torch.mm(w.hidden_grad, w.features_t, out=hidden.grad_matrix)
        np.sum(w.hidden_grad_array, axis=1, out=hidden.grad_bias_array)
        torch.mm(hidden.matrix_t, w.hidden_grad, out=w.features_grad)
        self._convolution_gradients(w, first_input)

    def _local_gradients(self, half: np.ndarray, local: np.ndarray, local_hidden: np.ndarray) -> None:
        local_in, local_out = self.local_in, self.local_out
        np.matmul(half.T, local_hidden, out=local_out.grad_matrix_array)
        np.sum(half, axis=0, out=local_out.grad_bias_array)
        hidden_grad = half @ local_out.matrix_array
        np.matmul(hidden_grad.T, local, out=local_in.grad_matrix_array)
        np.sum(hidden_grad, axis=0, out=local_in.grad_bias_array)

    def _convolution_gradients(self, w: _Workspace, first_input: torch.Tensor) -> None:
        """From the gradient in the last stage's ``map_grad``, down to conv1's parameters."""
        for k in range(len(self.convolutions) - 1, -1, -1):
            layer, stage = self.convolutions[k], w.stages[k]
            stage.relu_backward()
            inputs_t = w.windows[k - 1].matrix_t if k > 0 else first_input.t()
            torch.mm(stage.pre_grad, inputs_t, out=layer.grad_matrix)
            np.sum(stage.pre_grad_array, axis=1, out=layer.grad_bias_array)
            if k == 0:
                break  # the boards need no gradient
            windows, below = w.windows[k - 1], w.stages[k - 1]
            torch.mm(layer.matrix_t, stage.pre_grad, out=windows.grad)
            below.map_grad.zero_()
            below.map_grad_cells.index_add_(1, self.indices[k - 1], windows.grad_cells)
