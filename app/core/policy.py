"""The policy network, its inputs, the preference loss (eq. 1), the epoch schedule
(docs/algorithm.md §11) and the learner that trains the network.

The network sees the one-hot board (global branch, a small CNN) and the raw values of the four
neighbouring cells (local branch, linear); the logits are the average of both branches. Its
layers are declared in ``app.core.network_plan``; how the learner computes (forward pass,
gradients, optimiser step) is its numerics' business (``app.core.numerics``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from app.core.algorithms import AgentConfig
from app.core.gridworld import ACTIONS, CELL_KINDS, GridMap, Position
from app.core.network_plan import (
    ADAPTIVE_PADDING,
    CONVOLUTIONS,
    DEFAULT_SHAPE,
    GLOBAL_HEAD,
    GLOBAL_OUT,
    KERNEL,
    LINEARS,
    LOCAL_IN,
    LOCAL_OUT,
    NO_PADDING,
    POOLED_CELLS,
    Convolution,
    Linear,
)
from app.core.numerics import FAST, Optimiser, Speedups

PROBABILITY_EPSILON = 1e-7  # added to both probabilities before their ratio, as published
PAIR_SIGNS = torch.tensor([[1.0, -1.0]])  # d rho / d p1 is positive, d rho / d p2 negative
_PAIR_SIGNS_ARRAY = PAIR_SIGNS.numpy()


def _init_like_pytorch(module: nn.Module, generator: torch.Generator) -> None:
    """PyTorch's default Conv2d/Linear initialisation, drawn from ``generator``."""
    for layer in module.modules():
        if isinstance(layer, nn.Conv2d | nn.Linear):
            nn.init.kaiming_uniform_(layer.weight, a=math.sqrt(5), generator=generator)
            fan_in = layer.weight[0].numel()
            bound = 1 / math.sqrt(fan_in)
            assert layer.bias is not None
            nn.init.uniform_(layer.bias, -bound, bound, generator=generator)


