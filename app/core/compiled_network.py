"""The ``compiled`` numerics: the lean epoch's layout, with a whole training call's epochs
(forward pass, eq. 1's gradient, backward pass, Adam) in one Numba-compiled call.

The ``lean`` epoch (``app.core.lean_network``) spends about a third of its time in Python and
numpy between its torch calls, and every eager torch call costs microseconds whatever its size;
compiled, an epoch is one call and a training call of N epochs one call too, with the matrix
products still BLAS calls inside it (``app.core.compiled_kernels``).

Numba is an optional dependency (the ``compiled`` extra): it is imported only when this numerics
is chosen (``kernels()``), and without it choosing it raises ``CompiledNumericsUnavailable``
with one line naming the extra. Compiled code is cached on disk (``cache_directory()``), so only
the first process on a machine pays the compile; ``warm_up()`` compiles (or loads) it before a
server accepts participants.
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from pathlib import Path
from types import ModuleType

import numpy as np
import torch

from app.core.convolution import TAPS, MatmulNetwork
from app.core.gridworld import CELL_KINDS
from app.core.lean_network import FlatParameters, window_index
from app.core.network_plan import (
    ADAPTIVE_PADDING,
    CONVOLUTIONS,
    DEFAULT_SHAPE,
    Padding,
    PlannedNetwork,
    fixed_input_sizes,
)

EXTRA_HINT = "the compiled numerics needs Numba: pip install 'jpal-ha-lab[compiled]'"
CACHE_VARIABLE = "JPAL_COMPILED_CACHE"


class CompiledNumericsUnavailable(RuntimeError):
    """The ``compiled`` numerics was chosen but Numba is not installed."""


def cache_directory() -> Path:
    """Where compiled code is kept: ``$JPAL_COMPILED_CACHE``, else ``$XDG_CACHE_HOME/jpal-lab/numba``
    (``~/.cache/jpal-lab/numba``). Never site-packages: a wheel install cannot write there."""
    explicit = os.environ.get(CACHE_VARIABLE)
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "jpal-lab" / "numba"


_kernels: ModuleType | None = None


def kernels() -> ModuleType:
    """``app.core.compiled_kernels``, imported the first time it is asked for. Numba reads its
    cache directory once, at import, so ``NUMBA_CACHE_DIR`` is set first (unless already set)."""
    global _kernels
    if _kernels is None:
        os.environ.setdefault("NUMBA_CACHE_DIR", str(cache_directory()))
        # The kernels' products call SciPy's OpenBLAS (Numba's np.dot), which otherwise starts a
        # thread per core and hands each product of these sizes to two threads: on a busy
        # machine each hand-off waited for the scheduler, and an epoch took 10-40 times longer
        # (measured: 217 ms against 5.8 ms for the gradients at 5 states). One thread, as torch
        # has; read when that OpenBLAS loads, which in a trial or server process is here.
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        if "scipy.linalg" in sys.modules:
            warnings.warn("SciPy's BLAS was loaded before the compiled numerics: its threads stay as set", stacklevel=2)
        try:
            import numba  # noqa: F401  (only to tell a missing Numba from another import error)
        except ImportError as missing:
            raise CompiledNumericsUnavailable(EXTRA_HINT) from missing
        from app.core import compiled_kernels

        _kernels = compiled_kernels
    return _kernels


def available() -> bool:
    """Whether the compiled numerics can run here (Numba importable)."""
    try:
        kernels()
    except CompiledNumericsUnavailable:
        return False
    return True


def _layout(network: PlannedNetwork) -> np.ndarray:
    """(offset, rows, columns) of each parameter in the flat buffer, in ``parameters()`` order."""
    rows, offset = [], 0
    for parameter in network.parameters():
        size = parameter.numel()
        rows.append((offset, parameter.shape[0], size // parameter.shape[0]))
        offset += size
    return np.array(rows, dtype=np.int64)


class CompiledNetwork:
    """The network's forward pass, gradients and Adam over ``FlatParameters``' buffers: the 7x9
    board's fixed paddings, or the adaptive-pool variant on any other board.

    The optimiser's moments and step count are a ``DirectAdam``'s tensors (``app.core.numerics``),
    so snapshots save and restore them as they do ``lean``'s; the kernels update their memory
    through numpy views. On other boards than 7x9 the geometry (window indices, pooling) is read
    off the first boards given to ``first_layer_input``, which every forward pass starts from.
    """

    def __init__(self, network: PlannedNetwork, flat: FlatParameters, exp_avg: torch.Tensor,
                 exp_avg_sq: torch.Tensor, step_count: torch.Tensor) -> None:  # fmt: skip
        self.kernels = kernels()
        self.fixed_padding = network.fixed_padding
        self._first = MatmulNetwork(network) if network.fixed_padding else None  # only its first_layer_input
        self.layout = _layout(network)
        self.geometry: tuple[np.ndarray, ...] = ()
        self._shape: tuple[int, int] | None = None
        assert flat.values.grad is not None
        self.params, self.grads = flat.values.data.numpy(), flat.values.grad.numpy()
        self.exp_avg, self.exp_avg_sq = exp_avg.numpy(), exp_avg_sq.numpy()
        self.step = step_count.view(1).numpy()
        if network.fixed_padding:
            self._set_geometry(*DEFAULT_SHAPE)

    def first_layer_input(self, boards: torch.Tensor) -> torch.Tensor:
        """conv1's windows ``(5 * 9, cells * batch)`` of one-hot boards ``(batch, 5, H, W)``, contiguous."""
        height, width = boards.shape[2], boards.shape[3]
        self._set_geometry(height, width)
        if self._first is not None:
            return self._first.first_layer_input(boards).contiguous()
        batch = boards.shape[0]
        cells = boards.reshape(batch, CELL_KINDS, -1).permute(1, 2, 0)  # (5, H * W, batch)
        padded = torch.cat([cells, cells.new_zeros(CELL_KINDS, 1, batch)], dim=1)  # the zero cell
        windows = torch.index_select(padded, 1, _adaptive_index(height, width))
        return windows.reshape(CELL_KINDS * TAPS, -1).contiguous()

    def _set_geometry(self, height: int, width: int) -> None:
        if self._shape == (height, width):
            return
        if self._shape is not None:
            raise ValueError(f"a network trains on one board shape, not {self._shape} and {(height, width)}")
        self._shape = (height, width)
        if self.fixed_padding:
            sizes = fixed_input_sizes()
            indices = [
                window_index(*size, c.fixed_padding) for size, c in zip(sizes[1:], CONVOLUTIONS[1:], strict=True)
            ]
            pool = np.empty(0, dtype=np.int64)
        else:
            indices = [_adaptive_index(height, width)] * 3
            pool = np.array([height, width], dtype=np.int64)
        self.geometry = (*(np.ascontiguousarray(index.numpy().astype(np.int64)) for index in indices), pool)

    def logits(self, first_input: torch.Tensor, local: torch.Tensor) -> np.ndarray:
        return self.kernels.logits(self.params, self.layout, first_input.numpy(), _array(local), *self.geometry)

    def gradients(self, first_input: torch.Tensor, local: torch.Tensor, pairs: tuple[np.ndarray, np.ndarray]) -> None:
        self.kernels.gradients(
            self.params, self.grads, self.layout, first_input.numpy(), _array(local), *self.geometry, *pairs
        )

    def adam_step(self, lr: float) -> None:
        self.kernels.adam(self.params, self.grads, self.exp_avg, self.exp_avg_sq, self.step, lr)

    def train(self, epochs: int, lr: float, first_input: torch.Tensor, local: torch.Tensor,
              pairs: tuple[np.ndarray, np.ndarray]) -> None:  # fmt: skip
        self.kernels.train(
            epochs, self.params, self.grads, self.exp_avg, self.exp_avg_sq, self.step, lr,
            self.layout, first_input.numpy(), _array(local), self.geometry, pairs,
        )  # fmt: skip


