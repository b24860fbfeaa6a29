"""The reference and plan plumbing of the flight logic: who owns the current plan and the held
SegmentReference, and the primitives every mode flies (go to, hold, land, idle on the ground).

The plan is sent piece by piece as ``SetReference`` events at each piece's start time
(module doc of flight/logic.py)."""

from __future__ import annotations

from ..core.events import SegmentReference, SetReference
from ..core.snapshot import Snapshot
from .profiles import Plan, brake_plan, goto_plan, land_plan, rest_point
from .types import Activity

#: armed on the ground, the reference sits this far below the ground (module doc of flight/logic.py)
GROUND_PUSH_M = 0.25


class ReferenceMixin:
    """A part of :class:`~tiltrotor_sitl.flight.logic.FlightLogic` (a mixin: it uses the logic's state)."""

    # ---------------------------------------------------------------- reference plumbing
    def _set_ref(self, ref: SegmentReference) -> None:
        self._ref = ref
        self._events.append(SetReference(ref))

    def _start_plan(self, t_us: int, plan: Plan, activity: Activity) -> None:
        self._plan = plan
        self._activity = activity
        self._advance_plan(t_us)

    def _advance_plan(self, t_us: int) -> None:
        plan = self._plan
        if plan is None:
            return
        piece = plan.due(t_us)
        if piece is not None:
            self._set_ref(plan.reference(piece))

    def _rest_point(self, t_us: int, snap: Snapshot):
        return rest_point(self._ref, self._plan, t_us, snap.position_enu_m)

    def _ground_idle(self, snap: Snapshot) -> None:
        x, y, _ = snap.position_enu_m
        self._plan = None
        self._activity = Activity.GROUND if self.armed else Activity.IDLE
        self._set_ref(SegmentReference((x, y, -GROUND_PUSH_M), yaw_rad=snap.euler_rad[2], t0_us=snap.t_us))

    def _goto(self, t_us: int, snap: Snapshot, target, activity: Activity, speed: float | None = None,
              yaw: float | None = None, vertical_speed: tuple[float, float] | None = None) -> Plan:
        """Brake if moving, then a straight line to ``target`` (ENU)."""
        plan = goto_plan(t_us, snap, self._rest_point(t_us, snap), target, self.params, speed or self.cruise_speed_m_s,
                         yaw, vertical_speed)
        self._start_plan(t_us, plan, activity)
        return plan

    def _hold(self, t_us: int, snap: Snapshot) -> None:
        """Hold: keep a reference that is already at rest (e.g. a takeoff's target), otherwise
        brake from the vehicle's state and hold where it stops (PX4's Hold)."""
        if not self.armed or self._on_ground:
            self._ground_idle(snap)
        elif self._rest_point(t_us, snap) is not None:
            self._plan = None
            self._activity = Activity.HOLD
        else:
            self._start_plan(t_us, brake_plan(t_us, snap, self.params), Activity.HOLD)

    def _land(self, t_us: int, snap: Snapshot) -> None:
        """Descend at MPC_LAND_SPEED from where the vehicle is (after braking)."""
        if self._on_ground:
            self._ground_idle(snap)
        else:
            self._start_plan(t_us, land_plan(t_us, snap, self._rest_point(t_us, snap), self.params), Activity.LAND)

    def _near(self, snap: Snapshot, target, radius_m: float | None = None) -> bool:
        radius = self.params.acceptance_radius_m if radius_m is None else radius_m
        d2 = sum((snap.position_enu_m[k] - target[k]) ** 2 for k in range(3))
        return d2 <= radius * radius
