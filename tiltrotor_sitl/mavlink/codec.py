"""Snapshot -> MAVLink payloads (setpoint messages -> flight setpoints: setpoints.py).

:class:`Telemetry` builds each message's payload at most once per loop iteration (all links
share it, through :attr:`Telemetry.current`, which wire.Framer.frame_each reads) and computes
what several messages need (NED attitude, position, geodetic fix) lazily, once.  Telemetry is
about half of the loop at ``--speedup max`` (~770 frames per simulated second), so the builders
work on plain floats, bind their packers once and return lists; the bytes are the same as the
code they replaced (tests/unit/test_telemetry_bytes.py holds them to it for random snapshots).  Frames through frames.py only: LOCAL_POSITION_NED x = north = ENU y,
y = east = ENU x, z = down = -Z; body FLU -> FRD.  Every time field is simulation time.

Mapping choices (documented in the README's mavlink section):
* SERVO_OUTPUT_RAW: channels 1-4 are the rotors as PWM 1000 + 1000 |w| / TR_W_MAX,
  channels 5-8 the tilts as PWM 1500 + 500 alpha / max(|TR_TILT_MIN|, |TR_TILT_MAX|).
* ACTUATOR_OUTPUT_STATUS: the same eight outputs in SI: signed rotor speeds (rad/s), then
  tilts (rad).
* NAMED_VALUE_FLOAT ``DET_RATIO`` (|det Delta|/|det Delta_hover|) and ``GAIT_PHASE``
  ([0, 1)); NAMED_VALUE_INT ``SAT_COUNT`` (control steps with a clipped rotor).
* BATTERY_STATUS: a 3S 5000 mAh LiPo drained by the rotors' shaft power
  sum K_m |w|^3 / 0.7 (an efficiency assumption of ours); it never triggers a failsafe
  (battery.py).
* ALTITUDE, ESTIMATOR_STATUS, GPS_GLOBAL_ORIGIN, POSITION_TARGET_GLOBAL_INT, SCALED_PRESSURE,
  WIND_COV, PING and AUTOPILOT_VERSION: px4_messages.py (its rules for a vehicle without an EKF).
* HIGHRES_IMU and GPS_RAW_INT: the sensor stage's latest samples (sensors.py: IMU 250 Hz,
  barometer and magnetometer 50 Hz, GNSS 10 Hz, each with its seeded noise), stamped with
  the sample's own time; body FLU -> FRD.
"""

from __future__ import annotations

import math
import struct
from typing import Callable

from pymavlink.dialects.v20 import common as mav

from ..core import frames
from ..core.geodesy import LocalGeodetic
from ..core.snapshot import Snapshot
from . import px4
from .battery import BATTERY_CAPACITY_MAH, BATTERY_CELLS, Battery
from .px4_messages import PACKERS as _PX4_PACKERS, Px4Messages
from .wire import packer

P = {cls.id: packer(cls) for cls in (
    mav.MAVLink_heartbeat_message, mav.MAVLink_sys_status_message, mav.MAVLink_extended_sys_state_message,
    mav.MAVLink_attitude_message, mav.MAVLink_attitude_quaternion_message, mav.MAVLink_local_position_ned_message,
    mav.MAVLink_global_position_int_message, mav.MAVLink_gps_raw_int_message, mav.MAVLink_home_position_message,
    mav.MAVLink_position_target_local_ned_message, mav.MAVLink_servo_output_raw_message,
    mav.MAVLink_actuator_output_status_message, mav.MAVLink_highres_imu_message, mav.MAVLink_vfr_hud_message,
    mav.MAVLink_battery_status_message, mav.MAVLink_timesync_message, mav.MAVLink_system_time_message,
    mav.MAVLink_odometry_message, mav.MAVLink_named_value_float_message, mav.MAVLink_named_value_int_message,
    mav.MAVLink_mission_current_message, mav.MAVLink_mission_item_reached_message, mav.MAVLink_statustext_message,
    mav.MAVLink_command_ack_message, mav.MAVLink_param_value_message,
    mav.MAVLink_mission_count_message, mav.MAVLink_mission_request_int_message, mav.MAVLink_mission_item_int_message,
    mav.MAVLink_mission_item_message, mav.MAVLink_mission_ack_message, mav.MAVLink_message_interval_message,
)} | _PX4_PACKERS

