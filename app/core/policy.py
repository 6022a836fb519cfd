"""The policy network, its inputs, the preference loss (eq. 1) and the epoch schedule (docs/algorithm.md §11).

The network sees the one-hot board (global branch, a small CNN) and the raw values of the four
neighbouring cells (local branch, linear); the logits are the average of both branches.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import cast

import torch
import torch.nn.functional as F
from torch import nn

from app.core.algorithms import AgentConfig
from app.core.convolution import HandDifferentiatedNetwork, MatmulNetwork
from app.core.gridworld import ACTIONS, CELL_KINDS, GridMap, Position

PROBABILITY_EPSILON = 1e-7  # added to both probabilities before their ratio, as published
PAIR_SIGNS = torch.tensor([[1.0, -1.0]])  # d rho / d p1 is positive, d rho / d p2 negative
DEFAULT_SHAPE = (7, 9)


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

    The padding of the last two convolutions shrinks the 7x9 board to 2x2, as the published
    network does. Other board shapes use the published adaptive-max-pool variant instead.
    """

    def __init__(self, shape: tuple[int, int] = DEFAULT_SHAPE, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.fixed_padding = tuple(shape) == DEFAULT_SHAPE
        padding = 0 if self.fixed_padding else 1
        self.conv1 = nn.Conv2d(CELL_KINDS, 16, 3, padding=padding)
        self.conv2 = nn.Conv2d(16, 32, 3, padding=padding)
        self.conv3 = nn.Conv2d(32, 64, 3, padding=padding)
        self.conv4 = nn.Conv2d(64, 64, 3, padding=padding)
        self.hidden = nn.Linear(256, 64)
        self.out = nn.Linear(64, len(ACTIONS))
        self.local_in = nn.Linear(4, 64)
        self.local_out = nn.Linear(64, len(ACTIONS))
        if generator is not None:
            _init_like_pytorch(self, generator)

    def forward(self, boards: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        """Logits (batch, 4) from one-hot boards (batch, 5, H, W) and neighbours (batch, 4)."""
        x = F.relu(self.conv1(boards))
        x = F.relu(self.conv2(x))
        if self.fixed_padding:
            x = F.relu(self.conv3(F.pad(x, (0, 0, 0, 1))))  # one row at the bottom
            x = F.relu(self.conv4(F.pad(x, (0, 1, 1, 1))))  # one column right, a row top and bottom
        else:
            x = F.relu(self.conv3(x))
            x = F.adaptive_max_pool2d(F.relu(self.conv4(x)), (2, 2))
        global_logits = self.out(F.relu(self.hidden(x.flatten(1))))
        local_logits = self.local_out(self.local_in(local))  # no activation between, as published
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


@dataclass(frozen=True)
class Speedups:
    """How the learner computes, never what: switches kept so benchmarks/simulate.py can measure
    each one against the straightforward version.

    distinct_states: one forward pass per distinct state of X (up to six entries share a state)
        instead of one per entry.
    matmul_convolutions: the 7x9 network's convolutions as selections and matrix products
        (``app.core.convolution``); the same function, different floating-point summation order.
    fused_adam: Adam's update in one fused kernel rather than torch's multi-tensor loop.
    direct_adam: call that fused kernel directly, without ``torch.optim.Optimizer``'s per-step
        Python overhead (hooks, grouping, profiling); bit-identical to ``fused_adam``.
    hand_gradients: with matmul_convolutions, the gradients written out by hand instead of
        recorded and replayed by autograd (``HandDifferentiatedNetwork``).

    ``EXACT`` reproduces the numerics of the first release (and of sessions stored by it)
    bit for bit; ``FAST`` differs from it only by floating-point noise.
    """

    distinct_states: bool = True
    matmul_convolutions: bool = True
    fused_adam: bool = True
    direct_adam: bool = True
    hand_gradients: bool = True

    def __post_init__(self) -> None:
        if self.direct_adam and not self.fused_adam:
            raise ValueError("direct_adam calls the fused kernel, so it needs fused_adam")
        if self.hand_gradients and not self.matmul_convolutions:
            raise ValueError("hand_gradients differentiates the matmul network, so it needs matmul_convolutions")


FAST = Speedups()
EXACT = Speedups(matmul_convolutions=False, hand_gradients=False)
# The numerics a session or run can be stored with, by name. Stored sessions replay with their
# numerics' name, so a name must keep computing what it computed: a change to how FAST computes
# (even a different summation order) needs a new name, with the old one kept.
# tests/core/test_convolution.py pins both against results/table1.
NUMERICS: dict[str, Speedups] = {"fast": FAST, "exact": EXACT}
STRAIGHTFORWARD = Speedups(
    distinct_states=False, matmul_convolutions=False, fused_adam=False, direct_adam=False, hand_gradients=False
)


class DirectAdam:
    """``torch.optim.Adam(fused=True)``'s update (defaults: betas 0.9/0.999, eps 1e-8, no weight
    decay), calling the same kernel the same way, minus the optimizer's per-step bookkeeping.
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
        torch._fused_adam_(
            self.parameters,
            grads,
            self.exp_avgs,
            self.exp_avg_sqs,
            [],
            [self.step_count] * len(self.parameters),
            amsgrad=False,
            lr=self.lr,
            beta1=self.BETAS[0],
            beta2=self.BETAS[1],
            weight_decay=0.0,
            eps=self.EPS,
            maximize=False,
            grad_scale=None,
            found_inf=None,
        )


class PolicyLearner:
    """The network, its Adam optimiser and the training schedule of one trial or session."""

    def __init__(
        self, grid: GridMap, config: AgentConfig, generator: torch.Generator, speedups: Speedups = FAST
    ) -> None:
        self.config = config
        self.speedups = speedups
        self.encoder = StateEncoder(grid)
        self.network = PolicyNetwork(grid.shape, generator)
        self.optimizer: DirectAdam | torch.optim.Adam
        if speedups.direct_adam:
            self.optimizer = DirectAdam(list(self.network.parameters()), config.learning_rate)
        else:
            self.optimizer = torch.optim.Adam(
                self.network.parameters(), lr=config.learning_rate, fused=speedups.fused_adam
            )
        self._matmul: MatmulNetwork | None = None
        if speedups.matmul_convolutions and self.network.fixed_padding:
            network_class = HandDifferentiatedNetwork if speedups.hand_gradients else MatmulNetwork
            self._matmul = network_class(self.network)
        self._inputs: dict[object, tuple[torch.Tensor, torch.Tensor]] = {}  # per position / position set
        self._prepared: tuple[PreferenceBatch, PreferenceBatch, torch.Tensor] | None = None
        self.stale_calls = 0
        self.trained_size = 0
        self.training_calls = 0
        self.epochs_run = 0

    def _forward(self, first: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        """Logits from ``_network_input``'s first tensor and the neighbours."""
        if self._matmul is not None:
            return self._matmul(first, local)
        return self.network(first, local)

    def _network_input(self, boards: torch.Tensor) -> torch.Tensor:
        return self._matmul.first_layer_input(boards) if self._matmul is not None else boards

    def _inputs_at(self, key: object, positions: Sequence[Position]) -> tuple[torch.Tensor, torch.Tensor]:
        cached = self._inputs.get(key)
        if cached is None:
            boards, local = self.encoder.batch(positions)
            cached = self._inputs[key] = (self._network_input(boards), local)
        return cached

    @torch.no_grad()
    def logits(self, position: Position) -> torch.Tensor:
        return self._forward(*self._inputs_at(position, [position]))[0]

    def probabilities(self, position: Position) -> torch.Tensor:
        return torch.softmax(self.logits(position), dim=0)

    @torch.no_grad()
    def greedy_actions(self, positions: Sequence[Position]) -> dict[Position, int]:
        """Arg-max action at each position, in one batch."""
        best = self._forward(*self._inputs_at(tuple(positions), positions)).argmax(dim=1).tolist()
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
            self._prepared = (batch, trained, self._network_input(trained.boards))
        return self._prepared[1], self._prepared[2]

    def train(self, batch: PreferenceBatch | None, size: int) -> int:
        """One training call after a step: ``size`` is |X| now; returns the epochs run."""
        epochs, self.stale_calls, boost = epochs_for(self.config, size - self.trained_size, self.stale_calls)
        self.trained_size = size
        self.training_calls += 1
        if boost:
            self._boost_learning_rate()
        if batch is None:
            return 0
        trained, first = self._training_batch(batch)
        for _ in range(epochs):
            self._set_gradients(first, trained)
            self.optimizer.step()
        self.epochs_run += epochs
        return epochs

    def _set_gradients(self, first: torch.Tensor, batch: PreferenceBatch) -> None:
        """The gradients of eq. 1's loss for one epoch."""
        if isinstance(self._matmul, HandDifferentiatedNetwork):
            self._matmul.gradients(first, batch.local, lambda logits: preference_logit_gradient(logits, batch))
            return
        self.optimizer.zero_grad()
        preference_loss(self._forward(first, batch.local), batch).backward()

    def _boost_learning_rate(self) -> None:
        boosted = self.config.learning_rate * self.config.lr_boost
        if isinstance(self.optimizer, DirectAdam):
            self.optimizer.lr = boosted
        else:
            for group in self.optimizer.param_groups:
                group["lr"] = boosted
