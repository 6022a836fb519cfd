"""Participant tokens and completion codes.

A participant link carries a token of 192 random bits; only its SHA-256 hash is stored, so a link
can be shown only when it is made. A finished session shows its completion code (``ABCD-EF23``,
without the look-alike letters and digits 0 O 1 I) for the participant to quote to the recruiter.
"""

from __future__ import annotations

import hashlib
import secrets

COMPLETION_CODE_ALPHABET = "ABCDEFGHJKLMNPQRSTUVWXYZ23456789"


def new_token() -> str:
    """A participant token: 192 random bits, URL-safe."""
    return secrets.token_urlsafe(24)


def hash_token(token: str) -> str:
    """What is stored of a token (and looked up by)."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def new_completion_code() -> str:
    """Eight random characters in two groups of four."""
    code = "".join(secrets.choice(COMPLETION_CODE_ALPHABET) for _ in range(8))
    return f"{code[:4]}-{code[4:]}"
