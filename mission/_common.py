"""What every mission script needs, in MAVLink only (pymavlink): connect, wait for health,
arm, change mode, take off, stream setpoints on the vehicle's clock, land.

Nothing here imports the simulator: these scripts fly PX4 SITL (and, best effort, ArduPilot
SITL) the same way.  From the package they import only PX4's mode table
(``tiltrotor_sitl.mavlink.px4``, pymavlink only), which is installed wherever they run (the
project's venv, the Docker image), so the table is written once.  Conventions:

* The vehicle's clock is ``time_boot_ms`` of the messages it sends (:attr:`Vehicle.now_ms`).
  Setpoint streams and in-flight timeouts count in that clock, so a mission is right at any
  simulation speed-up; a wall-clock watchdog (:data:`LINK_TIMEOUT_S`) ends a mission whose
  vehicle went silent, so every wait is bounded.
* Positions are MAVLink LOCAL_NED (x north, y east, z down), in metres.
* Every failure raises :class:`MissionError` with a sentence that says why; ``run_mission``
  turns it into one line on stderr and exit code 1.

Exit codes: 0 the mission succeeded, 1 it failed (message on stderr), 2 bad arguments,
3 it flew but a requested tracking check (``--max-rms-m``) failed, 130 Ctrl-C.
"""

from __future__ import annotations

import argparse
import math
import os
import stat
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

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

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_CHECK = 0, 1, 2, 3

#: what a setpoint-streaming script reads, in Hz of vehicle time (see :func:`lean_streams`):
#: LOCAL_POSITION_NED carries the clock the setpoints follow (a tick every 20 ms) and the track
LEAN_STREAMS_HZ = {mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0, mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
                   mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0}
#: the streams of PX4's onboard (API) link above 5 Hz that no script here reads
UNREAD_STREAMS = (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                  mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                  mavlink.MAVLINK_MSG_ID_ODOMETRY, mavlink.MAVLINK_MSG_ID_WIND_COV, mavlink.MAVLINK_MSG_ID_VFR_HUD,
                  mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
                  mavlink.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT, mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS)

# ArduCopter equivalents of the PX4 modes these scripts use
ARDUPILOT_MODES = {"OFFBOARD": "GUIDED", "AUTO.LOITER": "LOITER", "AUTO.MISSION": "AUTO",
                   "AUTO.LAND": "LAND", "AUTO.RTL": "RTL", "POSCTL": "POSHOLD"}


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


# ---------------------------------------------------------------------- the narrative steps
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


def lean_streams(v: Vehicle) -> None:
    """Ask the link for what the script reads and stop the fast streams it does not read.

    Decision: a script that streams setpoints on the vehicle's clock must keep up with
    everything the link sends.  PX4's onboard link sends about 430 messages per vehicle second;
    at a 25x simulation speed-up that is ~11 000 a wall second, more than pymavlink parses on a
    busy core.  The script then falls behind, its clock lags the vehicle's, its setpoints arrive
    late, and after COM_OF_LOSS_T the vehicle leaves OFFBOARD.  So, as MAVSDK sets the rate of
    each telemetry it subscribes to, the script sets LEAN_STREAMS_HZ and stops UNREAD_STREAMS
    (SET_MESSAGE_INTERVAL, -1 = off).  The rates belong to this link only; PX4 keeps them until
    it reboots, tiltrotor-sitl until the link's clients have been silent for 10 s.  A refusal is
    not an error (an autopilot may not offer a message): the script reads what arrives."""
    refused = []
    for msgid, hz in [*LEAN_STREAMS_HZ.items(), *((m, 0.0) for m in UNREAD_STREAMS)]:
        interval_us = 1e6 / hz if hz > 0 else -1
        result = v.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, interval_us,
                           what=f"SET_MESSAGE_INTERVAL {msgid}")
        if result != mavlink.MAV_RESULT_ACCEPTED:
            refused.append(f"{mavlink.mavlink_map[msgid].msgname} {result_name(result)}")
    kept = ", ".join(f"{mavlink.mavlink_map[m].msgname} {hz:g} Hz" for m, hz in LEAN_STREAMS_HZ.items())
    say(f"streams: {kept}; {len(UNREAD_STREAMS)} unread fast streams off"
        + (f" (refused: {'; '.join(refused)})" if refused else ""))


