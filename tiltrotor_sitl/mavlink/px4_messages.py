"""Builders for the PX4 stream messages that only need what the snapshot already holds, and
the vehicle's identity (AUTOPILOT_VERSION).  A mixin of :class:`.codec.Telemetry`, whose
shared values (``pos()``, ``geo_fix()``, ``snap``, ``vehicle``) they use.

Honesty rules (the README's "Streams" section):

* There is no estimator: the position, velocity and attitude streams are the true state
  (docs/mavlink.md).  ESTIMATOR_STATUS therefore says what PX4 SITL's EKF says on a
  healthy vehicle, because for this vehicle it is true: every solution flag set (attitude,
  horizontal and vertical velocity, relative and absolute horizontal position, absolute
  vertical position, and their predictions), every test ratio 0 and the accuracies 0 m
  (the estimate is the truth).  WIND_COV is the configured wind with zero variance.
* ALTITUDE: monotonic = the barometer's pressure altitude (PX4 uses the baro), AMSL and
  local from the true position, relative to home; the ground is flat at home's altitude,
  so terrain = home AMSL and bottom clearance = height above the ground.
* SCALED_PRESSURE is the barometer sample (sensors.py), stamped with its own time.
* PING: PX4's ping requests (target 0/0), one sequence number per emission.

Identity (decided here): MAVSDK and QGC judge features by the PX4 version,
so ``flight_sw_version`` is a current PX4 release (:data:`PX4_VERSION`, FIRMWARE_VERSION_TYPE_
OFFICIAL, packed ``(major << 24) | (minor << 16) | (patch << 8) | type`` as PX4 packs it), and
``middleware_sw_version`` repeats it, as PX4 does.  The product's own version (pyproject's, via
the package metadata) is in ``flight_custom_version``, in the slot MAVSDK reads as the vendor
version: bytes 0, 1, 2 = patch, minor, major (MAVSDK's ``info.get_version()`` shows it as
``flight_sw_vendor_major/minor/patch``); bytes 3-7, where PX4 puts its git hash, stay zero: this
product reports no hash.
"""

from __future__ import annotations

import math
import re
from importlib import metadata

from pymavlink.dialects.v20 import common as mav

from ..core import frames
from .wire import packer

PACKERS = {cls.id: packer(cls) for cls in (
    mav.MAVLink_altitude_message, mav.MAVLink_estimator_status_message, mav.MAVLink_gps_global_origin_message,
    mav.MAVLink_position_target_global_int_message, mav.MAVLink_scaled_pressure_message,
    mav.MAVLink_wind_cov_message, mav.MAVLink_ping_message, mav.MAVLink_autopilot_version_message,
    mav.MAVLink_orbit_execution_status_message,
)}
P = PACKERS

#: the PX4 release this vehicle presents itself as (the stream table in px4_streams.py is PX4's)
PX4_VERSION = (1, 15, 4)

_ESTIMATOR_GOOD = (mav.ESTIMATOR_ATTITUDE | mav.ESTIMATOR_VELOCITY_HORIZ | mav.ESTIMATOR_VELOCITY_VERT
                   | mav.ESTIMATOR_POS_HORIZ_REL | mav.ESTIMATOR_POS_HORIZ_ABS | mav.ESTIMATOR_POS_VERT_ABS
                   | mav.ESTIMATOR_PRED_POS_HORIZ_REL | mav.ESTIMATOR_PRED_POS_HORIZ_ABS)
_TARGET_MASK = 0b0000_1001_1100_0000  # POSITION_TARGET_*: acceleration and yaw rate ignored

CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)


def pack_version(major: int, minor: int, patch: int, kind: int) -> int:
    """PX4's version word: (major << 24) | (minor << 16) | (patch << 8) | FIRMWARE_VERSION_TYPE."""
    return ((major & 0xFF) << 24) | ((minor & 0xFF) << 16) | ((patch & 0xFF) << 8) | (kind & 0xFF)


def product_version() -> tuple[int, int, int, int]:
    """The package's version (pyproject) as (major, minor, patch, FIRMWARE_VERSION_TYPE): a plain
    release is OFFICIAL, anything with a pre/dev/local part DEV; unknown (not installed) 0.0.0 DEV."""
    try:
        text = metadata.version("tiltrotor-sitl")
    except metadata.PackageNotFoundError:
        return 0, 0, 0, mav.FIRMWARE_VERSION_TYPE_DEV
    m = re.match(r"(\d+)\.(\d+)(?:\.(\d+))?(.*)$", text)
    if m is None:
        return 0, 0, 0, mav.FIRMWARE_VERSION_TYPE_DEV
    kind = mav.FIRMWARE_VERSION_TYPE_OFFICIAL if not m.group(4) else mav.FIRMWARE_VERSION_TYPE_DEV
    return int(m.group(1)), int(m.group(2)), int(m.group(3) or 0), kind


