"""Reference profiles: the constant-acceleration pieces the auto modes fly (ENU).

A profile is a list of :class:`Piece` (each one a segment p0 + v0 tau + a0 tau^2/2 of
core/events.py's SegmentReference, evaluated by ``SegmentReference.at``) that the flight logic
sends at each piece's start time.  Speeds, accelerations and (on lines) jerks are PX4's MPC_*
limits, so the FL controller is never handed a position step.  The brake and the velocity ramp
are constant-acceleration pieces (their acceleration steps once at each end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.events import SegmentReference
from ..core.snapshot import Snapshot
from .params import FlightParams

ZERO3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Piece:
    t_us: int
    p: tuple[float, float, float]
    v: tuple[float, float, float]
    a: tuple[float, float, float]
    #: this piece's own yaw and yaw rate (ENU; None: the plan's, Plan.reference), e.g. an orbit's
    yaw_rad: float | None = None
    yaw_rate_rad_s: float = 0.0

    def at(self, t_us: int):
        """(position, velocity) of this piece at ``t_us`` (the segment polynomial, core/events.py)."""
        p, v, _ = SegmentReference(self.p, self.v, self.a, t0_us=self.t_us).at(t_us)
        return p, v

    def reference(self, yaw_enu_rad: float, yaw_rate_rad_s: float = 0.0) -> SegmentReference:
        return SegmentReference(self.p, self.v, self.a, yaw_enu_rad, yaw_rate_rad_s, self.t_us)


#: a jerk phase of a line is sent as pieces this long (the kernel's segment is quadratic,
#: core/events.py, so a constant jerk is flown as an acceleration that steps by J * dt)
JERK_PIECE_US = 20_000


def _scurve_phases(dist: float, v: float, a: float, j: float) -> list[tuple[float, float]]:
    """The rest-to-rest jerk-limited ("S-curve", PX4's VelocitySmoothing for auto) phases over
    ``dist``: (duration s, jerk) for jerk-up, constant acceleration, jerk-down, cruise and the
    mirror image.  With T_j = min(a/J, sqrt(v/J)) (the acceleration reached is a' = J T_j) and
    T_a = v/a' - T_j, the acceleration phase lasts 2 T_j + T_a and covers v (2 T_j + T_a) / 2
    (docs/model.md §8).  When two of them exceed ``dist`` the peak speed is the
    root of v^2 + (a^2/J) v - a dist = 0 (a reached), or v = (dist sqrt(J) / 2)^(2/3) (it is not)."""
    def accel(v_peak: float) -> tuple[float, float]:
        tj = min(a / j, math.sqrt(v_peak / j))
        return tj, max(0.0, v_peak / (j * tj) - tj)
    tj, ta = accel(v)
    if v * (2.0 * tj + ta) > dist:
        v1 = 0.5 * (-(a * a / j) + math.sqrt((a * a / j) ** 2 + 4.0 * a * dist))
        v = v1 if v1 >= a * a / j else (0.5 * dist * math.sqrt(j)) ** (2.0 / 3.0)
        tj, ta = accel(v)
    cruise = max(0.0, (dist - v * (2.0 * tj + ta)) / v)
    return [(tj, j), (ta, 0.0), (tj, -j), (cruise, 0.0), (tj, -j), (ta, 0.0), (tj, j)]


def line_profile(t0_us: int, p0, p1, v_hor: float, v_up: float, v_down: float,
                 a_hor: float, a_up: float, a_down: float, jerk: float = math.inf) -> tuple[list[Piece], int]:
    """Rest-to-rest straight line p0 -> p1, speed, acceleration and jerk limited: the one
    profile every auto and offboard position target is flown with.

    The speed and acceleration along the line are the largest that keep the horizontal and
    vertical components within their limits (MPC_XY_* / MPC_Z_*, MPC_ACC_*); the jerk along
    the line is at most ``jerk`` (MPC_JERK_AUTO for the auto modes, MPC_JERK_MAX offboard), so
    the phases are PX4's S-curve (:func:`_scurve_phases`); ``jerk`` infinite gives the old
    trapezoid.  A jerk phase is sent as JERK_PIECE_US pieces, each exact on the S-curve at its
    start (s, v from the cubic) and carrying the phase's mean acceleration over it, so the
    piece-to-piece acceleration change is J * dt and no acceleration exceeds the limit.
    Returns the pieces and the arrival time."""
    p0 = np.asarray(p0, float)
    d_vec = np.asarray(p1, float) - p0
    dist = float(np.linalg.norm(d_vec))
    if dist < 1e-6:
        return [Piece(t0_us, tuple(p1), ZERO3, ZERO3)], t0_us
    u = d_vec / dist
    uh = math.hypot(u[0], u[1])
    uz = u[2]
    vz_lim = v_up if uz > 0 else v_down
    az_lim = a_up if uz > 0 else a_down
    s_max = min(v_hor / uh if uh > 1e-9 else math.inf, vz_lim / abs(uz) if abs(uz) > 1e-9 else math.inf)
    acc = min(a_hor / uh if uh > 1e-9 else math.inf, az_lim / abs(uz) if abs(uz) > 1e-9 else math.inf)
    jerk = jerk if math.isfinite(jerk) and jerk > 0 else 1e9  # "unlimited": T_j of nanoseconds
    pieces: list[Piece] = []
    s = v = a_now = 0.0  # along the line: distance, speed, acceleration at t_s
    t_s = 0.0
    for dur, j in _scurve_phases(dist, s_max, acc, jerk):
        n = 1 if j == 0.0 else max(1, math.ceil(dur * 1e6 / JERK_PIECE_US - 1e-9))
        h = dur / n
        for _ in range(n):
            t_us = t0_us + int(round(t_s * 1e6))
            piece = Piece(t_us, tuple(float(c) for c in p0 + s * u), tuple(float(c) for c in v * u),
                          tuple(float(c) for c in (a_now + 0.5 * j * h) * u))
            if pieces and pieces[-1].t_us == t_us:
                pieces[-1] = piece  # a sub-microsecond phase: the later piece replaces it
            elif dur > 0.0:
                pieces.append(piece)
            s += v * h + 0.5 * a_now * h * h + j * h ** 3 / 6.0
            v += a_now * h + 0.5 * j * h * h
            a_now += j * h
            t_s += h
    t_end = t0_us + int(round(t_s * 1e6))
    pieces.append(Piece(t_end, tuple(float(x) for x in p1), ZERO3, ZERO3))
    return pieces, t_end


def brake_profile(t0_us: int, p0, v0, a_hor: float, a_vert: float) -> tuple[list[Piece], int]:
    """Decelerate from velocity v0 to rest along v0 (PX4's braking when a hold starts)."""
    v0 = np.asarray(v0, float)
    speed = float(np.linalg.norm(v0))
    if speed < 0.05:
        return [Piece(t0_us, tuple(float(x) for x in p0), ZERO3, ZERO3)], t0_us
    u = v0 / speed
    uh = math.hypot(u[0], u[1])
    acc = min(a_hor / uh if uh > 1e-9 else math.inf, a_vert / abs(u[2]) if abs(u[2]) > 1e-9 else math.inf)
    t_b = speed / acc
    first = Piece(t0_us, tuple(float(x) for x in p0), tuple(v0), tuple(-acc * u))
    t_end = t0_us + int(round(t_b * 1e6))
    p, _ = first.at(t_end)
    return [first, Piece(t_end, p, ZERO3, ZERO3)], t_end


@dataclass
class Plan:
    """A position profile plus a constant yaw target (ENU), with the time it arrives."""

    pieces: list[Piece]
    t_end_us: int
    yaw_enu_rad: float
    target_enu_m: tuple[float, float, float]
    next_index: int = 0
    #: a yaw that turns at this rate from ``yaw_enu_rad`` at ``yaw_t0_us`` (a velocity ramp's yaw rate)
    yaw_rate_rad_s: float = 0.0
    yaw_t0_us: int = 0

    def reference(self, piece: Piece) -> SegmentReference:
        """The reference a piece of this plan is flown with (its yaw, turning at the plan's rate),
        or the piece's own yaw when it has one."""
        if piece.yaw_rad is not None:
            return piece.reference(piece.yaw_rad, piece.yaw_rate_rad_s)
        yaw = self.yaw_enu_rad + self.yaw_rate_rad_s * (piece.t_us - self.yaw_t0_us) * 1e-6
        return piece.reference(yaw, self.yaw_rate_rad_s)

    def due(self, t_us: int) -> Piece | None:
        """Pass every piece that has started by ``t_us``; the last of them, unless it is a
        zero-length piece that a later started piece replaces (None: nothing new)."""
        latest = None
        while self.next_index < len(self.pieces) and self.pieces[self.next_index].t_us <= t_us:
            latest = self.pieces[self.next_index]
            self.next_index += 1
        return latest


# ---------------------------------------------------------------- the plans the modes fly
def rest_point(ref: SegmentReference, plan: Plan | None, t_us: int, here_enu_m, within_m: float = 2.0):
    """The reference position if the reference is at rest near the vehicle (a reached target),
    else None.  Plans then start from it, so legs chain without re-capturing the lag."""
    if any(c != 0.0 for c in (*ref.velocity_enu_m_s, *ref.acceleration_enu_m_s2)) or ref.yaw_rate_rad_s != 0.0:
        return None
    if plan is not None and t_us < plan.t_end_us:
        return None
    p = ref.position_enu_m
    if sum((p[k] - here_enu_m[k]) ** 2 for k in range(3)) > within_m * within_m:
        return None
    return p


def goto_plan(t_us: int, snap: Snapshot, rest, target, prm: FlightParams, speed_m_s: float,
              yaw_enu_rad: float | None = None, vertical_speed: tuple[float, float] | None = None,
              jerk_m_s3: float | None = None) -> Plan:
    """Brake if moving (unless starting from a ``rest`` point), then a straight line to ``target``
    (jerk-limited at ``jerk_m_s3``, MPC_JERK_AUTO unless given)."""
    pos = snap.position_enu_m
    vel = snap.velocity_enu_m_s
    pieces: list[Piece] = []
    t0 = t_us
    start = pos
    if rest is not None:
        start = rest
    elif math.sqrt(sum(v * v for v in vel)) > 0.3:
        pieces, t0 = brake_profile(t_us, pos, vel, prm.acc_hor_m_s2, prm.acc_down_m_s2)
        start = pieces[-1].p
        pieces = pieces[:-1]
    up, down = vertical_speed or (prm.auto_up_speed_m_s, prm.auto_down_speed_m_s)
    line, t_end = line_profile(t0, start, target, speed_m_s, up, down, prm.acc_hor_m_s2, prm.acc_up_m_s2,
                               prm.acc_down_m_s2, prm.jerk_auto_m_s3 if jerk_m_s3 is None else jerk_m_s3)
    return Plan(pieces + line, t_end, snap.euler_rad[2] if yaw_enu_rad is None else yaw_enu_rad,
                tuple(float(x) for x in target))


def brake_plan(t_us: int, snap: Snapshot, prm: FlightParams) -> Plan:
    """PX4's Hold: brake from the vehicle's state and stay where it stops."""
    pieces, t_end = brake_profile(t_us, snap.position_enu_m, snap.velocity_enu_m_s, prm.acc_hor_m_s2,
                                  prm.acc_down_m_s2)
    return Plan(pieces, t_end, snap.euler_rad[2], pieces[-1].p)


def land_plan(t_us: int, snap: Snapshot, rest, prm: FlightParams) -> Plan:
    """Descend at MPC_LAND_SPEED from the reached target (``rest``) or, braking first, from
    where the vehicle is; the descent continues below the ground: touchdown ends it."""
    if rest is not None:  # descend from the reached target, not from where the lag left the vehicle
        pieces, t0 = [Piece(t_us, rest, ZERO3, ZERO3)], t_us
    else:
        pieces, t0 = brake_profile(t_us, snap.position_enu_m, snap.velocity_enu_m_s, prm.acc_hor_m_s2,
                                   prm.acc_down_m_s2)
    p = pieces[-1].p
    pieces[-1] = Piece(t0, p, (0.0, 0.0, -prm.land_speed_m_s), ZERO3)
    return Plan(pieces, t0 + int(1e6 * (p[2] + 1.0) / prm.land_speed_m_s), snap.euler_rad[2], (p[0], p[1], 0.0))


#: an offboard position target at most this high is a landing: the last metre is flown at
#: MPC_LAND_SPEED (README "Offboard and auto limits") [ours: PX4's offboard does not slow down]
OFFBOARD_GROUND_M = 0.3
#: the landing descent at MPC_LAND_SPEED starts this high (or where the vehicle is, if lower)
LAND_SLOW_ALT_M = 1.0


def offboard_plan(t_us: int, snap: Snapshot, rest, target, yaw_enu_rad: float, prm: FlightParams) -> Plan:
    """A position-only offboard setpoint flown as PX4's position controller flies it: brake if
    moving, then a straight line within MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN, MPC_ACC_HOR /
    MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX and MPC_JERK_MAX (the same line_profile the auto modes fly).  A target on
    the ground ends in a descent at MPC_LAND_SPEED from LAND_SLOW_ALT_M, so the touchdown is a
    landing, not an impact."""
    x, y, z = (float(c) for c in target)
    landing = z <= OFFBOARD_GROUND_M
    line_z = max(0.0, min(snap.position_enu_m[2], LAND_SLOW_ALT_M)) if landing else z
    plan = goto_plan(t_us, snap, rest, (x, y, line_z), prm, prm.xy_vel_max_m_s, yaw_enu_rad,
                     (prm.z_vel_max_up_m_s, prm.z_vel_max_down_m_s), prm.jerk_max_m_s3)
    plan.target_enu_m = (x, y, z)
    if landing:
        last = plan.pieces[-1]
        plan.pieces[-1] = Piece(last.t_us, last.p, (0.0, 0.0, -prm.land_speed_m_s), ZERO3)
        plan.t_end_us = last.t_us + int(1e6 * (last.p[2] + 1.0) / prm.land_speed_m_s)
    return plan



def velocity_ramp_plan(t_us: int, v_from, ref: SegmentReference, prm: FlightParams) -> Plan:
    """A velocity setpoint (``ref``: the reference offboard.py made of it, from ``t_us``) reached
    from the velocity flown until now (``v_from``) within MPC_ACC_HOR horizontally and
    MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX vertically, along the change: a ramp, then ``ref``'s
    velocity held, instead of a velocity step."""
    p0 = np.asarray(ref.position_enu_m, float)
    v0 = np.asarray(v_from, float)
    dv = np.asarray(ref.velocity_enu_m_s, float) - v0
    size = float(np.linalg.norm(dv))
    plan = Plan([], t_us, ref.yaw_rad, tuple(float(c) for c in p0), yaw_rate_rad_s=ref.yaw_rate_rad_s,
                yaw_t0_us=ref.t0_us)
    if size < 1e-6:
        plan.pieces = [Piece(t_us, tuple(p0), ref.velocity_enu_m_s, ref.acceleration_enu_m_s2)]
        return plan
    u = dv / size
    uh = math.hypot(u[0], u[1])
    az = prm.acc_up_m_s2 if u[2] > 0 else prm.acc_down_m_s2
    acc = min(prm.acc_hor_m_s2 / uh if uh > 1e-9 else math.inf, az / abs(u[2]) if abs(u[2]) > 1e-9 else math.inf)
    ramp = Piece(t_us, tuple(float(c) for c in p0), tuple(float(c) for c in v0), tuple(float(c) for c in acc * u))
    t1 = t_us + max(1, int(round(size / acc * 1e6)))
    p1, _ = ramp.at(t1)
    plan.pieces = [ramp, Piece(t1, p1, ref.velocity_enu_m_s, ref.acceleration_enu_m_s2)]
    plan.t_end_us = t1
    return plan
