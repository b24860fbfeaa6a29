"""Named configurations shipped with the package: ``tiltrotor_sitl/core/presets/<name>.toml``.

A preset is a config TOML (the tables of params.py: ``[vehicle]``, ``[plant]``, ``[limits]``,
``[controller]``, ``[simulation]``, ``[gait]``) plus a ``[preset]`` table with a one-line
``description``.  It states only what differs from the package defaults, so every default keeps
one definition (params.py).

Precedence, lowest first: the package defaults, then ``--preset NAME``, then ``--config FILE``,
then the command's own flags (``--gait``, ``--feedforward``, ...).  A ``--config`` file is read
on top of the preset, so a file that sets one gain changes that gain and keeps the rest of the
preset, as a PX4 airframe file is overlaid by the user's parameters.

Shipped presets:

* ``paper``: the paper's tracking simulation (§4): the author's FL gains (K_p = K_d = 10 on the
  attitude and altitude channels), outer position gains that track, and rotors that spin up from
  300 rad/s (below hover) through a 30 ms first-order lag, so the inputs are continuous from t = 0
  and the altitude really dips before it recovers.  Each choice is explained in the TOML.
* ``tuned``: the package defaults (what the SITL service flies), stiffer loops for centimetre
  tracking with instantaneous rotors.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from typing import Any

from ..errors import ConfigError
from .config import from_text, parse_toml
from .params import SimConfig

#: the package folder the presets ship in (pyproject.toml lists it as package data)
PRESET_PACKAGE = "tiltrotor_sitl.core"
PRESET_FOLDER = "presets"
#: the preset the paper's figures draw first; the other is drawn beside it
PAPER = "paper"
TUNED = "tuned"


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    config: SimConfig


def _folder():
    return resources.files(PRESET_PACKAGE) / PRESET_FOLDER


def preset_names() -> list[str]:
    """The shipped presets, sorted by name."""
    return sorted(p.name[:-5] for p in _folder().iterdir() if p.name.endswith(".toml"))


def load_preset(name: str) -> Preset:
    """The preset ``name`` on top of the package defaults.  An unknown name raises
    ConfigError naming the known ones; so does a broken shipped file (a test loads them all)."""
    names = preset_names()
    if name not in names:
        raise ConfigError("preset", f"unknown preset {name!r} (known: {', '.join(names)})")
    text = (_folder() / f"{name}.toml").read_text(encoding="utf-8")
    where = f"preset {name}"
    data: dict[str, Any] = parse_toml(text, "preset", name)  # the one loader's rules (config.py)
    meta = data.pop("preset", {})
    description = meta.get("description", "") if isinstance(meta, dict) else ""
    config = from_text(text, data, where, SimConfig()).sim
    return Preset(name, str(description), config)


def preset_config(name: str | None) -> SimConfig:
    """The config of preset ``name``, or the package defaults for None."""
    return SimConfig() if name is None else load_preset(name).config


def describe(preset: Preset) -> list[str]:
    """Lines for ``--list-presets``: the description, then the values a reader compares
    (computed from the loaded config, not restated)."""
    c = preset.config
    g = c.controller
    rotor_lag = c.plant.rotor_time_constant_s
    return [
        f"{preset.name}: {preset.description}",
        f"    attitude K_p {list(g.kp_attitude_1_s2)}, K_d {list(g.kd_attitude_1_s)}; "
        f"altitude K_p {g.kp_z_1_s2:g}, K_d {g.kd_z_1_s:g}; position K_pp {g.kp_xy_1_s2:g}, K_dp {g.kd_xy_1_s:g}",
        f"    rotors start at {c.simulation.initial_rotor_speed_rad_s:g} rad/s "
        f"(hover {c.vehicle.hover_rotor_speed_rad_s:.1f}); rotor lag "
        + (f"{rotor_lag * 1e3:g} ms" if rotor_lag > 0 else "none (instantaneous)")
        + f"; gait {c.gait if isinstance(c.gait, str) else c.gait.name}",
    ]
