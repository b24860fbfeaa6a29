"""PX4's custom-mode encoding (docs/mavlink.md "Identity").

custom_mode = (main_mode << 16) | (sub_mode << 24); base_mode carries
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, plus SAFETY_ARMED while armed.  The flag sets per
mode are PX4's (commander's get_mavlink_navigation_mode), so pymavlink's
``interpret_px4_mode``, QGC and MAVSDK all name our modes as they name PX4's.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mav

from ..flight.types import FlightMode

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6
SUB_RTGS, SUB_FOLLOW_TARGET, SUB_PRECLAND = 7, 8, 9
#: PX4_CUSTOM_SUB_MODE_POSCTL: NAVIGATION_STATE_ORBIT is reported as main POSCTL, sub ORBIT
SUB_POSCTL_ORBIT = 1

#: every PX4 mode by name -> (main, sub): the one table (the mission scripts use it too)
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (MAIN_MANUAL, 0), "ALTCTL": (MAIN_ALTCTL, 0), "POSCTL": (MAIN_POSCTL, 0),
    "ORBIT": (MAIN_POSCTL, SUB_POSCTL_ORBIT),
    "AUTO.READY": (MAIN_AUTO, SUB_READY), "AUTO.TAKEOFF": (MAIN_AUTO, SUB_TAKEOFF),
    "AUTO.LOITER": (MAIN_AUTO, SUB_LOITER), "AUTO.MISSION": (MAIN_AUTO, SUB_MISSION),
    "AUTO.RTL": (MAIN_AUTO, SUB_RTL), "AUTO.LAND": (MAIN_AUTO, SUB_LAND),
    "AUTO.RTGS": (MAIN_AUTO, SUB_RTGS), "AUTO.FOLLOW_TARGET": (MAIN_AUTO, SUB_FOLLOW_TARGET),
    "AUTO.PRECLAND": (MAIN_AUTO, SUB_PRECLAND),
    "ACRO": (MAIN_ACRO, 0), "OFFBOARD": (MAIN_OFFBOARD, 0), "STABILIZED": (MAIN_STABILIZED, 0),
}
#: the modes this vehicle flies (no attitude-only modes: MANUAL, ACRO, STABILIZED)
FLOWN = tuple(m.value for m in FlightMode)  # the flight logic's one list of its modes
MODES: dict[str, tuple[int, int]] = {name: PX4_MODES[name] for name in FLOWN}
_BY_NUMBERS = {v: k for k, v in MODES.items()}
#: PX4 modes that exist but that this vehicle does not fly
KNOWN_UNSUPPORTED: dict[tuple[int, int], str] = {v: k for k, v in PX4_MODES.items() if k not in MODES}

_AUTO_FLAGS = (mav.MAV_MODE_FLAG_AUTO_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
               | mav.MAV_MODE_FLAG_GUIDED_ENABLED)
_ALTCTL_FLAGS = mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
_POSCTL_FLAGS = _ALTCTL_FLAGS | mav.MAV_MODE_FLAG_GUIDED_ENABLED
#: base_mode flags by mode (PX4: ORBIT has POSCTL's); the rest have _AUTO_FLAGS
_FLAGS = {"POSCTL": _POSCTL_FLAGS, "ORBIT": _POSCTL_FLAGS, "ALTCTL": _ALTCTL_FLAGS}


def custom_mode(mode: str) -> int:
    main, sub = MODES[mode]
    return (main << 16) | (sub << 24)


def base_mode(mode: str, armed: bool) -> int:
    flags = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    flags |= _FLAGS.get(mode, _AUTO_FLAGS)
    if armed:
        flags |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def decode(main: int, sub: int) -> str | None:
    """(main, sub) -> one of MODES, or None.  PX4 ignores the sub mode outside AUTO and POSCTL
    (where sub ORBIT is the orbit's report; an unknown POSCTL sub mode is POSCTL)."""
    return _BY_NUMBERS.get(_numbers(main, sub))


def _numbers(main: int, sub: int) -> tuple[int, int]:
    if main == MAIN_POSCTL and sub == SUB_POSCTL_ORBIT:
        return main, sub
    return (main, sub) if main == MAIN_AUTO else (main, 0)


def describe(main: int, sub: int) -> str:
    main, sub = _numbers(main, sub)
    return _BY_NUMBERS.get((main, sub)) or KNOWN_UNSUPPORTED.get((main, sub)) or f"main {main} sub {sub}"


def decode_custom_mode(value: int) -> tuple[int, int]:
    return (value >> 16) & 0xFF, (value >> 24) & 0xFF


def mode_name(value: int) -> str:
    """The PX4 name of a HEARTBEAT custom_mode (``main M sub S`` for one PX4 does not have)."""
    return describe(*decode_custom_mode(value))
