"""The command line: ``tiltrotor-sitl <command>``.

Each command lives in its own module, which exposes ``register(subparsers)``: it adds
its parser and sets ``func`` (args -> exit code).  This file only dispatches, and
turns expected failures into one clear line and exit code 2 (never a traceback).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ..errors import CliError

#: command modules, in the order ``--help`` lists them
COMMAND_MODULES = (
    "tiltrotor_sitl.cli.run",         # run: the MAVLink/Zenoh vehicle service
    "tiltrotor_sitl.cli.simulate",   # simulate, figures, warmup
    "tiltrotor_sitl.cli.log",        # log: record telemetry
    "tiltrotor_sitl.cli.view",       # view: live 3-D view for Foxglove
    "tiltrotor_sitl.cli.analyze",     # analyze: plots and summary of a log (or a sweep folder)
    "tiltrotor_sitl.cli.sweep",       # sweep: parameter sweeps on Dask distributed
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tiltrotor-sitl",
        description="Software-in-the-loop simulator of Ryll's tilt-rotor (Two Color Map gait + FL control).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # that command is not part of this build
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"tiltrotor-sitl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
