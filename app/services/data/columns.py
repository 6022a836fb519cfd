"""The definition of one column of an exported table: the single source of the CSV header, the
codebook (``codebook.csv``, ``docs/codebook.md``) and the bundle's Frictionless Table Schema."""

from __future__ import annotations

from dataclasses import dataclass

COLUMN_TYPES = ("integer", "number", "boolean", "string", "datetime", "json")


@dataclass(frozen=True)
class Column:
    """One CSV column: its name, its type (integer, number, boolean, string, datetime, json),
    what it holds, and optionally its unit (e.g. "ms") and the only values it may take."""

    name: str
    type: str
    description: str
    unit: str | None = None
    values: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if self.type not in COLUMN_TYPES:
            raise ValueError(f"column {self.name!r}: unknown type {self.type!r}")

    def described(self) -> str:
        """The description with the unit and the allowed values, as the codebook shows it."""
        text = self.description
        if self.unit:
            text += f" Unit: {self.unit}."
        if self.values:
            text += " Values: " + ", ".join(self.values) + "."
        return text
