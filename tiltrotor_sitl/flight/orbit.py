"""PX4's multicopter Orbit (MAV_CMD_DO_ORBIT, PX4's FlightTaskOrbit; docs/mavlink.md "Orbit").

The semantics are PX4's (``FlightTaskOrbit::applyCommandParameters`` / ``setRadius`` /
``setVelocity``):

* **radius** (param1): its sign is the direction, positive = clockwise seen from above
  (NED); |r| is clamped to [ORBIT_RADIUS_MIN_M, MC_ORBIT_RAD_MAX].  NaN keeps the current
  radius (ORBIT_RADIUS_MIN_M when not yet orbiting, PX4's activation default).
* **velocity** (param2): the tangential speed; NaN keeps the current one (1 m/s at first,
  PX4's default).  PX4 refuses |v| >= MPC_XY_VEL_MAX and v^2 >= MPC_ACC_HOR * r (the
  centripetal acceleration v^2/r must stay below MPC_ACC_HOR): so do we (DENIED, with why).
* **yaw behaviour** (param3, ORBIT_YAW_BEHAVIOUR): 0 front to the centre (default), 1 hold the
  initial heading, 2 uncontrolled (held as 1: the FL controller always tracks a yaw),
  3 front tangent to the circle, 4 RC controlled (held as 1: there are no sticks in an orbit
  here), 5 unchanged.  NaN keeps the current behaviour.
* **centre** (lat/lon, NaN: the current centre when orbiting, else the vehicle's position,
  MAVLink's rule) and **altitude** (NaN: the current one).  param4 (number of orbits) is
  ignored, as PX4 does: the orbit goes on until another mode is commanded.

How it is flown: first the approach, a straight line to the closest point of the circle at
MPC_XY_CRUISE (PX4's ``_circle_approach_line``) and the orbit altitude, then the circle itself as
a smooth reference (:func:`circle_pieces`): the tangential speed ramps from rest to v at
a_t = min(MPC_ACC_HOR, sqrt(MPC_ACC_HOR_MAX^2 - (v^2/r)^2)), so the total acceleration
sqrt(a_t^2 + (v^2/r)^2) never exceeds MPC_ACC_HOR_MAX, and the speed never exceeds v.
The mode is reported as PX4 reports NAVIGATION_STATE_ORBIT: main mode POSCTL, sub mode
ORBIT (mavlink/px4.py), with ORBIT_EXECUTION_STATUS while it runs.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

from ..core.snapshot import Snapshot
from .profiles import Piece, Plan
from .types import ACCEPTED, DENIED, INFO, WARNING, Activity, CommandResult, FlightMode

M = FlightMode

#: PX4's FlightTaskOrbit ``_radius_min``; MC_ORBIT_RAD_MAX's default (FlightParams.orbit_radius_max_m)
ORBIT_RADIUS_MIN_M = 1.0
#: PX4's tangential speed when none was ever commanded
ORBIT_DEFAULT_SPEED_M_S = 1.0
#: the circle is sent as pieces this long, each exact at its start (position, velocity and
#: acceleration on the circle); the error at a piece's end is jerk * dt^3 / 6 = v^3/r^2 * dt^3/6
#: (2 m/s on 10 m: 1.3e-5 m)
CIRCLE_PIECE_US = 100_000
#: one plan covers at most this much of the circle; the next one continues where it ended
CIRCLE_HORIZON_US = 60_000_000


class OrbitYaw(enum.IntEnum):
    """ORBIT_YAW_BEHAVIOUR."""

    FRONT_TO_CENTER = 0
    INITIAL_HEADING = 1
    UNCONTROLLED = 2
    FRONT_TANGENT = 3
    RC_CONTROLLED = 4
    UNCHANGED = 5


@dataclass(frozen=True)
class Orbit:
    """The orbit being flown (ENU): centre, altitude, signed radius (+ clockwise), speed, yaw."""

    centre_enu_m: tuple[float, float]
    alt_m: float
    radius_m: float
    speed_m_s: float
    yaw: OrbitYaw
    initial_yaw_enu_rad: float
    approaching: bool = True

    @property
    def direction(self) -> float:
        """+1 counter-clockwise in ENU (the angle grows), -1 clockwise: PX4's positive radius."""
        return -1.0 if self.radius_m > 0 else 1.0

    def point(self, angle_rad: float) -> tuple[float, float, float]:
        r = abs(self.radius_m)
        cx, cy = self.centre_enu_m
        return (cx + r * math.cos(angle_rad), cy + r * math.sin(angle_rad), self.alt_m)

    def yaw_at(self, angle_rad: float, speed_m_s: float) -> tuple[float, float]:
        """(yaw, yaw rate) ENU at a point of the circle (PX4's generate_circle_yaw_setpoints)."""
        rate = self.direction * speed_m_s / abs(self.radius_m)
        if self.yaw is OrbitYaw.FRONT_TO_CENTER:
            return angle_rad + math.pi, rate
        if self.yaw is OrbitYaw.FRONT_TANGENT:
            return angle_rad + self.direction * math.pi / 2, rate
        return self.initial_yaw_enu_rad, 0.0


