"""The flight logic: PX4-style modes that turn commands and setpoints into core events.

Pure: no sockets, no clocks, no printing.  Every method takes the simulation time
``t_us`` and the latest :class:`~tiltrotor_sitl.core.sim.Snapshot`; the logic answers with a
:class:`CommandResult` and queues core events (``SetReference``, ``Arm`` ...) and
operator messages, which the service drains with :meth:`FlightLogic.drain`.

How the vehicle is driven (the gait always stays onboard; setpoints choose *where*):

* **Everything is a SegmentReference.**  A mode produces a piecewise profile of
  constant-acceleration pieces p(t) = p0 + v0 tau + a0 tau^2/2 (the core's held
  reference, sim.py) and the logic sends each piece at its start time; the service
  advances the simulation exactly to :meth:`FlightLogic.next_deadline`, so a piece
  starts at its control step, not at the next telemetry tick.
* **Armed on the ground** the reference sits ``GROUND_PUSH_M`` below the ground under
  the vehicle: the outer loop then asks for a_d,z = -K_pz * 0.25 m = -4 m/s^2, i.e.
  ~60 % of the weight, so the rotors idle above the non-zero saturation's minimum
  (measured: no clipped step in 20 s with gait1) and the vehicle stays down until a
  takeoff, a mission or an offboard setpoint lifts it.
* **Takeoff, land, go-to, RTL, missions** fly straight lines with a trapezoidal speed
  profile (PX4's MPC_* speed and acceleration limits), so the FL controller is never
  handed a position step.  Waypoints are flown stop-and-go (no corner cutting).
* **OFFBOARD** setpoints become a SegmentReference at the next control step, field by
  field (type_mask semantics are resolved in mavlink.codec): a given position is held
  with its velocity and acceleration as feed-forward of the reference; a velocity-only
  axis continues from the current reference position (integrated velocity), an
  unused axis holds its reference.  Between setpoints the reference extrapolates along
  its velocity, which keeps a 20 Hz circle smooth.  PX4's rules: any valid setpoint is
  proof of life in any mode; OFFBOARD needs one within COM_OF_LOSS_T; losing the stream
  for COM_OF_LOSS_T holds (failsafe), and COM_FAIL_ACT_T later lands.
* **Pre-arm checks** are real: a gait that the sign-fixed saturation cannot hover
  (red gaits) is refused unless forced, OFFBOARD needs a live setpoint stream, MISSION
  needs a mission, and LAND/RTL are not armable.

Frames: the core is ENU; MAVLink-facing values (setpoints) are NED and converted here
through frames.py only.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..core import frames
from ..core.params import _non_negative, _positive
from ..errors import ConfigError
from .severity import Severity
from ..core.sim import Arm, Disarm, Event, SegmentReference, SetReference, Snapshot

#: armed on the ground, the reference sits this far below the ground (see module doc)
GROUND_PUSH_M = 0.25
#: a velocity-only offboard axis re-bases on the vehicle when its reference ran this far ahead
VELOCITY_REBASE_M = 2.0
#: PX4's arming "force" magic number (MAV_CMD_COMPONENT_ARM_DISARM param2)
FORCE_MAGIC = 21196.0

# MAV_RESULT values (kept here so the pure logic does not import pymavlink)
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_SEVERITY (severity.py)
EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO = tuple(Severity)[:7]
# MAV_CMD values of the mission items we fly
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF = 16, 17, 19, 20, 21, 22
DO_CHANGE_SPEED = 178
MISSION_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF,
                    DO_CHANGE_SPEED)

MODES = ("POSCTL", "OFFBOARD", "AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.MISSION", "AUTO.RTL", "AUTO.LAND")


# ============================================================================ parameters
@dataclass(frozen=True)
class FlightParams:
    """Flight-logic settings, PX4's names and defaults where PX4 has them (units in names)."""

    #: COM_OF_LOSS_T: offboard setpoint stream considered lost after this
    offboard_loss_timeout_s: float = 1.0
    #: COM_FAIL_ACT_T: hold this long after a failsafe triggers, then act (land)
    failsafe_action_delay_s: float = 5.0
    #: COM_DISARM_LAND: auto-disarm this long after landing (0 = never)
    disarm_after_land_s: float = 2.0
    #: COM_DISARM_PRFLT: auto-disarm when armed but not taken off for this long (0 = never)
    disarm_preflight_s: float = 10.0
    #: MIS_TAKEOFF_ALT: default takeoff altitude above home
    takeoff_alt_m: float = 2.5
    #: MPC_TKO_SPEED, MPC_LAND_SPEED
    takeoff_speed_m_s: float = 1.5
    land_speed_m_s: float = 0.7
    #: MPC_XY_CRUISE: horizontal speed of auto modes
    cruise_speed_m_s: float = 5.0
    #: MPC_Z_V_AUTO_UP / MPC_Z_V_AUTO_DN: vertical speeds of auto modes
    auto_up_speed_m_s: float = 3.0
    auto_down_speed_m_s: float = 1.5
    #: MPC_ACC_HOR, MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX: accelerations of auto modes
    acc_hor_m_s2: float = 3.0
    acc_up_m_s2: float = 4.0
    acc_down_m_s2: float = 3.0
    #: setpoint limits: MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN, MPC_ACC_HOR_MAX, MC_YAWRATE_MAX
    xy_vel_max_m_s: float = 12.0
    z_vel_max_up_m_s: float = 3.0
    z_vel_max_down_m_s: float = 1.5
    acc_max_m_s2: float = 5.0
    yaw_rate_max_rad_s: float = math.radians(200.0)
    #: MPC_YAWRAUTO_MAX: yaw rate of auto-mode heading changes
    auto_yaw_rate_rad_s: float = math.radians(45.0)
    #: NAV_ACC_RAD: waypoint acceptance radius
    acceptance_radius_m: float = 2.0
    #: RTL_RETURN_ALT: RTL climbs to at least this altitude above home
    rtl_return_alt_m: float = 10.0
    #: GF_MAX_HOR_DIST, GF_MAX_VER_DIST: targets beyond these are refused
    max_horizontal_m: float = 500.0
    max_altitude_m: float = 120.0
    #: TR_DET_WARN: warn when |det Delta| / |det Delta_hover| falls below this
    det_warn_ratio: float = 0.1

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("disarm_after_land_s", "disarm_preflight_s"):
                _non_negative(f"flight.{f.name}", v)
            else:
                _positive(f"flight.{f.name}", v)
        if self.det_warn_ratio >= 1.0:
            raise ConfigError("flight.det_warn_ratio", f"must be < 1, got {self.det_warn_ratio}")
        if self.takeoff_alt_m > self.max_altitude_m:
            raise ConfigError("flight.takeoff_alt_m", f"must not exceed max_altitude_m ({self.max_altitude_m})")


