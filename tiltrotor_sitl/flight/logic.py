"""The flight logic: PX4-style modes that turn commands and setpoints into core events.

Pure: no sockets, no clocks, no printing.  Every method takes the simulation time
``t_us`` and the latest :class:`~tiltrotor_sitl.core.snapshot.Snapshot`; the logic answers with a
:class:`CommandResult` and queues core events (``SetReference``, ``Arm`` ...) and
operator messages, which the service drains with :meth:`FlightLogic.drain`.

How the vehicle is driven (the gait always stays onboard; setpoints choose *where*):

* **Everything is a SegmentReference.**  A mode produces a piecewise profile of
  constant-acceleration pieces p(t) = p0 + v0 tau + a0 tau^2/2 (the core's held
  reference, core/events.py) and the logic sends each piece at its start time; the service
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
  field (offboard.py; type_mask semantics are resolved in mavlink/setpoints.py).  PX4's rules: any valid setpoint is
  proof of life in any mode; OFFBOARD needs one within COM_OF_LOSS_T; losing the stream
  for COM_OF_LOSS_T holds (failsafe), and COM_FAIL_ACT_T later lands.
* **Pre-arm checks** are real: a gait that the sign-fixed saturation cannot hover
  (red gaits) is refused unless forced, OFFBOARD needs a live setpoint stream, MISSION
  needs a mission, and LAND/RTL are not armable.

The parts: limits.py (limits and geofence, "" or the reason), offboard.py (setpoint ->
reference), missions.py (the sequencer: what to fly next), profiles.py (the pieces),
types.py (modes, states, results).  FlightLogic's own methods are split by job into
mixins: reference.py, maneuvers.py, arming.py, offboard_mode.py, failsafe.py.  This class
owns the state, switches the modes, runs the clock and flies their decisions.

Frames: the core is ENU, and so is everything here; the MAVLink codec resolves every
MAVLink frame (NED, body, global) before a value reaches the flight logic.
"""

from __future__ import annotations

from ..core.events import Event, SegmentReference
from ..core.snapshot import Snapshot
from . import missions as seq
from .arming import ArmingMixin
from .failsafe import FailsafeMixin
from .land_detector import LandDetector
from .limits import Limits
from .maneuvers import ManeuversMixin
from .geofence import Fence, GeofenceMixin
from .manual import ManualMixin
from .missions import Mission
from .offboard_mode import OffboardMixin
from .orbit import OrbitMixin
from .params import FlightParams
from .profiles import OFFBOARD_GROUND_M, Plan
from .reference import GROUND_PUSH_M, ReferenceMixin
from .types import (ACCEPTED, CRITICAL, DENIED, FAILED, INFO, MODES, WARNING, Activity, CommandResult, FlightMode,
                    LandedState, MissionItem, MissionState, RtlStage, Setpoint)

__all__ = ["ACCEPTED", "DENIED", "GROUND_PUSH_M", "CommandResult", "FlightLogic"]  # what the edges import from here

M = FlightMode


