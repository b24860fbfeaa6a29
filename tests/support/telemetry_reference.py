"""The telemetry builders as they were before the fast path (commit aa29f99's mavlink/codec.py):
the oracle that tests/unit/test_telemetry_bytes.py holds the fast builders to, byte for byte.

Frozen on purpose: it is the *old* code path, kept only here so the new one can be compared
with it for random snapshots.  When a message's content is changed on purpose, change the
builder in mavlink/codec.py and this one the same way (or drop the message from the test)."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mav

from tiltrotor_sitl.core import frames
from tiltrotor_sitl.core.geodesy import LocalGeodetic
from tiltrotor_sitl.core.snapshot import Snapshot
from tiltrotor_sitl.mavlink import px4
from tiltrotor_sitl.mavlink.battery import (BATTERY_CAPACITY_MAH, BATTERY_CELLS, BATTERY_EFFICIENCY, CELL_EMPTY_V,
                                            CELL_FULL_V)
from tiltrotor_sitl.mavlink.codec import INT16_MAX, LANDED, P, UINT16_MAX, _GEOFENCE, _PREARM, _SENSORS
from tiltrotor_sitl.mavlink.px4_messages import Px4Messages


def _clamp_i(v: float, lo: int, hi: int) -> int:
    if v != v:  # NaN
        return 0
    return int(max(lo, min(hi, v)))


class Battery:
    """Energy drawn by the rotors, integrated at each loop iteration (simulation time)."""

    def __init__(self) -> None:
        self.energy_j = 0.0
        self.power_w = 0.0
        self._t_us: int | None = None

    def update(self, t_us: int, snap: Snapshot, k_m: float) -> None:
        w = snap.rotor_speed_rad_s
        self.power_w = (k_m * (abs(w[0]) ** 3 + abs(w[1]) ** 3 + abs(w[2]) ** 3 + abs(w[3]) ** 3)
                        / BATTERY_EFFICIENCY) if snap.armed else 0.0
        if self._t_us is not None and t_us > self._t_us:
            self.energy_j += self.power_w * (t_us - self._t_us) * 1e-6
        self._t_us = t_us

    @property
    def remaining(self) -> float:
        # capacity in joules at the mean cell voltage
        cap_j = BATTERY_CAPACITY_MAH * 3.6 * BATTERY_CELLS * 0.5 * (CELL_FULL_V + CELL_EMPTY_V)
        return max(0.0, 1.0 - self.energy_j / cap_j)

    @property
    def cell_voltage(self) -> float:
        return CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * self.remaining

    @property
    def current_a(self) -> float:
        return self.power_w / (self.cell_voltage * BATTERY_CELLS)

    @property
    def consumed_mah(self) -> float:
        return (1.0 - self.remaining) * BATTERY_CAPACITY_MAH


class ReferenceTelemetry(Px4Messages):
    """Payload builders over the current snapshot; ``vehicle`` supplies what the snapshot lacks
    (mode, home, limits, mission progress, pre-arm state)."""

    def __init__(self, vehicle, geo: LocalGeodetic, epoch_us: int):
        self.vehicle = vehicle
        self.geo = geo
        self.epoch_us = epoch_us
        self.battery = Battery()
        self.snap: Snapshot | None = None
        self.status = None
        self._cache: dict[int, list[bytes]] = {}
        self._failed: set[int] = set()
        self._att = None
        self._euler = None
        self._rot = None
        self._pos = None
        self._geo = None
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
            **self.px4_builders(),
        }
        self.streamable = frozenset(self.builders) - {mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION}

    # ------------------------------------------------------------------ per iteration
    def begin(self, snap: Snapshot, status) -> None:
        self.snap = snap
        self.status = status
        self._cache.clear()
        self._att = self._pos = self._geo = self._euler = self._rot = None
        self.battery.update(snap.t_us, snap, self.vehicle.config.vehicle.k_m_N_m_s2_rad2)

    def payloads(self, msgid: int) -> list[bytes]:
        out = self._cache.get(msgid)
        if out is None:
            try:
                out = self.builders[msgid]()
            except Exception as exc:  # a value out of a field's range: skip the message, say so once
                if msgid not in self._failed:
                    self._failed.add(msgid)
                    self.vehicle.report_exception(f"building {mav.mavlink_map[msgid].msgname}", exc)
                out = []
            if isinstance(out, bytes):
                out = [out]
            self._cache[msgid] = out
        return out

    # ------------------------------------------------------------------ shared values
    def euler(self):
        """(roll, pitch, yaw) NED/FRD, and body rates FRD: what ATTITUDE needs (100 Hz on the API link)."""
        if self._euler is None:
            s = self.snap
            self._euler = (frames.euler_ned_frd_from_euler_enu_flu(*s.euler_rad),
                           frames.flu_to_frd(s.omega_flu_rad_s))
        return self._euler

    def att(self):
        """(q_ned_frd (w,x,y,z), (roll, pitch, yaw) NED/FRD, body rates FRD)."""
        if self._att is None:
            rpy, rates = self.euler()
            q = frames.quat_enu_flu_to_ned_frd(self.snap.quat_enu_flu)
            self._att = (q, rpy, rates)
        return self._att

    def rot(self):
        """R_ned_frd (world NED <- body FRD) as a matrix."""
        if self._rot is None:
            self._rot = frames.quat_to_matrix(self.att()[0])
        return self._rot

    def pos(self):
        """(position NED, velocity NED)."""
        if self._pos is None:
            s = self.snap
            self._pos = (frames.enu_to_ned(s.position_enu_m), frames.enu_to_ned(s.velocity_enu_m_s))
        return self._pos

    def geo_fix(self):
        if self._geo is None:
            p = self.snap.position_enu_m
            self._geo = self.geo.enu_to_geodetic(p[0], p[1], p[2])
        return self._geo

    @property
    def time_boot_ms(self) -> int:
        return (self.snap.t_us // 1000) & 0xFFFFFFFF

    # ------------------------------------------------------------------ builders
    def _heartbeat(self) -> bytes:
        st = self.status
        system_status = (mav.MAV_STATE_CRITICAL if st.failsafe else
                         mav.MAV_STATE_ACTIVE if st.armed else mav.MAV_STATE_STANDBY)
        return P[mav.MAVLINK_MSG_ID_HEARTBEAT].payload(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, px4.base_mode(st.mode, st.armed),
                            px4.custom_mode(st.mode), system_status, 3)

    def _sys_status(self) -> bytes:
        v = self.vehicle
        fence = _GEOFENCE if v.flight.geofence_enabled else 0
        health = _SENSORS | (_PREARM if v.prearm_ok else 0) | (0 if v.flight.geofence_breached else _GEOFENCE)
        b = self.battery
        return P[mav.MAVLINK_MSG_ID_SYS_STATUS].payload(_SENSORS | _PREARM | fence, _SENSORS | _PREARM | fence, health,
                            int(v.load_permille),
                            int(b.cell_voltage * BATTERY_CELLS * 1000), _clamp_i(b.current_a * 100, -1, 32767),
                            int(round(b.remaining * 100)), 0, min(v.errors_comm, UINT16_MAX), 0, 0, 0, 0, 0, 0, 0)

    def _extended_sys_state(self) -> bytes:
        return P[mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE].payload(mav.MAV_VTOL_STATE_UNDEFINED, LANDED.get(self.status.landed_state, 0))

    def _attitude(self) -> bytes:
        (r, p, y), (wr, wp, wy) = self.euler()
        return P[mav.MAVLINK_MSG_ID_ATTITUDE].payload(self.time_boot_ms, r, p, y, wr, wp, wy)

    def _attitude_quaternion(self) -> bytes:
        q, _, (wr, wp, wy) = self.att()
        return P[mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION].payload(self.time_boot_ms, q[0], q[1], q[2], q[3], wr, wp, wy, (0.0, 0.0, 0.0, 0.0))

    def _local_position_ned(self) -> bytes:
        (x, y, z), (vx, vy, vz) = self.pos()
        return P[mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED].payload(self.time_boot_ms, x, y, z, vx, vy, vz)

    def _global_position_int(self) -> bytes:
        lat, lon, alt = self.geo_fix()
        _, (vn, ve, vd) = self.pos()
        (_, _, yaw), _ = self.euler()
        hdg = int(round(math.degrees(yaw) * 100.0)) % 36000
        rel = self.snap.position_enu_m[2]
        return P[mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT].payload(self.time_boot_ms, int(round(lat * 1e7)), int(round(lon * 1e7)),
                             int(round(alt * 1000)), int(round(rel * 1000)),
                             _clamp_i(vn * 100, -32768, 32767), _clamp_i(ve * 100, -32768, 32767),
                             _clamp_i(vd * 100, -32768, 32767), hdg)

    def _gps_raw_int(self) -> bytes:
        ms = self.snap.measured
        g = ms.gnss_position_enu_m
        lat, lon, alt = self.geo.enu_to_geodetic(g[0], g[1], g[2])
        vn, ve, _ = frames.enu_to_ned(ms.gnss_velocity_enu_m_s)
        speed = math.hypot(vn, ve)
        cog = int(round(math.degrees(math.atan2(ve, vn)) * 100)) % 36000 if speed > 0.2 else UINT16_MAX
        noise = self.vehicle.config.simulation.gps_noise_m
        acc_mm = max(1, int(noise * 1000))
        return P[mav.MAVLINK_MSG_ID_GPS_RAW_INT].payload(ms.gnss_t_us, mav.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)), int(round(lon * 1e7)),
                             int(round(alt * 1000)), 80, 120, _clamp_i(speed * 100, 0, 65534), cog, 12,
                             int(round(alt * 1000)), acc_mm, acc_mm, 10, 0, 0)

    def _home_position(self) -> bytes:
        h = self.vehicle.home
        return P[mav.MAVLINK_MSG_ID_HOME_POSITION].payload(int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)), int(round(h.alt_m * 1000)),
                              0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, self.snap.t_us)

    def _position_target(self) -> bytes:
        s = self.snap
        p = frames.enu_to_ned(s.reference_position_enu_m)
        v = frames.enu_to_ned(s.reference_velocity_enu_m_s)
        yaw = frames.yaw_enu_to_ned(s.reference_yaw_rad)
        mask = 0b0000_1001_1100_0000  # acceleration and yaw rate ignored
        return P[mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED].payload(self.time_boot_ms, mav.MAV_FRAME_LOCAL_NED, mask, float(p[0]), float(p[1]), float(p[2]),
                             float(v[0]), float(v[1]), float(v[2]), 0.0, 0.0, 0.0, yaw, 0.0)

    def _servo_output_raw(self) -> bytes:
        s = self.snap
        lim = self.vehicle.config.limits
        wmax = lim.rotor_speed_max_rad_s
        tmax = max(abs(lim.tilt_min_rad), abs(lim.tilt_max_rad))
        w1, w2, w3, w4 = s.rotor_speed_rad_s
        a1, a2, a3, a4 = s.tilt_rad
        kw = 1000.0 / wmax
        ka = 500.0 / tmax
        rot = (min(2000, int(1000 + kw * abs(w1))), min(2000, int(1000 + kw * abs(w2))),
               min(2000, int(1000 + kw * abs(w3))), min(2000, int(1000 + kw * abs(w4))))
        tilt = (_clamp_i(1500 + ka * a1, 1000, 2000), _clamp_i(1500 + ka * a2, 1000, 2000),
                _clamp_i(1500 + ka * a3, 1000, 2000), _clamp_i(1500 + ka * a4, 1000, 2000))
        return P[mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW].payload(s.t_us & 0xFFFFFFFF, 0, *rot, *tilt, 0, 0, 0, 0, 0, 0, 0, 0)

    def _actuator_output_status(self) -> bytes:
        s = self.snap
        return P[mav.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS].payload(s.t_us, 8, (*s.rotor_speed_rad_s, *s.tilt_rad) + (0.0,) * 24)

    def _highres_imu(self) -> bytes:
        ms = self.snap.measured
        acc = frames.flu_to_frd(ms.accel_flu_m_s2)
        gyr = frames.flu_to_frd(ms.gyro_flu_rad_s)
        mag = frames.flu_to_frd(ms.mag_flu_gauss)
        return P[mav.MAVLINK_MSG_ID_HIGHRES_IMU].payload(ms.imu_t_us, acc[0], acc[1], acc[2], gyr[0], gyr[1], gyr[2], mag[0], mag[1], mag[2],
                              ms.pressure_hpa, 0.0, ms.pressure_altitude_m, ms.temperature_c, 0x1FFF, 0)

    def _vfr_hud(self) -> bytes:
        s = self.snap
        _, (vn, ve, vd) = self.pos()
        (_, _, yaw), _ = self.euler()
        wind = self.vehicle.config.plant.wind_enu_m_s
        v = s.velocity_enu_m_s
        air = math.sqrt(sum((v[k] - wind[k]) ** 2 for k in range(3)))
        wmax = self.vehicle.config.limits.rotor_speed_max_rad_s
        thr = sum(abs(x) for x in s.rotor_speed_rad_s) / (4 * wmax) * 100
        heading = int(round(math.degrees(yaw))) % 360
        return P[mav.MAVLINK_MSG_ID_VFR_HUD].payload(air, math.hypot(vn, ve), heading, _clamp_i(thr, 0, 100),
                             self.vehicle.home.alt_m + s.position_enu_m[2], -vd)

    def _battery_status(self) -> bytes:
        b = self.battery
        cells = [int(b.cell_voltage * 1000)] * BATTERY_CELLS + [UINT16_MAX] * (10 - BATTERY_CELLS)
        t_rem = int(b.remaining * BATTERY_CAPACITY_MAH * 3.6 / max(b.current_a, 1e-3)) if b.current_a > 0.1 else 0
        return P[mav.MAVLINK_MSG_ID_BATTERY_STATUS].payload(0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, INT16_MAX, cells,
                              _clamp_i(b.current_a * 100, -1, 32767), int(b.consumed_mah),
                              int(b.energy_j / 100), int(round(b.remaining * 100)), min(t_rem, 2 ** 31 - 1),
                              mav.MAV_BATTERY_CHARGE_STATE_OK, (0, 0, 0, 0), 0, 0)

    def _timesync(self) -> bytes:
        # a request (tc1 = 0) stamped with our clock in ns; PX4 sends these on its API link
        return P[mav.MAVLINK_MSG_ID_TIMESYNC].payload(0, self.snap.t_us * 1000)

    def _system_time(self) -> bytes:
        return P[mav.MAVLINK_MSG_ID_SYSTEM_TIME].payload(self.epoch_us + self.snap.t_us, self.time_boot_ms)

    def _odometry(self) -> bytes:
        (x, y, z), v_ned = self.pos()
        q, _, (wr, wp, wy) = self.att()
        v_frd = self.rot().T @ v_ned  # PX4 reports the velocity in the body frame
        nan_cov = (math.nan,) + (0.0,) * 20
        return P[mav.MAVLINK_MSG_ID_ODOMETRY].payload(self.snap.t_us, mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD, x, y, z, q,
                              float(v_frd[0]), float(v_frd[1]), float(v_frd[2]), wr, wp, wy, nan_cov, nan_cov,
                              0, mav.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)

    def _named_value_float(self) -> list[bytes]:
        s = self.snap
        t = self.time_boot_ms
        return [P[mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT].payload(t, b"DET_RATIO", s.det_ratio), P[mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT].payload(t, b"GAIT_PHASE", s.gait_phase)]

    def _named_value_int(self) -> bytes:
        return P[mav.MAVLINK_MSG_ID_NAMED_VALUE_INT].payload(self.time_boot_ms, b"SAT_COUNT", min(self.snap.saturated_steps, 2 ** 31 - 1))

    def _mission_current(self) -> bytes:
        v = self.vehicle
        return P[mav.MAVLINK_MSG_ID_MISSION_CURRENT].payload(v.mission_seq, v.mission_total, v.mission_state, 1 if self.status.mode == "AUTO.MISSION"
                             else 0)