def wait_for_health(v: Vehicle, *, vehicle_s: float = 30.0) -> None:
    """Wait for what MAVSDK's health_all_ok wants: healthy sensors, a local position, a home."""
    say("waiting for health: sensors, local position, home ...")

    def ready() -> bool:
        if v.home is None and time.monotonic() - v._last_home_req_wall > 2.0:
            v._last_home_req_wall = time.monotonic()  # MAVSDK asks every 2 s until one arrives
            v.conn.mav.command_long_send(v.system, v.component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                         mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
        return v.sensors_ok and v.position is not None and v.home is not None

    try:
        v.wait_for(ready, "health", vehicle_s=vehicle_s)
    except MissionError:
        missing = [what for what, ok in (("healthy gyro/accel/GPS in SYS_STATUS", v.sensors_ok),
                                         ("LOCAL_POSITION_NED", v.position is not None),
                                         ("HOME_POSITION", v.home is not None)) if not ok]
        raise MissionError(f"vehicle not healthy after {vehicle_s:g} s (vehicle time): "
                           f"no {', no '.join(missing)}") from None
    lat, lon, alt = v.home
    say(f"healthy: home {lat:.6f}, {lon:.6f}, {alt:.1f} m AMSL; "
        f"position N {v.position.x:.2f} E {v.position.y:.2f} D {v.position.z:.2f} m")


def set_mode(v: Vehicle, name: str, *, vehicle_s: float = 5.0) -> None:
    """Switch to a PX4 mode (DO_SET_MODE, as MAVSDK does) and wait for the HEARTBEAT to show it."""
    if v.autopilot == mavlink.MAV_AUTOPILOT_PX4:
        main, sub = px4.PX4_MODES[name]
        v.require(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub,
                  what=f"mode {name}")
        shown = name
    else:
        shown = ARDUPILOT_MODES.get(name, name)
        mapping = v.conn.mode_mapping() or {}
        if shown not in mapping:
            raise MissionError(f"mode {name} ({shown}) is not offered by this autopilot")
        v.require(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mapping[shown],
                  what=f"mode {shown}")
    v.wait_for(lambda: v.mode == shown, f"the HEARTBEAT to show mode {shown}", vehicle_s=vehicle_s)
    say(f"mode {shown}")


def arm(v: Vehicle) -> None:
    if v.autopilot == mavlink.MAV_AUTOPILOT_PX4 and v.mode in ("AUTO.LAND", "AUTO.RTL"):
        set_mode(v, "AUTO.LOITER")  # PX4 does not arm in LAND or RTL (a previous flight ended there)
    say("arming ...")
    v.require(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, what="arming")
    v.wait_for(lambda: v.armed, "the HEARTBEAT to show armed", vehicle_s=5.0)
    say("armed")


def takeoff(v: Vehicle, altitude_m: float, *, vehicle_s: float = 60.0) -> None:
    """NAV_TAKEOFF to ``altitude_m`` above home (param7 is AMSL, as QGC and MAVSDK send it)."""
    say(f"taking off to {altitude_m:g} m ...")
    amsl = v.home[2] + altitude_m
    v.require(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, amsl, what="takeoff")
    v.wait_for(lambda: v.position is not None and -v.position.z >= altitude_m - 0.1
               and abs(v.position.vz) < 0.2, f"the vehicle to reach {altitude_m:g} m", vehicle_s=vehicle_s)
    say(f"at {-v.position.z:.2f} m")


def land(v: Vehicle, *, vehicle_s: float = 120.0) -> None:
    """NAV_LAND, then wait until landed and disarmed (disarming ourselves if it does not)."""
    say("landing ...")
    v.require(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan, what="land")
    v.wait_for(lambda: v.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND or not v.armed,
               "touchdown", vehicle_s=vehicle_s)
    say("landed")
    try:
        v.wait_for(lambda: not v.armed, "auto-disarm", vehicle_s=5.0)
    except MissionError:
        v.require(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, what="disarming")
        v.wait_for(lambda: not v.armed, "the HEARTBEAT to show disarmed", vehicle_s=5.0)
    say("disarmed")


# ---------------------------------------------------------------------- metrics and CLI
def rms(values: Iterable[float]) -> float:
    vals = list(values)
    return math.sqrt(sum(x * x for x in vals) / len(vals)) if vals else math.nan


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--url", default=DEFAULT_URL,
                        help=f"pymavlink URL of the vehicle's link (default: {DEFAULT_URL}, the API link)")
    parser.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                        help="wall seconds to wait for the vehicle's first HEARTBEAT (default 10)")


def add_stream_argument(parser: argparse.ArgumentParser) -> None:
    """For the scripts that stream setpoints (see :func:`lean_streams`)."""
    parser.add_argument("--keep-streams", action="store_true",
                        help="leave the link's stream rates as they are (default: ask for what the script "
                             "reads and stop the fast streams it does not read, to keep up at any speed-up)")


#: an input file (a .plan) is at most this big: a 1000-item QGC plan is ~0.5 MB
INPUT_MAX_BYTES = 8 << 20


def read_input_file(path: str, cap_bytes: int = INPUT_MAX_BYTES) -> bytes:
    """The bytes of a small regular file, or MissionError naming the path and why not: a FIFO,
    device (/dev/zero) or folder is refused before it is opened, and at most cap+1 bytes are
    read, so no input file can hang or exhaust the script.  The same rule as the simulator's
    tiltrotor_sitl/core/safe_files.py, kept here because these scripts never import the simulator."""
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            kind = "a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode) else \
                "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "not a regular file"
            raise MissionError(f"{path}: is {kind}, not a regular file")
        if st.st_size > cap_bytes:
            raise MissionError(f"{path}: {st.st_size} bytes, larger than the {cap_bytes} allowed")
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise MissionError(f"{path}: not a regular file")
            data = b""
            while len(data) <= cap_bytes and (chunk := os.read(fd, cap_bytes + 1 - len(data))):
                data += chunk
        finally:
            os.close(fd)
    except FileNotFoundError:
        raise MissionError(f"{path}: no such file") from None
    except (OSError, ValueError) as exc:
        raise MissionError(f"{path}: cannot read it: {getattr(exc, 'strerror', None) or exc}") from None
    if len(data) > cap_bytes:
        raise MissionError(f"{path}: grew beyond the {cap_bytes} bytes allowed while being read")
    return data


def positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def run_mission(body: Callable[[], int]) -> int:
    """Run a mission body; a MissionError becomes one line on stderr and exit code 1."""
    try:
        return body()
    except MissionError as exc:
        print(f"mission failed: {exc}", file=sys.stderr, flush=True)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("mission interrupted", file=sys.stderr, flush=True)
        return 130