LANDED = {name: getattr(mav, f"MAV_LANDED_STATE_{name}") for name in ("UNDEFINED", "ON_GROUND", "IN_AIR", "TAKEOFF", "LANDING")}

_SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mav.MAV_SYS_STATUS_AHRS | mav.MAV_SYS_STATUS_SENSOR_BATTERY)
_PREARM = mav.MAV_SYS_STATUS_PREARM_CHECK
#: present and enabled while a fence is configured (zones or GF_MAX_*), healthy unless breached;
#: never "present but unhealthy" without a breach (MAVProxy reads that as "fence breach")
_GEOFENCE = mav.MAV_SYS_STATUS_GEOFENCE

UINT16_MAX = 65535
INT16_MAX = 32767


def _clamp_i(v: float, lo: int, hi: int) -> int:
    """int(max(lo, min(hi, v))), 0 for NaN, with comparisons instead of two builtin calls
    (it runs several times per telemetry message)."""
    if v >= hi:
        return hi
    if v > lo:
        return int(v)
    if v <= lo:
        return lo
    return 0  # NaN


class _Payloads(dict):
    """msgid -> this iteration's payloads (a list of bytes), each message built on first use.

    A dict whose misses build: a hit (the second link, or a message due twice) costs one
    C-level lookup, which :meth:`.wire.Framer.frame_each` does for every frame it makes."""

    __slots__ = ("builders", "failed")

    def __missing__(self, msgid: int) -> list[bytes]:
        try:
            out = self.builders[msgid]()
        except Exception as exc:  # a value out of a field's range: skip the message (failed says so once)
            out = self.failed(msgid, exc)
        self[msgid] = out
        return out


# the packers of the messages sent at 10 Hz or more, bound once (telemetry builds ~450 payloads
# per simulated second)
(_PK_ATTITUDE, _PK_ATTITUDE_QUATERNION, _PK_LOCAL_POSITION_NED, _PK_GLOBAL_POSITION_INT, _PK_POSITION_TARGET_LOCAL_NED,
 _PK_SERVO_OUTPUT_RAW, _PK_HIGHRES_IMU, _PK_VFR_HUD, _PK_ODOMETRY, _PK_TIMESYNC, _PK_NAMED_VALUE_FLOAT,
 _PK_NAMED_VALUE_INT, _PK_GPS_RAW_INT) = (
    P[getattr(mav, "MAVLINK_MSG_ID_" + name)].payload for name in (
        "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "POSITION_TARGET_LOCAL_NED",
        "SERVO_OUTPUT_RAW", "HIGHRES_IMU", "VFR_HUD", "ODOMETRY", "TIMESYNC", "NAMED_VALUE_FLOAT", "NAMED_VALUE_INT",
        "GPS_RAW_INT"))
#: ODOMETRY's covariances: unknown (first element NaN)
_NAN_COV = (math.nan,) + (0.0,) * 20


def _listed(build: Callable[[], bytes | list[bytes]]) -> Callable[[], list[bytes]]:
    """A Px4Messages builder (one payload, or a list) as a builder of a list."""
    def listed() -> list[bytes]:
        out = build()
        return [out] if isinstance(out, bytes) else out
    return listed