class PolicyNetwork(nn.Module):
    """Global CNN plus local linear branch, logits averaged (78,088 parameters on the 7x9 map;
    docs/algorithm.md §11.2).

    The layers are those of ``app.core.network_plan``, registered under the plan's names. The
    padding of the last two convolutions shrinks the 7x9 board to 2x2, as the published network
    does. Other board shapes use the published adaptive-max-pool variant instead.
    """

    def __init__(self, shape: tuple[int, int] = DEFAULT_SHAPE, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.fixed_padding = tuple(shape) == DEFAULT_SHAPE
        padding = 0 if self.fixed_padding else ADAPTIVE_PADDING
        self._convolutions: list[tuple[tuple[int, int, int, int] | None, nn.Conv2d]] = []
        for planned in CONVOLUTIONS:
            convolution = nn.Conv2d(planned.in_channels, planned.out_channels, KERNEL, padding=padding)
            self.add_module(planned.name, convolution)
            explicit = self.fixed_padding and planned.fixed_padding != NO_PADDING
            self._convolutions.append((planned.fixed_padding.for_f_pad() if explicit else None, convolution))
        for linear in LINEARS:
            self.add_module(linear.name, nn.Linear(linear.in_features, linear.out_features))
        # a plain tuple, not module attributes: those would register each layer twice
        self._linears = tuple(self.layer(linear) for linear in (GLOBAL_HEAD, GLOBAL_OUT, LOCAL_IN, LOCAL_OUT))
        if generator is not None:
            _init_like_pytorch(self, generator)

    def layer(self, planned: Convolution | Linear) -> nn.Conv2d | nn.Linear:
        """The module of a layer of the plan."""
        module = self.get_submodule(planned.name)
        assert isinstance(module, nn.Conv2d | nn.Linear)
        return module

    def forward(self, boards: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        """Logits (batch, 4) from one-hot boards (batch, 5, H, W) and neighbours (batch, 4)."""
        x = boards
        for explicit_padding, convolution in self._convolutions:
            if explicit_padding is not None:
                x = F.pad(x, explicit_padding)
            x = F.relu(convolution(x))
        if not self.fixed_padding:
            x = F.adaptive_max_pool2d(x, POOLED_CELLS)
        global_head, global_out, local_in, local_out = self._linears
        global_logits = global_out(F.relu(global_head(x.flatten(1))))
        local_logits = local_out(local_in(local))  # no activation between, as published
        return (global_logits + local_logits) / 2


class StateEncoder:
    """Network inputs per agent position, computed once per map."""

    def __init__(self, grid: GridMap) -> None:
        self.grid = grid
        self._cache: dict[Position, tuple[torch.Tensor, torch.Tensor]] = {}

    def encode(self, position: Position) -> tuple[torch.Tensor, torch.Tensor]:
        cached = self._cache.get(position)
        if cached is None:
            board = torch.from_numpy(self.grid.board(position).astype("int64"))
            one_hot = F.one_hot(board, CELL_KINDS).permute(2, 0, 1).float()
            local = torch.tensor(self.grid.neighbours(position), dtype=torch.float32)
            cached = self._cache[position] = (one_hot, local)
        return cached

    def batch(self, positions: Sequence[Position]) -> tuple[torch.Tensor, torch.Tensor]:
        encoded = [self.encode(p) for p in positions]
        return torch.stack([e[0] for e in encoded]), torch.stack([e[1] for e in encoded])


@dataclass(frozen=True)
class PreferenceBatch:
    """The memory X as tensors: distinct states once, and per entry an index into them."""

    boards: torch.Tensor
    local: torch.Tensor
    state_index: torch.Tensor
    first: torch.Tensor
    second: torch.Tensor
    mu: torch.Tensor

    flat_pairs: torch.Tensor = field(init=False, repr=False)  # see __post_init__

    def __post_init__(self) -> None:
        # (entries, 2) positions of p(first), p(second) in the flattened (states, 4) probabilities
        pairs = torch.stack([self.first, self.second], dim=1)
        object.__setattr__(self, "flat_pairs", self.state_index.unsqueeze(1) * len(ACTIONS) + pairs)


def preference_loss(logits: torch.Tensor, batch: PreferenceBatch) -> torch.Tensor:
    """Eq. 1 (docs/algorithm.md §11.3): BCE between mu and p1 / (p1 + p2), mean over all entries of X."""
    probabilities = torch.softmax(logits, dim=1)[batch.state_index]
    p1 = probabilities.gather(1, batch.first.unsqueeze(1)).squeeze(1) + PROBABILITY_EPSILON
    p2 = probabilities.gather(1, batch.second.unsqueeze(1)).squeeze(1) + PROBABILITY_EPSILON
    return F.binary_cross_entropy(p1 / (p1 + p2), batch.mu)


def preference_logit_gradient(logits: torch.Tensor, batch: PreferenceBatch) -> torch.Tensor:
    """d (eq. 1 loss) / d logits, by hand.

    With p1, p2 the two probabilities (plus epsilon) and rho = p1 / (p1 + p2), the binary
    cross-entropy's derivative (rho - mu) / (rho (1 - rho)) times d rho / d p1 = p2 / (p1 + p2)^2
    simplifies to (rho - mu) / p1, and to -(rho - mu) / p2 for p2. (Torch's backward clamps
    rho (1 - rho) at 1e-12 and log at -100; with the 1e-7 epsilons neither bound is reachable.)
    """
    probabilities = torch.softmax(logits, dim=1)
    picked = probabilities.view(-1)[batch.flat_pairs] + PROBABILITY_EPSILON  # (entries, 2)
    rho = picked[:, 0] / picked.sum(1)
    scale = ((rho - batch.mu) / len(rho)).unsqueeze(1)
    grad_picked = scale * PAIR_SIGNS.to(picked.dtype) / picked
    grad = probabilities.new_zeros(probabilities.numel()).index_add_(0, batch.flat_pairs.view(-1), grad_picked.view(-1))
    grad = grad.view_as(probabilities)
    return probabilities * (grad - (grad * probabilities).sum(1, keepdim=True))


def preference_logit_gradient_array(logits: np.ndarray, flat_pairs: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """``preference_logit_gradient`` in numpy, for the ``lean`` numerics: the same formula, with
    numpy's own exp and summation order (so other bits). ``flat_pairs`` is
    ``PreferenceBatch.flat_pairs`` flattened, ``mu`` the targets in the logits' dtype. The
    per-entry terms are added up in float64 (``bincount``), then rounded to the logits' dtype."""
    shifted = logits - logits.max(axis=1, keepdims=True)
    probabilities = np.exp(shifted)
    probabilities /= probabilities.sum(axis=1, keepdims=True)
    picked = probabilities.ravel()[flat_pairs].reshape(-1, 2)
    picked += logits.dtype.type(PROBABILITY_EPSILON)
    rho = picked[:, 0] / picked.sum(axis=1)
    scale = (rho - mu) / logits.dtype.type(len(rho))
    grad_picked = scale[:, None] * _PAIR_SIGNS_ARRAY.astype(logits.dtype, copy=False) / picked
    grad = np.bincount(flat_pairs, weights=grad_picked.ravel(), minlength=probabilities.size)
    grad = grad.astype(logits.dtype).reshape(probabilities.shape)
    grad -= (grad * probabilities).sum(axis=1, keepdims=True)
    grad *= probabilities
    return grad


@dataclass(frozen=True)
class PreferenceObjective:
    """Eq. 1 on one batch, as the numerics' ``Objective``: the loss and its logit gradient."""

    batch: PreferenceBatch

    def loss(self, logits: torch.Tensor) -> torch.Tensor:
        return preference_loss(logits, self.batch)

    def logit_gradient(self, logits: torch.Tensor) -> torch.Tensor:
        return preference_logit_gradient(logits, self.batch)

    def logit_gradient_array(self, logits: np.ndarray) -> np.ndarray:
        return preference_logit_gradient_array(logits, self._flat_pairs, self._mu.astype(logits.dtype, copy=False))

    def pair_arrays(self, dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
        return np.ascontiguousarray(self._flat_pairs, dtype=np.int64), self._mu.astype(dtype, copy=False)

    @cached_property
    def _flat_pairs(self) -> np.ndarray:
        return self.batch.flat_pairs.numpy().ravel()

    @cached_property
    def _mu(self) -> np.ndarray:
        return self.batch.mu.numpy()


def epochs_for(config: AgentConfig, new_entries: int, stale_calls: int) -> tuple[int, int, bool]:
    """The epoch rule of docs/algorithm.md §11.4: (epochs, stale calls after this one, boost the learning rate).

    ``stale_calls`` is the count of consecutive training calls without a new entry before this one.
    """
    if new_entries != 0:
        return max(0, math.ceil(config.epoch_weight * new_entries)), 0, False
    stale_calls += 1
    if config.lr_scheduler and stale_calls >= config.stale_limit:
        return config.stale_epochs, 0, True
    return config.default_epochs, stale_calls, False


class PolicyLearner:
    """The network, its Adam optimiser and the training schedule of one trial or session.

    How it computes is its numerics' ``Computation`` (``app.core.numerics``); what it computes
    is eq. 1's loss on X with the epoch rule of docs/algorithm.md §11.4.
    """

    def __init__(
        self, grid: GridMap, config: AgentConfig, generator: torch.Generator, speedups: Speedups = FAST
    ) -> None:
        self.config = config
        self.speedups = speedups
        self.encoder = StateEncoder(grid)
        self.network = PolicyNetwork(grid.shape, generator)
        self.computation = speedups.computation(self.network, config.learning_rate)
        self._inputs: dict[object, tuple[torch.Tensor, torch.Tensor]] = {}  # per position / position set
        self._prepared: tuple[PreferenceBatch, PreferenceBatch, torch.Tensor] | None = None
        self.stale_calls = 0
        self.trained_size = 0
        self.training_calls = 0
        self.epochs_run = 0

    @property
    def optimizer(self) -> Optimiser:
        return self.computation.optimizer

    def _inputs_at(self, key: object, positions: Sequence[Position]) -> tuple[torch.Tensor, torch.Tensor]:
        cached = self._inputs.get(key)
        if cached is None:
            boards, local = self.encoder.batch(positions)
            cached = self._inputs[key] = (self.computation.network_input(boards), local)
        return cached

    @torch.no_grad()
    def logits(self, position: Position) -> torch.Tensor:
        return self.computation.forward(*self._inputs_at(position, [position]))[0]

    def probabilities(self, position: Position) -> torch.Tensor:
        return torch.softmax(self.logits(position), dim=0)

    @torch.no_grad()
    def greedy_actions(self, positions: Sequence[Position]) -> dict[Position, int]:
        """Arg-max action at each position, in one batch."""
        best = self.computation.forward(*self._inputs_at(tuple(positions), positions)).argmax(dim=1).tolist()
        return dict(zip(positions, best, strict=True))

    def _training_batch(self, batch: PreferenceBatch) -> tuple[PreferenceBatch, torch.Tensor]:
        """The batch as trained on (per entry unless ``distinct_states``) and its network input,
        prepared once per version of X: every epoch of a call reuses it."""
        if self._prepared is None or self._prepared[0] is not batch:
            trained = batch
            if not self.speedups.distinct_states:
                index = batch.state_index
                trained = PreferenceBatch(
                    boards=batch.boards[index],
                    local=batch.local[index],
                    state_index=torch.arange(len(index)),
                    first=batch.first,
                    second=batch.second,
                    mu=batch.mu,
                )
            self._prepared = (batch, trained, self.computation.network_input(trained.boards))
        return self._prepared[1], self._prepared[2]

    def schedule(self, size: int) -> tuple[int, bool]:
        """The epoch rule's bookkeeping of one training call (``size`` is |X| now): (epochs,
        whether this call boosts the learning rate for good). ``train`` runs them; an external
        trainer (``app.core.lockstep``) runs them itself."""
        epochs, self.stale_calls, boost = epochs_for(self.config, size - self.trained_size, self.stale_calls)
        self.trained_size = size
        self.training_calls += 1
        return epochs, boost

    def use_parameter_storage(self, flat: torch.Tensor, *, holds_values: bool = False) -> None:
        """Move the parameters into ``flat`` (their values copied, in ``parameters()`` order, unless
        ``holds_values``: the trainer has moved them there itself) and make them views of it, so an
        external trainer updates them in place; the forward pass is rebuilt on the views."""
        offset = 0
        for parameter in self.network.parameters():
            size = parameter.numel()
            view = flat[offset : offset + size].view_as(parameter)
            if not holds_values:
                view.copy_(parameter.detach())
            parameter.data = view
            offset += size
        self.computation = self.speedups.computation(self.network, self.config.learning_rate)
        self._inputs.clear()
        self._prepared = None

    def train(self, batch: PreferenceBatch | None, size: int) -> int:
        """One training call after a step: ``size`` is |X| now; returns the epochs run."""
        epochs, boost = self.schedule(size)
        if boost:
            self.computation.set_learning_rate(self.config.learning_rate * self.config.lr_boost)
        if batch is None:
            return 0
        trained, inputs = self._training_batch(batch)
        objective = PreferenceObjective(trained)
        with self.speedups.training_mode():
            self.computation.train_epochs(inputs, trained.local, objective, epochs)
        self.epochs_run += epochs
        return epochs