def tangential_acceleration(orbit: Orbit, acc_hor: float, acc_max: float) -> float:
    """a_t = min(MPC_ACC_HOR, sqrt(MPC_ACC_HOR_MAX^2 - (v^2/r)^2)) (module doc)."""
    centripetal = orbit.speed_m_s ** 2 / abs(orbit.radius_m)
    return max(0.05 * acc_hor, min(acc_hor, math.sqrt(max(0.0, acc_max * acc_max - centripetal * centripetal))))


def circle_pieces(t0_us: int, orbit: Orbit, angle0_rad: float, speed0_m_s: float, a_t: float,
                  horizon_us: int = CIRCLE_HORIZON_US) -> tuple[list[Piece], int, float]:
    """The circle from ``angle0_rad`` at ``speed0_m_s``, the speed ramping at ``a_t`` to the
    orbit's speed: arc length s(tau) = s0 + v0 tau + a_t tau^2 / 2 (then v tau), angle
    theta = theta0 + dir * s / r; each piece carries p = c + r (cos, sin) theta,
    v = dir * speed * (-sin, cos) theta and a = -(speed^2 / r)(cos, sin) theta + dir * a_t (-sin, cos) theta.
    Returns the pieces (yaw per piece, Orbit.yaw_at), the end time and the angle there."""
    r, d, v_goal = abs(orbit.radius_m), orbit.direction, orbit.speed_m_s
    pieces: list[Piece] = []
    s, v = 0.0, speed0_m_s
    dt = CIRCLE_PIECE_US * 1e-6
    t = t0_us
    while t - t0_us < horizon_us and len(pieces) < horizon_us // CIRCLE_PIECE_US + 1:
        acc_t = a_t if v < v_goal - 1e-9 else 0.0
        th = angle0_rad + d * s / r
        c, sn = math.cos(th), math.sin(th)
        p = orbit.point(th)
        vel = (-d * v * sn, d * v * c, 0.0)
        acc = (-(v * v / r) * c - d * acc_t * sn, -(v * v / r) * sn + d * acc_t * c, 0.0)
        yaw, rate = orbit.yaw_at(th, v)
        pieces.append(Piece(t, p, vel, acc, yaw, rate))
        step = dt if acc_t == 0.0 else min(dt, (v_goal - v) / acc_t)
        s += v * step + 0.5 * acc_t * step * step
        v = min(v_goal, v + acc_t * step)
        t += max(1, int(round(step * 1e6)))
    return pieces, t, angle0_rad + d * s / r


