"""The narrative steps every mission script takes, in MAVLink only (pymavlink): wait for
health, arm, change mode, take off, land, and the scripts' command line (arguments, exit
codes).  The link to the vehicle (``connect``, setpoint streams on the vehicle's clock) is
``_vehicle.py``; reading an input file is ``_files.py``.

Nothing here imports the simulator: these scripts fly PX4 SITL (and, best effort, ArduPilot
SITL) the same way.  From the package they import only PX4's mode table
(``tiltrotor_sitl.mavlink.px4``, pymavlink only) and the argparse types
(``tiltrotor_sitl.argtypes``, the standard library only), which are installed wherever they
run (the project's venv, the Docker image), so each is written once.  Conventions:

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
import sys
import time
from typing import Callable, Iterable

from _vehicle import DEFAULT_URL, MissionError, Vehicle, mavlink, px4, result_name, say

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

def lift_off(v: Vehicle, altitude_m: float, *, keep_streams: bool = False) -> None:
    """The start of every setpoint-streaming mission: lean streams (unless ``keep_streams``),
    healthy, armed, hovering at ``altitude_m`` above home."""
    if not keep_streams:
        lean_streams(v)  # keep up with the vehicle's clock at any speed-up
    wait_for_health(v)
    arm(v)
    takeoff(v, altitude_m)


def stop_streaming(v: Vehicle, *, land_after: bool = True) -> None:
    """The end of a setpoint-streaming mission: hold where it is (AUTO.LOITER, so leaving
    OFFBOARD is PX4's clean switch, not a lost-setpoint failsafe), stop streaming, come down."""
    set_mode(v, "AUTO.LOITER")
    v.setpoint_source = None
    if land_after:
        land(v)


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
