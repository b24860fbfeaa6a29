"""Manual control: MANUAL_CONTROL sticks fly POSCTL and ALTCTL as PX4's sticks do, and losing
them is PX4's RC loss (COM_RC_LOSS_T, NAV_RCL_ACT).  docs/mavlink.md "Manual control".

The sticks (:class:`Sticks`, each in [-1, 1], resolved by mavlink/endpoint.py from PX4's
MANUAL_CONTROL scaling: x pitch (forward +), y roll (right +), z throttle (PX4 reads z in
[0, 1000] as (z/1000)*2 - 1, so 500 is the centre), r yaw (right +)) are shaped as PX4 shapes
them: a dead zone MPC_HOLD_DZ and the expo curve e(v) = (1 - k) v + k v^3 (MPC_XY_MAN_EXPO,
MPC_Z_MAN_EXPO, MPC_YAW_EXPO), all at PX4's defaults (constants below, not parameters).

* **POSCTL** (PX4's FlightTaskManualPosition): horizontal velocity setpoint
  = MPC_VEL_MANUAL * e(stick) in the body's heading frame; climb rate = e(z) * MPC_Z_VEL_MAX_UP
  (stick up) or MPC_Z_VEL_MAX_DN (down); yaw rate = e(r) * MPC_MAN_Y_MAX.  Centred sticks brake
  and hold the position.  Each new input is reached by the velocity ramp of offboard velocity
  setpoints (profiles.velocity_ramp_plan, within MPC_ACC_HOR / MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX).
* **ALTCTL** (PX4's FlightTaskManualAltitude): the vertical axis and yaw as POSCTL; the
  horizontal sticks are a tilt e(stick) * MPC_MAN_TILT_MAX, i.e. a horizontal acceleration
  g tan(tilt) [ours: the FL controller tracks positions, so ALTCTL's attitude setpoint is flown
  as the acceleration it gives]; the velocity reached stays when the sticks centre (no position
  hold, as in PX4) and is capped at MPC_XY_VEL_MAX.
* **Arming** in POSCTL or ALTCTL needs a live manual-control input, as PX4 refuses to arm a
  stick mode without RC.  The only stick source is MAVLink (PX4's COM_RC_IN_MODE "joystick
  only", 1; this vehicle has no RC receiver): documented, not a parameter.
* **Loss**: in a stick mode, no MANUAL_CONTROL for COM_RC_LOSS_T (0.5 s) holds (AUTO.LOITER,
  a failsafe STATUSTEXT); COM_FAIL_ACT_T later it does NAV_RCL_ACT (1 hold, 2 return (PX4's
  default), 3 land).  Input back during the hold returns to the stick mode; after the action
  the mode stays (switch back by hand).  Other modes ignore the loss (PX4: only modes that need
  manual control).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..core.snapshot import Snapshot
from .failsafe import MANUAL_LOSS, manual_signal
from .offboard import reference_from_setpoint
from .profiles import velocity_ramp_plan
from .types import INFO, Activity, FlightMode, Setpoint

M = FlightMode

#: PX4's defaults: MPC_HOLD_DZ (stick dead zone), MPC_XY_MAN_EXPO, MPC_Z_MAN_EXPO, MPC_YAW_EXPO
HOLD_DZ = 0.1
XY_EXPO = 0.6
Z_EXPO = 0.6
YAW_EXPO = 0.6
#: standard gravity for ALTCTL's tilt -> acceleration
G_M_S2 = 9.81


@dataclass(frozen=True)
class Sticks:
    """One MANUAL_CONTROL, each axis in [-1, 1] (module doc)."""

    x: float
    y: float
    z: float
    r: float


def expo_deadzone(v: float, expo: float, dz: float = HOLD_DZ) -> float:
    """PX4's math::expo_deadzone: the dead zone removed and rescaled, then the expo curve."""
    v = max(-1.0, min(1.0, v))
    d = 0.0 if abs(v) <= dz else (v - math.copysign(dz, v)) / (1.0 - dz)
    return (1.0 - expo) * d + expo * d * d * d


