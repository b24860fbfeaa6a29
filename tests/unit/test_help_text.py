"""Every ``--help`` reads as plain text: no reST roles, literals or emphasis marks from the
module docstrings the commands use as their descriptions."""

from __future__ import annotations

import re

from tiltrotor_sitl.argtypes import plain_text
from tiltrotor_sitl.cli.main import build_parser

MARKUP = re.compile(r"``|:(class|mod|func|meth|attr|data|exc|obj):`|\*\*\w")


def test_plain_text_strips_roles_literals_and_emphasis():
    assert plain_text("see :class:`~a.b.Recorder` and :mod:`x.y`, ``--out X``, **Resume**, *only*") == \
        "see Recorder and x.y, --out X, Resume, only"
    assert plain_text("* a bullet\n* another") == "* a bullet\n* another"


def test_every_commands_help_is_plain_text():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    assert {"log", "analyze", "view", "run", "simulate"} <= set(sub.choices)
    for name, p in sub.choices.items():
        text = p.format_help()
        assert not MARKUP.search(text), (name, MARKUP.search(text)[0])
