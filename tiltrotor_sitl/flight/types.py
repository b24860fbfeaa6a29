"""The flight logic's vocabulary: modes, states, results, setpoints and mission items.

Pure data (no pymavlink: the numbers below are MAVLink's, named here once so the pure logic
can use them; ``mavlink/px4.py`` derives the modes it flies from :class:`FlightMode`).
Frames: everything here is the local ENU frame of the core; the MAVLink codec resolves every
MAVLink frame (LOCAL_NED, BODY_NED, GLOBAL_INT ...) before a value reaches this package.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from .severity import Severity


class MavResult(enum.IntEnum):
    """MAV_RESULT (COMMAND_ACK.result)."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = MavResult
EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO = tuple(Severity)[:7]


class MissionCommand(enum.IntEnum):
    """The MAV_CMD values of the mission items this vehicle flies (README "Mission items")."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_JUMP = 177
    DO_CHANGE_SPEED = 178
    DO_LAND_START = 189


(NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF,
 DO_JUMP, DO_CHANGE_SPEED, DO_LAND_START) = MissionCommand
MISSION_COMMANDS = tuple(MissionCommand)


class PayloadCommand(enum.IntEnum):
    """Mission items for a camera, a gimbal or a region of interest.  PX4 accepts them and
    hands them to payload drivers; with no such hardware nothing happens.  The vehicle has no
    payload, so it accepts them too and passes them at once (MISSION_ITEM_REACHED), as a PX4
    without a camera does (README "Mission items")."""

    DO_SET_ROI_LOCATION = 195
    DO_SET_ROI_WPNEXT_OFFSET = 196
    DO_SET_ROI_NONE = 197
    DO_SET_ROI = 201
    DO_DIGICAM_CONTROL = 203
    DO_MOUNT_CONFIGURE = 204
    DO_MOUNT_CONTROL = 205
    DO_SET_CAM_TRIGG_DIST = 206
    DO_SET_CAM_TRIGG_INTERVAL = 214
    SET_CAMERA_MODE = 530
    SET_CAMERA_ZOOM = 531
    SET_CAMERA_FOCUS = 532
    DO_GIMBAL_MANAGER_PITCHYAW = 1000
    DO_GIMBAL_MANAGER_CONFIGURE = 1001
    IMAGE_START_CAPTURE = 2000
    IMAGE_STOP_CAPTURE = 2001
    DO_TRIGGER_CONTROL = 2003
    VIDEO_START_CAPTURE = 2500
    VIDEO_STOP_CAPTURE = 2501


PAYLOAD_COMMANDS = tuple(PayloadCommand)
#: items passed at once, without flying (reported reached as they pass)
INSTANT_COMMANDS = (DO_CHANGE_SPEED, DO_LAND_START, DO_JUMP, *PAYLOAD_COMMANDS)

#: PX4's arming "force" magic number (MAV_CMD_COMPONENT_ARM_DISARM param2)
FORCE_MAGIC = 21196.0

class FlightMode(enum.StrEnum):
    """The modes this vehicle flies, by their PX4 names: the one list of them.

    A StrEnum so that a mode *is* its PX4 name ("AUTO.LOITER") on every surface (Zenoh,
    logs, STATUSTEXT).  Adding a mode: a member here, what it does in
    ``FlightLogic._enter_mode``, and its numbers in ``mavlink/px4.py``'s PX4_MODES (which
    holds every PX4 mode; px4.MODES, the ones flown, is derived from this enum)."""

    POSCTL = "POSCTL"
    ALTCTL = "ALTCTL"
    #: PX4's NAVIGATION_STATE_ORBIT (entered with MAV_CMD_DO_ORBIT only; flight/orbit.py)
    ORBIT = "ORBIT"
    OFFBOARD = "OFFBOARD"
    AUTO_TAKEOFF = "AUTO.TAKEOFF"
    AUTO_LOITER = "AUTO.LOITER"
    AUTO_MISSION = "AUTO.MISSION"
    AUTO_RTL = "AUTO.RTL"
    AUTO_LAND = "AUTO.LAND"

    @property
    def armable(self) -> bool:
        """PX4 refuses to arm in LAND and RTL."""
        return self not in (FlightMode.AUTO_RTL, FlightMode.AUTO_LAND, FlightMode.ORBIT)

    @property
    def needs_manual_control(self) -> bool:
        """PX4's modes flown with the sticks (MANUAL_CONTROL here; flight/manual.py)."""
        return self in (FlightMode.POSCTL, FlightMode.ALTCTL)


MODES = tuple(m.value for m in FlightMode)


class Activity(enum.StrEnum):
    """What the reference is doing now (the landed state and the mode ticks read it)."""

    IDLE = "idle"
    GROUND = "ground"
    TAKEOFF = "takeoff"
    HOLD = "hold"
    HOLD_PENDING = "hold_pending"
    GOTO = "goto"
    RTL = "rtl"
    LAND = "land"
    OFFBOARD = "offboard"
    ORBIT = "orbit"
    MANUAL = "manual"


class MissionState(enum.StrEnum):
    """Where the mission sequencer is within the current item."""

    IDLE = "idle"
    TAKEOFF_IMPLICIT = "takeoff_implicit"
    TAKEOFF = "takeoff"
    GOTO = "goto"
    WAIT = "wait"
    LAND_APPROACH = "land_approach"
    LAND = "land"
    DONE = "done"


class RtlStage(enum.StrEnum):
    """RTL: climb to RTL_RETURN_ALT, fly home at that altitude, land."""

    CLIMB = "climb"
    HOME = "home"
    LAND = "land"


class LandedState(enum.StrEnum):
    """MAV_LANDED_STATE by name (EXTENDED_SYS_STATE, the Zenoh status)."""

    ON_GROUND = "ON_GROUND"
    IN_AIR = "IN_AIR"
    TAKEOFF = "TAKEOFF"
    LANDING = "LANDING"


@dataclass(frozen=True)
class CommandResult:
    result: int
    text: str = ""
    severity: int = Severity.INFO

    @property
    def ok(self) -> bool:
        return self.result == MavResult.ACCEPTED


NAN3 = (math.nan,) * 3


@dataclass(frozen=True)
class Setpoint:
    """An offboard setpoint in the local ENU frame (mavlink/setpoints.py resolved its MAVLink frame).
    NaN marks an ignored field (type_mask bit set)."""

    position_enu_m: tuple[float, float, float] = NAN3
    velocity_enu_m_s: tuple[float, float, float] = NAN3
    acceleration_enu_m_s2: tuple[float, float, float] = NAN3
    yaw_enu_rad: float = math.nan
    yaw_rate_enu_rad_s: float = math.nan
    #: the sender's time_boot_ms, when the message carries one (see offboard.setpoint_anchor_us)
    sent_time_boot_ms: int | None = None


@dataclass(frozen=True)
class MissionItem:
    """A mission item resolved to the local ENU frame.  NaN position axes mean "where the
    vehicle is" (PX4: lat/lon of 0 or NaN keep the current position).  The params are the
    item's MAVLink params as sent (param4 of a waypoint: yaw in degrees, NED, NaN: keep)."""

    seq: int
    command: int
    position_enu_m: tuple[float, float, float]
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = math.nan
    autocontinue: bool = True