class OrbitMixin:
    """A part of :class:`~tiltrotor_sitl.flight.logic.FlightLogic` (a mixin: it uses the logic's state)."""

    _orbit: Orbit | None = None

    @property
    def orbit_status(self) -> Orbit | None:
        """The orbit ORBIT_EXECUTION_STATUS reports (None: not orbiting)."""
        return self._orbit if self.mode is M.ORBIT and self.armed else None

    def orbit(self, t_us: int, snap: Snapshot, radius_m: float, speed_m_s: float, yaw_behaviour: float,
              centre_enu_m: tuple[float, float], alt_m: float) -> CommandResult:
        """MAV_CMD_DO_ORBIT (module doc); NaN arguments keep the current value."""
        if not self.armed or self._on_ground:
            return CommandResult(DENIED, "Orbit denied: not flying", WARNING)
        prm = self.params
        cur = self._orbit if self.mode is M.ORBIT else None
        if math.isfinite(radius_m) and radius_m != 0.0:
            clockwise = radius_m > 0
            r = min(max(abs(radius_m), ORBIT_RADIUS_MIN_M), prm.orbit_radius_max_m)
        else:
            clockwise = cur.radius_m > 0 if cur else True
            r = abs(cur.radius_m) if cur else ORBIT_RADIUS_MIN_M
        v = abs(speed_m_s) if math.isfinite(speed_m_s) else (cur.speed_m_s if cur else ORBIT_DEFAULT_SPEED_M_S)
        if v >= prm.xy_vel_max_m_s or v * v >= prm.acc_hor_m_s2 * r:
            return CommandResult(DENIED, f"Orbit denied: {v:g} m/s on a {r:g} m radius needs v < MPC_XY_VEL_MAX "
                                         f"({prm.xy_vel_max_m_s:g}) and v^2/r < MPC_ACC_HOR ({prm.acc_hor_m_s2:g} m/s^2)",
                                 WARNING)
        yaw = cur.yaw if cur else OrbitYaw.FRONT_TO_CENTER
        if math.isfinite(yaw_behaviour):
            if yaw_behaviour not in tuple(OrbitYaw):
                return CommandResult(DENIED, f"Orbit denied: yaw behaviour {yaw_behaviour:g} is not an "
                                             f"ORBIT_YAW_BEHAVIOUR (0..5)", WARNING)
            if OrbitYaw(int(yaw_behaviour)) is not OrbitYaw.UNCHANGED:
                yaw = OrbitYaw(int(yaw_behaviour))
        here = snap.position_enu_m
        centre = tuple(centre_enu_m) if all(math.isfinite(c) for c in centre_enu_m) else \
            (cur.centre_enu_m if cur else (here[0], here[1]))
        alt = alt_m if math.isfinite(alt_m) else (cur.alt_m if cur else here[2])
        dx, dy = here[0] - centre[0], here[1] - centre[1]
        dist = math.hypot(*centre)
        ux, uy = (centre[0] / dist, centre[1] / dist) if dist > 1e-6 else (1.0, 0.0)
        reach = (ux * (dist + r), uy * (dist + r))  # the circle's point farthest from home
        for p in ((centre[0], centre[1], alt), (*reach, alt)):
            why = self.limits.target(p)
            if why:
                return CommandResult(DENIED, f"Orbit denied: {why}", WARNING)
        orbit = Orbit(centre, alt, r if clockwise else -r, v, yaw, snap.euler_rad[2])
        angle = math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-3 else snap.euler_rad[2]
        if self.mode is not M.ORBIT:
            self._say(INFO, f"Mode {M.ORBIT}")
        self.mode = M.ORBIT
        self.failsafe = ""
        self._orbit = orbit
        # PX4 approaches the circle perpendicularly again on every new command
        self._goto(t_us, snap, orbit.point(angle), Activity.ORBIT, yaw=orbit.yaw_at(angle, 0.0)[0]
                   if yaw is not OrbitYaw.INITIAL_HEADING else orbit.initial_yaw_enu_rad)
        return CommandResult(ACCEPTED)

    def _orbit_tick(self, t_us: int, snap: Snapshot) -> None:
        """At the end of the approach start the circle; at the end of a circle plan, continue it."""
        orbit, plan = self._orbit, self._plan
        if orbit is None or plan is None or t_us < plan.t_end_us:
            return
        prm = self.params
        a_t = tangential_acceleration(orbit, prm.acc_hor_m_s2, prm.acc_max_m_s2)
        last = plan.pieces[-1]
        cx, cy = orbit.centre_enu_m
        angle = math.atan2(last.p[1] - cy, last.p[0] - cx)
        speed0 = 0.0 if orbit.approaching else orbit.speed_m_s
        if orbit.approaching:
            self._orbit = orbit = replace(orbit, approaching=False)
        else:  # the last piece started on the circle: continue from where it ends
            angle += orbit.direction * orbit.speed_m_s * (plan.t_end_us - last.t_us) * 1e-6 / abs(orbit.radius_m)
        pieces, t_end, angle_end = circle_pieces(plan.t_end_us, orbit, angle, speed0, a_t)
        yaw, rate = orbit.yaw_at(angle, speed0)
        self._start_plan(t_us, Plan(pieces, t_end, yaw, orbit.point(angle_end)), Activity.ORBIT)
