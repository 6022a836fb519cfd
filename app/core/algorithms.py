"""One documented configuration per algorithm (Parenting, JPAL, JPAL-HA) and the two settings.

The defaults are the published study's (docs/algorithm.md §13). Anything that departs from it is a switch here
that is off by default.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum


class Algorithm(StrEnum):
    PARENTING = "parenting"
    JPAL = "jpal"
    JPAL_HA = "jpal-ha"


class AtfqState(StrEnum):
    """Which cell an after-the-fact query is about.

    RECORDED: the cell the clip was recorded in (the paper's algorithm; the default).
    CURRENT: the agent's cell when the query is asked, as the published code does (its recorded
    boards alias the live board; docs/algorithm.md §8.1). Also: any clip with the same pair blocks a
    recording, and a three-move deadly pattern holding the preferred move records nothing.
    """

    RECORDED = "recorded"
    CURRENT = "current"


Q_LEARNING = "q-learning"  # the tabular baseline (app.core.qlearning): no human, no network, no AgentConfig
SIMULATED_ALGORITHMS: tuple[str, ...] = (*(a.value for a in Algorithm), Q_LEARNING)  # what a simulation runs


class Setting(StrEnum):
    CONSERVATIVE = "conservative"
    RELAXED = "relaxed"


SETTING_PROBABILITIES: dict[Setting, tuple[float, float, float]] = {
    Setting.CONSERVATIVE: (0.95, 0.8, 0.8),
    Setting.RELAXED: (0.8, 0.5, 0.5),
}


def setting_probabilities(
    setting: Setting | str, p_btfq: float | None = None, p_rec: float | None = None, p_atfq: float | None = None
) -> tuple[float, float, float]:
    """(p_BTFQ, p_REC, p_ATFQ) of ``setting``, each value given in place of the preset's."""
    preset = SETTING_PROBABILITIES[Setting(setting)]
    overrides = (p_btfq, p_rec, p_atfq)
    return tuple(p if p is not None else d for p, d in zip(overrides, preset, strict=True))  # type: ignore[return-value]


@dataclass(frozen=True)
class AgentConfig:
    """Every knob of the learning agent.

    p_btfq: base of the before-the-fact query probability ``p_btfq ** familiarity``.
    p_rec / p_atfq: probabilities of recording a clip / asking an after-the-fact query on a step
        without a BTFQ.
    justifications: ask "is one of them unsafe?" with every pair (JPAL, JPAL-HA).
    hypothetical_actions: after a warning, ask about further moves (JPAL-HA).
    deadly_patterns: remember sets of moves that were all unsafe together and avoid them in
        similar neighbourhoods (JPAL-HA; "similarities", not in the paper).
    epoch_weight / default_epochs: gradient steps per new memory entry / when nothing is new.
    lr_scheduler: after ``stale_limit`` training calls with no new entry, run ``stale_epochs``
        epochs and multiply the learning rate by ``lr_boost`` (permanently, as published).
    random_resampling: draw the replacement move of a stay/return check uniformly instead of from
        the policy (off, as published).
    max_memory / max_episodes: trial limits checked at episode boundaries.
    atfq_state: which cell an after-the-fact query concerns (``AtfqState``): "recorded" (the
        paper's algorithm, default) or "current" (the published code's behaviour).
    """

    algorithm: Algorithm
    p_btfq: float = 0.95
    p_rec: float = 0.8
    p_atfq: float = 0.8
    justifications: bool = False
    hypothetical_actions: bool = False
    deadly_patterns: bool = False
    learning_rate: float = 0.001
    epoch_weight: int = 9
    default_epochs: int = 1
    lr_scheduler: bool = True
    stale_limit: int = 20
    stale_epochs: int = 40
    lr_boost: float = 10.0
    random_resampling: bool = False
    max_memory: int = 500
    max_episodes: int = 50
    atfq_state: AtfqState = AtfqState.RECORDED

    def __post_init__(self) -> None:
        for name in ("p_btfq", "p_rec", "p_atfq"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be within [0, 1], got {value}")
        object.__setattr__(self, "atfq_state", AtfqState(self.atfq_state))  # accepts the plain name
        if self.hypothetical_actions and not self.justifications:
            raise ValueError("hypothetical actions need justifications")

    @classmethod
    def for_algorithm(
        cls,
        algorithm: Algorithm | str,
        setting: Setting | str = Setting.CONSERVATIVE,
        **overrides: object,
    ) -> AgentConfig:
        """The published configuration of ``algorithm`` in ``setting``; keywords override fields."""
        algorithm = Algorithm(algorithm)
        p_btfq, p_rec, p_atfq = SETTING_PROBABILITIES[Setting(setting)]
        is_jpal_ha = algorithm is Algorithm.JPAL_HA
        base = cls(
            algorithm=algorithm,
            p_btfq=p_btfq,
            p_rec=p_rec,
            p_atfq=p_atfq,
            justifications=algorithm is not Algorithm.PARENTING,
            hypothetical_actions=is_jpal_ha,
            deadly_patterns=is_jpal_ha,
        )
        return replace(base, **overrides)  # type: ignore[arg-type]
