"""Passwords (argon2id) and opaque access tokens stored as keyed hashes."""

from __future__ import annotations

import hashlib
import hmac
import secrets

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError

__all__ = ["MIN_PASSWORD_LENGTH", "hash_password", "hash_token", "new_token", "verify_password"]

#: Shortest password accepted for a new user.
MIN_PASSWORD_LENGTH = 10

_hasher = PasswordHasher()
#: A hash to verify against when the e-mail is unknown, so a failed login takes as long
#: whether or not the account exists.
_DUMMY_HASH = _hasher.hash("not-a-password-of-anyone")


def hash_password(password: str) -> str:
    """The argon2id hash of ``password``."""
    return _hasher.hash(password)


def verify_password(password_hash: str | None, password: str) -> bool:
    """Whether ``password`` matches ``password_hash`` (None: unknown user, always False)."""
    try:
        return _hasher.verify(password_hash or _DUMMY_HASH, password) and password_hash is not None
    except (VerificationError, InvalidHashError):
        return False


def new_token() -> str:
    """A fresh random access token (256 bits, URL-safe)."""
    return secrets.token_urlsafe(32)


def hash_token(token: str, secret_key: str) -> str:
    """HMAC-SHA256 of ``token`` keyed with the service secret: what the database keeps."""
    return hmac.new(secret_key.encode(), token.encode(), hashlib.sha256).hexdigest()
