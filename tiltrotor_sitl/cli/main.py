"""The command line: ``tiltrotor-sitl <command>``.

Each command lives in its own module, which exposes ``register(subparsers)``: it adds
its parser and sets ``func`` (args -> exit code).  This file only dispatches, and
turns expected failures into one clear line and exit code 2 (never a traceback).

Dispatch imports only the module of the command on the command line (``COMMANDS``), so
``simulate`` never loads the MAVLink, Zenoh, Dask or Foxglove stacks that ``run``, ``log``,
``view`` and ``sweep`` need (README "The paper's simulation", start-up).  ``--help``, no
command or an unknown one builds the whole parser, so the usage lists every command.
"""

from __future__ import annotations

import os

# One BLAS thread per process, unless the user says otherwise, set before anything imports numpy.
# The package's linear algebra is on 3x3 to 8x8 matrices (the gait check, the decoupler), where
# OpenBLAS's worker threads only spin: with numpy 2.4 they were ~25 % of `simulate`'s start-up
# CPU (0.43 against 0.25 s user time, `/usr/bin/time`). The parallelism is processes: a sweep's
# Dask workers inherit this, which is what Dask's nanny sets for its own workers.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import signal  # noqa: E402
import sys  # noqa: E402

from ..errors import CliError  # noqa: E402

#: each command -> the module that registers it, in the order ``--help`` lists them
#: (tests/unit/test_cli_dispatch.py holds this table to what the modules register)
COMMANDS = {
    "run": "tiltrotor_sitl.cli.run",               # the MAVLink/Zenoh vehicle service
    "simulate": "tiltrotor_sitl.cli.simulate",     # the headless core
    "figures": "tiltrotor_sitl.cli.simulate",      # the paper's figures
    "warmup": "tiltrotor_sitl.cli.simulate",       # compile and cache the numba kernels
    "log": "tiltrotor_sitl.cli.log",               # record telemetry
    "view": "tiltrotor_sitl.cli.view",             # live 3-D view for Foxglove
    "analyze": "tiltrotor_sitl.cli.analyze",       # plots and summary of a log (or a sweep folder)
    "sweep": "tiltrotor_sitl.cli.sweep",           # parameter sweeps on Dask distributed
}
#: the command modules, in ``--help`` order
COMMAND_MODULES = tuple(dict.fromkeys(COMMANDS.values()))


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; for a known ``command``, only the parsers its module registers."""
    parser = argparse.ArgumentParser(
        prog="tiltrotor-sitl",
        description="Software-in-the-loop simulator of Ryll's tilt-rotor (Two Color Map gait + FL control).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in (COMMANDS[command],) if command in COMMANDS else COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # that command is not part of this build
                continue
            raise
        module.register(sub)
    return parser


def _command_of(argv: list[str]) -> str | None:
    """The command word: the first argument (the top-level parser has no option but -h)."""
    return argv[0] if argv and argv[0] in COMMANDS else None


def main(argv: list[str] | None = None) -> int:
    """Run a command.  From the program itself (``argv`` None), a command whose parser sets
    ``exit_fast`` (``simulate``) ends the process with ``os._exit`` once its files are closed
    and stdout/stderr are flushed: the same exit code, without the ~0.1 s interpreter teardown
    (numba/LLVM and thousands of modules finalised one by one).  Called with a list (tests,
    other programs), ``main`` always returns."""
    from_program = argv is None
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(_command_of(argv))
    args = parser.parse_args(argv)
    try:
        code = int(args.func(args) or 0)
    except CliError as exc:
        print(f"tiltrotor-sitl {args.command}: error: {exc}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        code = _stdout_gone()
    if from_program and getattr(args, "exit_fast", False):
        _exit_now(code)
    return code


def _stdout_gone() -> int:
    """The reader of stdout went away (``simulate | head -1``).  End as a C tool killed by SIGPIPE
    would: exit 141 and no traceback.  Nothing written is lost: ``simulate`` prints one line
    before its run and its summary only after its files are closed, so a reader gone before the
    first line stops it before any file exists, and one gone later cuts only the summary.  stdout
    is pointed at /dev/null first, so the interpreter's final flush of what is still buffered
    cannot fail a second time."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # stdout closed or replaced by something without a descriptor
        pass
    return 128 + signal.SIGPIPE  # as the shell reports a process its signal ended


def _exit_now(code: int) -> None:
    """``os._exit(code)`` after flushing the standard streams; a failed flush (a closed pipe)
    gives 120, as the interpreter's own shutdown would."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        code = 120
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
