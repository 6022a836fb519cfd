"""The policy network's layer plan (docs/algorithm.md §11.2), stated once.

``PolicyNetwork`` (``app.core.policy``) builds its modules from this plan and runs it with
autograd; ``MatmulNetwork`` (``app.core.convolution``) reads the same plan to lay out its
selection matrices. Both import this module, never each other, so the two cannot drift apart: the matmul side
knows the network only as a ``PlannedNetwork``.

The published network: a global branch of four 3x3 convolutions (stride 1, ReLU after each) over
the one-hot board, then two linear layers; a local branch of two linear layers over the four
neighbouring cells, with no activation between them; the logits are the average of both. On the
7x9 board the convolutions have no built-in padding and explicit zero rows and columns shrink
the board to 2x2; any other board shape uses the published adaptive-max-pool variant (built-in
padding of one cell, adaptive max-pool to 2x2).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import torch
from torch import nn

from app.core.gridworld import ACTIONS, CELL_KINDS

KERNEL = 3  # every convolution is 3x3, stride 1
DEFAULT_SHAPE = (7, 9)  # the board the fixed paddings are made for
POOLED_CELLS = (2, 2)  # the global branch's last feature map, on every board shape
ADAPTIVE_PADDING = 1  # the built-in padding of each convolution on other board shapes
LOCAL_INPUTS = 4  # the raw values of the neighbours up, down, left, right


class Padding(NamedTuple):
    """Rows and columns of zeros added around a feature map before a convolution."""

    top: int = 0
    bottom: int = 0
    left: int = 0
    right: int = 0

    def for_f_pad(self) -> tuple[int, int, int, int]:
        """The order ``torch.nn.functional.pad`` takes for the last two dimensions."""
        return (self.left, self.right, self.top, self.bottom)


NO_PADDING = Padding()


@dataclass(frozen=True)
class Convolution:
    """One 3x3 convolution of the global branch: the ``PolicyNetwork`` attribute holding it, its
    channels and the zero padding it gets on the 7x9 board."""

    name: str
    in_channels: int
    out_channels: int
    fixed_padding: Padding = NO_PADDING


@dataclass(frozen=True)
class Linear:
    """One linear layer: the ``PolicyNetwork`` attribute holding it and its sizes."""

    name: str
    in_features: int
    out_features: int


CONVOLUTIONS: tuple[Convolution, ...] = (
    Convolution("conv1", CELL_KINDS, 16),
    Convolution("conv2", 16, 32),
    Convolution("conv3", 32, 64, Padding(bottom=1)),  # one row at the bottom
    Convolution("conv4", 64, 64, Padding(top=1, bottom=1, right=1)),  # a row top and bottom, a column right
)
GLOBAL_FEATURES = CONVOLUTIONS[-1].out_channels * POOLED_CELLS[0] * POOLED_CELLS[1]  # 256
GLOBAL_HEAD = Linear("hidden", GLOBAL_FEATURES, 64)  # then ReLU
GLOBAL_OUT = Linear("out", 64, len(ACTIONS))
LOCAL_IN = Linear("local_in", LOCAL_INPUTS, 64)  # no activation after it, as published
LOCAL_OUT = Linear("local_out", 64, len(ACTIONS))
# Registration order fixes the order parameters are initialised from the trial's generator.
LINEARS: tuple[Linear, ...] = (GLOBAL_HEAD, GLOBAL_OUT, LOCAL_IN, LOCAL_OUT)


class PlannedNetwork(Protocol):
    """What the matmul path and the numerics need of ``PolicyNetwork``: its layers by plan entry."""

    fixed_padding: bool  # the 7x9 board's explicit paddings (else the adaptive-pool variant)

    def layer(self, planned: Convolution | Linear) -> nn.Conv2d | nn.Linear: ...

    def parameters(self) -> Iterator[nn.Parameter]: ...

    def __call__(self, boards: torch.Tensor, local: torch.Tensor) -> torch.Tensor: ...


def output_size(height: int, width: int, padding: Padding) -> tuple[int, int]:
    """A 3x3 convolution's output size over a ``height`` x ``width`` map padded by ``padding``."""
    return (height + padding.top + padding.bottom - KERNEL + 1, width + padding.left + padding.right - KERNEL + 1)


def fixed_input_sizes() -> list[tuple[int, int]]:
    """The (unpadded) map each convolution reads on the 7x9 board: 7x9, 5x7, 3x5, 2x3."""
    sizes = [DEFAULT_SHAPE]
    for convolution in CONVOLUTIONS[:-1]:
        sizes.append(output_size(*sizes[-1], convolution.fixed_padding))
    return sizes


def _check_fixed_plan() -> None:
    last = output_size(*fixed_input_sizes()[-1], CONVOLUTIONS[-1].fixed_padding)
    if last != POOLED_CELLS:
        raise AssertionError(f"the fixed paddings shrink {DEFAULT_SHAPE} to {last}, not {POOLED_CELLS}")


_check_fixed_plan()
