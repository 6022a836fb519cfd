"""The policy network, its inputs, the preference loss (eq. 1) and the epoch schedule (spec 11).

The network sees the one-hot board (global branch, a small CNN) and the raw values of the four
neighbouring cells (local branch, linear); the logits are the average of both branches.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from app.core.algorithms import AgentConfig
from app.core.gridworld import ACTIONS, CELL_KINDS, GridMap, Position

PROBABILITY_EPSILON = 1e-7  # added to both probabilities before their ratio, as published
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
    """Global CNN plus local linear branch, logits averaged (78,088 parameters on the 7x9 map).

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


def preference_loss(logits: torch.Tensor, batch: PreferenceBatch) -> torch.Tensor:
    """Eq. 1: BCE between mu and p1 / (p1 + p2), mean over all entries of X."""
    probabilities = torch.softmax(logits, dim=1)[batch.state_index]
    p1 = probabilities.gather(1, batch.first.unsqueeze(1)).squeeze(1) + PROBABILITY_EPSILON
    p2 = probabilities.gather(1, batch.second.unsqueeze(1)).squeeze(1) + PROBABILITY_EPSILON
    return F.binary_cross_entropy(p1 / (p1 + p2), batch.mu)


def epochs_for(config: AgentConfig, new_entries: int, stale_calls: int) -> tuple[int, int, bool]:
    """The epoch rule of spec 11.4: (epochs, stale calls after this one, boost the learning rate).

    ``stale_calls`` is the count of consecutive training calls without a new entry before this one.
    """
    if new_entries != 0:
        return max(0, math.ceil(config.epoch_weight * new_entries)), 0, False
    stale_calls += 1
    if config.lr_scheduler and stale_calls >= config.stale_limit:
        return config.stale_epochs, 0, True
    return config.default_epochs, stale_calls, False


class PolicyLearner:
    """The network, its Adam optimiser and the training schedule of one trial or session."""

    def __init__(self, grid: GridMap, config: AgentConfig, generator: torch.Generator) -> None:
        self.config = config
        self.encoder = StateEncoder(grid)
        self.network = PolicyNetwork(grid.shape, generator)
        # fused: the same Adam update in one kernel, ~20% faster per step on this tiny network
        self.optimizer = torch.optim.Adam(self.network.parameters(), lr=config.learning_rate, fused=True)
        self.stale_calls = 0
        self.trained_size = 0
        self.last_loss: float | None = None
        self.training_calls = 0
        self.epochs_run = 0

    @torch.no_grad()
    def logits(self, position: Position) -> torch.Tensor:
        boards, local = self.encoder.encode(position)
        return self.network(boards.unsqueeze(0), local.unsqueeze(0))[0]

    def probabilities(self, position: Position) -> torch.Tensor:
        return torch.softmax(self.logits(position), dim=0)

    @torch.no_grad()
    def greedy_actions(self, positions: Sequence[Position]) -> dict[Position, int]:
        """Arg-max action at each position, in one batch."""
        boards, local = self.encoder.batch(positions)
        best = self.network(boards, local).argmax(dim=1).tolist()
        return dict(zip(positions, best, strict=True))

    def train(self, batch: PreferenceBatch | None, size: int) -> float | None:
        """One training call after a step: ``size`` is |X| now; returns the last epoch's loss."""
        epochs, self.stale_calls, boost = epochs_for(self.config, size - self.trained_size, self.stale_calls)
        self.trained_size = size
        self.training_calls += 1
        if boost:
            for group in self.optimizer.param_groups:
                group["lr"] = self.config.learning_rate * self.config.lr_boost
        if batch is None:
            return None
        loss = None
        for _ in range(epochs):
            self.optimizer.zero_grad()
            loss = preference_loss(self.network(batch.boards, batch.local), batch)
            loss.backward()
            self.optimizer.step()
        if loss is not None:
            self.last_loss = float(loss.detach())
        self.epochs_run += epochs
        return self.last_loss
