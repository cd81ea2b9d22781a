"""Authenticity of model files: an HMAC-SHA256 signature made with a secret key (standard library ``hmac``).

The sha256 in a model file's header only catches accidents (truncation, a flipped byte): anyone who edits the
payload can recompute it. A signature can only be made with the key, so when a key is configured a file
that was edited, signed with another key, or not signed at all is refused.

The key comes, in this order, from an explicit argument, from the file named by
``$COSTMAP_LEARNING_MODEL_KEY_FILE``, or from ``$COSTMAP_LEARNING_MODEL_KEY`` itself. Setting both variables
is an error, so that nobody wonders which one is in force.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import os
from collections.abc import Mapping
from pathlib import Path

from costmap_learning.errors import ConfigError

__all__ = [
    "ENV_KEY",
    "ENV_KEY_FILE",
    "FROM_ENVIRONMENT",
    "MIN_KEY_BYTES",
    "KeySource",
    "ModelKey",
    "key_from_environment",
    "read_key_file",
    "resolve_key",
    "sign",
    "verify",
]

ENV_KEY = "COSTMAP_LEARNING_MODEL_KEY"
"""Environment variable holding the key itself (its UTF-8 bytes are the key)."""

ENV_KEY_FILE = "COSTMAP_LEARNING_MODEL_KEY_FILE"
"""Environment variable naming a file whose contents (surrounding whitespace removed) are the key."""

MIN_KEY_BYTES = 16
"""Shorter keys are refused: they can be guessed."""

_DOMAIN = b"costmap_learning.model hmac-sha256 v1\n"


class KeySource(enum.Enum):
    """Where a key comes from when none is passed explicitly."""

    ENVIRONMENT = "environment"


FROM_ENVIRONMENT = KeySource.ENVIRONMENT
"""Default of every ``key`` parameter: read the key from the environment (or use none when it is unset)."""

ModelKey = bytes | None | KeySource
"""A key's bytes, ``None`` for no key (no signing, no checking), or :data:`FROM_ENVIRONMENT`."""


def _checked(key: bytes, where: str) -> bytes:
    if len(key) < MIN_KEY_BYTES:
        raise ConfigError(f"the model key from {where} has {len(key)} bytes; use at least {MIN_KEY_BYTES}")
    return key


def read_key_file(path: str | Path) -> bytes:
    """The key stored in ``path``, without surrounding whitespace.

    Raises
    ------
    ConfigError
        If the file cannot be read or holds fewer than :data:`MIN_KEY_BYTES` bytes.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read model key file {path}: {exc.strerror or exc}") from exc
    return _checked(raw.strip(), f"key file {path}")


def key_from_environment(environ: Mapping[str, str] | None = None) -> bytes | None:
    """The key configured in the environment, or ``None`` when neither variable is set (or both are empty).

    Raises
    ------
    ConfigError
        If both variables are set, the key file cannot be read, or the key is too short.
    """
    env = os.environ if environ is None else environ
    key_file, key = env.get(ENV_KEY_FILE, ""), env.get(ENV_KEY, "")
    if key_file and key:
        raise ConfigError(f"both {ENV_KEY} and {ENV_KEY_FILE} are set; set only one of them")
    if key_file:
        return read_key_file(key_file)
    if key:
        return _checked(key.encode("utf-8"), f"${ENV_KEY}")
    return None


def resolve_key(key: ModelKey) -> bytes | None:
    """The key bytes to sign and check with: ``key`` itself, or the environment's for :data:`FROM_ENVIRONMENT`."""
    if key is FROM_ENVIRONMENT:
        return key_from_environment()
    if key is None or isinstance(key, bytes):
        return None if key is None else _checked(key, "the caller")
    raise ConfigError(f"a model key must be bytes, got {type(key).__name__}")


def sign(key: bytes, message: bytes) -> str:
    """The HMAC-SHA256 of ``message`` under ``key``, as hex."""
    return hmac.new(key, _DOMAIN + message, hashlib.sha256).hexdigest()


def verify(key: bytes, message: bytes, signature: object) -> bool:
    """Whether ``signature`` is :func:`sign`'s output for ``message``, compared in constant time."""
    if not isinstance(signature, str) or not signature.isascii():
        return False
    return hmac.compare_digest(sign(key, message), signature)
