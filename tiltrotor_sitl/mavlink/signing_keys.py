"""The MAVLink signing key given at start: read from a file or an environment variable and
checked (docs/mavlink.md "Signing"); the signing policy itself is ``signing.py``.

A key is 32 bytes, written raw, as 64 hex digits or as base64; an all-zero key is refused
(SETUP_SIGNING uses it to mean "signing off").  A bad key is one ``SigningKeyError`` line
naming its source, which the CLI prints with exit 2.
"""

from __future__ import annotations

import base64
import binascii
import os
from pathlib import Path
from typing import Mapping

from ..core.safe_files import UnsafeFileError, read_small_regular_file
from ..errors import CliError

KEY_LEN = 32
#: a key file holds 32 raw bytes, 64 hex digits or base64 (with whitespace): this is plenty,
#: and bounds what is read (safe_files)
KEY_FILE_MAX_BYTES = 4096
#: the environment variable a key may be given in (hex or base64)
KEY_ENV = "TILTROTOR_SIGNING_KEY"


class SigningKeyError(CliError):
    """A signing key that cannot be used; the message names the source and the problem."""


def parse_key(data: bytes, source: str) -> bytes:
    """A 32-byte key from what a user wrote: the raw 32 bytes, 64 hex digits, or base64 of 32
    bytes (surrounding whitespace allowed in the text forms).  Anything else is refused."""
    if len(data) == KEY_LEN:  # raw; 32 bytes of text cannot be a hex or base64 form of 32 bytes
        key = bytes(data)
    else:
        try:
            text = data.decode("ascii").strip()
        except UnicodeDecodeError:
            raise SigningKeyError(f"signing key from {source}: {len(data)} bytes that are neither 32 raw bytes "
                                  f"nor ASCII text (expected 32 raw bytes, 64 hex digits or base64 of 32 bytes)"
                                  ) from None
        if not text:
            raise SigningKeyError(f"signing key from {source}: empty (expected 32 raw bytes, 64 hex digits "
                                  f"or base64 of 32 bytes)")
        key = _key_from_text(text, source)
    if key == bytes(KEY_LEN):
        raise SigningKeyError(f"signing key from {source}: all zeros, which SETUP_SIGNING uses to mean "
                              f"'signing off'; use a random key, e.g. `python -c \"import secrets; "
                              f"print(secrets.token_hex(32))\"`")
    return key


def _key_from_text(text: str, source: str) -> bytes:
    hex_digits = set("0123456789abcdefABCDEF")
    if all(c in hex_digits for c in text):
        if len(text) != 2 * KEY_LEN:
            raise SigningKeyError(f"signing key from {source}: {len(text)} hex digits, expected {2 * KEY_LEN} "
                                  f"(32 bytes)")
        return bytes.fromhex(text)
    try:
        key = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        bad = next((i for i, c in enumerate(text) if not (c.isalnum() or c in "+/=")), None)
        where = f" (character {bad + 1}: {text[bad]!r})" if bad is not None else ""
        raise SigningKeyError(f"signing key from {source}: neither 64 hex digits nor valid base64{where}"
                              ) from None
    if len(key) != KEY_LEN:
        raise SigningKeyError(f"signing key from {source}: base64 of {len(key)} bytes, expected {KEY_LEN}")
    return key


def load_key(path: str | os.PathLike | None = None, env: Mapping[str, str] | None = None) -> bytes | None:
    """The key given at start: ``path`` if given, else the ``TILTROTOR_SIGNING_KEY`` variable,
    else None (signing off).  Giving both is refused, so nobody wonders which one won."""
    env = os.environ if env is None else env
    from_env = env.get(KEY_ENV)
    if path is not None:
        if from_env:
            raise SigningKeyError(f"signing key given twice: --signing-key-file {path} and ${KEY_ENV}; "
                                  f"give one")
        p = Path(path)
        try:
            data = read_small_regular_file(p, KEY_FILE_MAX_BYTES, "signing key file")  # a FIFO, /dev/zero: refused
        except UnsafeFileError as exc:
            raise SigningKeyError(str(exc)) from None
        return parse_key(data, f"file {p}")
    if from_env:
        return parse_key(from_env.encode("utf-8", "surrogateescape"), f"${KEY_ENV}")
    return None
