"""The one config loader: a TOML file -> :class:`SimConfig` plus the registered sections.

``simulate``, ``figures`` and ``run`` (and the shipped presets) all read through here, so a
file means the same to every command and is refused the same way:

* the file itself (missing, not a regular file, over :data:`CONFIG_MAX_BYTES`, not UTF-8, not
  TOML, nested deeper than :data:`CONFIG_MAX_DEPTH`) raises :class:`ConfigFileError`, one line
  naming the flag and the path (read through :mod:`.safe_files`: no FIFO or device hangs it);
* a refused value raises :class:`ConfigError` naming the dotted key, the reason, the line of
  the file and the file: ``vehicle.mass_kg: must be > 0, got -1.0 (line 4) in c.toml``.

The core's tables are ``[vehicle]``, ``[plant]``, ``[limits]``, ``[controller]``,
``[simulation]`` and ``gait`` (a name, or a ``[gait]`` table: :func:`.gait.gait_from_mapping`).
A layer above the core registers its own table as a :class:`Section` (the flight logic's
``[flight]`` -> ``FlightParams``) by passing it to :func:`load`; the core never imports it.
Every table is a frozen dataclass: unknown keys are refused, and its ``__post_init__``
validates the values.  Precedence: package defaults < ``--preset`` (``base``) < the file.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..errors import REASON_MAX_CHARS, ConfigError, ConfigFileError
from .gait import gait_from_mapping
from .params import ControllerGains, LimitParams, PlantOptions, SimConfig, SimulationParams, VehicleParams
from .safe_files import UnsafeFileError, max_nesting, read_small_regular_file

#: a config file is at most this big (a full config is ~2 kB): a resource bound, README
CONFIG_MAX_BYTES = 1 << 20
#: tables and arrays may nest this deep (a config needs 3: a table, a key, a list)
CONFIG_MAX_DEPTH = 8

#: the core's tables and the dataclass each one fills
CORE_SECTIONS: Mapping[str, type] = {
    "vehicle": VehicleParams,
    "plant": PlantOptions,
    "limits": LimitParams,
    "controller": ControllerGains,
    "simulation": SimulationParams,
}


@dataclass(frozen=True)
class Section:
    """A table owned by a layer above the core: ``[name]`` fills the frozen dataclass ``cls``
    (its defaults when the file has no such table)."""
    name: str
    cls: type


@dataclass(frozen=True)
class LoadedConfig:
    """What a file gave: the core's config, and one instance per registered section."""
    sim: SimConfig
    sections: Mapping[str, Any]


def _build(section: str, cls: type, table: Any, base: Any) -> Any:
    if not isinstance(table, Mapping):
        raise ConfigError(section, f"must be a table, got {table!r}")
    known = {f.name for f in fields(cls)}
    for key in table:
        if key not in known:
            raise ConfigError(f"{section}.{key}", f"unknown key (known: {', '.join(sorted(known))})")
    values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in table.items()}
    try:
        return dataclasses.replace(base, **values)
    except TypeError as exc:  # pragma: no cover - guarded by the known-key check
        raise ConfigError(section, str(exc)) from None


def section_from_mapping(section: Section, table: Any, base: Any = None) -> Any:
    """``[section.name]`` -> its frozen dataclass on top of ``base`` (default: its defaults),
    refusing unknown keys; ConfigError naming the dotted key."""
    return _build(section.name, section.cls, table, section.cls() if base is None else base)


def config_from_mapping(data: Mapping[str, Any], base: SimConfig | None = None) -> SimConfig:
    """Build a SimConfig from nested tables, refusing unknown sections and keys."""
    base = base or SimConfig()
    changes: dict[str, Any] = {}
    for section, table in data.items():
        if section == "gait":
            if isinstance(table, Mapping):
                changes["gait"] = gait_from_mapping(table)
            elif isinstance(table, str):
                changes["gait"] = table
            else:
                raise ConfigError("gait", f"must be a gait name or a [gait] table, got {table!r}")
            continue
        cls = CORE_SECTIONS.get(section)
        if cls is None:
            raise ConfigError(section, f"unknown section (known: gait, {', '.join(CORE_SECTIONS)})")
        changes[section] = _build(section, cls, table, getattr(base, section))
    return dataclasses.replace(base, **changes)


def _dotted_depth(text: str) -> int:
    """The most segments in a dotted key, in a table header (``[a.b.c]``), before ``=``
    (``a.b.c = 1``) or in an inline table (``x = {a.b = 1}``), strings blanked out: linear
    time, run before tomllib (which is quadratic in a dotted key's length)."""
    deepest = 0
    for line in text.splitlines():
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if '"' in s or "'" in s:
            s = re.sub(r""""(?:[^"\\]|\\.)*"|'[^']*'""", '""', s)
        if s.startswith("["):
            deepest = max(deepest, s.lstrip("[").split("]", 1)[0].count(".") + 1)
            continue
        for part in s.split("=")[:-1]:  # what comes before each '=' ends in a key
            deepest = max(deepest, re.split(r"[{,]", part)[-1].count(".") + 1)
    return deepest