FLIGHT_SW_VERSION = pack_version(*PX4_VERSION, mav.FIRMWARE_VERSION_TYPE_OFFICIAL)
#: the product's version as MAVSDK's vendor version (little endian: patch, minor, major), no git hash
FLIGHT_CUSTOM_VERSION = bytes((product_version()[2] & 0xFF, product_version()[1] & 0xFF,
                               product_version()[0] & 0xFF)) + b"\0" * 5


class Px4Messages:
    """ALTITUDE, ESTIMATOR_STATUS, GPS_GLOBAL_ORIGIN, POSITION_TARGET_GLOBAL_INT, SCALED_PRESSURE,
    WIND_COV, PING, ORBIT_EXECUTION_STATUS and AUTOPILOT_VERSION over :class:`.codec.Telemetry`'s shared values."""

    _ping_seq = 0

    def px4_builders(self) -> dict:
        return {
            mav.MAVLINK_MSG_ID_ALTITUDE: self._altitude,
            mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS: self._estimator_status,
            mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._gps_global_origin,
            mav.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: self._position_target_global,
            mav.MAVLINK_MSG_ID_SCALED_PRESSURE: self._scaled_pressure,
            mav.MAVLINK_MSG_ID_WIND_COV: self._wind_cov,
            mav.MAVLINK_MSG_ID_PING: self._ping,
            mav.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS: self._orbit_execution_status,
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }

    def _altitude(self) -> bytes:
        _, _, amsl = self.geo_fix()
        up = self.snap.position_enu_m[2]
        home = self.vehicle.home.alt_m
        return P[mav.MAVLINK_MSG_ID_ALTITUDE].payload(self.snap.t_us, self.snap.measured.pressure_altitude_m, amsl, up, amsl - home,
                              home, up)

    def _estimator_status(self) -> bytes:
        return P[mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS].payload(self.snap.t_us, _ESTIMATOR_GOOD, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _gps_global_origin(self) -> bytes:
        o = self.geo.home  # the local frame's origin
        return P[mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN].payload(int(round(o.lat_deg * 1e7)), int(round(o.lon_deg * 1e7)), int(round(o.alt_m * 1000)),
                             self.snap.t_us)

    def _position_target_global(self) -> bytes:
        s = self.snap
        e, n, u = s.reference_position_enu_m
        lat, lon, alt = self.geo.enu_to_geodetic(e, n, u)
        v = frames.enu_to_ned(s.reference_velocity_enu_m_s)
        yaw = frames.yaw_enu_to_ned(s.reference_yaw_rad)
        return P[mav.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT].payload(self.time_boot_ms, mav.MAV_FRAME_GLOBAL_INT, _TARGET_MASK, int(round(lat * 1e7)),
                             int(round(lon * 1e7)), alt, float(v[0]), float(v[1]), float(v[2]), 0.0, 0.0, 0.0, yaw, 0.0)

    def _scaled_pressure(self) -> bytes:
        ms = self.snap.measured
        t_c = ms.temperature_c
        cdeg = int(round(t_c * 100)) if math.isfinite(t_c) else 0
        return P[mav.MAVLINK_MSG_ID_SCALED_PRESSURE].payload((ms.baro_t_us // 1000) & 0xFFFFFFFF, ms.pressure_hpa, 0.0, max(-32768, min(32767, cdeg)),
                             0)

    def _wind_cov(self) -> bytes:
        wn, we, wd = frames.enu_to_ned(self.vehicle.config.plant.wind_enu_m_s)
        _, _, amsl = self.geo_fix()
        return P[mav.MAVLINK_MSG_ID_WIND_COV].payload(self.snap.t_us, float(wn), float(we), float(wd), 0.0, 0.0, amsl, 0.0, 0.0)

    def _orbit_execution_status(self) -> list[bytes]:
        """While an orbit runs (px4_streams.WHILE_ACTIVE), as PX4's FlightTaskOrbit reports it:
        the signed radius (+ clockwise), MAV_FRAME_GLOBAL, the centre's lat/lon * 1e7 and its AMSL
        altitude."""
        orbit = self.vehicle.flight.orbit_status
        if orbit is None:
            return []
        lat, lon, alt = self.geo.enu_to_geodetic(*orbit.centre_enu_m, orbit.alt_m)
        return [P[mav.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS].payload(
            self.snap.t_us, orbit.radius_m, mav.MAV_FRAME_GLOBAL, int(round(lat * 1e7)), int(round(lon * 1e7)), alt)]

    def _ping(self) -> bytes:
        self._ping_seq = (self._ping_seq + 1) & 0xFFFFFFFF
        return P[mav.MAVLINK_MSG_ID_PING].payload(self.snap.t_us, self._ping_seq, 0, 0)

    def _autopilot_version(self) -> bytes:
        uid = self.vehicle.system_id
        return P[mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION].payload(CAPABILITIES, FLIGHT_SW_VERSION, FLIGHT_SW_VERSION, 0, 0,
                                                               FLIGHT_CUSTOM_VERSION, b"\0" * 8, b"\0" * 8, 0, 0, uid,
                                                               b"\0" * 18)
