"""argparse value types shared by the commands and the mission scripts: a bad value is a usage
error (exit 2).

A bottom layer beside ``errors.py`` (the standard library only), so that ``mission/`` scripts,
which import nothing of the simulator, take the same ``positive_float`` as the CLI.
"""

from __future__ import annotations

import argparse
import math
import re


def positive_float(text: str) -> float:
    """A finite number > 0 (durations, rates)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def int_in_range(lo: int, hi: int, noun: str):
    """An argparse type for a whole number in [lo, hi]; ``noun`` names it in the refusal
    ("a port", "a system id")."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{noun} is a whole number {lo}..{hi}, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{noun} is {lo}..{hi}, got {value}")
        return value

    return parse


port = int_in_range(0, 65535, "a port")
_system_id = int_in_range(1, 255, "a system id ('*' for all)")


def sysid_or_all(text: str) -> int | str:
    """A MAVLink system id (1..255), or ``*`` for every vehicle."""
    return "*" if text == "*" else _system_id(text)


_ROLE = re.compile(r":(?:class|mod|func|meth|attr|data|exc|obj):`~?([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")
_EMPHASIS = re.compile(r"(?<![\w*])\*\*?([^*\n]+?)\*\*?(?![\w*])")


def plain_text(doc: str | None) -> str:
    """A module docstring (reST, for the code's readers) as plain text for ``--help``:
    roles lose their markup (``:class:`~a.B``` -> ``B``), literals and emphasis their marks."""
    text = _ROLE.sub(lambda m: m[1].rsplit(".", 1)[-1] if m[0].find("~") >= 0 else m[1], doc or "")
    text = _LITERAL.sub(r"\1", text)
    return _EMPHASIS.sub(r"\1", text)