class Telemetry(Px4Messages):
    """Payload builders over the current snapshot; ``vehicle`` supplies what the snapshot lacks
    (mode, home, limits, mission progress, pre-arm state).

    Per loop iteration (:meth:`begin`), each message is built at most once, on first use, and
    shared by every link (:attr:`current`); what several messages need (NED/FRD attitude,
    position and velocity, the geodetic fix) is computed once, when a message first needs it.
    The geodetic fix must stay lazy and in message order: LocalGeodetic re-anchors as the
    points it is asked for move, so the order of its calls is part of the bytes."""

    def __init__(self, vehicle, geo: LocalGeodetic, epoch_us: int):
        self.vehicle = vehicle
        self.geo = geo
        self.epoch_us = epoch_us
        self.battery = Battery()
        self.snap: Snapshot | None = None
        self.status = None
        #: (snap.t_us // 1000) mod 2^32, set by begin
        self.time_boot_ms = 0
        self._failed: set[int] = set()
        self._att = None
        self._euler = None
        self._pos = None
        self._geo = None
        self._servo_scale: tuple | None = None  # (limits, 1000 / w_max, 500 / tilt_max)
        self.builders = {
            mav.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            mav.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            mav.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            mav.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            mav.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self._position_target,
            mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._servo_output_raw,
            mav.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: self._actuator_output_status,
            mav.MAVLINK_MSG_ID_HIGHRES_IMU: self._highres_imu,
            mav.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            mav.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            mav.MAVLINK_MSG_ID_TIMESYNC: self._timesync,
            mav.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            mav.MAVLINK_MSG_ID_ODOMETRY: self._odometry,
            mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: self._named_value_float,
            mav.MAVLINK_MSG_ID_NAMED_VALUE_INT: self._named_value_int,
            mav.MAVLINK_MSG_ID_MISSION_CURRENT: self._mission_current,
            **{m: _listed(b) for m, b in self.px4_builders().items()},
        }
        self.streamable = frozenset(self.builders) - {mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
        #: msgid -> this iteration's payloads (see _Payloads); what Framer.frame_each reads
        self.current = _Payloads()
        self.current.builders = self.builders
        self.current.failed = self._failed_build

    # ------------------------------------------------------------------ per iteration
    def begin(self, snap: Snapshot, status) -> None:
        self.snap = snap
        self.status = status
        self.current.clear()
        self._att = self._pos = self._geo = self._euler = None
        t_us = snap.t_us
        self.time_boot_ms = (t_us // 1000) & 0xFFFFFFFF
        self.battery.update(t_us, snap, self.vehicle.config.vehicle.k_m_N_m_s2_rad2)

    def payloads(self, msgid: int) -> list[bytes]:
        return self.current[msgid]

    def _failed_build(self, msgid: int, exc: Exception) -> list[bytes]:
        if msgid not in self._failed:
            self._failed.add(msgid)
            self.vehicle.report_exception(f"building {mav.mavlink_map[msgid].msgname}", exc)
        return []

    # ------------------------------------------------------------------ shared values
    def euler(self):
        """(roll, pitch, yaw) NED/FRD, and body rates FRD: what ATTITUDE needs (100 Hz on the API link)."""
        e = self._euler
        if e is None:
            s = self.snap
            phi, theta, psi = s.euler_rad
            e = self._euler = (frames.euler_ned_frd_from_euler_enu_flu(phi, theta, psi),
                               frames.flu_to_frd(s.omega_flu_rad_s))
        return e

    def att(self):
        """(q_ned_frd (w,x,y,z), (roll, pitch, yaw) NED/FRD, body rates FRD)."""
        a = self._att
        if a is None:
            rpy, rates = self._euler or self.euler()
            a = self._att = (frames.quat_enu_flu_to_ned_frd(self.snap.quat_enu_flu), rpy, rates)
        return a

    def pos(self):
        """(position NED, velocity NED)."""
        p = self._pos
        if p is None:
            s = self.snap
            p = self._pos = (frames.enu_to_ned(s.position_enu_m), frames.enu_to_ned(s.velocity_enu_m_s))
        return p

    def geo_fix(self):
        g = self._geo
        if g is None:
            e, n, u = self.snap.position_enu_m
            g = self._geo = self.geo.enu_to_geodetic(e, n, u)
        return g

    # ------------------------------------------------------------------ builders
    def _heartbeat(self) -> list[bytes]:
        st = self.status
        system_status = (mav.MAV_STATE_CRITICAL if st.failsafe else
                         mav.MAV_STATE_ACTIVE if st.armed else mav.MAV_STATE_STANDBY)
        return [P[mav.MAVLINK_MSG_ID_HEARTBEAT].payload(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, px4.base_mode(st.mode, st.armed),
                            px4.custom_mode(st.mode), system_status, 3)]

    def _sys_status(self) -> list[bytes]:
        v = self.vehicle
        fence = _GEOFENCE if v.flight.geofence_enabled else 0
        health = _SENSORS | (_PREARM if v.prearm_ok else 0) | (0 if v.flight.geofence_breached else _GEOFENCE)
        b = self.battery
        return [P[mav.MAVLINK_MSG_ID_SYS_STATUS].payload(_SENSORS | _PREARM | fence, _SENSORS | _PREARM | fence, health,
                            int(v.load_permille),
                            int(b.cell_voltage * BATTERY_CELLS * 1000), _clamp_i(b.current_a * 100, -1, 32767),
                            int(round(b.remaining * 100)), 0, min(v.errors_comm, UINT16_MAX), 0, 0, 0, 0, 0, 0, 0)]

    def _extended_sys_state(self) -> list[bytes]:
        return [P[mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE].payload(mav.MAV_VTOL_STATE_UNDEFINED, LANDED.get(self.status.landed_state, 0))]

    def _attitude(self) -> list[bytes]:
        (r, p, y), (wr, wp, wy) = self._euler or self.euler()
        return [_PK_ATTITUDE(self.time_boot_ms, r, p, y, wr, wp, wy)]

    def _attitude_quaternion(self) -> list[bytes]:
        q, _, (wr, wp, wy) = self._att or self.att()
        return [_PK_ATTITUDE_QUATERNION(self.time_boot_ms, q[0], q[1], q[2], q[3], wr, wp, wy, (0.0, 0.0, 0.0, 0.0))]

    def _local_position_ned(self) -> list[bytes]:
        (x, y, z), (vx, vy, vz) = self._pos or self.pos()
        return [_PK_LOCAL_POSITION_NED(self.time_boot_ms, x, y, z, vx, vy, vz)]

    def _global_position_int(self) -> list[bytes]:
        lat, lon, alt = self._geo or self.geo_fix()
        vn, ve, vd = (self._pos or self.pos())[1]
        yaw = (self._euler or self.euler())[0][2]
        hdg = round(math.degrees(yaw) * 100.0) % 36000
        rel = self.snap.position_enu_m[2]
        return [_PK_GLOBAL_POSITION_INT(self.time_boot_ms, round(lat * 1e7), round(lon * 1e7),
                                        round(alt * 1000), round(rel * 1000),
                                        _clamp_i(vn * 100, -32768, 32767), _clamp_i(ve * 100, -32768, 32767),
                                        _clamp_i(vd * 100, -32768, 32767), hdg)]

    def _gps_raw_int(self) -> list[bytes]:
        ms = self.snap.measured
        e, n, u = ms.gnss_position_enu_m
        lat, lon, alt = self.geo.enu_to_geodetic(e, n, u)
        vn, ve, _ = frames.enu_to_ned(ms.gnss_velocity_enu_m_s)
        speed = math.hypot(vn, ve)
        cog = round(math.degrees(math.atan2(ve, vn)) * 100) % 36000 if speed > 0.2 else UINT16_MAX
        noise = self.vehicle.config.simulation.gps_noise_m
        acc_mm = max(1, int(noise * 1000))
        alt_mm = round(alt * 1000)
        return [_PK_GPS_RAW_INT(ms.gnss_t_us, mav.GPS_FIX_TYPE_3D_FIX, round(lat * 1e7), round(lon * 1e7),
                                alt_mm, 80, 120, _clamp_i(speed * 100, 0, 65534), cog, 12,
                                alt_mm, acc_mm, acc_mm, 10, 0, 0)]

    def _home_position(self) -> list[bytes]:
        h = self.vehicle.home
        return [P[mav.MAVLINK_MSG_ID_HOME_POSITION].payload(int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)), int(round(h.alt_m * 1000)),
                              0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, self.snap.t_us)]

    def _position_target(self) -> list[bytes]:
        s = self.snap
        x, y, z = frames.enu_to_ned(s.reference_position_enu_m)
        vx, vy, vz = frames.enu_to_ned(s.reference_velocity_enu_m_s)
        yaw = frames.yaw_enu_to_ned(s.reference_yaw_rad)
        mask = 0b0000_1001_1100_0000  # acceleration and yaw rate ignored
        return [_PK_POSITION_TARGET_LOCAL_NED(self.time_boot_ms, mav.MAV_FRAME_LOCAL_NED, mask, x, y, z,
                                              vx, vy, vz, 0.0, 0.0, 0.0, yaw, 0.0)]

    def _servo_output_raw(self) -> list[bytes]:
        s = self.snap
        lim = self.vehicle.config.limits
        scale = self._servo_scale
        if scale is None or scale[0] is not lim:  # the limits object changes when a parameter does
            scale = self._servo_scale = (lim, 1000.0 / lim.rotor_speed_max_rad_s,
                                         500.0 / max(abs(lim.tilt_min_rad), abs(lim.tilt_max_rad)))
        _, kw, ka = scale
        w1, w2, w3, w4 = s.rotor_speed_rad_s
        a1, a2, a3, a4 = s.tilt_rad
        r1, r2, r3, r4 = int(1000 + kw * abs(w1)), int(1000 + kw * abs(w2)), int(1000 + kw * abs(w3)), int(1000 + kw * abs(w4))
        return [_PK_SERVO_OUTPUT_RAW(s.t_us & 0xFFFFFFFF, 0,
                                     r1 if r1 < 2000 else 2000, r2 if r2 < 2000 else 2000,
                                     r3 if r3 < 2000 else 2000, r4 if r4 < 2000 else 2000,
                                     _clamp_i(1500 + ka * a1, 1000, 2000), _clamp_i(1500 + ka * a2, 1000, 2000),
                                     _clamp_i(1500 + ka * a3, 1000, 2000), _clamp_i(1500 + ka * a4, 1000, 2000),
                                     0, 0, 0, 0, 0, 0, 0, 0)]

    def _actuator_output_status(self) -> list[bytes]:
        s = self.snap
        return [P[mav.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS].payload(s.t_us, 8, (*s.rotor_speed_rad_s, *s.tilt_rad) + (0.0,) * 24)]

    def _highres_imu(self) -> list[bytes]:
        ms = self.snap.measured
        ax, ay, az = frames.flu_to_frd(ms.accel_flu_m_s2)
        gx, gy, gz = frames.flu_to_frd(ms.gyro_flu_rad_s)
        mx, my, mz = frames.flu_to_frd(ms.mag_flu_gauss)
        return [_PK_HIGHRES_IMU(ms.imu_t_us, ax, ay, az, gx, gy, gz, mx, my, mz,
                                ms.pressure_hpa, 0.0, ms.pressure_altitude_m, ms.temperature_c, 0x1FFF, 0)]

    def _vfr_hud(self) -> list[bytes]:
        s = self.snap
        _, (vn, ve, vd) = self._pos or self.pos()
        yaw = (self._euler or self.euler())[0][2]
        cfg = self.vehicle.config
        w0, w1, w2 = cfg.plant.wind_enu_m_s
        v0, v1, v2 = s.velocity_enu_m_s
        # the sums keep the order (and so the bits) of sum() over the components
        air = math.sqrt((v0 - w0) ** 2 + (v1 - w1) ** 2 + (v2 - w2) ** 2)
        r1, r2, r3, r4 = s.rotor_speed_rad_s
        thr = (abs(r1) + abs(r2) + abs(r3) + abs(r4)) / (4 * cfg.limits.rotor_speed_max_rad_s) * 100
        heading = round(math.degrees(yaw)) % 360
        return [_PK_VFR_HUD(air, math.hypot(vn, ve), heading, _clamp_i(thr, 0, 100),
                            self.vehicle.home.alt_m + s.position_enu_m[2], -vd)]

    def _battery_status(self) -> list[bytes]:
        b = self.battery
        cells = [int(b.cell_voltage * 1000)] * BATTERY_CELLS + [UINT16_MAX] * (10 - BATTERY_CELLS)
        t_rem = int(b.remaining * BATTERY_CAPACITY_MAH * 3.6 / max(b.current_a, 1e-3)) if b.current_a > 0.1 else 0
        return [P[mav.MAVLINK_MSG_ID_BATTERY_STATUS].payload(0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, INT16_MAX, cells,
                              _clamp_i(b.current_a * 100, -1, 32767), int(b.consumed_mah),
                              int(b.energy_j / 100), int(round(b.remaining * 100)), min(t_rem, 2 ** 31 - 1),
                              mav.MAV_BATTERY_CHARGE_STATE_OK, (0, 0, 0, 0), 0, 0)]

    def _timesync(self) -> list[bytes]:
        # a request (tc1 = 0) stamped with our clock in ns; PX4 sends these on its API link
        return [_PK_TIMESYNC(0, self.snap.t_us * 1000)]

    def _system_time(self) -> list[bytes]:
        return [P[mav.MAVLINK_MSG_ID_SYSTEM_TIME].payload(self.epoch_us + self.snap.t_us, self.time_boot_ms)]

    def _odometry(self) -> list[bytes]:
        (x, y, z), v_ned = self._pos or self.pos()
        q, _, (wr, wp, wy) = self._att or self.att()
        # PX4 reports the velocity in the body frame: R_ned_frd^T v_ned.  0.0 + keeps the bits
        # of the matrix product this replaced (NumPy's matmul sums from +0.0, so an exactly
        # zero component is +0.0, never -0.0).
        bx, by, bz = frames.world_to_body(q, v_ned)
        return [_PK_ODOMETRY(self.snap.t_us, mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD, x, y, z, q,
                             0.0 + bx, 0.0 + by, 0.0 + bz, wr, wp, wy, _NAN_COV, _NAN_COV,
                             0, mav.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)]

    def _named_value_float(self) -> list[bytes]:
        s = self.snap
        t = self.time_boot_ms
        return [_PK_NAMED_VALUE_FLOAT(t, b"DET_RATIO", s.det_ratio), _PK_NAMED_VALUE_FLOAT(t, b"GAIT_PHASE", s.gait_phase)]

    def _named_value_int(self) -> list[bytes]:
        return [_PK_NAMED_VALUE_INT(self.time_boot_ms, b"SAT_COUNT", min(self.snap.saturated_steps, 2 ** 31 - 1))]

    def _mission_current(self) -> list[bytes]:
        v = self.vehicle
        return [P[mav.MAVLINK_MSG_ID_MISSION_CURRENT].payload(v.mission_seq, v.mission_total, v.mission_state, 1 if self.status.mode == "AUTO.MISSION"
                             else 0)]


#: STATUSTEXT's text field (char[50])
STATUSTEXT_CHUNK_BYTES = 50


def statustext_payloads(severity: int, text: str, text_id: int) -> list[bytes]:
    """STATUSTEXT, split into 50-byte chunks (MAVLink 2 id/chunk_seq) when longer."""
    raw = text.encode("utf-8", "replace")
    n = STATUSTEXT_CHUNK_BYTES
    if len(raw) <= n:
        return [P[mav.MAVLINK_MSG_ID_STATUSTEXT].payload(severity, raw, 0, 0)]
    chunks = [raw[i:i + n] for i in range(0, len(raw), n)]
    if len(raw) % n == 0:
        chunks.append(b"")  # receivers (QGC, MAVSDK) end a chunked text at a chunk shorter than 50
    return [P[mav.MAVLINK_MSG_ID_STATUSTEXT].payload(severity, c, text_id, k) for k, c in enumerate(chunks)]


def param_value_payload(name: str, wire_value: float, mav_type: int, count: int, index: int) -> bytes:
    return P[mav.MAVLINK_MSG_ID_PARAM_VALUE].payload(name.encode("ascii"), wire_value, mav_type, count, index)


def pack_float_bits(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]