# ============================================================================ data
@dataclass(frozen=True)
class CommandResult:
    result: int
    text: str = ""
    severity: int = INFO

    @property
    def ok(self) -> bool:
        return self.result == ACCEPTED


@dataclass(frozen=True)
class Setpoint:
    """An offboard setpoint in the local NED frame (already resolved from its MAVLink frame).
    NaN marks an ignored field (type_mask bit set)."""

    position_ned_m: tuple[float, float, float] = (math.nan,) * 3
    velocity_ned_m_s: tuple[float, float, float] = (math.nan,) * 3
    acceleration_ned_m_s2: tuple[float, float, float] = (math.nan,) * 3
    yaw_ned_rad: float = math.nan
    yaw_rate_ned_rad_s: float = math.nan
    #: the sender's time_boot_ms, when the message carries one (see FlightLogic._setpoint_anchor_us)
    sent_time_boot_ms: int | None = None


@dataclass(frozen=True)
class MissionItem:
    """A mission item resolved to the local ENU frame.  NaN position axes mean "where the
    vehicle is" (PX4: lat/lon of 0 or NaN keep the current position)."""

    seq: int
    command: int
    position_enu_m: tuple[float, float, float]
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = math.nan
    autocontinue: bool = True


# ============================================================================ profiles
@dataclass(frozen=True)
class Piece:
    t_us: int
    p: tuple[float, float, float]
    v: tuple[float, float, float]
    a: tuple[float, float, float]


def _eval_piece(pc: Piece, t_us: int):
    tau = (t_us - pc.t_us) * 1e-6
    p = tuple(pc.p[k] + pc.v[k] * tau + 0.5 * pc.a[k] * tau * tau for k in range(3))
    v = tuple(pc.v[k] + pc.a[k] * tau for k in range(3))
    return p, v


