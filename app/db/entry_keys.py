"""The key of a study's entry link: 128 random bits, URL-safe (22 characters)."""

from __future__ import annotations

import secrets


def new_entry_key() -> str:
    return secrets.token_urlsafe(16)
