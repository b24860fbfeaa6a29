"""What a caller asks of the Simulation: the references it tracks and the events it applies.

Pure data (frozen dataclasses), world ENU, SI units, the integer-microsecond clock; the
kernel's packed reference array is built here (``reference_array``).  The events take effect
at the next control step (``Simulation.apply``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import layout
from .params import SimConfig


# --------------------------------------------------------------------- references
@dataclass(frozen=True)
class CircleReference:
    """Paper eqs. (5)-(7): x = cx + r cos(w t + ph), y = cy + r sin(w t + ph), z = cz (ENU)."""

    radius_m: float = 5.0
    omega_rad_s: float = 0.1
    center_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    phase_rad: float = 0.0
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class SegmentReference:
    """A held setpoint that extrapolates along its own feed-forward terms:
    p(t) = p0 + v0 (t - t0) + a0 (t - t0)^2 / 2, yaw(t) = yaw0 + yaw_rate (t - t0) (ENU).

    A hover is v0 = a0 = 0; a line is a0 = 0."""

    position_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity_enu_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acceleration_enu_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    t0_us: int = 0

    def at(self, t_us: int) -> tuple[tuple[float, float, float], tuple[float, float, float], float]:
        """(position, velocity, yaw) at ``t_us`` (ENU): p0 + v0 tau + a0 tau^2 / 2, v0 + a0 tau,
        yaw0 + yaw_rate tau, with tau = t - t0 in seconds.

        The one Python copy of the segment polynomial (the flight logic's profiles and the
        offboard converter evaluate through it).  The kernel keeps its own compiled copy
        (kernel.py, ``REF_SEGMENT``): numba's nopython code cannot call a Python method, and
        the reference is evaluated there every control step from the packed array (``R_T0``
        in float seconds, tau clamped at 0).  Python callers evaluate at t >= t0 only."""
        tau = (t_us - self.t0_us) * 1e-6
        p0, v0, a0 = self.position_enu_m, self.velocity_enu_m_s, self.acceleration_enu_m_s2
        p = (p0[0] + v0[0] * tau + 0.5 * a0[0] * tau * tau, p0[1] + v0[1] * tau + 0.5 * a0[1] * tau * tau,
             p0[2] + v0[2] * tau + 0.5 * a0[2] * tau * tau)
        v = (v0[0] + a0[0] * tau, v0[1] + a0[1] * tau, v0[2] + a0[2] * tau)
        return p, v, self.yaw_rad + self.yaw_rate_rad_s * tau


Reference = CircleReference | SegmentReference


def reference_array(ref: Reference) -> np.ndarray:
    R = np.zeros(layout.N_R)
    if isinstance(ref, CircleReference):
        R[layout.R_KIND] = layout.REF_CIRCLE
        R[layout.R_PX:layout.R_PX + 3] = ref.center_enu_m
        R[layout.R_RADIUS] = ref.radius_m
        R[layout.R_OMEGA] = ref.omega_rad_s
        R[layout.R_PHASE] = ref.phase_rad
        R[layout.R_YAW] = ref.yaw_rad
    else:
        R[layout.R_KIND] = layout.REF_SEGMENT
        R[layout.R_T0] = ref.t0_us * 1e-6
        R[layout.R_PX:layout.R_PX + 3] = ref.position_enu_m
        R[layout.R_VX:layout.R_VX + 3] = ref.velocity_enu_m_s
        R[layout.R_AX:layout.R_AX + 3] = ref.acceleration_enu_m_s2
        R[layout.R_YAW] = ref.yaw_rad
        R[layout.R_YAW_RATE] = ref.yaw_rate_rad_s
    if not np.all(np.abs(R) <= layout.STATE_LIMIT):
        raise ValueError(f"reference has a non-finite field or one beyond {layout.STATE_LIMIT:g}: {ref!r}")
    return R


# --------------------------------------------------------------------- events
@dataclass(frozen=True)
class Arm:
    pass


@dataclass(frozen=True)
class Disarm:
    pass


@dataclass(frozen=True)
class SetReference:
    reference: Reference


@dataclass(frozen=True)
class SetConfig:
    """New parameters (gains, limits, plant options), applied at the next control step.
    A changed gait name is checked first; the state is kept."""

    config: SimConfig


@dataclass(frozen=True)
class ResetState:
    """Put the vehicle back at rest at a position (ENU) and yaw, disarmed, rotors stopped,
    and clear a failed run (used to respawn after a crash)."""

    position_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0


Event = Arm | Disarm | SetReference | SetConfig | ResetState