def parse_toml(text: str, what: str, path: str) -> dict:
    """The tables of a TOML text, nested at most CONFIG_MAX_DEPTH deep (ConfigFileError if not)."""
    if _dotted_depth(text) > CONFIG_MAX_DEPTH:  # tomllib takes quadratic time on long dotted keys (1 MiB: minutes)
        raise ConfigFileError(f"{what} {path}", f"tables or arrays nested more than {CONFIG_MAX_DEPTH} levels deep")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigFileError(f"{what} {path}", f"not valid TOML: {exc}") from None
    except RecursionError:  # tomllib recurses into nested arrays and inline tables
        raise ConfigFileError(f"{what} {path}", f"arrays or inline tables nested too deep to read (at most "
                                                f"{CONFIG_MAX_DEPTH} levels are allowed)") from None
    if max_nesting(data, CONFIG_MAX_DEPTH) > CONFIG_MAX_DEPTH:
        raise ConfigFileError(f"{what} {path}", f"tables or arrays nested more than {CONFIG_MAX_DEPTH} levels deep")
    return data


def read_toml(path: str | Path, what: str = "--config") -> tuple[str, dict]:
    """The text and tables of a TOML config file, read safely (a regular file of at most
    CONFIG_MAX_BYTES, UTF-8, nested at most CONFIG_MAX_DEPTH deep); ConfigFileError if not."""
    try:
        raw = read_small_regular_file(path, CONFIG_MAX_BYTES, what)
    except UnsafeFileError as exc:
        raise ConfigFileError(f"{what} {path}", exc.reason) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise ConfigFileError(f"{what} {path}", f"not UTF-8 text (line {line}: byte {exc.start} is "
                                                f"0x{raw[exc.start]:02x})") from None
    return text, parse_toml(text, what, str(path))


def from_text(text: str, data: Mapping[str, Any], where: str, base: SimConfig | None = None,
              sections: Sequence[Section] = ()) -> LoadedConfig:
    """Tables already read from ``text`` -> LoadedConfig; a refused value names its line and ``where``."""
    data = dict(data)
    try:
        extra = {s.name: _build(s.name, s.cls, data.pop(s.name, {}), s.cls()) for s in sections}
        return LoadedConfig(config_from_mapping(data, base), extra)
    except ConfigError as exc:
        line = key_line(text, exc.key)
        suffix = f"{f' (line {line})' if line else ''} in {where}"
        room = max(0, REASON_MAX_CHARS - len(suffix))  # a long reason is cut, never the place
        reason = exc.reason if len(exc.reason) <= room else exc.reason[:max(0, room - 1)] + "\u2026"
        raise ConfigError(exc.key, reason + suffix) from None


def load(path: str | Path | None, base: SimConfig | None = None, sections: Sequence[Section] = (),
         what: str = "--config") -> LoadedConfig:
    """``base`` (the package defaults, or a preset) overridden by the file at ``path`` (None: no
    file), with the registered ``sections``.  ConfigFileError or ConfigError, one line each."""
    base = base or SimConfig()
    if path is None:
        return LoadedConfig(base, {s.name: s.cls() for s in sections})
    text, data = read_toml(path, what)
    return from_text(text, data, str(path), base, sections)


def load_config(path: str | Path, base: SimConfig | None = None) -> SimConfig:
    """The SimConfig of a TOML file on top of ``base`` (no registered sections)."""
    return load(path, base).sim


def key_line(text: str, dotted_key: str) -> int | None:
    """1-based line of ``section.key`` (or of ``[section]``) in a TOML text, for error messages.

    tomllib reports positions only for syntax errors; a refused *value* is located here by
    scanning the tables in order.  Array indices (``key[2]``) point at the key's line."""
    parts = dotted_key.split("[")[0].split(".")
    section, key = (parts[0], parts[1]) if len(parts) > 1 else (None, parts[0])
    current = None
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if line.startswith("[") and not line.startswith("[["):
            current = line.strip("[] \t").split("#")[0].strip()
            if section is None and current == key:
                return n
            continue
        name = line.split("=", 1)[0].strip().strip('"') if "=" in line else None
        if name is None:
            continue
        if section is None and current is None and name == key:
            return n
        if current == section and name == key:
            return n
        if current is None and section is not None and name == f"{section}.{key}":
            return n
    return None