def _adaptive_index(height: int, width: int) -> torch.Tensor:
    """The windows of a convolution with the adaptive variant's padding of one cell all round."""
    side = ADAPTIVE_PADDING
    return window_index(height, width, Padding(side, side, side, side))


def _array(values: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(values.numpy())


def warm_up() -> float:
    """Compile (or load from the cache) the float32 kernels the app trains with, by training a throwaway
    network for one epoch; returns the seconds it took. A server calls it before it accepts
    participants, so no participant's first answer waits for the compiler."""
    from app.core.algorithms import AgentConfig
    from app.core.gridworld import DEFAULT_MAP
    from app.core.numerics import COMPILED
    from app.core.policy import PolicyLearner, PreferenceBatch

    started = time.perf_counter()
    learner = PolicyLearner(
        DEFAULT_MAP, AgentConfig.for_algorithm("jpal-ha"), torch.Generator().manual_seed(0), COMPILED
    )
    positions = DEFAULT_MAP.free_positions()[:2]
    boards, local = learner.encoder.batch(positions)
    first, second = torch.tensor([0, 1]), torch.tensor([1, 2])
    batch = PreferenceBatch(boards, local, torch.tensor([0, 1]), first, second, torch.tensor([1.0, 0.0]))
    learner.train(batch, 2)
    learner.greedy_actions(positions)
    return time.perf_counter() - started
