"""Reference profiles: the constant-acceleration pieces the auto modes fly (ENU).

A profile is a list of :class:`Piece` (each one a segment p0 + v0 tau + a0 tau^2/2 of
core/sim.py's SegmentReference, evaluated by ``SegmentReference.at``) that the flight logic
sends at each piece's start time.  Speeds and accelerations are PX4's MPC_* limits, so the
FL controller is never handed a position step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.sim import SegmentReference

ZERO3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Piece:
    t_us: int
    p: tuple[float, float, float]
    v: tuple[float, float, float]
    a: tuple[float, float, float]

    def at(self, t_us: int):
        """(position, velocity) of this piece at ``t_us`` (the segment polynomial, sim.py)."""
        p, v, _ = SegmentReference(self.p, self.v, self.a, t0_us=self.t_us).at(t_us)
        return p, v

    def reference(self, yaw_enu_rad: float) -> SegmentReference:
        return SegmentReference(self.p, self.v, self.a, yaw_enu_rad, 0.0, self.t_us)


def line_profile(t0_us: int, p0, p1, v_hor: float, v_up: float, v_down: float,
                 a_hor: float, a_up: float, a_down: float) -> tuple[list[Piece], int]:
    """Rest-to-rest straight line p0 -> p1 with a trapezoidal (or triangular) speed profile.

    The speed and acceleration along the line are the largest that keep the horizontal and
    vertical components within their limits.  Returns the pieces and the arrival time."""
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
    t_acc = s_max / acc
    d_acc = 0.5 * acc * t_acc * t_acc
    if 2.0 * d_acc > dist:  # triangle
        s_max = math.sqrt(acc * dist)
        t_acc = s_max / acc
        d_acc = 0.5 * dist
    t_cruise = (dist - 2.0 * d_acc) / s_max
    pieces = []
    t = t0_us
    pieces.append(Piece(t, tuple(p0), ZERO3, tuple(acc * u)))
    t1 = t + int(round(t_acc * 1e6))
    p, v = pieces[-1].at(t1)
    if t_cruise > 1e-6:
        pieces.append(Piece(t1, p, tuple(s_max * u), ZERO3))
        t1 = t1 + int(round(t_cruise * 1e6))
        p, v = pieces[-1].at(t1)
    pieces.append(Piece(t1, p, v, tuple(-acc * u)))
    t_end = t1 + int(round(t_acc * 1e6))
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

    def due(self, t_us: int) -> Piece | None:
        """Pass every piece that has started by ``t_us``; the last of them, unless it is a
        zero-length piece that a later started piece replaces (None: nothing new)."""
        latest = None
        while self.next_index < len(self.pieces) and self.pieces[self.next_index].t_us <= t_us:
            latest = self.pieces[self.next_index]
            self.next_index += 1
        return latest
