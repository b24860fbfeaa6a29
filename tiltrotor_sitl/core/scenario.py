"""The paper's scenario as data: its circle, its lap, and the references a headless run flies.

``simulate`` and ``sweep`` both name a reference by :class:`ReferenceKind` and build it here,
so that "circle" means eqs. (5)-(7) with r = 5 m, omega = 0.1 rad/s to both (docs/model.md §6).
"""

from __future__ import annotations

import enum
import math

from .events import CircleReference, Reference, SegmentReference

PAPER_OMEGA_RAD_S = 0.1
PAPER_RADIUS_M = 5.0
#: one lap of the paper's circle; the "last lap" of a non-periodic reference is its last 2 pi / 0.1 s too
LAP_S = 2 * math.pi / PAPER_OMEGA_RAD_S
#: two laps, so that the last lap is a full lap after the transient
DEFAULT_DURATION_S = 2 * LAP_S
LINE_SPEED_M_S = 0.5


class ReferenceKind(enum.Enum):
    CIRCLE = "circle"   # paper eqs. 5-7
    HOVER = "hover"     # hold the origin
    LINE = "line"       # +x at LINE_SPEED_M_S from the origin


def reference_of(kind: ReferenceKind) -> Reference:
    if kind is ReferenceKind.CIRCLE:
        return CircleReference(PAPER_RADIUS_M, PAPER_OMEGA_RAD_S)
    if kind is ReferenceKind.HOVER:
        return SegmentReference()
    return SegmentReference(velocity_enu_m_s=(LINE_SPEED_M_S, 0.0, 0.0))