def stick_setpoint(mode: FlightMode, sticks: Sticks, yaw_enu_rad: float, v_ref_enu_m_s, prm) -> Setpoint:
    """The velocity setpoint (ENU) and yaw rate the sticks ask for in ``mode`` (module doc);
    ``v_ref_enu_m_s`` is the reference velocity flown now (ALTCTL keeps it)."""
    fx, fy = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)  # forward; right is (fy, -fx)
    sx, sy = expo_deadzone(sticks.x, XY_EXPO), expo_deadzone(sticks.y, XY_EXPO)
    if mode is M.POSCTL:
        vx = prm.vel_manual_m_s * (sx * fx + sy * fy)
        vy = prm.vel_manual_m_s * (sx * fy - sy * fx)
    else:  # ALTCTL: the tilt's acceleration over one input period is flown as a velocity change
        vx, vy = v_ref_enu_m_s[0], v_ref_enu_m_s[1]
    sz = expo_deadzone(sticks.z, Z_EXPO)
    vz = sz * (prm.z_vel_max_up_m_s if sz > 0 else prm.z_vel_max_down_m_s)
    rate = -expo_deadzone(sticks.r, YAW_EXPO) * prm.man_yaw_rate_rad_s  # right stick: clockwise = ENU negative
    return Setpoint(velocity_enu_m_s=(vx, vy, vz), yaw_rate_enu_rad_s=rate)


def altctl_acceleration(sticks: Sticks, yaw_enu_rad: float, prm) -> tuple[float, float]:
    """ALTCTL's horizontal acceleration g tan(e(stick) * MPC_MAN_TILT_MAX), ENU."""
    fx, fy = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    ax = G_M_S2 * math.tan(expo_deadzone(sticks.x, XY_EXPO) * prm.man_tilt_max_rad)
    ay = G_M_S2 * math.tan(expo_deadzone(sticks.y, XY_EXPO) * prm.man_tilt_max_rad)
    return ax * fx + ay * fy, ax * fy - ay * fx


class ManualMixin:
    """A part of :class:`~tiltrotor_sitl.flight.logic.FlightLogic` (a mixin: it uses the logic's state)."""

    _last_manual_us: int | None = None
    _sticks: Sticks | None = None

    def manual_signal(self, t_us: int) -> bool:
        return manual_signal(t_us, self._last_manual_us, self.params)

    def manual_input(self, t_us: int, snap: Snapshot, sticks: Sticks) -> None:
        """A MANUAL_CONTROL: flown in POSCTL / ALTCTL, a proof of life in every mode."""
        prev_us, self._last_manual_us, self._sticks = self._last_manual_us, t_us, sticks
        if self.failsafe.startswith(MANUAL_LOSS) and self._failsafe_action_at_us and self._stick_mode is not None:
            self._say(INFO, f"Manual control regained: back to {self._stick_mode}")
            self._enter_mode(t_us, snap, self._stick_mode, announce=False)
        if self.mode.needs_manual_control and self.armed:
            self._fly_sticks(t_us, snap, sticks, prev_us)

    def _fly_sticks(self, t_us: int, snap: Snapshot, sticks: Sticks, prev_us: int | None = None) -> None:
        prm = self.params
        if self._on_ground and expo_deadzone(sticks.z, Z_EXPO) <= 0.0:
            return  # on the ground only a climb stick lifts off (PX4's takeoff in POSCTL)
        yaw = self._ref.at(t_us)[2]
        v_ref = self._ref.at(t_us)[1]
        if self.mode is M.ALTCTL:
            dt = min(0.5, (t_us - prev_us) * 1e-6) if prev_us is not None else 0.0
            ax, ay = altctl_acceleration(sticks, yaw, prm)
            vx, vy = v_ref[0] + ax * dt, v_ref[1] + ay * dt
            scale = min(1.0, prm.xy_vel_max_m_s / max(math.hypot(vx, vy), 1e-9))
            v_ref = (vx * scale, vy * scale, v_ref[2])
        sp = stick_setpoint(self.mode, sticks, yaw, v_ref, prm)
        ref = reference_from_setpoint(t_us, sp, self._ref, snap.position_enu_m, prm.rc_loss_timeout_s)
        self._start_plan(t_us, velocity_ramp_plan(t_us, self._ref.at(t_us)[1], ref, prm), Activity.MANUAL)

    def manual_loss_deadline_us(self) -> int | None:
        if self.mode.needs_manual_control and self.armed and self._last_manual_us is not None:
            return self._last_manual_us + int(self.params.rc_loss_timeout_s * 1e6) + 1
        return None

    #: the stick mode a manual-control failsafe left (it returns there when the input comes back)
    _stick_mode: FlightMode | None = None
