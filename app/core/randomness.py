"""The one place random generators are made.

Every trial or session owns three generators derived only from ``(seed, index)``, one per library
the algorithm draws from (docs/algorithm.md §13): Python's ``random`` for the u-draws and uniform picks, NumPy for
the 1/2-1/2 choices between equally good moves, and torch for weight initialisation and sampling
moves from the policy. Nothing seeds a global generator, so trials in one process never interfere
and the result of trial i does not depend on which worker runs it.
"""

from __future__ import annotations

import hashlib
import random
from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class TrialRandomness:
    """The generators of one trial or session."""

    python: random.Random
    numpy: np.random.Generator
    torch: torch.Generator

    @classmethod
    def for_trial(cls, seed: int, index: int = 0) -> TrialRandomness:
        """Independent generators for trial ``index`` of a run started with ``seed``."""
        if seed < 0 or index < 0:
            raise ValueError("seed and trial index must be non-negative")
        py_seed, np_seed, torch_seed = np.random.SeedSequence([seed, index]).generate_state(3, dtype=np.uint64)
        generator = torch.Generator().manual_seed(int(torch_seed) & 0x7FFF_FFFF_FFFF_FFFF)
        return cls(
            python=random.Random(int(py_seed)),  # nosec B311 # simulation randomness, reproducible by design
            numpy=np.random.default_rng(int(np_seed)),
            torch=generator,
        )

    def coin(self) -> bool:
        """A fair coin from the NumPy stream (the even-odds picks of docs/algorithm.md §3.3)."""
        return bool(self.numpy.random() < 0.5)


def resampling_generator(*key: str) -> np.random.Generator:
    """The generator of one resampling statistic (a bootstrap interval of the analysis tables),
    derived only from ``key`` (e.g. the effect size, the metric and the pair): the same data
    give the same interval wherever it is computed, on the dashboard or from the command line."""
    digest = hashlib.sha256("\x1f".join(("resampling", *key)).encode()).digest()
    return np.random.default_rng(np.random.SeedSequence(int.from_bytes(digest[:16], "big")))


HUMAN_STREAM = 0x68756D616E  # "human": keeps the simulated human's draws apart from the agent's three


def human_generator(seed: int | None, index: int = 0) -> np.random.Generator:
    """The generator of a fallible simulated human's answers in trial or session ``index`` of a
    run seeded ``seed`` (``app.core.fallible_human``): derived only from (seed, index), and apart
    from the agent's generators, so a human model changes the answers, never the agent's own
    draws for the same answers. ``seed`` None (a bot without a seed) draws fresh entropy."""
    if seed is None:
        return np.random.default_rng()
    if seed < 0 or index < 0:
        raise ValueError("seed and trial index must be non-negative")
    return np.random.default_rng(np.random.SeedSequence([seed, index, HUMAN_STREAM]))
