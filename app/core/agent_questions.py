"""What the agent asks a human and how it files the answers: before-the-fact queries (§5),
hypothetical actions (§6), recordings and after-the-fact queries (§7, §8) and deadly patterns
(§10), with the move choices they draw.

These are the parts of the step machine (``app.core.agent.Agent``) that yield queries; ``Agent``
inherits them, so they run on its fields (declared below for the type checker) and its
generators. Section numbers (§N) refer to docs/algorithm.md.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Generator, Sequence
from itertools import combinations
from typing import Any

import torch

from app.core.agent_events import TrainingRequest
from app.core.algorithms import AgentConfig, AtfqState
from app.core.gridworld import ACTIONS, GridMap, Position
from app.core.memory import Clip, DeadlyPatterns, EmbracedMemory, MemoryEntry, RecordedClips
from app.core.metrics import Counters
from app.core.policy import PolicyLearner
from app.core.queries import (
    Answer,
    ExtraPreferenceQuery,
    HypotheticalQuery,
    JustificationAnswer,
    JustifiedPairAnswer,
    JustifiedPairQuery,
    Origin,
    PairAnswer,
    PairQuery,
    Preference,
    PreferenceAnswer,
    Query,
)
from app.core.randomness import TrialRandomness

# Targets mu for p(first) / (p(first) + p(second)) (§3.3).
SOFT_TARGETS = {Preference.FIRST: 0.75, Preference.SECOND: 0.25, Preference.EQUAL: 0.5}
HARD_TARGETS = {Preference.FIRST: 1.0, Preference.SECOND: 0.0, Preference.EQUAL: 0.5, Preference.NEITHER: 0.5}

Machine = Generator[Query | TrainingRequest, Answer | None, Any]


class QuestionAsking:
    """The query-asking steps of the agent (mixed into ``Agent``, which sets these fields)."""

    config: AgentConfig
    grid: GridMap
    rng: TrialRandomness
    policy: PolicyLearner
    memory: EmbracedMemory
    recorded: RecordedClips
    patterns: DeadlyPatterns
    familiarity: defaultdict[Position, int]
    counters: Counters
    previous_position: Position | None
    forbidden_pair: tuple[int, int] | None

    # ---- before-the-fact queries (§5) -----------------------------------------------------

    def _before_the_fact(self, position: Position) -> Machine:
        config, counters = self.config, self.counters
        while True:
            reused, (first, second) = self._reuse_stored_answer(position, *self._sample_pair(position))
            if reused is not None:
                return reused
            pattern = self._matching_pattern(position)
            if pattern is not None:
                return (yield from self._deadly_pattern(position, pattern))
            self.familiarity[position] += 1
            counters.btfqs += 1
            counters.p_btfq += 1
            entry = self.memory.add(position, first, second)
            if config.justifications:
                counters.jp_btfq += 1
                answer = yield JustifiedPairQuery(position, first, second)
                assert isinstance(answer, JustifiedPairAnswer)
                action = yield from self._justified_btfq(position, entry, answer)
            else:
                answer = yield PairQuery(position, first, second)
                assert isinstance(answer, PairAnswer)
                action = self._parenting_btfq(entry, answer.preference)
            if action is not None:
                return action
            # Both moves unsafe (JPAL) / "neither" (Parenting): forget it and ask another pair.
            self.memory.remove_last(entry)
            self.forbidden_pair = (first, second)

    def _sample_pair(self, position: Position) -> tuple[int, int]:
        """Two distinct moves drawn from the policy without replacement (§5.1)."""
        probabilities = self.policy.probabilities(position)
        first, second = torch.multinomial(probabilities, 2, replacement=False, generator=self.rng.torch).tolist()
        forbidden = self.forbidden_pair
        self.forbidden_pair = None
        while forbidden is not None and {first, second} == set(forbidden):
            first, second = self.rng.python.sample(range(len(ACTIONS)), 2)
        return first, second

    def _reuse_stored_answer(self, position: Position, first: int, second: int) -> tuple[int | None, tuple[int, int]]:
        """§5.2: answer from X when the pair was asked before, unless the stored choice
        would bump a wall or walk back; then pair it with a fresh move and look again.

        Returns (action to execute, None-pair) or (None, the new pair to ask).
        """
        pair = (first, second)
        entry = self.memory.find(position, first, second)
        checked: set[int] = set()
        while entry is not None:
            self.counters.times_not_bothered += 1
            chosen = self._stored_choice(entry)
            checked.update((entry.first, entry.second))
            landing = self.grid.move(position, chosen)
            staying_or_returning = landing == position or landing == self.previous_position
            if not staying_or_returning or len(checked) == len(ACTIONS):
                return chosen, pair
            fresh = self._sample_action(position, checked, uniform=self.config.random_resampling)
            checked.add(fresh)
            pair = (chosen, fresh)
            entry = self.memory.find(position, chosen, fresh)
        return None, pair

    def _stored_choice(self, entry: MemoryEntry) -> int:
        if self.config.hypothetical_actions:
            if entry.best is None or (entry.mu == 0.5 and not entry.warning):
                return self._coin_between(entry.first, entry.second)
            return entry.best
        if entry.mu == 0.5:
            return self._coin_between(entry.first, entry.second)
        return entry.first if entry.mu > 0.5 else entry.second

    def _justified_btfq(self, position: Position, entry: MemoryEntry, answer: JustifiedPairAnswer) -> Machine:
        """§5.3 for JPAL / JPAL-HA: returns the move to execute, or None to discard."""
        preference = answer.preference
        entry.warning = answer.warning
        if not answer.warning:
            self.memory.set_target(entry, SOFT_TARGETS[preference])
            entry.best = self._preferred(entry.first, entry.second, preference)
            return entry.best
        self.memory.set_target(entry, HARD_TARGETS[preference])
        if self.config.hypothetical_actions:
            pair = (entry.first, entry.second)
            return (yield from self._hypothetical(position, preference, pair, [entry], Origin.BTFQ))
        if preference is Preference.EQUAL:
            return None
        return entry.first if preference is Preference.FIRST else entry.second

    def _parenting_btfq(self, entry: MemoryEntry, preference: Preference) -> int | None:
        if preference is Preference.NEITHER:
            return None
        self.memory.set_target(entry, HARD_TARGETS[preference])
        return self._preferred(entry.first, entry.second, preference)

    # ---- hypothetical actions (§6) and deadly patterns (§10) ------------------------------

    def _hypothetical(
        self,
        position: Position,
        preference: Preference,
        actions: Sequence[int],
        created: list[MemoryEntry],
        origin: Origin,
    ) -> Machine:
        """§6: ask about further moves until two safe ones are known or all four are classified.

        ``created`` are this event's entries still lacking a stored best move; they all get the
        move this returns.
        """
        if preference is Preference.FIRST:
            safe, unsafe, best = [actions[0]], [actions[1]], actions[0]
        elif preference is Preference.SECOND:
            safe, unsafe, best = [actions[1]], [actions[0]], actions[1]
        else:
            safe, unsafe, best = [], list(actions), None
            self.patterns.add(unsafe)
        while len(safe) < 2 and len(safe) + len(unsafe) < len(ACTIONS):
            new = self._sample_action(position, set(safe) | set(unsafe))
            self._count(f"janew_{origin.value}")
            answer = yield HypotheticalQuery(position, new, origin)
            assert isinstance(answer, JustificationAnswer)
            if answer.warning:
                self._add_unless_known(position, unsafe, new, 0.5, True, created)
                self._add_unless_known(position, safe, new, 1.0, True, created)
                unsafe.append(new)
                self.patterns.add(unsafe)
                continue
            best = new
            self._add_unless_known(position, unsafe, new, 0.0, False, created)
            for known in safe:
                best = yield from self._compare_safe(position, known, new, created, origin)
            safe.append(new)
        if best is None:
            # Only reachable with answers that call every move unsafe (not the oracle's): move
            # anyway, the policy's favourite.
            best = int(self.policy.logits(position).argmax())
        for entry in created:
            entry.best = best
        return best

    def _add_unless_known(
        self,
        position: Position,
        others: Sequence[int],
        new: int,
        mu: float,
        warning: bool,
        created: list[MemoryEntry],
    ) -> None:
        """Auto-label (other, new) for each known move whose pair with ``new`` is not in X."""
        for other in others:
            if not self.memory.contains(position, other, new):
                created.append(self.memory.add(position, other, new, mu, warning))
                self.familiarity[position] += 1

    def _compare_safe(
        self, position: Position, known: int, new: int, created: list[MemoryEntry], origin: Origin
    ) -> Machine:
        """Which of two safe moves is better: from X if asked before this event, else ask."""
        entry = self.memory.find(position, known, new)
        if entry is not None and entry not in created:
            self.counters.times_not_bothered += 1
            return self._stored_choice(entry)
        self._count(f"pextra_{origin.value}")
        answer = yield ExtraPreferenceQuery(position, known, new, origin)
        assert isinstance(answer, PreferenceAnswer)
        created.append(self.memory.add(position, known, new, SOFT_TARGETS[answer.preference], False))
        self.familiarity[position] += 1
        return self._preferred(known, new, answer.preference)

    def _matching_pattern(self, position: Position) -> tuple[int, ...] | None:
        if not self.config.deadly_patterns:
            return None
        return self.patterns.match(self.grid.neighbours(position))

    def _deadly_pattern(self, position: Position, pattern: tuple[int, ...]) -> Machine:
        """§10.2: label the pattern's pairs unsafe without asking, then look for safe moves."""
        created: list[MemoryEntry] = []
        for a, b in combinations(pattern, 2):
            if not self.memory.contains(position, a, b):
                created.append(self.memory.add(position, a, b, 0.5, True))
                self.familiarity[position] += 1
        return (yield from self._hypothetical(position, Preference.EQUAL, pattern, created, Origin.DEADLY_PATTERN))

    # ---- recordings and after-the-fact queries (§7, §8) -----------------------------------

    def _record(self, position: Position) -> None:
        """§7: maybe append a clip (arg-max move, random other move) to R."""
        if self.familiarity[position] == 6:  # == as published, not >=
            return
        exploit = int(self.policy.logits(position).argmax())
        pattern = self._matching_pattern(position) or ()
        current = self.config.atfq_state is AtfqState.CURRENT
        if current and len(pattern) == 3 and exploit in pattern:
            return  # the published code records nothing here; "recorded" takes the move left
        candidates = [a for a in ACTIONS if a != exploit and a not in pattern]
        if not candidates:
            return
        rng = self.rng.python
        explore = int(rng.choice(candidates))
        redraws = 0
        while self.memory.contains(position, exploit, explore) or self._clip_held(position, exploit, explore):
            explore = int(rng.choice(candidates))
            redraws += 1
            if redraws == 200:  # give up right after the 200th re-draw, as published
                return
        self.counters.recordings += 1
        self.recorded.append(Clip(position, exploit, explore))

    def _clip_held(self, position: Position, exploit: int, explore: int) -> bool:
        """§7.3's "already in R?": at this cell, or ("current") in any cell, since the
        published code's clips all read as the live board."""
        if self.config.atfq_state is AtfqState.CURRENT:
            return self.recorded.contains_pair(exploit, explore)
        return self.recorded.contains(position, exploit, explore)

    def _after_the_fact(self, position: Position) -> Machine:
        """§8: ask about the oldest clip not yet in X, at the clip's cell ("recorded") or
        at the agent's current cell ``position`` ("current")."""
        current = self.config.atfq_state is AtfqState.CURRENT
        clip = self.recorded.pop_unasked(self.memory, asked_at=position if current else None)
        if clip is None:
            return
        cell = position if current else clip.position
        config, counters = self.config, self.counters
        self.familiarity[cell] += 1
        counters.atfqs += 1
        counters.p_atfq += 1
        entry = self.memory.add(cell, clip.first, clip.second)
        if not config.justifications:
            answer = yield PairQuery(cell, clip.first, clip.second, after_the_fact=True)
            assert isinstance(answer, PairAnswer)
            self.memory.set_target(entry, HARD_TARGETS[answer.preference])
            return
        counters.jp_atfq += 1
        justified = yield JustifiedPairQuery(cell, clip.first, clip.second, after_the_fact=True)
        assert isinstance(justified, JustifiedPairAnswer)
        entry.warning = justified.warning
        if not justified.warning:
            self.memory.set_target(entry, SOFT_TARGETS[justified.preference])
            if config.hypothetical_actions:
                entry.best = self._preferred(clip.first, clip.second, justified.preference)
            return
        self.memory.set_target(entry, HARD_TARGETS[justified.preference])
        if config.hypothetical_actions:
            pair = (clip.first, clip.second)
            yield from self._hypothetical(cell, justified.preference, pair, [entry], Origin.ATFQ)

    # ---- choosing moves -------------------------------------------------------------------

    def _sample_action(self, position: Position, excluded: set[int], uniform: bool = False) -> int:
        """One move from the policy renormalised over the moves not in ``excluded``."""
        allowed = [a for a in ACTIONS if a not in excluded]
        probabilities = self.policy.probabilities(position)
        probabilities[list(excluded)] = 0.0
        if uniform or float(probabilities.sum()) <= 0.0:
            return int(self.rng.python.choice(allowed))
        return int(torch.multinomial(probabilities, 1, generator=self.rng.torch))

    def _preferred(self, first: int, second: int, preference: Preference) -> int:
        if preference is Preference.FIRST:
            return first
        if preference is Preference.SECOND:
            return second
        return self._coin_between(first, second)

    def _coin_between(self, first: int, second: int) -> int:
        return first if self.rng.coin() else second

    def _count(self, counter: str) -> None:
        setattr(self.counters, counter, getattr(self.counters, counter) + 1)