class FlightLogic(ReferenceMixin, ManeuversMixin, ArmingMixin, OffboardMixin, FailsafeMixin, GeofenceMixin,
                  OrbitMixin, ManualMixin):
    """The mode state machine of one vehicle (see the module doc).  Its parts by job are the
    mixins: reference.py (the plan and the held reference), maneuvers.py (takeoff, land, RTL,
    reposition), arming.py (pre-arm checks, arm, disarm), offboard_mode.py (setpoints),
    failsafe.py (setpoint loss, decoupling margin), orbit.py (MAV_CMD_DO_ORBIT), manual.py
    (MANUAL_CONTROL sticks, RC loss); this class owns the state, the modes and the clock."""

    def __init__(self, params: FlightParams | None = None, *, home_yaw_enu_rad: float = 0.0,
                 gait_predicts_saturation: bool = False, gait_name: str = ""):
        self.params = params or FlightParams()
        self.limits = Limits(self.params)
        self.mode = M.AUTO_LOITER  # PX4 boots in Hold
        self.armed = False
        self.failsafe = ""
        self.home_yaw_enu_rad = home_yaw_enu_rad
        self.gait_predicts_saturation = gait_predicts_saturation
        self.gait_name = gait_name
        self.mission = Mission()
        #: the uploaded geofence zones and rally points (flight/geofence.py), and the breach being acted on
        self.fence = Fence()
        self.rally_points_enu_m: tuple[tuple[float, float, float], ...] = ()
        self._gf_breached = ""
        self._rtl_rally: int | None = None  # the rally point an RTL flies to (None: home)
        self.cruise_speed_m_s = self.params.cruise_speed_m_s
        self._events: list[Event] = []
        self._texts: list[tuple[int, str]] = []
        self._reached: list[int] = []
        self._plan: Plan | None = None
        self._activity = Activity.IDLE
        self.land_detector = LandDetector()
        self._last_setpoint_us: int | None = None
        self._setpoint: Setpoint | None = None
        #: the position-only offboard target (ENU + yaw) being flown as a plan (None: none)
        self._offboard_target: tuple[float, float, float, float] | None = None
        #: why the last touchdown was a crash ("" none); the service respawns (take_crash)
        self._crash = ""
        self._ref: SegmentReference = SegmentReference((0.0, 0.0, -GROUND_PUSH_M), yaw_rad=home_yaw_enu_rad)
        self._offboard_loss_at_us: int | None = None
        self._failsafe_action_at_us: int | None = None
        self._takeoff_target_m: float | None = None
        self._det_warned = False
        self._rtl_stage = RtlStage.CLIMB

    # ---------------------------------------------------------------- outputs
    def drain(self) -> tuple[list[Event], list[tuple[int, str]], list[int]]:
        ev, tx, rc = self._events, self._texts, self._reached
        self._events, self._texts, self._reached = [], [], []
        return ev, tx, rc

    def _say(self, severity: int, text: str) -> None:
        self._texts.append((severity, text))

    @property
    def mission_changed(self) -> bool:
        return self.mission.changed

    @mission_changed.setter
    def mission_changed(self, value: bool) -> None:
        self.mission.changed = value

    @property
    def landed_state(self) -> LandedState:
        if self._on_ground:
            return LandedState.ON_GROUND
        if not self.armed:
            return LandedState.IN_AIR
        if self._activity is Activity.TAKEOFF:
            return LandedState.TAKEOFF
        if self._activity is Activity.LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def reference(self) -> SegmentReference:
        return self._ref

    @property
    def _on_ground(self) -> bool:
        return self.land_detector.on_ground

    # reference plumbing (reference.py), manoeuvres (maneuvers.py), arming (arming.py),
    # offboard setpoints (offboard_mode.py) and failsafes (failsafe.py) are the mixins above

    # ---------------------------------------------------------------- modes
    def set_mode(self, t_us: int, snap: Snapshot, mode: str) -> CommandResult:
        if mode not in MODES:
            return CommandResult(DENIED, f"Mode {mode} is not supported by this vehicle", WARNING)
        mode = M(mode)
        if mode is self.mode and not self.failsafe:
            return CommandResult(ACCEPTED)
        if mode is M.OFFBOARD and not self._offboard_signal(t_us):
            return CommandResult(DENIED, "Switching to OFFBOARD is not possible: no offboard setpoint stream "
                                         f"(send setpoints first; lost after COM_OF_LOSS_T = "
                                         f"{self.params.offboard_loss_timeout_s:g} s)", WARNING)
        if mode is M.AUTO_MISSION and not self.mission.items:
            return CommandResult(DENIED, "Switching to AUTO.MISSION is not possible: no mission loaded", WARNING)
        if mode is M.ORBIT:
            return CommandResult(DENIED, "ORBIT is entered with MAV_CMD_DO_ORBIT (it needs a centre and radius)",
                                 WARNING)
        if mode.needs_manual_control and not self.manual_signal(t_us):
            return CommandResult(DENIED, f"Switching to {mode} is not possible: no manual control input "
                                         f"(send MANUAL_CONTROL first; lost after COM_RC_LOSS_T = "
                                         f"{self.params.rc_loss_timeout_s:g} s)", WARNING)
        if mode is M.AUTO_RTL and self.armed and self._on_ground:
            return CommandResult(DENIED, "RTL denied: landed", WARNING)
        why = self._enter_mode(t_us, snap, mode)
        if why:  # only a mission start can fail here: hold where the vehicle is (PX4's Hold), armed as it was
            self._enter_mode(t_us, snap, M.AUTO_LOITER)
            return CommandResult(FAILED, f"Mission start failed: {why}; holding in AUTO.LOITER", CRITICAL)
        return CommandResult(ACCEPTED)

    def _enter_mode(self, t_us: int, snap: Snapshot, mode: FlightMode, announce: bool = True) -> str:
        """Switch to ``mode`` and start what it does when armed; the reason when it could not
        start (a mission only: see :meth:`_mission_begin`), else ""."""
        old = self.mode
        self.mode = mode
        self.failsafe = ""
        self._offboard_loss_at_us = None
        self._failsafe_action_at_us = None
        self._offboard_target = None  # a mode change re-plans the offboard target from the vehicle
        if announce and old is not mode:
            self._say(INFO, f"Mode {mode}")
        if not self.armed:
            self._plan = None
            return ""
        if mode in (M.AUTO_LOITER, M.POSCTL, M.ALTCTL):
            self._hold(t_us, snap)
            if mode.needs_manual_control and self._sticks is not None:
                self._fly_sticks(t_us, snap, self._sticks)
        elif mode is M.AUTO_LAND:
            self._land(t_us, snap)
        elif mode is M.AUTO_RTL:
            self._rtl(t_us, snap)
        elif mode is M.AUTO_TAKEOFF:
            self._start_takeoff(t_us, snap)
        elif mode is M.AUTO_MISSION:
            return self._mission_begin(t_us, snap)
        elif mode is M.OFFBOARD:
            if self._setpoint is not None:
                self._apply_setpoint(t_us, snap, self._setpoint)
        return ""
    # ---------------------------------------------------------------- missions: fly the sequencer's steps
    def set_mission(self, items: list[MissionItem]) -> None:
        self.mission = Mission(items=list(items))
        if self.mode is M.AUTO_MISSION and self.armed:
            self._say(WARNING, "Mission replaced while flying it: holding")
            self.mode = M.AUTO_LOITER
            self._plan = None
            self._activity = Activity.HOLD_PENDING

    def set_mission_current(self, t_us: int, snap: Snapshot, seq_: int) -> CommandResult:
        """MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT, DO_LAND_START: the next item to fly.  While
        the mission is flown it flies that item now, as PX4."""
        res = self.mission.set_current(seq_)
        if res.ok and self.mode is M.AUTO_MISSION and self.armed:
            why = self._mission_begin(t_us, snap)
            if why:
                self._enter_mode(t_us, snap, M.AUTO_LOITER)
                return CommandResult(FAILED, f"Mission item {seq_} failed: {why}; holding in AUTO.LOITER", CRITICAL)
        return res

    @property
    def mission_state(self) -> int:
        """MISSION_STATE: 1 no mission, 2 not started, 3 active, 4 paused, 5 complete."""
        return self.mission.mavlink_state(self.mode is M.AUTO_MISSION and self.armed)

    def _mission_begin(self, t_us: int, snap: Snapshot) -> str:
        """Start (or resume) the mission; "" when it started, else why not.

        A mission that cannot start must not leave the vehicle armed in a mission it does
        not fly (README "Hardening report" class 9: it was left in AUTO.MISSION, stuck at item 328).  Uploads are
        validated (missions.resolve) and items are passed in a bounded loop, so nothing is
        known to raise here; the guard is what keeps the state sane if something does.  The
        callers decide the state: arming disarms again (the mode stays), a mode switch holds."""
        m = self.mission
        try:
            self._fly_steps(t_us, snap, m.begin(self._on_ground, snap.position_enu_m, self.params.takeoff_alt_m))
        except Exception as exc:  # noqa: BLE001 - a core invariant: no input raises out of the logic
            m.state = MissionState.IDLE
            self._plan = None
            return f"item {m.current}: {type(exc).__name__}: {exc}"[:160]
        return ""

    def _fly_steps(self, t_us: int, snap: Snapshot, steps: list[seq.Step]) -> None:
        """Carry out the sequencer's decisions, in order."""
        for step in steps:
            if isinstance(step, seq.Reached):
                self._reached.append(step.seq)
            elif isinstance(step, seq.Say):
                self._say(step.severity, step.text)
            elif isinstance(step, seq.ChangeSpeed):
                self.change_speed(step.speed_m_s)  # a speed beyond MPC_XY_VEL_MAX is ignored, as before
            elif isinstance(step, seq.TakeOff):
                self._takeoff_target_m = step.alt_m
                self._start_takeoff(t_us, snap, announce=step.implicit)
            elif isinstance(step, seq.FlyTo):
                self._goto(t_us, snap, step.target_enu_m, Activity.GOTO, yaw=step.yaw_enu_rad)
            elif isinstance(step, seq.Land):
                self._land(t_us, snap)
            elif isinstance(step, seq.ReturnHome):
                self._enter_mode(t_us, snap, M.AUTO_RTL)
            elif isinstance(step, seq.Hold):
                self._hold(t_us, snap)
            else:  # pragma: no cover - a new step kind must be flown here
                raise TypeError(f"unknown mission step {step!r}")

    def _mission_tick(self, t_us: int, snap: Snapshot) -> None:
        m = self.mission
        if not m.active:
            return
        plan = self._plan
        arrived = plan is not None and t_us >= plan.t_end_us and \
            self._near(snap, plan.target_enu_m, m.acceptance_radius_m(self.params.acceptance_radius_m))
        self._fly_steps(t_us, snap, m.tick(t_us, arrived, self._on_ground, snap.position_enu_m,
                                           self.params.takeoff_alt_m))

    # ---------------------------------------------------------------- parameters, crash
    def set_params(self, params: FlightParams) -> None:
        if params.cruise_speed_m_s != self.params.cruise_speed_m_s:
            self.cruise_speed_m_s = params.cruise_speed_m_s
        self.params = params
        self.limits = Limits(params, self.fence)

    def reset(self, snap: Snapshot) -> None:
        """After a crash the service respawns the vehicle landed and disarmed at home."""
        self.armed = False
        self.mode = M.AUTO_LOITER
        self.failsafe = ""
        self._plan = None
        self._activity = Activity.IDLE
        self.land_detector.reset()
        self._offboard_loss_at_us = None
        self._failsafe_action_at_us = None
        if self.mission.state is not MissionState.DONE:
            self.mission.state = MissionState.IDLE
        self._ref = SegmentReference((0.0, 0.0, -GROUND_PUSH_M), yaw_rad=self.home_yaw_enu_rad, t0_us=snap.t_us)
        self._offboard_target = None
        self._orbit = None
        self._crash = ""

    def take_crash(self) -> str:
        """The crash the last touchdown was, once ("" none): the service respawns on it."""
        why, self._crash = self._crash, ""
        return why

    # ---------------------------------------------------------------- the clock
    def next_deadline(self, t_us: int) -> int | None:
        """The next simulation time at which the logic must run (a piece starts, a timer ends).

        The earliest candidate after ``t_us``, kept as a running minimum (no lists: the
        service asks once per loop iteration, issue 14)."""
        best = None
        plan = self._plan
        if plan is not None:
            c = plan.pieces[plan.next_index].t_us if plan.next_index < len(plan.pieces) else plan.t_end_us
            if c > t_us:
                best = c
        if self.mode is M.OFFBOARD and self.armed and self._last_setpoint_us is not None:
            c = self._last_setpoint_us + int(self.params.offboard_loss_timeout_s * 1e6)
            if c > t_us and (best is None or c < best):
                best = c
        c = self._failsafe_action_at_us
        if c is not None and c > t_us and (best is None or c < best):
            best = c
        c = self.manual_loss_deadline_us()
        if c is not None and c > t_us and (best is None or c < best):
            best = c
        if self.mission.state is MissionState.WAIT and self.mode is M.AUTO_MISSION:
            c = self.mission.wait_until_us
            if c > t_us and (best is None or c < best):
                best = c
        if self.armed:
            c = self.land_detector.disarm_deadline_us(self.params)
            if c is not None and c > t_us and (best is None or c < best):
                best = c
        return best

    def has_output(self) -> bool:
        """Whether :meth:`drain` has anything (the service drains after every iteration)."""
        return bool(self._events or self._texts or self._reached)

    def tick(self, t_us: int, snap: Snapshot) -> None:
        """Run the logic at ``t_us`` with the state ``snap`` (the state at that time)."""
        self._advance_plan(t_us)
        if self._land_detector(t_us, snap):
            return
        if self.armed:
            self._mode_tick(t_us, snap)
            self._geofence_tick(t_us, snap)
        self._det_watch(snap)

    def _land_detector(self, t_us: int, snap: Snapshot) -> bool:
        """React to a touchdown and to a due auto-disarm (land_detector.py); True when disarmed."""
        ld = self.land_detector
        touched_down = ld.update(t_us, snap.on_ground, self.armed)
        if not snap.on_ground:
            ld.observe_air(snap.velocity_enu_m_s, snap.euler_rad)
        elif touched_down:
            self._crash = ld.crash_reason(self.params)
            if self._crash:
                return True  # not a landing: the service respawns (Vehicle.respawn, the one crash path)
        if not self.armed:
            return False
        if touched_down:
            self._say(INFO, "Landing detected")
            tgt = self._offboard_target
            if self.mode is M.OFFBOARD and tgt is not None and tgt[2] <= OFFBOARD_GROUND_M:
                self._ground_idle(snap)  # an offboard landing: stay down (the target stays, no re-plan)
            # a landing that was meant: keep the vehicle down (OFFBOARD keeps its own target)
            if self._activity is Activity.LAND or self.mode in (M.AUTO_LAND, M.AUTO_RTL) or self.failsafe \
                    or self.mode.needs_manual_control:  # the sticks put it down: stay down
                self._ground_idle(snap)
            if self.mode is M.AUTO_MISSION and self.mission.state is MissionState.LAND:
                self._ground_idle(snap)
                self._fly_steps(t_us, snap, self.mission.reached(t_us, True, snap.position_enu_m,
                                                                 self.params.takeoff_alt_m))
        why = self.land_detector.disarm_due(t_us, self.params)
        if why:
            self.disarm(t_us, snap, reason=why)
            return True
        return False

    def _mode_tick(self, t_us: int, snap: Snapshot) -> None:
        mode = self.mode
        if mode is M.AUTO_TAKEOFF and self._plan is not None and t_us >= self._plan.t_end_us \
                and self._activity is Activity.TAKEOFF and self._near(snap, self._plan.target_enu_m):
            self._say(INFO, "Takeoff complete: holding")
            self._enter_mode(t_us, snap, M.AUTO_LOITER)
        elif mode is M.AUTO_RTL:
            self._rtl_tick(t_us, snap)
        elif mode is M.AUTO_MISSION:
            self._mission_tick(t_us, snap)
        elif mode is M.ORBIT:
            self._orbit_tick(t_us, snap)
        elif mode is M.AUTO_LOITER and self._activity is Activity.HOLD_PENDING:
            self._hold(t_us, snap)
        # OFFBOARD's setpoint loss, the stick modes' manual-control loss and the failsafe's action (failsafe.py)
        self._failsafe_tick(t_us, snap)
