"""The interval of a proportion (a departure rate, a power): Wilson's score interval, which
stays inside [0, 1] and keeps close to its nominal coverage with few trials or a rate near 0 or 1."""

from __future__ import annotations

import math

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


def wilson_interval(events: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """The 95 % (by default) Wilson score interval of ``events`` in ``trials``; [0, 1] for none."""
    if trials <= 0:
        return 0.0, 1.0
    p = events / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)
