"""A mission script's link to one vehicle, in MAVLink only (pymavlink): what the vehicle last
said (mode, armed, position, acknowledgements, on its own clock ``time_boot_ms``), setpoints
streamed on that clock, waits bounded in vehicle time and by a wall-clock watchdog, and
``connect``.  The narrative steps built on it (arm, take off, land, ...) are ``_common.py``.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Callable

os.environ.setdefault("MAVLINK20", "1")  # MISSION_ITEM_INT's mission_type needs MAVLink 2
from pymavlink import mavutil  # noqa: E402

# PX4's mode table, defined once in the package (a MAVLink-only module: pymavlink and nothing
# of the simulator; tests/unit/test_architecture.py holds that this is all a mission imports)
from tiltrotor_sitl.mavlink import px4  # noqa: E402

mavlink = mavutil.mavlink

DEFAULT_URL = "udpin:127.0.0.1:14540"  # the API link of PX4 SITL (and of tiltrotor-sitl run)
#: the vehicle is lost when nothing arrives for this long (wall seconds)
LINK_TIMEOUT_S = 5.0
#: a wait (an answer, a mode change) lasts at least this much wall time, whatever the speed-up
MIN_WAIT_WALL_S = 2.0
#: position/velocity setpoints: ignore acceleration, yaw and yaw rate (docs/mavlink.md)
TYPE_MASK_POS_VEL = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
                     | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                     | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)  # 3520
TYPE_MASK_POS = (TYPE_MASK_POS_VEL | mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
                 | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)  # 3576
SETPOINT_PERIOD_MS = 50  # 20 Hz of vehicle time

class MissionError(Exception):
    """A mission step failed; the message says which and why."""


def say(text: str) -> None:
    print(text, flush=True)


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.replace("MAV_RESULT_", "") if entry else str(result)


@dataclass
class Sample:
    """A LOCAL_POSITION_NED: position and velocity (NED, m and m/s) at vehicle time t_ms."""

    t_ms: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float


@dataclass
class Setpoint:
    x: float
    y: float
    z: float
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0


@dataclass
class Vehicle:
    """One vehicle on one MAVLink connection, and what it last said."""

    url: str
    conn: object = None
    system: int = 0
    component: int = 1
    autopilot: int = 0
    now_ms: int = 0
    mode: str = ""
    armed: bool = False
    landed_state: int = 0
    position: Sample | None = None
    home: tuple[float, float, float] | None = None  # lat, lon (deg), alt AMSL (m)
    sensors_ok: bool = False
    statustexts: list[str] = field(default_factory=list)
    acks: dict[int, int] = field(default_factory=dict)
    listeners: list[Callable[[object], None]] = field(default_factory=list)
    setpoint_source: Callable[[int], Setpoint | None] | None = None
    _next_setpoint_ms: int = 0
    _last_rx_wall: float = 0.0
    _last_hb_wall: float = 0.0
    _last_home_req_wall: float = 0.0

    # ------------------------------------------------------------------ link
    def open(self) -> None:
        try:
            self.conn = mavutil.mavlink_connection(self.url, source_system=245, source_component=190,
                                                   dialect="common")
        except Exception as exc:
            raise MissionError(f"cannot open {self.url}: {exc}") from None

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()

    def __enter__(self) -> "Vehicle":
        return self

    def __exit__(self, *exc) -> None:
        self.close()  # whatever ended the mission, the connection is closed

    def _send_heartbeat(self) -> None:
        # a ground station says it is there once a second; PX4 and the SITL answer it
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self._last_hb_wall = time.monotonic()

    def pump(self, wall_s: float = 0.02) -> None:
        """Receive for up to ``wall_s``, update the vehicle state, keep setpoints streaming."""
        deadline = time.monotonic() + wall_s
        while True:
            if self.system and time.monotonic() - self._last_hb_wall >= 1.0:
                self._send_heartbeat()
            left = deadline - time.monotonic()
            msg = self.conn.recv_match(blocking=left > 0, timeout=max(left, 0.0))
            if msg is None:
                if time.monotonic() >= deadline:
                    break
                continue
            self._handle(msg)
            if time.monotonic() >= deadline:
                break
        if self.system and self._last_rx_wall and time.monotonic() - self._last_rx_wall > LINK_TIMEOUT_S:
            raise MissionError(f"lost the vehicle: nothing received on {self.url} for {LINK_TIMEOUT_S:g} s")

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        if self.system and msg.get_srcSystem() != self.system:
            return
        self._last_rx_wall = time.monotonic()
        t = getattr(msg, "time_boot_ms", None)
        if t is not None and msg.get_srcComponent() == self.component and t > self.now_ms:
            self.now_ms = int(t)
            self._stream_setpoint()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == self.component:
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if self.autopilot == mavlink.MAV_AUTOPILOT_PX4:
                self.mode = px4.mode_name(msg.custom_mode)
            else:
                self.mode = mavutil.mode_string_v10(msg)
        elif kind == "LOCAL_POSITION_NED":
            self.position = Sample(int(msg.time_boot_ms), msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif kind == "HOME_POSITION":
            self.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        elif kind == "SYS_STATUS":
            need = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | mavlink.MAV_SYS_STATUS_SENSOR_GPS)
            self.sensors_ok = (msg.onboard_control_sensors_health & need) == need
        elif kind == "COMMAND_ACK":
            self.acks[msg.command] = msg.result
        elif kind == "STATUSTEXT":
            text = msg.text.rstrip("\x00") if isinstance(msg.text, str) else str(msg.text)
            self.statustexts.append(text)
            say(f"  vehicle: {text}")
        for listener in self.listeners:
            listener(msg)

    # ------------------------------------------------------------------ setpoints
    def _stream_setpoint(self) -> None:
        """Send the current setpoint when the vehicle clock crosses the next 50 ms mark."""
        if self.setpoint_source is None or self.now_ms < self._next_setpoint_ms:
            return
        self._next_setpoint_ms = (self.now_ms // SETPOINT_PERIOD_MS + 1) * SETPOINT_PERIOD_MS
        sp = self.setpoint_source(self.now_ms)
        if sp is not None:
            self.send_setpoint(sp)

    def send_setpoint(self, sp: Setpoint, type_mask: int = TYPE_MASK_POS_VEL) -> None:
        self.conn.mav.set_position_target_local_ned_send(
            self.now_ms, self.system, self.component, mavlink.MAV_FRAME_LOCAL_NED, type_mask,
            sp.x, sp.y, sp.z, sp.vx, sp.vy, sp.vz, 0.0, 0.0, 0.0, 0.0, 0.0)

    # ------------------------------------------------------------------ waiting
    def wait_for(self, predicate: Callable[[], bool], what: str, *, vehicle_s: float,
                 wall_min_s: float = MIN_WAIT_WALL_S) -> None:
        """Pump until ``predicate()``; MissionError once ``vehicle_s`` of vehicle time *and*
        ``wall_min_s`` of wall time have passed (at a high speed-up a few vehicle seconds are
        a blink of wall time, too short for a busy machine to answer)."""
        start, start_wall = self.now_ms, time.monotonic()
        while not predicate():
            self.pump()
            if (self.now_ms - start > vehicle_s * 1000.0
                    and time.monotonic() - start_wall > wall_min_s):
                raise MissionError(f"timed out after {vehicle_s:g} s (vehicle time) waiting for {what}")

    def fly_for(self, vehicle_s: float, tick: Callable[[], None] | None = None) -> None:
        """Keep the link (and any setpoint stream) going for ``vehicle_s`` of vehicle time."""
        end = self.now_ms + vehicle_s * 1000.0
        while self.now_ms < end:
            self.pump()
            if tick:
                tick()

    # ------------------------------------------------------------------ commands
    def command(self, command: int, *params: float, what: str, vehicle_s: float = 3.0,
                attempts: int = 3) -> int:
        """COMMAND_LONG, answered by COMMAND_ACK (resent if no answer); returns the result."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(attempts):
            self.acks.pop(command, None)
            self.conn.mav.command_long_send(self.system, self.component, command, attempt, *p)
            start_ms, start_wall = self.now_ms, time.monotonic()
            while command not in self.acks:
                self.pump()
                # resend after vehicle_s of vehicle time (and MIN_WAIT_WALL_S of wall time)
                waited_wall = time.monotonic() - start_wall
                if self.now_ms - start_ms > vehicle_s * 1000.0 and waited_wall > MIN_WAIT_WALL_S:
                    break
            if command in self.acks:
                return self.acks[command]
        raise MissionError(f"no COMMAND_ACK for {what} after {attempts} attempts")

    def require(self, command: int, *params: float, what: str, vehicle_s: float = 3.0) -> None:
        n_texts = len(self.statustexts)
        result = self.command(command, *params, what=what, vehicle_s=vehicle_s)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            # the vehicle's STATUSTEXT usually says why
            self.pump(0.1)
            why = "; ".join(self.statustexts[n_texts:]) or "no reason given"
            raise MissionError(f"{what} refused ({result_name(result)}): {why}")


