"""Reading small input files (configs, keys) so that no file can hang or exhaust the process.

Issue 11: a FIFO given as ``--config`` hung the command, ``/dev/zero`` was read until memory
ran out, and a deeply nested TOML ended in a traceback.  Every file-taking flag reads through
:func:`read_small_regular_file`:

* ``os.stat`` first: only a regular file (symlinks followed) of at most ``cap_bytes`` is read;
  a folder, FIFO, socket or device is refused by its kind, before anything is opened;
* then ``open`` with ``O_NONBLOCK`` (a FIFO swapped in after the stat cannot block the open)
  and ``fstat`` again on what was opened, and at most ``cap_bytes + 1`` bytes are read, so a
  file that grows meanwhile is refused too.

Failures raise :class:`UnsafeFileError` (a :class:`CliError`: one line, exit 2) whose message
names the flag, the path and the reason.  The caps (README, Resource bounds) are constants of
the callers: ``config.CONFIG_MAX_BYTES``, ``signing_keys.KEY_FILE_MAX_BYTES``,
``telemetry.zenoh_config.ZENOH_CONFIG_MAX_BYTES``.
"""

from __future__ import annotations

import os
import stat

from ..errors import CliError

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))


class UnsafeFileError(CliError):
    """An input file that is not read: ``what`` (the flag) ``path``: ``reason``."""

    def __init__(self, what: str, path: str, reason: str):
        self.what, self.path, self.reason = what, path, reason
        super().__init__(f"{what} {path}: {reason}")


def _kind(mode: int) -> str | None:
    """What a non-regular file is, or None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def _size(n: int) -> str:
    return f"{n >> 20} MiB" if n and n % (1 << 20) == 0 else f"{n} bytes"


def read_small_regular_file(path: str | os.PathLike, cap_bytes: int, what: str) -> bytes:
    """The bytes of ``path`` if it is a regular file of at most ``cap_bytes``; else
    :class:`UnsafeFileError` naming ``what`` (e.g. ``--config``), the path and the reason."""
    p = os.fspath(path)
    shown = str(p)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise UnsafeFileError(what, shown, "cannot read it: no such file") from None
    except OSError as exc:  # ELOOP (a symlink loop), ENOTDIR, ENAMETOOLONG, EACCES ...
        raise UnsafeFileError(what, shown, f"cannot read it: {exc.strerror or exc}") from None
    except ValueError as exc:  # a NUL byte in the path
        raise UnsafeFileError(what, shown, f"not a usable path: {exc}") from None
    kind = _kind(st.st_mode)
    if kind:
        raise UnsafeFileError(what, shown, f"is {kind}, not a regular file")
    if st.st_size > cap_bytes:
        raise UnsafeFileError(what, shown, f"{_size(st.st_size)}, larger than the {_size(cap_bytes)} allowed")
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(p, flags)
    except OSError as exc:
        raise UnsafeFileError(what, shown, f"cannot read it: {exc.strerror or exc}") from None
    try:
        kind = _kind(os.fstat(fd).st_mode)  # what was opened may not be what was stat'ed
        if kind:
            raise UnsafeFileError(what, shown, f"is {kind}, not a regular file")
        chunks, total = [], 0
        while total <= cap_bytes:
            chunk = os.read(fd, cap_bytes + 1 - total)
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
    except OSError as exc:
        raise UnsafeFileError(what, shown, f"cannot read it: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if total > cap_bytes:
        raise UnsafeFileError(what, shown, f"grew beyond the {_size(cap_bytes)} allowed while being read")
    return b"".join(chunks)


def max_nesting(value, limit: int) -> int:
    """The nesting depth of parsed data (dicts and lists), counted without recursion and
    stopping once ``limit`` is passed (so the answer is at most ``limit + 1``)."""
    deepest = 0
    stack = [(value, 1)]
    while stack:
        v, depth = stack.pop()
        if isinstance(v, dict):
            children = v.values()
        elif isinstance(v, (list, tuple)):
            children = v
        else:
            continue
        deepest = max(deepest, depth)
        if deepest > limit:
            return deepest
        stack.extend((c, depth + 1) for c in children)
    return deepest


def bracket_nesting(text: str, limit: int) -> int:
    """The deepest ``{``/``[`` nesting of a JSON or JSON5 text, outside strings ('...' and
    "..." with backslash escapes) and comments (// and /* */), stopping once ``limit`` is
    passed.  Run before a parser that recurses: Zenoh's JSON5 parser (Rust) overflows its
    stack and kills the process on a deep enough text, and Python's json raises
    RecursionError."""
    depth = deepest = 0
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c in "\"'":
            i += 1
            while i < n and text[i] != c:
                i += 2 if text[i] == "\\" else 1
        elif c == "/" and text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif c == "/" and text.startswith("/*", i):
            j = text.find("*/", i + 2)
            i = n if j < 0 else j + 1
        elif c in "{[":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > limit:
                    return deepest
        elif c in "}]":
            depth -= 1
        i += 1
    return deepest
