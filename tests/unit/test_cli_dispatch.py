"""The command line imports only the module of the command it runs (cli/main.py ``COMMANDS``)."""

from __future__ import annotations

from tiltrotor_sitl.cli.main import COMMAND_MODULES, COMMANDS, _command_of, build_parser


def _choices(parser) -> dict:
    return next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction").choices


def test_the_table_names_every_command_the_modules_register_and_no_other():
    assert set(_choices(build_parser())) == set(COMMANDS)
    assert list(_choices(build_parser())) == list(COMMANDS)  # --help lists them in the table's order


def test_each_command_parses_with_only_its_own_module():
    for command, module in COMMANDS.items():
        choices = _choices(build_parser(command))
        assert command in choices, (command, module)
        same_module = {c for c, m in COMMANDS.items() if m == module}
        assert set(choices) == same_module, command


def test_the_command_word_is_the_first_argument_only():
    assert _command_of(["simulate", "--duration", "1"]) == "simulate"
    assert _command_of(["--help"]) is None and _command_of([]) is None
    assert _command_of(["nonsense", "simulate"]) is None  # argparse then lists the real commands
    assert len(COMMAND_MODULES) == len(set(COMMANDS.values()))
