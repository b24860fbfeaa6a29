"""The Snapshot: the immutable state an adapter may see, and why a run ended (ExitReason).

Every Snapshot field named as a group of ``layout.STATE_ROW`` is read from that group's
columns by name; its constructor is generated once from that one definition.
"""

from __future__ import annotations

import enum
from typing import Callable, NamedTuple

from . import layout
from .sensors import Measured


class ExitReason(enum.Enum):
    """Why a run ended (RotorPy-style readable exits)."""

    RUNNING = "running"
    COMPLETED = "completed: reached the requested duration"
    SINGULAR = "decoupling matrix Delta near singular (|det| below the threshold) with no recent saturation"
    SATURATED_SINGULAR = ("decoupling matrix Delta near singular (|det| below the threshold) within 1 s of a rotor "
                          "saturation, without crossing its singular set")
    DIVERGED = "diverged: position error beyond the limit, or pitch beyond the Euler-angle chart"
    #: kept short: the service's crash STATUSTEXT carries it whole (see README, Failure is an outcome)
    LOST_CONTROL = ("lost control: the non-zero saturation made the decoupling matrix Delta singular "
                    "(the attitude reached roll +-90 deg)")
    NONFINITE = ("non-finite number in the controller or plant, or a state beyond 1e12 (SI: numerically blown up); "
                 "state kept at the last good step")

    @property
    def failed(self) -> bool:
        return self not in (ExitReason.RUNNING, ExitReason.COMPLETED)


class Snapshot(NamedTuple):
    """The state an adapter may see.  World ENU (Z up), body FLU, SI units.

    Immutable like the frozen dataclasses, but a NamedTuple: the service builds one per loop
    iteration (thousands per wall second at --speedup max), and a frozen dataclass's
    __init__ (one object.__setattr__ per field) cost more than the numbers inside.

    A field named as a group of layout.STATE_ROW (the one state-row definition) holds that
    group's columns; :func:`_snapshot_builder` finds each by name, never by position."""

    t_us: int
    position_enu_m: tuple[float, float, float]
    velocity_enu_m_s: tuple[float, float, float]
    quat_enu_flu: tuple[float, float, float, float]  # (w, x, y, z), world <- body
    euler_rad: tuple[float, float, float]  # (phi, theta, psi), R = Rz Ry Rx
    omega_flu_rad_s: tuple[float, float, float]
    rotor_speed_rad_s: tuple[float, float, float, float]  # signed
    tilt_rad: tuple[float, float, float, float]
    reference_position_enu_m: tuple[float, float, float]
    reference_velocity_enu_m_s: tuple[float, float, float]
    reference_yaw_rad: float
    error_m: float
    det_ratio: float  # |det Delta| / |det Delta_hover|
    clipped: bool  # any rotor clipped at this step
    reference_clamped: bool  # the decoupler clamped roll/pitch references
    saturated_steps: int
    gait_phase: float  # [0, 1)
    armed: bool
    on_ground: bool
    exit_reason: ExitReason
    #: the sensor stage's latest samples (each at its own instant <= t_us, with its noise);
    #: everything above is the true state, which the controller flies on
    measured: Measured
    #: every number above and more, laid out as layout.SNAPSHOT_COLUMNS (the state-table row
    #: first): what the state table, the Zenoh sample and the logger take, by column name
    values: tuple[float, ...]

    def column(self, name: str) -> float:
        """One named column of layout.STATE_ROW (e.g. ``"err_x_m"``)."""
        return self.values[layout.LOG_INDEX[name]]

    @property
    def table_row(self) -> tuple[float, ...]:
        """The state-table row (layout.LOG_COLUMNS), as kernel.write_log_row writes it."""
        return self.values[:layout.N_LOG]


#: how a Snapshot field that is a group of layout.STATE_ROW is read from its columns (a FLAG
#: is true when > 0; an INTEGER is an int); the fields not in STATE_ROW are the loop's own
_FLAGS = frozenset(name for name, _, where in layout.STATE_ROW if where & layout.FLAG)
_COUNTS = frozenset(name for name, _, where in layout.STATE_ROW if where & layout.INTEGER)
_OWN = ("t_us", "armed", "on_ground", "exit_reason", "measured")


def _snapshot_builder() -> Callable[..., Snapshot]:
    """``build(v, t_us, armed, on_ground, exit_reason, measured)``: a Snapshot from the list
    ``v`` of kernel.snapshot_values, every field found by its name in layout.STATE_ROW.

    The constructor's source is generated once from the definition (as collections.namedtuple
    does), so a Snapshot costs one call with constant indices: the service builds thousands
    per wall second at --speedup max."""
    args = []
    for name in Snapshot._fields:
        if name in _OWN:
            args.append(name)
        elif name == "values":
            args.append("tuple(v)")
        else:
            a, b = layout.ROW_GROUPS[name]  # a Snapshot field not in STATE_ROW fails here, at import
            if name in _FLAGS:
                args.append(f"v[{a}] > 0.0")
            elif name in _COUNTS:
                args.append(f"int(v[{a}])")
            elif b - a == 1:
                args.append(f"v[{a}]")
            else:
                args.append("(" + ", ".join(f"v[{i}]" for i in range(a, b)) + ")")
    src = f"def build(v, {', '.join(_OWN)}):\n    return _new(_cls, ({', '.join(args)}))\n"
    scope = {"_new": tuple.__new__, "_cls": Snapshot}
    exec(src, scope)  # noqa: S102  (source built above from names only)
    return scope["build"]


#: ``build_snapshot(v, t_us, armed, on_ground, exit_reason, measured)`` (Simulation.snapshot)
build_snapshot = _snapshot_builder()
