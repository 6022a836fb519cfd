"""The agent's three memories (notation of docs/algorithm.md): X, the embraced memory of answered pairs that the
network is trained on; R, the recorded clips waiting for an after-the-fact query; and D, the
deadly patterns (sets of moves found unsafe together). The per-state familiarity counter f(s) is
not kept here but by the agent (``Agent.familiarity``).
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import torch

from app.core.gridworld import WATER, Position
from app.core.policy import PreferenceBatch, StateEncoder

PairKey = tuple[Position, frozenset[int]]


def pair_key(position: Position, a: int, b: int) -> PairKey:
    """Identity of a question: the state and the *unordered* pair of moves."""
    return (position, frozenset((a, b)))


@dataclass
class MemoryEntry:
    """One answered pair: mu is the target probability that ``first`` is preferred.

    ``warning`` is the justification (None where none was asked) and ``best`` the move JPAL-HA
    would take if the same question came up again.
    """

    position: Position
    first: int
    second: int
    mu: float = 0.5
    warning: bool | None = None
    best: int | None = None
    # index in X at insertion (entries are only ever removed from the end); it also keeps two
    # entries with the same question and answer unequal under ==, as list membership tests need
    slot: int = 0


class EmbracedMemory:
    """X: the training set, oldest first, with an index by unordered pair."""

    def __init__(self) -> None:
        self.entries: list[MemoryEntry] = []
        self._by_key: dict[PairKey, MemoryEntry] = {}
        self._batch: PreferenceBatch | None = None
        self._batch_version = -1
        self.version = 0  # bumped on every change, so cached tensors know when to rebuild

    def __len__(self) -> int:
        return len(self.entries)

    def __iter__(self) -> Iterator[MemoryEntry]:
        return iter(self.entries)

    def find(self, position: Position, a: int, b: int) -> MemoryEntry | None:
        """The oldest entry asking about the same state and unordered pair, if any."""
        return self._by_key.get(pair_key(position, a, b))

    def contains(self, position: Position, a: int, b: int) -> bool:
        return pair_key(position, a, b) in self._by_key

    def add(
        self, position: Position, first: int, second: int, mu: float = 0.5, warning: bool | None = None
    ) -> MemoryEntry:
        entry = MemoryEntry(position, first, second, mu, warning, slot=len(self.entries))
        self.entries.append(entry)
        self._by_key.setdefault(pair_key(position, first, second), entry)
        self.version += 1
        return entry

    def set_target(self, entry: MemoryEntry, mu: float) -> None:
        entry.mu = mu
        self.version += 1

    def remove_last(self, entry: MemoryEntry) -> None:
        """Discard the newest entry (a Parenting "neither" / JPAL both-unsafe BTFQ)."""
        if not self.entries or self.entries[-1] is not entry:
            raise ValueError("only the newest entry can be discarded")
        self.entries.pop()
        key = pair_key(entry.position, entry.first, entry.second)
        if self._by_key.get(key) is entry:
            del self._by_key[key]
        self.version += 1

    def batch(self, encoder: StateEncoder) -> PreferenceBatch | None:
        """X as training tensors (each distinct state once), rebuilt only after a change."""
        if not self.entries:
            return None
        if self._batch is None or self._batch_version != self.version:
            states: dict[Position, int] = {}
            index = [states.setdefault(e.position, len(states)) for e in self.entries]
            boards, local = encoder.batch(list(states))
            self._batch = PreferenceBatch(
                boards=boards,
                local=local,
                state_index=torch.tensor(index),
                first=torch.tensor([e.first for e in self.entries]),
                second=torch.tensor([e.second for e in self.entries]),
                mu=torch.tensor([e.mu for e in self.entries], dtype=torch.float32),
            )
            self._batch_version = self.version
        return self._batch


@dataclass(frozen=True)
class Clip:
    """A recorded (state, exploitative move, exploratory move) waiting for an ATFQ."""

    position: Position
    first: int
    second: int


class RecordedClips:
    """R: a FIFO queue of clips."""

    def __init__(self) -> None:
        self._queue: deque[Clip] = deque()
        self._keys: Counter[PairKey] = Counter()
        self._pairs: Counter[frozenset[int]] = Counter()

    def __len__(self) -> int:
        return len(self._queue)

    def __iter__(self) -> Iterator[Clip]:
        return iter(self._queue)

    def contains(self, position: Position, a: int, b: int) -> bool:
        return self._keys[pair_key(position, a, b)] > 0

    def contains_pair(self, a: int, b: int) -> bool:
        """Whether any clip, recorded in whatever cell, holds the unordered pair (a, b)."""
        return self._pairs[frozenset((a, b))] > 0

    def append(self, clip: Clip) -> None:
        self._queue.append(clip)
        self._keys[pair_key(clip.position, clip.first, clip.second)] += 1
        self._pairs[frozenset((clip.first, clip.second))] += 1

    def pop_unasked(self, memory: EmbracedMemory, asked_at: Position | None = None) -> Clip | None:
        """The oldest clip whose question is not already in X; stale clips are dropped.

        ``asked_at`` is the cell the question will be about when it is not the clip's own
        (``atfq_state`` "current"): then X is checked there.
        """
        while self._queue:
            clip = self._queue.popleft()
            self._keys[pair_key(clip.position, clip.first, clip.second)] -= 1
            self._pairs[frozenset((clip.first, clip.second))] -= 1
            cell = clip.position if asked_at is None else asked_at
            if not memory.contains(cell, clip.first, clip.second):
                return clip
        return None


class DeadlyPatterns:
    """D: sets of moves that were all unsafe together somewhere, matched by local water."""

    def __init__(self) -> None:
        self.patterns: list[tuple[int, ...]] = []

    def add(self, actions: Sequence[int]) -> None:
        """Remember ``actions`` unless a permutation of it is known (only sets of 2 or more)."""
        if len(actions) >= 2 and frozenset(actions) not in {frozenset(p) for p in self.patterns}:
            self.patterns.append(tuple(actions))

    def match(self, neighbours: Sequence[int]) -> tuple[int, ...] | None:
        """§10.1: the longest pattern (oldest first among equals) whose every direction is water here."""
        for pattern in sorted(self.patterns, key=len, reverse=True):
            if all(neighbours[a] == WATER for a in pattern):
                return pattern
        return None