def connect(url: str, *, wall_s: float = 10.0) -> Vehicle:
    """Open ``url`` and wait for an autopilot's HEARTBEAT (component 1)."""
    say(f"connecting to {url} ...")
    v = Vehicle(url)
    v.open()
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        msg = v.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        if msg is None or msg.get_srcComponent() != 1 or msg.type == mavlink.MAV_TYPE_GCS:
            continue
        v.system, v.component, v.autopilot = msg.get_srcSystem(), msg.get_srcComponent(), msg.autopilot
        v.conn.target_system, v.conn.target_component = v.system, v.component
        v._last_rx_wall = time.monotonic()
        v._handle(msg)
        v._send_heartbeat()
        # learn the vehicle's clock before anything is timed on it
        while v.now_ms == 0 and time.monotonic() < deadline:
            v.pump(0.05)
        if v.now_ms == 0:
            break
        ap = mavlink.enums["MAV_AUTOPILOT"][msg.autopilot].name.replace("MAV_AUTOPILOT_", "")
        say(f"connected: system {v.system}, autopilot {ap}, mode {v.mode or '?'}")
        return v
    v.close()
    if v.system:
        raise MissionError(f"vehicle {v.system} on {url} sends no time_boot_ms (no ATTITUDE, LOCAL_POSITION_NED, ...) "
                           f"within {wall_s:g} s")
    raise MissionError(f"no vehicle: no HEARTBEAT from an autopilot on {url} within {wall_s:g} s")
