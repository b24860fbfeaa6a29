"""``--preset`` and ``--config`` for ``simulate``, ``figures`` and ``run``: the one config loader
(:mod:`tiltrotor_sitl.core.config`) with the tables registered above the core, and its
refusals as one CLI line (exit 2).

A file means the same to every command: ``simulate`` and ``figures`` validate a ``[flight]``
table exactly as ``run`` does and then ignore it (a headless run has no autopilot), so one
file can drive a headless run and the service.
"""

from __future__ import annotations

from pathlib import Path

from ..core.config import LoadedConfig, Section, load
from ..core.presets import preset_config
from ..errors import CliError, ConfigError, ConfigFileError
from ..flight.params import FlightParams

#: the tables above the core a config file may hold
SECTIONS = (Section("flight", FlightParams),)


def load_cli_config(path: str | Path | None, preset: str | None) -> LoadedConfig:
    """The package defaults < ``--preset`` < ``--config`` (presets.py's precedence)."""
    try:
        return load(path, preset_config(preset), SECTIONS, what="--config")
    except ConfigFileError as exc:  # names the flag and the path already
        raise CliError(str(exc)) from None
    except ConfigError as exc:
        raise CliError(f"config: {exc}") from None
