"""Numbers typed into forms: ASCII only.

Python's ``int`` and ``float`` also read other scripts' digits (``int("١٢") == 12``, fullwidth
``５``); a form would then store a value its page shows differently, and accept in one field what
it refuses in another. Every number field of the study form and the quality thresholds parses
through these, so ``١٢`` and ``５`` are refused everywhere alike.
"""

from __future__ import annotations

import re

WHOLE = re.compile(r"[+-]?[0-9]+")
DECIMAL = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")


def whole_number(text: str) -> int:
    """``text`` (already stripped) as an int if it is ASCII digits, else ValueError."""
    if not WHOLE.fullmatch(text):
        raise ValueError(f"{text[:20]!r} is not a whole number")
    return int(text)


def decimal_number(text: str) -> float:
    """``text`` (already stripped) as a float if it is an ASCII decimal number, else ValueError
    (no ``inf``, ``nan`` or ``1_000`` either)."""
    if not DECIMAL.fullmatch(text):
        raise ValueError(f"{text[:20]!r} is not a number")
    return float(text)
