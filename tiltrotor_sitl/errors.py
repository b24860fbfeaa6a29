"""The error types of the product (one place, the bottom layer): each names what was refused and
why in one line, so that the command line ends with that line and exit code 2 and the service
answers a client with it (STATUSTEXT, COMMAND_ACK), never with a traceback."""

#: a refusal's reason is cut to this many characters (it may quote a value from the file)
REASON_MAX_CHARS = 300


class CliError(Exception):
    """An expected failure (bad argument, bad config, port in use, unwritable folder)."""


class ConfigError(ValueError):
    """A configuration value was refused.  ``key`` names it, dotted (``vehicle.mass_kg``)."""

    def __init__(self, key: str, reason: str):
        if len(reason) > REASON_MAX_CHARS:  # a quoted value can be as long as the file: keep one short line
            reason = reason[:REASON_MAX_CHARS - 1] + "\u2026"
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}")


class ConfigFileError(ConfigError):
    """A config file that is not read at all (missing, not a regular file, over the size cap,
    not UTF-8, not TOML, nested too deep): ``key`` is ``<flag> <path>``."""


class GaitError(ValueError):
    """A gait was refused.  ``t_s`` names the offending instant (None if not time-bound)."""

    def __init__(self, gait: str, reason: str, t_s: float | None = None):
        self.gait = gait
        self.reason = reason
        self.t_s = t_s
        at = f" at t = {t_s:.3f} s" if t_s is not None else ""
        super().__init__(f"gait {gait!r} refused{at}: {reason}")
