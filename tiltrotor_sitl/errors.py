"""Errors that end a command with one clear line and exit code 2."""


class CliError(Exception):
    """An expected failure (bad argument, bad config, port in use, unwritable folder)."""