def line_profile(t0_us: int, p0, p1, v_hor: float, v_up: float, v_down: float,
                 a_hor: float, a_up: float, a_down: float) -> tuple[list[Piece], int]:
    """Rest-to-rest straight line p0 -> p1 with a trapezoidal (or triangular) speed profile.

    The speed and acceleration along the line are the largest that keep the horizontal and
    vertical components within their limits.  Returns the pieces and the arrival time."""
    p0 = np.asarray(p0, float)
    d_vec = np.asarray(p1, float) - p0
    dist = float(np.linalg.norm(d_vec))
    if dist < 1e-6:
        return [Piece(t0_us, tuple(p1), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))], t0_us
    u = d_vec / dist
    uh = math.hypot(u[0], u[1])
    uz = u[2]
    vz_lim = v_up if uz > 0 else v_down
    az_lim = a_up if uz > 0 else a_down
    s_max = min(v_hor / uh if uh > 1e-9 else math.inf, vz_lim / abs(uz) if abs(uz) > 1e-9 else math.inf)
    acc = min(a_hor / uh if uh > 1e-9 else math.inf, az_lim / abs(uz) if abs(uz) > 1e-9 else math.inf)
    t_acc = s_max / acc
    d_acc = 0.5 * acc * t_acc * t_acc
    if 2.0 * d_acc > dist:  # triangle
        s_max = math.sqrt(acc * dist)
        t_acc = s_max / acc
        d_acc = 0.5 * dist
    t_cruise = (dist - 2.0 * d_acc) / s_max
    pieces = []
    t = t0_us
    pieces.append(Piece(t, tuple(p0), (0.0, 0.0, 0.0), tuple(acc * u)))
    t1 = t + int(round(t_acc * 1e6))
    p, v = _eval_piece(pieces[-1], t1)
    if t_cruise > 1e-6:
        pieces.append(Piece(t1, p, tuple(s_max * u), (0.0, 0.0, 0.0)))
        t1 = t1 + int(round(t_cruise * 1e6))
        p, v = _eval_piece(pieces[-1], t1)
    pieces.append(Piece(t1, p, v, tuple(-acc * u)))
    t_end = t1 + int(round(t_acc * 1e6))
    pieces.append(Piece(t_end, tuple(float(x) for x in p1), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    return pieces, t_end


def brake_profile(t0_us: int, p0, v0, a_hor: float, a_vert: float) -> tuple[list[Piece], int]:
    """Decelerate from velocity v0 to rest along v0 (PX4's braking when a hold starts)."""
    v0 = np.asarray(v0, float)
    speed = float(np.linalg.norm(v0))
    if speed < 0.05:
        return [Piece(t0_us, tuple(float(x) for x in p0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))], t0_us
    u = v0 / speed
    uh = math.hypot(u[0], u[1])
    acc = min(a_hor / uh if uh > 1e-9 else math.inf, a_vert / abs(u[2]) if abs(u[2]) > 1e-9 else math.inf)
    t_b = speed / acc
    first = Piece(t0_us, tuple(float(x) for x in p0), tuple(v0), tuple(-acc * u))
    t_end = t0_us + int(round(t_b * 1e6))
    p, _ = _eval_piece(first, t_end)
    return [first, Piece(t_end, p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))], t_end


@dataclass
class Plan:
    """A position profile plus a constant yaw target (ENU), with the time it arrives."""

    pieces: list[Piece]
    t_end_us: int
    yaw_enu_rad: float
    target_enu_m: tuple[float, float, float]
    next_index: int = 0


# ============================================================================ the logic
@dataclass
class _Mission:
    items: list[MissionItem] = field(default_factory=list)
    current: int = 0
    state: str = "idle"  # idle | goto | takeoff | wait | land | rtl | done
    reached_sent: bool = False
    wait_until_us: int = 0


class FlightLogic:
    """The mode state machine of one vehicle (see the module doc)."""

    def __init__(self, params: FlightParams | None = None, *, home_yaw_enu_rad: float = 0.0,
                 gait_predicts_saturation: bool = False, gait_name: str = ""):
        self.params = params or FlightParams()
        self.mode = "AUTO.LOITER"  # PX4 boots in Hold
        self.armed = False
        self.failsafe = ""
        self.home_yaw_enu_rad = home_yaw_enu_rad
        self.gait_predicts_saturation = gait_predicts_saturation
        self.gait_name = gait_name
        self.mission = _Mission()
        self.mission_changed = True
        self.cruise_speed_m_s = self.params.cruise_speed_m_s
        self._events: list[Event] = []
        self._texts: list[tuple[int, str]] = []
        self._reached: list[int] = []
        self._plan: Plan | None = None
        self._activity = "idle"  # idle | ground | takeoff | hold | goto | land | offboard
        self._airborne = False
        self._armed_at_us = 0
        self._landed_since_us: int | None = None
        self._last_setpoint_us: int | None = None
        self._setpoint: Setpoint | None = None
        self._ref: SegmentReference = SegmentReference((0.0, 0.0, -GROUND_PUSH_M), yaw_rad=home_yaw_enu_rad)
        self._offboard_loss_at_us: int | None = None
        self._failsafe_action_at_us: int | None = None
        self._takeoff_target_m: float | None = None
        self._det_warned = False
        self._on_ground = True
        self._rtl_stage = "climb"

    # ---------------------------------------------------------------- outputs
    def drain(self) -> tuple[list[Event], list[tuple[int, str]], list[int]]:
        ev, tx, rc = self._events, self._texts, self._reached
        self._events, self._texts, self._reached = [], [], []
        return ev, tx, rc

    def _say(self, severity: int, text: str) -> None:
        self._texts.append((severity, text))

    @property
    def landed_state(self) -> str:
        if self._on_ground:
            return "ON_GROUND"
        if not self.armed:
            return "IN_AIR"
        if self._activity == "takeoff":
            return "TAKEOFF"
        if self._activity == "land":
            return "LANDING"
        return "IN_AIR"

    @property
    def reference(self) -> SegmentReference:
        return self._ref

    # ---------------------------------------------------------------- reference plumbing
    def _set_ref(self, ref: SegmentReference) -> None:
        self._ref = ref
        self._events.append(SetReference(ref))

    def _ref_state(self, t_us: int):
        r = self._ref
        tau = (t_us - r.t0_us) * 1e-6
        p = [r.position_enu_m[k] + r.velocity_enu_m_s[k] * tau + 0.5 * r.acceleration_enu_m_s2[k] * tau * tau
             for k in range(3)]
        v = [r.velocity_enu_m_s[k] + r.acceleration_enu_m_s2[k] * tau for k in range(3)]
        yaw = r.yaw_rad + r.yaw_rate_rad_s * tau
        return p, v, yaw

    def _start_plan(self, t_us: int, plan: Plan, activity: str) -> None:
        self._plan = plan
        self._activity = activity
        self._advance_plan(t_us)

    def _advance_plan(self, t_us: int) -> None:
        plan = self._plan
        if plan is None:
            return
        while plan.next_index < len(plan.pieces) and plan.pieces[plan.next_index].t_us <= t_us:
            pc = plan.pieces[plan.next_index]
            plan.next_index += 1
            nxt = plan.pieces[plan.next_index].t_us if plan.next_index < len(plan.pieces) else None
            if nxt is not None and nxt <= t_us:
                continue  # a zero-length piece
            self._set_ref(SegmentReference(pc.p, pc.v, pc.a, plan.yaw_enu_rad, 0.0, pc.t_us))

    def _rest_point(self, t_us: int, snap: Snapshot, within_m: float = 2.0):
        """The reference position if the reference is at rest near the vehicle (a reached target),
        else None.  Plans then start from it, so legs chain without re-capturing the lag."""
        r = self._ref
        if any(c != 0.0 for c in (*r.velocity_enu_m_s, *r.acceleration_enu_m_s2)) or r.yaw_rate_rad_s != 0.0:
            return None
        if self._plan is not None and t_us < self._plan.t_end_us:
            return None
        p = r.position_enu_m
        if sum((p[k] - snap.position_enu_m[k]) ** 2 for k in range(3)) > within_m * within_m:
            return None
        return p

    def _ground_idle(self, snap: Snapshot) -> None:
        x, y, _ = snap.position_enu_m
        self._plan = None
        self._activity = "ground" if self.armed else "idle"
        self._set_ref(SegmentReference((x, y, -GROUND_PUSH_M), yaw_rad=snap.euler_rad[2], t0_us=snap.t_us))

    def _goto(self, t_us: int, snap: Snapshot, target, activity: str, speed: float | None = None,
              yaw: float | None = None, vertical_speed: tuple[float, float] | None = None) -> Plan:
        """Brake if moving, then a straight line to ``target`` (ENU)."""
        prm = self.params
        pos = snap.position_enu_m
        vel = snap.velocity_enu_m_s
        pieces: list[Piece] = []
        t0 = t_us
        start = pos
        rest = self._rest_point(t_us, snap)
        if rest is not None:
            start = rest
        elif math.sqrt(sum(v * v for v in vel)) > 0.3:
            pieces, t0 = brake_profile(t_us, pos, vel, prm.acc_hor_m_s2, prm.acc_down_m_s2)
            start = pieces[-1].p
            pieces = pieces[:-1]
        up, down = vertical_speed or (prm.auto_up_speed_m_s, prm.auto_down_speed_m_s)
        line, t_end = line_profile(t0, start, target, speed or self.cruise_speed_m_s, up, down,
                                   prm.acc_hor_m_s2, prm.acc_up_m_s2, prm.acc_down_m_s2)
        plan = Plan(pieces + line, t_end, snap.euler_rad[2] if yaw is None else yaw,
                    tuple(float(x) for x in target))
        self._start_plan(t_us, plan, activity)
        return plan

    def _hold(self, t_us: int, snap: Snapshot) -> None:
        """Hold: keep a reference that is already at rest (e.g. a takeoff's target), otherwise
        brake from the vehicle's state and hold where it stops (PX4's Hold)."""
        if not self.armed or self._on_ground:
            self._ground_idle(snap)
            return
        if self._rest_point(t_us, snap) is not None:
            self._plan = None
            self._activity = "hold"
            return
        pieces, t_end = brake_profile(t_us, snap.position_enu_m, snap.velocity_enu_m_s,
                                      self.params.acc_hor_m_s2, self.params.acc_down_m_s2)
        self._start_plan(t_us, Plan(pieces, t_end, snap.euler_rad[2], pieces[-1].p), "hold")

    def _land(self, t_us: int, snap: Snapshot) -> None:
        """Descend at MPC_LAND_SPEED from where the vehicle is (after braking)."""
        if self._on_ground:
            self._ground_idle(snap)
            return
        prm = self.params
        rest = self._rest_point(t_us, snap)
        if rest is not None:  # descend from the reached target, not from where the lag left the vehicle
            pieces, t0 = [Piece(t_us, rest, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))], t_us
        else:
            pieces, t0 = brake_profile(t_us, snap.position_enu_m, snap.velocity_enu_m_s, prm.acc_hor_m_s2,
                                       prm.acc_down_m_s2)
        p = pieces[-1].p
        # a constant descent rate that continues below the ground: touchdown ends it
        pieces[-1] = Piece(t0, p, (0.0, 0.0, -prm.land_speed_m_s), (0.0, 0.0, 0.0))
        self._start_plan(t_us, Plan(pieces, t0 + int(1e6 * (p[2] + 1.0) / prm.land_speed_m_s), snap.euler_rad[2],
                                    (p[0], p[1], 0.0)), "land")

    # ---------------------------------------------------------------- checks
    def _within_limits(self, target_enu) -> str:
        x, y, z = target_enu
        prm = self.params
        if not all(math.isfinite(c) for c in (x, y, z)):
            return "target is not finite"
        if math.hypot(x, y) > prm.max_horizontal_m:
            return f"target {math.hypot(x, y):.1f} m from home is beyond GF_MAX_HOR_DIST = {prm.max_horizontal_m:g} m"
        if z > prm.max_altitude_m:
            return f"target altitude {z:.1f} m is above GF_MAX_VER_DIST = {prm.max_altitude_m:g} m"
        if z < -1e-6:
            return f"target altitude {z:.2f} m is below the ground (home)"
        return ""

    def preflight_failures(self, mode: str | None = None, t_us: int | None = None) -> list[str]:
        """The pre-arm checks that fail now (empty = armable); also SYS_STATUS' PREARM bit."""
        mode = mode or self.mode
        out = []
        if self.gait_predicts_saturation:
            out.append(f"gait {self.gait_name} cannot hover under the sign-fixed rotor saturation "
                       f"(force-arm to fly it anyway)")
        if mode in ("AUTO.LAND", "AUTO.RTL"):
            out.append(f"{mode} is not an armable mode")
        if mode == "AUTO.MISSION" and not self.mission.items:
            out.append("no mission loaded")
        if mode == "OFFBOARD" and t_us is not None and not self._offboard_signal(t_us):
            out.append("no offboard setpoint stream")
        return out

    def _offboard_signal(self, t_us: int) -> bool:
        last = self._last_setpoint_us
        return last is not None and t_us - last <= int(self.params.offboard_loss_timeout_s * 1e6)

    # ---------------------------------------------------------------- arming
    def arm(self, t_us: int, snap: Snapshot, force: bool = False) -> CommandResult:
        if self.armed:
            return CommandResult(ACCEPTED)
        if not force:
            fails = self.preflight_failures(self.mode, t_us)
            if not self._on_ground:
                fails.append("vehicle is not landed")
            if fails:
                text = "Arming denied: " + "; ".join(fails)
                return CommandResult(DENIED, text[:200], CRITICAL)
        self.armed = True
        self._armed_at_us = t_us
        self._airborne = False
        self._landed_since_us = t_us if self._on_ground else None
        self._events.append(Arm())
        self._say(INFO, "Armed" + (" (forced)" if force else "") + f" in {self.mode}")
        # the mode decides what arming means
        if self.mode == "AUTO.TAKEOFF":
            self._start_takeoff(t_us, snap)
        elif self.mode == "AUTO.MISSION":
            why = self._mission_begin(t_us, snap)
            if why:  # armed for this mission only: disarm again, and stay in AUTO.MISSION (PX4 refuses the arm)
                self.disarm(t_us, snap, force=True, reason="the mission could not start")
                return CommandResult(FAILED, f"Arming failed: {why}; disarmed", CRITICAL)
        elif self.mode == "OFFBOARD" and self._setpoint is not None:
            self._apply_setpoint(t_us, snap, self._setpoint)
        else:
            self._hold(t_us, snap)
        return CommandResult(ACCEPTED)

    def disarm(self, t_us: int, snap: Snapshot, force: bool = False, reason: str = "") -> CommandResult:
        if not self.armed:
            return CommandResult(ACCEPTED)
        if not force and not self._on_ground:
            return CommandResult(DENIED, "Disarming denied: not landed (force to disarm in the air)", CRITICAL)
        self.armed = False
        self._events.append(Disarm())
        self._plan = None
        self._activity = "idle"
        self._say(INFO, "Disarmed" + (f" ({reason})" if reason else ""))
        if self._on_ground:
            self._ground_idle(snap)
        if self.mode in ("AUTO.LAND", "AUTO.RTL"):
            # the landing is over: back to Hold, so the vehicle can be armed again
            self.mode = "AUTO.LOITER"
            self.failsafe = ""
            self._say(INFO, "Mode AUTO.LOITER")
        return CommandResult(ACCEPTED)

    # ---------------------------------------------------------------- modes
    def set_mode(self, t_us: int, snap: Snapshot, mode: str) -> CommandResult:
        if mode not in MODES:
            return CommandResult(DENIED, f"Mode {mode} is not supported by this vehicle", WARNING)
        if mode == self.mode and not self.failsafe:
            return CommandResult(ACCEPTED)
        if mode == "OFFBOARD" and not self._offboard_signal(t_us):
            return CommandResult(DENIED, "Switching to OFFBOARD is not possible: no offboard setpoint stream "
                                         f"(send setpoints first; lost after COM_OF_LOSS_T = "
                                         f"{self.params.offboard_loss_timeout_s:g} s)", WARNING)
        if mode == "AUTO.MISSION" and not self.mission.items:
            return CommandResult(DENIED, "Switching to AUTO.MISSION is not possible: no mission loaded", WARNING)
        if mode == "AUTO.RTL" and self.armed and self._on_ground:
            return CommandResult(DENIED, "RTL denied: landed", WARNING)
        why = self._enter_mode(t_us, snap, mode)
        if why:  # only a mission start can fail here: hold where the vehicle is (PX4's Hold), armed as it was
            self._enter_mode(t_us, snap, "AUTO.LOITER")
            return CommandResult(FAILED, f"Mission start failed: {why}; holding in AUTO.LOITER", CRITICAL)
        return CommandResult(ACCEPTED)

    def _enter_mode(self, t_us: int, snap: Snapshot, mode: str, announce: bool = True) -> str:
        """Switch to ``mode`` and start what it does when armed; the reason when it could not
        start (a mission only: see :meth:`_mission_begin`), else ""."""
        old = self.mode
        self.mode = mode
        self.failsafe = ""
        self._offboard_loss_at_us = None
        self._failsafe_action_at_us = None
        if announce and old != mode:
            self._say(INFO, f"Mode {mode}")
        if not self.armed:
            self._plan = None
            return ""
        if mode in ("AUTO.LOITER", "POSCTL"):
            self._hold(t_us, snap)
        elif mode == "AUTO.LAND":
            self._land(t_us, snap)
        elif mode == "AUTO.RTL":
            self._rtl(t_us, snap)
        elif mode == "AUTO.TAKEOFF":
            self._start_takeoff(t_us, snap)
        elif mode == "AUTO.MISSION":
            return self._mission_begin(t_us, snap)
        elif mode == "OFFBOARD":
            if self._setpoint is not None:
                self._apply_setpoint(t_us, snap, self._setpoint)
        return ""

    # ---------------------------------------------------------------- takeoff / land / rtl / reposition
    def takeoff(self, t_us: int, snap: Snapshot, altitude_m: float | None) -> CommandResult:
        """NAV_TAKEOFF: ``altitude_m`` above home (None: MIS_TAKEOFF_ALT)."""
        alt = self.params.takeoff_alt_m if altitude_m is None else altitude_m
        why = self._within_limits((snap.position_enu_m[0], snap.position_enu_m[1], alt))
        if why or alt < 0.5:
            return CommandResult(DENIED, f"Takeoff denied: {why or f'altitude {alt:.2f} m is below 0.5 m'}", WARNING)
        self._takeoff_target_m = alt
        self.mode = "AUTO.TAKEOFF"
        self.failsafe = ""
        self._say(INFO, f"Mode AUTO.TAKEOFF (to {alt:.1f} m)")
        if self.armed:
            self._start_takeoff(t_us, snap)
        return CommandResult(ACCEPTED)

    def _start_takeoff(self, t_us: int, snap: Snapshot) -> None:
        alt = self._takeoff_target_m if self._takeoff_target_m is not None else self.params.takeoff_alt_m
        x, y, z = snap.position_enu_m
        prm = self.params
        up = prm.takeoff_speed_m_s if self._on_ground else prm.auto_up_speed_m_s
        self._goto(t_us, snap, (x, y, alt), "takeoff", vertical_speed=(up, prm.auto_down_speed_m_s))
        if self._on_ground:
            self._say(INFO, f"Takeoff to {alt:.1f} m")

    def land(self, t_us: int, snap: Snapshot) -> CommandResult:
        if not self.armed or self._on_ground:
            self.mode = "AUTO.LAND"
            return CommandResult(ACCEPTED)
        self._enter_mode(t_us, snap, "AUTO.LAND")
        return CommandResult(ACCEPTED)

    def rtl(self, t_us: int, snap: Snapshot) -> CommandResult:
        return self.set_mode(t_us, snap, "AUTO.RTL")

    def _rtl(self, t_us: int, snap: Snapshot) -> None:
        """Climb to RTL_RETURN_ALT (if lower), fly home at that altitude, then land."""
        if self._on_ground:
            self._ground_idle(snap)
            return
        x, y, z = snap.position_enu_m
        alt = max(z, self.params.rtl_return_alt_m)
        self._rtl_stage = "climb"
        self._goto(t_us, snap, (x, y, alt), "rtl")

    def reposition(self, t_us: int, snap: Snapshot, target_enu, speed_m_s: float | None,
                   yaw_enu_rad: float | None) -> CommandResult:
        """DO_REPOSITION: fly to a point and hold there (mode AUTO.LOITER). NaN axes keep the current value."""
        if not self.armed or self._on_ground:
            return CommandResult(DENIED, "Reposition denied: not flying", WARNING)
        tgt = tuple(snap.position_enu_m[k] if not math.isfinite(target_enu[k]) else float(target_enu[k])
                    for k in range(3))
        why = self._within_limits(tgt)
        if why:
            return CommandResult(DENIED, f"Reposition denied: {why}", WARNING)
        if speed_m_s is not None and (not math.isfinite(speed_m_s) or speed_m_s > self.params.xy_vel_max_m_s):
            return CommandResult(DENIED, f"Reposition denied: speed {speed_m_s} m/s beyond MPC_XY_VEL_MAX", WARNING)
        if self.mode != "AUTO.LOITER":
            self._say(INFO, "Mode AUTO.LOITER")
        self.mode = "AUTO.LOITER"
        self.failsafe = ""
        self._goto(t_us, snap, tgt, "goto", speed=speed_m_s, yaw=yaw_enu_rad)
        return CommandResult(ACCEPTED)

    def change_speed(self, speed_m_s: float) -> CommandResult:
        if not math.isfinite(speed_m_s) or speed_m_s <= 0 or speed_m_s > self.params.xy_vel_max_m_s:
            return CommandResult(DENIED, f"Speed change denied: {speed_m_s} m/s is not in (0, MPC_XY_VEL_MAX]",
                                 WARNING)
        self.cruise_speed_m_s = speed_m_s
        return CommandResult(ACCEPTED)

    # ---------------------------------------------------------------- offboard
    def validate_setpoint(self, sp: Setpoint) -> str:
        """'' when the setpoint is within the configured limits, else the reason."""
        prm = self.params
        pos, vel, acc = sp.position_ned_m, sp.velocity_ned_m_s, sp.acceleration_ned_m_s2
        used = [c for c in (*pos, *vel, *acc) if not math.isnan(c)]
        if not used:
            return "no position, velocity or acceleration field is used"
        if any(not math.isfinite(c) for c in used):
            return "a used field is infinite"
        if not all(math.isnan(c) for c in pos):
            n = 0.0 if math.isnan(pos[0]) else pos[0]
            e = 0.0 if math.isnan(pos[1]) else pos[1]
            if math.hypot(n, e) > prm.max_horizontal_m:
                return (f"position {math.hypot(n, e):.1f} m from home is beyond GF_MAX_HOR_DIST = "
                        f"{prm.max_horizontal_m:g} m")
            if not math.isnan(pos[2]):
                if -pos[2] > prm.max_altitude_m:
                    return f"altitude {-pos[2]:.1f} m is above GF_MAX_VER_DIST = {prm.max_altitude_m:g} m"
                if pos[2] > 1e-6:
                    return f"z = {pos[2]:.2f} m (down) is below the ground"
        vn, ve, vd = (0.0 if math.isnan(c) else c for c in vel)
        if math.hypot(vn, ve) > prm.xy_vel_max_m_s:
            return f"horizontal velocity {math.hypot(vn, ve):.2f} m/s beyond MPC_XY_VEL_MAX = {prm.xy_vel_max_m_s:g}"
        if -vd > prm.z_vel_max_up_m_s:
            return f"climb rate {-vd:.2f} m/s beyond MPC_Z_VEL_MAX_UP = {prm.z_vel_max_up_m_s:g}"
        if vd > prm.z_vel_max_down_m_s:
            return f"descent rate {vd:.2f} m/s beyond MPC_Z_VEL_MAX_DN = {prm.z_vel_max_down_m_s:g}"
        an, ae, ad = (0.0 if math.isnan(c) else c for c in acc)
        if math.sqrt(an * an + ae * ae + ad * ad) > prm.acc_max_m_s2:
            return f"acceleration beyond MPC_ACC_HOR_MAX = {prm.acc_max_m_s2:g} m/s^2"
        if math.isinf(sp.yaw_ned_rad):
            return "yaw is infinite"
        r = sp.yaw_rate_ned_rad_s
        if not math.isnan(r) and (not math.isfinite(r) or abs(r) > prm.yaw_rate_max_rad_s):
            return f"yaw rate beyond MC_YAWRATE_MAX = {math.degrees(prm.yaw_rate_max_rad_s):.0f} deg/s"
        return ""

    def offboard_setpoint(self, t_us: int, snap: Snapshot, sp: Setpoint) -> CommandResult:
        """A setpoint message: proof of life in any mode, flown in OFFBOARD at the next control step."""
        why = self.validate_setpoint(sp)
        if why:
            return CommandResult(DENIED, f"Offboard setpoint rejected: {why}; keeping the last good target", WARNING)
        self._last_setpoint_us = t_us
        self._setpoint = sp
        if self.mode == "AUTO.LOITER" and self.failsafe.startswith("offboard") and self._failsafe_action_at_us:
            # the stream came back during the failsafe hold: return to OFFBOARD (PX4 does)
            self._say(INFO, "Offboard setpoints regained: back to OFFBOARD")
            self._enter_mode(t_us, snap, "OFFBOARD", announce=False)
        if self.mode == "OFFBOARD" and self.armed:
            self._apply_setpoint(t_us, snap, sp)
        return CommandResult(ACCEPTED)

    def _apply_setpoint(self, t_us: int, snap: Snapshot, sp: Setpoint) -> None:
        ref_p, ref_v, ref_yaw = self._ref_state(t_us)
        pos = frames.ned_to_enu(sp.position_ned_m)
        vel = frames.ned_to_enu(sp.velocity_ned_m_s)
        acc = frames.ned_to_enu(sp.acceleration_ned_m_s2)
        p0, v0, a0 = [0.0] * 3, [0.0] * 3, [0.0] * 3
        here = snap.position_enu_m
        for k in range(3):
            has_p, has_v, has_a = not math.isnan(pos[k]), not math.isnan(vel[k]), not math.isnan(acc[k])
            if has_p:
                p0[k] = float(pos[k])
            elif has_v:
                p0[k] = ref_p[k] if abs(ref_p[k] - here[k]) <= VELOCITY_REBASE_M else here[k]
            elif has_a:
                p0[k] = ref_p[k]
                v0[k] = ref_v[k]
            else:
                p0[k] = ref_p[k]  # unused axis: hold where its reference is
            if has_v:
                v0[k] = float(vel[k])
            if has_a:
                a0[k] = float(acc[k])
        yaw = ref_yaw if math.isnan(sp.yaw_ned_rad) else frames.yaw_ned_to_enu(sp.yaw_ned_rad)
        rate = 0.0 if math.isnan(sp.yaw_rate_ned_rad_s) else frames.yaw_rate_ned_to_enu(sp.yaw_rate_ned_rad_s)
        self._plan = None
        self._activity = "offboard"
        positioned = all(not math.isnan(pos[k]) or (math.isnan(vel[k]) and math.isnan(acc[k])) for k in range(3))
        t0 = self._setpoint_anchor_us(t_us, sp) if positioned else t_us
        self._set_ref(SegmentReference(tuple(p0), tuple(v0), tuple(a0), yaw, rate, t0))

    def _setpoint_anchor_us(self, t_us: int, sp: Setpoint) -> int:
        """Where a held position setpoint's extrapolation starts [ours, beyond PX4].

        A position (+ velocity/acceleration) setpoint says where to be at one instant and how to
        move on from there.  PX4 takes that instant to be the arrival; at a high speed-up the
        transport lag of a script then becomes a position error of v * lag.  When the sender
        stamped the message with the *vehicle's* clock (its time_boot_ms lies within the last
        COM_OF_LOSS_T of ours, as MAVSDK-style scripts that follow the vehicle's clock do), the
        extrapolation starts at that stamp instead.  Any other stamp (0, or the sender's own
        boot clock) falls outside the window, and the arrival is used, as PX4 does."""
        if sp.sent_time_boot_ms is None:
            return t_us
        now_ms = (t_us // 1000) & 0xFFFFFFFF
        age_ms = (now_ms - int(sp.sent_time_boot_ms)) & 0xFFFFFFFF  # time_boot_ms wraps at 2^32
        if age_ms <= int(self.params.offboard_loss_timeout_s * 1000):
            return max(0, t_us - age_ms * 1000)
        return t_us

    # ---------------------------------------------------------------- missions
    def set_mission(self, items: list[MissionItem]) -> None:
        self.mission = _Mission(items=list(items))
        self.mission_changed = True
        if self.mode == "AUTO.MISSION" and self.armed:
            self._say(WARNING, "Mission replaced while flying it: holding")
            self.mode = "AUTO.LOITER"
            self._plan = None
            self._activity = "hold_pending"

    def set_mission_current(self, seq: int) -> CommandResult:
        if not 0 <= seq < len(self.mission.items):
            return CommandResult(DENIED, f"Mission item {seq} does not exist ({len(self.mission.items)} items)", WARNING)
        self.mission.current = seq
        self.mission.state = "idle"
        self.mission_changed = True
        return CommandResult(ACCEPTED)

    @property
    def mission_state(self) -> int:
        """MISSION_STATE: 1 no mission, 2 not started, 3 active, 4 paused, 5 complete."""
        m = self.mission
        if not m.items:
            return 1
        if m.state == "done":
            return 5
        if self.mode == "AUTO.MISSION" and self.armed:
            return 3
        return 2 if m.current == 0 and m.state == "idle" else 4

    def _mission_begin(self, t_us: int, snap: Snapshot) -> str:
        """Start (or resume) the mission; "" when it started, else why not.

        A mission that cannot start must not leave the vehicle armed in a mission it does
        not fly (issue 11: it was left in AUTO.MISSION, stuck at item 328).  Uploads are
        validated (missions.resolve) and items are passed in a bounded loop, so nothing is
        known to raise here; the guard is what keeps the state sane if something does.  The
        callers decide the state: arming disarms again (the mode stays), a mode switch holds."""
        m = self.mission
        if m.state == "done" or m.current >= len(m.items):
            m.current = 0
        m.state = "idle"
        self.mission_changed = True
        try:
            self._mission_start_item(t_us, snap)
        except Exception as exc:  # noqa: BLE001 - a core invariant: no input raises out of the logic
            seq = m.current
            m.state = "idle"
            self._plan = None
            return f"item {seq}: {type(exc).__name__}: {exc}"[:160]
        return ""

    def _item_target(self, item: MissionItem, snap: Snapshot) -> tuple[float, float, float]:
        return tuple(snap.position_enu_m[k] if math.isnan(item.position_enu_m[k]) else item.position_enu_m[k]
                     for k in range(3))

    def _mission_start_item(self, t_us: int, snap: Snapshot) -> None:
        """Start the current item.  Items that are done at once (DO_CHANGE_SPEED; LAND or RTL
        on the ground) are passed in a loop, never by recursion: 600 DO_CHANGE_SPEED items in
        a row used to overflow Python's stack (issue 11).  Each pass moves to a later item,
        so the loop ends within len(items) passes."""
        m = self.mission
        for _ in range(len(m.items)):
            if not self._mission_start_one(t_us, snap) or not self._mission_advance(t_us, snap):
                return

    def _mission_mark_reached(self, item: MissionItem) -> None:
        if not self.mission.reached_sent:
            self._reached.append(item.seq)
            self.mission.reached_sent = True

    def _mission_start_one(self, t_us: int, snap: Snapshot) -> bool:
        """Start the current item; True when it was done at once (and reported reached)."""
        m = self.mission
        item = m.items[m.current]
        m.reached_sent = False
        target = self._item_target(item, snap)
        yaw = None if not math.isfinite(item.param4) else frames.yaw_ned_to_enu(math.radians(item.param4))
        if item.command == DO_CHANGE_SPEED:
            if item.param2 > 0:
                self.change_speed(item.param2)
            self._mission_mark_reached(item)
            return True
        if self._on_ground and item.command not in (NAV_TAKEOFF,):
            if item.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
                self._mission_mark_reached(item)
                return True
            # PX4 takes off first when a mission starts on the ground without a takeoff item
            alt = max(target[2], self.params.takeoff_alt_m)
            self._say(INFO, f"Mission: taking off to {alt:.1f} m first")
            m.state = "takeoff_implicit"
            self._takeoff_target_m = alt
            self._start_takeoff(t_us, snap)
            return False
        if item.command == NAV_TAKEOFF:
            x, y, _ = snap.position_enu_m
            alt = target[2] if not math.isnan(item.position_enu_m[2]) else self.params.takeoff_alt_m
            m.state = "takeoff"
            self._takeoff_target_m = alt
            up = self.params.takeoff_speed_m_s if self._on_ground else self.params.auto_up_speed_m_s
            self._goto(t_us, snap, (x, y, alt), "takeoff", vertical_speed=(up, self.params.auto_down_speed_m_s))
        elif item.command in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM):
            m.state = "goto"
            self._goto(t_us, snap, target, "goto", yaw=yaw)
        elif item.command == NAV_LAND:
            m.state = "land_approach"
            self._goto(t_us, snap, (target[0], target[1], snap.position_enu_m[2]), "goto")
        elif item.command == NAV_RETURN_TO_LAUNCH:
            m.state = "rtl"
            self._rtl(t_us, snap)
        return False

    def _mission_reached(self, t_us: int, snap: Snapshot) -> None:
        m = self.mission
        item = m.items[m.current]
        self._mission_mark_reached(item)
        if item.command in (NAV_WAYPOINT, NAV_LOITER_TIME) and item.param1 > 0:
            m.state = "wait"
            m.wait_until_us = t_us + int(item.param1 * 1e6)
            return
        if item.command == NAV_LOITER_UNLIM:
            m.state = "wait"
            m.wait_until_us = 2 ** 62
            return
        self._mission_next(t_us, snap)

    def _mission_next(self, t_us: int, snap: Snapshot) -> None:
        if self._mission_advance(t_us, snap):
            self._mission_start_item(t_us, snap)

    def _mission_advance(self, t_us: int, snap: Snapshot) -> bool:
        """Move past the current item: True when there is a next one to start; False when
        the mission is finished (after LAND/RTL, or the last item), holding if airborne."""
        m = self.mission
        item = m.items[m.current]
        if item.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH) or m.current + 1 >= len(m.items):
            m.state = "done"
            self.mission_changed = True
            self._say(INFO, "Mission finished" + ("" if self._on_ground else ", holding"))
            if not self._on_ground:
                self._hold(t_us, snap)
            return False
        m.current += 1
        self.mission_changed = True
        return True

    def _mission_tick(self, t_us: int, snap: Snapshot) -> None:
        m = self.mission
        if not m.items or m.state == "done" or m.current >= len(m.items):
            return
        item = m.items[m.current]
        plan = self._plan
        arrived = plan is not None and t_us >= plan.t_end_us and self._near(snap, plan.target_enu_m, item)
        if m.state == "takeoff_implicit" and arrived:
            m.state = "idle"
            self._mission_start_item(t_us, snap)
        elif m.state in ("takeoff", "goto") and arrived:
            self._mission_reached(t_us, snap)
        elif m.state == "wait" and t_us >= m.wait_until_us:
            self._mission_next(t_us, snap)
        elif m.state == "land_approach" and arrived:
            m.state = "land"
            self._land(t_us, snap)

    def _near(self, snap: Snapshot, target, item: MissionItem | None = None) -> bool:
        radius = item.param2 if item is not None and item.command == NAV_WAYPOINT and item.param2 > 0 \
            else self.params.acceptance_radius_m
        d2 = sum((snap.position_enu_m[k] - target[k]) ** 2 for k in range(3))
        return d2 <= radius * radius

    # ---------------------------------------------------------------- parameters, crash
    def set_params(self, params: FlightParams) -> None:
        if params.cruise_speed_m_s != self.params.cruise_speed_m_s:
            self.cruise_speed_m_s = params.cruise_speed_m_s
        self.params = params

    def reset(self, snap: Snapshot) -> None:
        """After a crash the service respawns the vehicle landed and disarmed at home."""
        self.armed = False
        self.mode = "AUTO.LOITER"
        self.failsafe = ""
        self._plan = None
        self._activity = "idle"
        self._on_ground = True
        self._airborne = False
        self._offboard_loss_at_us = None
        self._failsafe_action_at_us = None
        if self.mission.state != "done":
            self.mission.state = "idle"
        self._ref = SegmentReference((0.0, 0.0, -GROUND_PUSH_M), yaw_rad=self.home_yaw_enu_rad, t0_us=snap.t_us)

    # ---------------------------------------------------------------- the clock
    def next_deadline(self, t_us: int) -> int | None:
        """The next simulation time at which the logic must run (a piece starts, a timer ends)."""
        cands = []
        plan = self._plan
        if plan is not None:
            if plan.next_index < len(plan.pieces):
                cands.append(plan.pieces[plan.next_index].t_us)
            elif plan.t_end_us > t_us:
                cands.append(plan.t_end_us)
        if self.mode == "OFFBOARD" and self.armed and self._last_setpoint_us is not None:
            cands.append(self._last_setpoint_us + int(self.params.offboard_loss_timeout_s * 1e6))
        if self._failsafe_action_at_us is not None:
            cands.append(self._failsafe_action_at_us)
        if self.mission.state == "wait" and self.mode == "AUTO.MISSION":
            cands.append(self.mission.wait_until_us)
        if self.armed and self._landed_since_us is not None:
            delay = self.params.disarm_after_land_s if self._airborne else self.params.disarm_preflight_s
            if delay > 0:
                cands.append(self._landed_since_us + int(delay * 1e6))
        cands = [c for c in cands if c > t_us]
        return min(cands) if cands else None

    def tick(self, t_us: int, snap: Snapshot) -> None:
        """Run the logic at ``t_us`` with the state ``snap`` (the state at that time)."""
        prm = self.params
        self._advance_plan(t_us)
        # ---- land detector: the ground plane reports contact (snapshot.on_ground)
        was_on_ground = self._on_ground
        self._on_ground = snap.on_ground
        if self.armed:
            if not snap.on_ground:
                if was_on_ground and not self._airborne:
                    self._airborne = True
                self._landed_since_us = None
            elif not was_on_ground:
                self._landed_since_us = t_us
                self._say(INFO, "Landing detected")
                # a landing that was meant: keep the vehicle down (OFFBOARD keeps its own target)
                if self._activity == "land" or self.mode in ("AUTO.LAND", "AUTO.RTL") or self.failsafe:
                    self._ground_idle(snap)
                if self.mode == "AUTO.MISSION" and self.mission.state in ("land", "rtl"):
                    self._ground_idle(snap)
                    self._mission_reached(t_us, snap)
            if self._landed_since_us is not None:
                delay = prm.disarm_after_land_s if self._airborne else prm.disarm_preflight_s
                if delay > 0 and t_us - self._landed_since_us >= int(delay * 1e6):
                    self.disarm(t_us, snap, reason="auto disarm: landed" if self._airborne
                                else f"auto disarm: no takeoff within COM_DISARM_PRFLT = {delay:g} s")
                    return
        # ---- mode logic
        if self.armed:
            if self.mode == "AUTO.TAKEOFF" and self._plan is not None and t_us >= self._plan.t_end_us \
                    and self._activity == "takeoff" and self._near(snap, self._plan.target_enu_m):
                self._say(INFO, "Takeoff complete: holding")
                self._enter_mode(t_us, snap, "AUTO.LOITER")
            elif self.mode == "AUTO.RTL" or (self.mode == "AUTO.MISSION" and self.mission.state == "rtl"):
                self._rtl_tick(t_us, snap)
            elif self.mode == "AUTO.MISSION":
                self._mission_tick(t_us, snap)
            elif self.mode == "OFFBOARD":
                last = self._last_setpoint_us
                if last is None or t_us - last >= int(prm.offboard_loss_timeout_s * 1e6):
                    self.mode = "AUTO.LOITER"
                    self.failsafe = "offboard setpoint loss: hold"
                    self._failsafe_action_at_us = t_us + int(prm.failsafe_action_delay_s * 1e6)
                    self._say(WARNING, f"Failsafe: offboard setpoints lost for COM_OF_LOSS_T = "
                                       f"{prm.offboard_loss_timeout_s:g} s: hold, land in "
                                       f"{prm.failsafe_action_delay_s:g} s")
                    self._hold(t_us, snap)
            elif self.mode == "AUTO.LOITER" and self._activity == "hold_pending":
                self._hold(t_us, snap)
            if self._failsafe_action_at_us is not None and t_us >= self._failsafe_action_at_us:
                self._failsafe_action_at_us = None
                self.failsafe = "offboard setpoint loss: land"
                self._say(WARNING, "Failsafe: landing")
                self.mode = "AUTO.LAND"
                self._land(t_us, snap)
        # ---- decoupling margin watch (with hysteresis: re-arms above twice the threshold)
        if self.armed and not snap.on_ground:
            if snap.det_ratio < prm.det_warn_ratio and not self._det_warned:
                self._det_warned = True
                self._say(WARNING, f"Decoupling margin low: |det D|/|det D_hover| = {snap.det_ratio:.3g} "
                                   f"(< TR_DET_WARN = {prm.det_warn_ratio:g})")
            elif snap.det_ratio > 2.0 * prm.det_warn_ratio:
                self._det_warned = False

    def _rtl_tick(self, t_us: int, snap: Snapshot) -> None:
        plan = self._plan
        if plan is None or t_us < plan.t_end_us or self._activity == "land":
            return
        stage = self._rtl_stage
        if stage == "climb":
            self._rtl_stage = "home"
            self._goto(t_us, snap, (0.0, 0.0, snap.position_enu_m[2]), "rtl")
        elif stage == "home":
            self._rtl_stage = "land"
            self._say(INFO, "RTL: landing at home")
            self._land(t_us, snap)
