"""SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT -> the flight logic's ENU setpoints.

The type mask, the frame and every used number are checked here (a refusal is a
SetpointError, which the endpoint answers with one STATUSTEXT); NED/FRD leave for ENU in
one place, ``_enu_setpoint``, through core/frames.py (docs/mavlink.md "Offboard setpoints").
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mav

from ..core import frames
from ..core.geodesy import LocalGeodetic
from ..core.snapshot import Snapshot
from ..flight.types import Setpoint

# SET_POSITION_TARGET_*: a set type_mask bit means "ignore this field"
_POS_BITS, _VEL_BITS, _ACC_BITS = (1, 2, 4), (8, 16, 32), (64, 128, 256)
FORCE_SET_BIT, YAW_BIT, YAW_RATE_BIT = 512, 1024, 2048
LOCAL_FRAMES = {mav.MAV_FRAME_LOCAL_NED: "LOCAL_NED", mav.MAV_FRAME_LOCAL_OFFSET_NED: "LOCAL_OFFSET_NED",
                mav.MAV_FRAME_BODY_NED: "BODY_NED", mav.MAV_FRAME_BODY_OFFSET_NED: "BODY_OFFSET_NED"}
GLOBAL_FRAMES = {mav.MAV_FRAME_GLOBAL_INT: "GLOBAL_INT", mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: "GLOBAL_RELATIVE_ALT_INT",
                 mav.MAV_FRAME_GLOBAL: "GLOBAL", mav.MAV_FRAME_GLOBAL_RELATIVE_ALT: "GLOBAL_RELATIVE_ALT"}


class SetpointError(ValueError):
    pass


def _fields(mask: int, bits, values) -> tuple[float, float, float]:
    out = []
    for b, v in zip(bits, values):
        if mask & b:
            out.append(math.nan)
        else:
            if not math.isfinite(v):
                raise SetpointError(f"a used field is {v!r} (NaN/Inf; type_mask {mask})")
            out.append(float(v))
    return tuple(out)


def _yaw_fields(mask: int, yaw: float, yaw_rate: float) -> tuple[float, float]:
    y = math.nan if mask & YAW_BIT else yaw
    r = math.nan if mask & YAW_RATE_BIT else yaw_rate
    for name, v in (("yaw", y), ("yaw_rate", r)):
        if not (mask & (YAW_BIT if name == "yaw" else YAW_RATE_BIT)) and not math.isfinite(v):
            raise SetpointError(f"used field {name} is {v!r} (NaN/Inf)")
    return y, r


def _rotate_yaw(vec_frd, yaw_ned: float) -> tuple[float, float, float]:
    """A body-frame (heading-aligned, level) vector into NED: rotate x/y by the heading."""
    c, s = math.cos(yaw_ned), math.sin(yaw_ned)
    x, y, z = vec_frd
    return (c * x - s * y, s * x + c * y, z)


def _enu_setpoint(msg, pos_enu, vel_ned, acc_ned, yaw_ned: float, rate_ned: float) -> Setpoint:
    """The one place a setpoint leaves MAVLink's NED for the flight logic's ENU (frames.py).
    NaN (unused) stays NaN; a non-finite yaw never gets here (_yaw_fields refuses it)."""
    return Setpoint(tuple(pos_enu), frames.ned_to_enu(vel_ned), frames.ned_to_enu(acc_ned),
                    math.nan if math.isnan(yaw_ned) else frames.yaw_ned_to_enu(yaw_ned),
                    math.nan if math.isnan(rate_ned) else frames.yaw_rate_ned_to_enu(rate_ned),
                    sent_time_boot_ms=getattr(msg, "time_boot_ms", None))


def setpoint_from_local(msg, snap: Snapshot, yaw_ned_now: float | None = None) -> Setpoint:
    """SET_POSITION_TARGET_LOCAL_NED -> Setpoint in the local ENU frame.

    Frames (MAVLink's definitions): LOCAL_NED absolute; LOCAL_OFFSET_NED positions relative
    to the vehicle; BODY_NED positions absolute, velocity/acceleration in the heading frame;
    BODY_OFFSET_NED positions relative to the vehicle in the heading frame, velocity and
    acceleration in the heading frame.  Yaw is always absolute (NED).  The heading frame is
    the vehicle's heading in ``snap`` unless ``yaw_ned_now`` is given."""
    if yaw_ned_now is None:
        yaw_ned_now = frames.yaw_enu_to_ned(snap.euler_rad[2])
    frame = msg.coordinate_frame
    if frame not in LOCAL_FRAMES:
        raise SetpointError(f"frame {frame} is not supported (use LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED or "
                            f"BODY_OFFSET_NED)")
    mask = msg.type_mask
    if mask & FORCE_SET_BIT and not all(mask & b for b in _ACC_BITS):
        raise SetpointError("force setpoints (FORCE_SET) are not supported")
    pos = _fields(mask, _POS_BITS, (msg.x, msg.y, msg.z))
    vel = _fields(mask, _VEL_BITS, (msg.vx, msg.vy, msg.vz))
    acc = _fields(mask, _ACC_BITS, (msg.afx, msg.afy, msg.afz))
    yaw, rate = _yaw_fields(mask, msg.yaw, msg.yaw_rate)
    if frame in (mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED):
        vel = _rotate_yaw(vel, yaw_ned_now)
        acc = _rotate_yaw(acc, yaw_ned_now)
    if frame == mav.MAV_FRAME_BODY_OFFSET_NED and not (math.isnan(pos[0]) and math.isnan(pos[1])):
        # a horizontal offset in the heading frame: an ignored component counts as 0
        n, e, _ = _rotate_yaw((0.0 if math.isnan(pos[0]) else pos[0], 0.0 if math.isnan(pos[1]) else pos[1], 0.0),
                              yaw_ned_now)
        pos = (n, e, pos[2])
    if frame in (mav.MAV_FRAME_LOCAL_OFFSET_NED, mav.MAV_FRAME_BODY_OFFSET_NED):
        here = frames.enu_to_ned(snap.position_enu_m)
        pos = tuple(c if math.isnan(c) else float(here[k]) + c for k, c in enumerate(pos))
    return _enu_setpoint(msg, frames.ned_to_enu(pos), vel, acc, yaw, rate)


def setpoint_from_global(msg, geo: LocalGeodetic, home_alt_m: float) -> Setpoint:
    """SET_POSITION_TARGET_GLOBAL_INT -> Setpoint in the local ENU frame (the message's velocities are NED)."""
    frame = msg.coordinate_frame
    if frame not in GLOBAL_FRAMES:
        raise SetpointError(f"frame {frame} is not supported (use GLOBAL_INT or GLOBAL_RELATIVE_ALT_INT)")
    mask = msg.type_mask
    if mask & FORCE_SET_BIT and not all(mask & b for b in _ACC_BITS):
        raise SetpointError("force setpoints (FORCE_SET) are not supported")
    lat = msg.lat_int * 1e-7
    lon = msg.lon_int * 1e-7
    alt = msg.alt
    vel = _fields(mask, _VEL_BITS, (msg.vx, msg.vy, msg.vz))
    acc = _fields(mask, _ACC_BITS, (msg.afx, msg.afy, msg.afz))
    yaw, rate = _yaw_fields(mask, msg.yaw, msg.yaw_rate)
    pos_enu = (math.nan,) * 3
    if not all(mask & b for b in _POS_BITS):
        if not math.isfinite(alt):
            raise SetpointError(f"altitude is {alt!r}")
        if frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            alt += home_alt_m
        # the type_mask's position bits are x = north (1), y = east (2), z = down (4)
        e, n, u = geo.geodetic_to_enu(lat, lon, alt)
        pos_enu = tuple(math.nan if mask & b else c for b, c in zip((_POS_BITS[1], _POS_BITS[0], _POS_BITS[2]),
                                                                   (e, n, u)))
    return _enu_setpoint(msg, pos_enu, vel, acc, yaw, rate)
