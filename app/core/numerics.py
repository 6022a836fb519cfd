"""How the learner computes, never what: the named numerics and the one interface they share.

A numerics is a recipe (``Speedups``) that builds, for one learner's network and learning rate,
a ``Computation``: the only thing the learner calls to compute. It has three jobs: the forward
pass (``network_input`` once per batch of states, then ``forward``), the gradients of a loss
(``set_gradients``) and the optimiser's step (``step``, ``set_learning_rate``). The recipes
differ in how they do these jobs, never in the function they compute; results differ by
floating-point summation order at most.

Stored sessions and runs name their numerics (``NUMERICS``): ``"exact"`` reproduces the first
release bit for bit, ``"fast"`` this release's Table 1 run, ``"lean"`` its own run of those
trials (results/lean; the epoch of ``app.core.lean_network``), ``"lean-ftz"`` the lean epoch
with subnormal numbers flushed to zero while training (results/lean-ftz; what new participant
sessions use), ``"compiled"`` the lean epoch compiled by Numba, a whole training call's epochs
in one call (``app.core.compiled_network``; the optional ``compiled`` extra, imported only when
chosen). A name must keep computing what it computed; a change to how one computes (even
another summation order) gets a new name, with the old one kept. tests/core/test_convolution.py
pins all four against their stored runs, bit for bit per machine signature (app.core.machine;
results/pins/), in statistics on a signature with no pins.
``"batched"`` (``BATCHED``) is for simulated trials only: many trials train together in lockstep
(``app.core.lockstep``, ``app.core.batched_training``), so it is not a per-learner recipe and
is not in ``NUMERICS``; ``SIMULATION_NUMERICS`` lists what a simulation run can name. The
step-by-step recipes between the straightforward version and ``FAST`` are the benchmark's
(benchmarks/simulate.py), not the core's.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass
from typing import Protocol, cast

import numpy as np
import torch

from app.core import torch_kernels
from app.core.convolution import HandDifferentiatedNetwork, MatmulNetwork
from app.core.lean_network import FlatParameters, LeanNetwork
from app.core.network_plan import PlannedNetwork


class Objective(Protocol):
    """A loss over the network's logits, with its gradient with respect to them."""

    def loss(self, logits: torch.Tensor) -> torch.Tensor: ...

    def logit_gradient(self, logits: torch.Tensor) -> torch.Tensor: ...

    def logit_gradient_array(self, logits: np.ndarray) -> np.ndarray:
        """``logit_gradient`` on a numpy array (the ``lean`` numerics' small steps run in numpy)."""
        ...

    def pair_arrays(self, dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
        """(flat pair positions ``(2 * entries,)`` int64, targets ``(entries,)`` in ``dtype``):
        eq. 1's batch as the ``compiled`` numerics' kernels take it."""
        ...


class DirectAdam:
    """``torch.optim.Adam(fused=True)``'s update (defaults: betas 0.9/0.999, eps 1e-8, no weight
    decay), calling the same kernel the same way, minus the optimizer's per-step bookkeeping.

    The kernel is private to torch (``app.core.torch_kernels``); where it is missing,
    ``Speedups.computation`` builds ``torch.optim.Adam(fused=True)`` instead, with the same bits.
    """

    BETAS = (0.9, 0.999)
    EPS = 1e-8

    def __init__(self, parameters: Sequence[torch.Tensor], lr: float) -> None:
        self.parameters = list(parameters)
        self.lr = lr
        self.exp_avgs = [torch.zeros_like(p) for p in self.parameters]
        self.exp_avg_sqs = [torch.zeros_like(p) for p in self.parameters]
        # Every parameter has taken the same number of steps: one shared counter, one increment.
        self.step_count = torch.zeros((), dtype=torch.float32)

    def zero_grad(self) -> None:
        for parameter in self.parameters:
            parameter.grad = None

    @torch.no_grad()
    def step(self) -> None:
        grads = cast(list[torch.Tensor], [p.grad for p in self.parameters])  # every parameter is used
        self.step_count += 1
        torch_kernels.fused_adam_step(
            self.parameters,
            grads,
            self.exp_avgs,
            self.exp_avg_sqs,
            [self.step_count] * len(self.parameters),
            lr=self.lr,
            betas=self.BETAS,
            eps=self.EPS,
        )


Optimiser = DirectAdam | torch.optim.Adam


class Computation:
    """One learner's way to compute: the module's own forward pass, autograd, a torch optimiser.

    Subclasses replace the forward pass (``MatmulComputation``) or the gradients as well
    (``HandGradientComputation``); the learner sees only these five methods.
    """

    def __init__(self, network: PlannedNetwork, optimizer: Optimiser) -> None:
        self.network = network
        self.optimizer = optimizer

    def network_input(self, boards: torch.Tensor) -> torch.Tensor:
        """What ``forward`` takes for these one-hot boards; computed once per batch of states."""
        return boards

    def forward(self, inputs: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        """Logits from ``network_input(boards)`` and the neighbours."""
        return self.network(inputs, local)

    def set_gradients(self, inputs: torch.Tensor, local: torch.Tensor, objective: Objective) -> None:
        """Set every parameter's ``.grad`` to the objective's gradient at these inputs."""
        self.optimizer.zero_grad()
        objective.loss(self.forward(inputs, local)).backward()

    def step(self) -> None:
        """One optimiser update from the gradients set."""
        self.optimizer.step()

    def train_epochs(self, inputs: torch.Tensor, local: torch.Tensor, objective: Objective, epochs: int) -> None:
        """``epochs`` epochs of ``set_gradients`` then ``step`` (the compiled numerics runs them in one call)."""
        for _ in range(epochs):
            self.set_gradients(inputs, local, objective)
            self.step()

    def set_learning_rate(self, lr: float) -> None:
        if isinstance(self.optimizer, DirectAdam):
            self.optimizer.lr = lr
        else:
            for group in self.optimizer.param_groups:
                group["lr"] = lr


class MatmulComputation(Computation):
    """The forward pass as selections and matrix products (``MatmulNetwork``), under autograd."""

    def __init__(self, network: PlannedNetwork, optimizer: Optimiser, matmul: MatmulNetwork | None = None) -> None:
        super().__init__(network, optimizer)
        self.matmul = matmul if matmul is not None else MatmulNetwork(network)

    def network_input(self, boards: torch.Tensor) -> torch.Tensor:
        return self.matmul.first_layer_input(boards)

    def forward(self, inputs: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        return self.matmul(inputs, local)


class HandGradientComputation(MatmulComputation):
    """``MatmulComputation`` with the gradients written out by hand (``HandDifferentiatedNetwork``)."""

    def __init__(self, network: PlannedNetwork, optimizer: Optimiser) -> None:
        self.hand = HandDifferentiatedNetwork(network)
        super().__init__(network, optimizer, self.hand)

    def set_gradients(self, inputs: torch.Tensor, local: torch.Tensor, objective: Objective) -> None:
        self.hand.gradients(inputs, local, objective.logit_gradient)  # writes .grad: nothing to zero


class LeanComputation(Computation):
    """The ``lean`` epoch (``LeanNetwork``): gathered windows, no allocation, numpy for the
    small steps, and one Adam update over one flat tensor holding every parameter."""

    def __init__(self, network: PlannedNetwork, learning_rate: float, direct_adam: bool) -> None:
        self.flat = FlatParameters(network)
        self.lean = LeanNetwork(network, self.flat)
        optimizer: Optimiser
        if direct_adam and torch_kernels.has_fused_adam():
            optimizer = DirectAdam([self.flat.values], learning_rate)
        else:
            optimizer = torch.optim.Adam([self.flat.values], lr=learning_rate, fused=True)
        super().__init__(network, optimizer)

    def network_input(self, boards: torch.Tensor) -> torch.Tensor:
        return self.lean.first_layer_input(boards)

    def forward(self, inputs: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(self.lean.logits(inputs, local))

    def set_gradients(self, inputs: torch.Tensor, local: torch.Tensor, objective: Objective) -> None:
        # written into the flat gradient buffer in place: nothing to zero
        self.lean.gradients(inputs, local, objective.logit_gradient_array)


class CompiledComputation(Computation):
    """The ``compiled`` epoch (``app.core.compiled_network``): the lean layout, and a training
    call's epochs (forward, gradient, backward, Adam) in one Numba-compiled call."""

    def __init__(self, network: PlannedNetwork, learning_rate: float) -> None:
        from app.core.compiled_network import CompiledNetwork  # imports Numba: only when chosen

        self.flat = FlatParameters(network)
        optimizer = DirectAdam([self.flat.values], learning_rate)  # its tensors hold Adam's state
        self.compiled = CompiledNetwork(
            network, self.flat, optimizer.exp_avgs[0], optimizer.exp_avg_sqs[0], optimizer.step_count
        )
        super().__init__(network, optimizer)

    def network_input(self, boards: torch.Tensor) -> torch.Tensor:
        return self.compiled.first_layer_input(boards)

    def forward(self, inputs: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(self.compiled.logits(inputs, local))

    def set_gradients(self, inputs: torch.Tensor, local: torch.Tensor, objective: Objective) -> None:
        self.compiled.gradients(inputs, local, objective.pair_arrays(self.compiled.params.dtype))

    def step(self) -> None:
        assert isinstance(self.optimizer, DirectAdam)
        self.compiled.adam_step(self.optimizer.lr)

    def train_epochs(self, inputs: torch.Tensor, local: torch.Tensor, objective: Objective, epochs: int) -> None:
        assert isinstance(self.optimizer, DirectAdam)
        pairs = objective.pair_arrays(self.compiled.params.dtype)
        self.compiled.train(epochs, self.optimizer.lr, inputs, local, pairs)


@dataclass(frozen=True)
class Speedups:
    """A numerics, as the switches it is made of.

    distinct_states: one forward pass per distinct state of X (up to six entries share a state)
        instead of one per entry.
    matmul_convolutions: the 7x9 network's convolutions as selections and matrix products
        (``app.core.convolution``); the same function, different floating-point summation order.
    fused_adam: Adam's update in one fused kernel rather than torch's multi-tensor loop.
    direct_adam: call that fused kernel directly, without ``torch.optim.Optimizer``'s per-step
        Python overhead (hooks, grouping, profiling); bit-identical to ``fused_adam``.
    hand_gradients: with matmul_convolutions, the gradients written out by hand instead of
        recorded and replayed by autograd (``HandDifferentiatedNetwork``).
    lean_epoch: with hand_gradients, the epoch of ``app.core.lean_network``: windows gathered
        instead of selected by products, no allocation, numpy for the small steps, one flat
        Adam update. Other kernels, so other bits: the ``lean`` numerics.
    flush_subnormals: training epochs run with the CPU's flush-to-zero and denormals-are-zero
        modes on (``training_mode``): a float32 below about 1.2e-38 counts as zero. A network
        trained for thousands of epochs, as a participant session's is, drifts into that range
        (tiny gradients, Adam's decaying second moments), where the CPU's arithmetic is many
        times slower. Bits change only where such a number arose: the ``lean-ftz`` numerics.
    compiled_epoch: with lean_epoch, the epoch compiled by Numba (``CompiledComputation``), on
        every board shape (the adaptive-pool variant too): the ``compiled`` numerics.
    """

    distinct_states: bool = True
    matmul_convolutions: bool = True
    fused_adam: bool = True
    direct_adam: bool = True
    hand_gradients: bool = True
    lean_epoch: bool = False
    flush_subnormals: bool = False
    compiled_epoch: bool = False

    def __post_init__(self) -> None:
        if self.direct_adam and not self.fused_adam:
            raise ValueError("direct_adam calls the fused kernel, so it needs fused_adam")
        if self.hand_gradients and not self.matmul_convolutions:
            raise ValueError("hand_gradients differentiates the matmul network, so it needs matmul_convolutions")
        if self.lean_epoch and not (self.hand_gradients and self.fused_adam):
            raise ValueError("lean_epoch writes the gradients by hand into a fused Adam's buffer")
        if self.compiled_epoch and not self.lean_epoch:
            raise ValueError("compiled_epoch compiles the lean epoch, so it needs lean_epoch")

    def computation(self, network: PlannedNetwork, learning_rate: float) -> Computation:
        """This numerics' ``Computation`` for ``network``, with a fresh Adam at ``learning_rate``.

        Only the 7x9 network (fixed paddings) has a matmul layout; others keep the module's own
        forward pass and autograd.
        """
        if self.compiled_epoch:  # the 7x9 board and the adaptive-pool variant alike
            return CompiledComputation(network, learning_rate)
        if self.lean_epoch and network.fixed_padding:
            return LeanComputation(network, learning_rate, self.direct_adam)
        optimizer = self._adam(network.parameters(), learning_rate)
        if not (self.matmul_convolutions and network.fixed_padding):
            return Computation(network, optimizer)
        if self.hand_gradients:
            return HandGradientComputation(network, optimizer)
        return MatmulComputation(network, optimizer)

    def _adam(self, parameters: Iterable[torch.nn.Parameter], learning_rate: float) -> Optimiser:
        if self.direct_adam and torch_kernels.has_fused_adam():
            return DirectAdam(list(parameters), learning_rate)
        # the public API; with direct_adam but no private kernel, the same update, only slower
        return torch.optim.Adam(parameters, lr=learning_rate, fused=self.fused_adam)

    def training_mode(self) -> AbstractContextManager[None]:
        """The floating-point mode a training call's epochs run in (see ``flush_subnormals``)."""
        return _subnormals_flushed() if self.flush_subnormals else nullcontext()


@contextmanager
def _subnormals_flushed() -> Iterator[None]:
    """Flush-to-zero and denormals-are-zero on this thread (the CPU's MXCSR register is per
    thread; torch's one intra-op thread is the caller's) for the block, then off again: outside
    training, and for every other numerics, the process computes with IEEE subnormals, torch's
    default, which nothing else in the app changes."""
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


FAST = Speedups()
EXACT = Speedups(matmul_convolutions=False, hand_gradients=False)
LEAN = Speedups(lean_epoch=True)
LEAN_FTZ = Speedups(lean_epoch=True, flush_subnormals=True)
COMPILED = Speedups(lean_epoch=True, compiled_epoch=True)
# The numerics a session or run can be stored with, by name (see the module's docstring).
NUMERICS: dict[str, Speedups] = {
    "fast": FAST, "exact": EXACT, "lean": LEAN, "lean-ftz": LEAN_FTZ, "compiled": COMPILED,
}  # fmt: skip
# What a new participant session and a simulation train with unless told otherwise: the fastest
# (lean's epoch; subnormals flushed, which long sessions need: docs/benchmarks.md). A stored
# session or run names its numerics, so changing this never changes what one replays.
DEFAULT_NUMERICS = "lean-ftz"
# Simulation only: trials trained in lockstep, each row of a batched epoch its own network.
BATCHED = "batched"
SIMULATION_NUMERICS: tuple[str, ...] = (*NUMERICS, BATCHED)
