"""Where the logger's samples come from: Zenoh (the default), a live MAVLink link or a .tlog.

Each source is a generator that feeds the :class:`~tiltrotor_sitl.log_recorder.Recorder`
and yields after each batch, so the caller can flush and stop between batches.  Nothing a
publisher sends can raise out of here: every Zenoh payload goes through the recorder's
checks (``log_schema``), which count a bad one and move on.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any, Callable, Iterator

from ..errors import CliError
from .log_recorder import Recorder

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
#: samples queued between Zenoh's network thread and the logger (a full queue makes the
#: network thread wait, and the publisher's DROP congestion control drop: counted as gaps)
STATE_QUEUE = 1 << 14
STATUS_QUEUE = 1 << 10
#: the largest message the default logger session reassembles (Zenoh's default is 1 GiB);
#: unfragmented messages are at most one batch (64 KiB) anyway
MAX_MESSAGE_BYTES = 1 << 16
#: state samples taken from the queue per batch, between flush checks
BATCH = 5000


def _key_sysid(key: str) -> int | None:
    """The ``<sysid>`` chunk of ``<prefix>/<sysid>/state`` (None if it is not 1..255)."""
    parts = key.rsplit("/", 2)
    chunk = parts[-2] if len(parts) >= 2 else ""
    return int(chunk) if chunk.isdigit() and 1 <= int(chunk) <= 255 else None


def zenoh_samples(args: argparse.Namespace, recorder: Recorder, stop: Callable[[], bool]) -> Iterator[None]:
    """Receive Zenoh samples into the recorder; yields after each batch so the caller can stop."""
    import orjson
    import zenoh

    from .zenoh_config import build_config, check_prefix, open_session
    prefix = check_prefix(args.prefix)
    sysid = str(args.sysid)
    if args.zenoh_config:
        config = build_config(config_file=args.zenoh_config, connect=args.zenoh_connect)
    else:
        config = build_config(mode="client", connect=args.zenoh_connect or [DEFAULT_CONNECT])
        config.insert_json5("transport/link/rx/max_message_size", str(MAX_MESSAGE_BYTES))
    session = open_session(config, "logger")
    try:
        state_sub = session.declare_subscriber(f"{prefix}/{sysid}/state", zenoh.handlers.FifoChannel(STATE_QUEUE))
        status_sub = session.declare_subscriber(f"{prefix}/{sysid}/status", zenoh.handlers.FifoChannel(STATUS_QUEUE))
        alive_sub = session.liveliness().declare_subscriber(f"{prefix}/{sysid}/alive", history=True)
        seen_alive = False
        loads = orjson.loads
        while not stop():
            got = 0
            while got < BATCH and (s := state_sub.try_recv()) is not None:
                got += 1
                recorder.add_state_payload(s.payload.to_bytes(), _key_sysid(str(s.key_expr)), loads)
            while (s := status_sub.try_recv()) is not None:
                recorder.add_event_payload(s.payload.to_bytes(), loads)
            while (a := alive_sub.try_recv()) is not None:
                alive = a.kind == zenoh.SampleKind.PUT
                key = str(a.key_expr)
                vehicle = _key_sysid(key)
                if vehicle is not None:
                    recorder.vehicle_alive(vehicle, alive)
                seen_alive = seen_alive or alive
                recorder.add_event({"event": "liveliness", "key": key, "alive": alive, "wall_unix_s": time.time()})
                if not alive and args.until_gone and seen_alive:
                    recorder.vehicle_gone = True
            yield
            if got == 0:
                time.sleep(0.002)
    finally:
        try:
            session.close()
        except Exception:
            pass


def _named(group: str, values) -> dict[str, float]:
    """The columns of one group of the core's state-row definition (layout.STATE_ROW), by name."""
    from ..core import layout
    a, b = layout.ROW_GROUPS[group]
    return dict(zip(layout.SNAPSHOT_COLUMNS[a:b], (float(x) for x in values), strict=True))


class _ServoDecoder:
    """SERVO_OUTPUT_RAW back to rotor speeds and tilts: the inverse of the service's mapping
    (``mavlink/codec.py``: rotors PWM 1000 + 1000 |w| / TR_W_MAX, tilts PWM 1500 + 500 alpha /
    max(|TR_TILT_MIN|, |TR_TILT_MAX|)).  The scales are the vehicle's own PARAM_VALUEs when
    the stream carries them, else the defaults; the rotor sign, which PWM drops, is the
    spin sign that lifts (``VehicleParams.spin_signs``).  Used only while no
    ACTUATOR_OUTPUT_STATUS (the same outputs in SI, exact) has been seen."""

    def __init__(self):
        from ..core.params import LimitParams, VehicleParams
        lim = LimitParams()
        self.scale_params = {"TR_W_MAX": lim.rotor_speed_max_rad_s, "TR_TILT_MIN": lim.tilt_min_rad,
                             "TR_TILT_MAX": lim.tilt_max_rad}
        self.signs = VehicleParams().spin_signs
        self.exact = False

    def decode(self, msg) -> tuple[tuple[float, ...], tuple[float, ...]]:
        p = self.scale_params
        wmax, amax = p["TR_W_MAX"], max(abs(p["TR_TILT_MIN"]), abs(p["TR_TILT_MAX"]))
        pwm = (msg.servo1_raw, msg.servo2_raw, msg.servo3_raw, msg.servo4_raw,
               msg.servo5_raw, msg.servo6_raw, msg.servo7_raw, msg.servo8_raw)
        rot = tuple(sign * (v - 1000) * wmax / 1000.0 for sign, v in zip(self.signs, pwm[:4]))
        tilt = tuple((v - 1500) * amax / 500.0 for v in pwm[4:])
        return rot, tilt


def _mavlink_rows(conn, sysid: int | None, is_file: bool) -> Iterator[dict[str, Any] | None]:
    """Rows from a pymavlink connection: one per LOCAL_POSITION_NED, the other fields the
    latest of ATTITUDE, POSITION_TARGET_LOCAL_NED, HEARTBEAT, ACTUATOR_OUTPUT_STATUS (or
    SERVO_OUTPUT_RAW, see :class:`_ServoDecoder`) and NAMED_VALUE_FLOAT DET_RATIO (sample
    and hold), so a tlog gives the tilt-rotor's rotors, tilts and margin as Zenoh does.
    Frames: MAVLink NED/FRD -> the state table's ENU/FLU via frames.py; the columns are named
    by the groups of layout.STATE_ROW they fill."""
    from pymavlink import mavutil

    from ..core import frames
    from ..mavlink import px4
    latest: dict[str, Any] = {"mode": "", "armed": False}
    servo = _ServoDecoder()
    ref = None  # the latest reference position (ENU), for the error columns
    seq = 0
    while True:
        msg = conn.recv_match() if is_file else conn.recv_match(blocking=False)
        if msg is None:
            if is_file:
                return
            yield None
            continue
        if sysid is not None and msg.get_srcSystem() != sysid:
            continue
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == mavutil.mavlink.MAV_COMP_ID_AUTOPILOT1:
            if msg.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4:  # PX4 names, as the Zenoh state has
                latest["mode"] = px4.decode(*px4.decode_custom_mode(msg.custom_mode)) or "UNKNOWN"
            else:
                latest["mode"] = mavutil.mode_string_v10(msg)
            latest["armed"] = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "ATTITUDE":
            q_ned = frames.matrix_to_quat(frames.matrix_from_euler_zyx(msg.roll, msg.pitch, msg.yaw))
            q = frames.quat_ned_frd_to_enu_flu(q_ned)
            latest.update(_named("euler_rad", frames.euler_zyx_from_matrix(frames.quat_to_matrix(q))))
            latest.update(_named("quat_enu_flu", q))
            latest.update(_named("omega_flu_rad_s", frames.frd_to_flu((msg.rollspeed, msg.pitchspeed, msg.yawspeed))))
        elif kind == "ACTUATOR_OUTPUT_STATUS" and msg.active >= 8:
            servo.exact = True  # SI values: these win over SERVO_OUTPUT_RAW's PWM from now on
            latest.update(_named("rotor_speed_rad_s", msg.actuator[0:4]))
            latest.update(_named("tilt_rad", msg.actuator[4:8]))
        elif kind == "SERVO_OUTPUT_RAW" and not servo.exact:
            rot, tilt = servo.decode(msg)
            latest.update(_named("rotor_speed_rad_s", rot))
            latest.update(_named("tilt_rad", tilt))
        elif kind == "NAMED_VALUE_FLOAT" and msg.name.rstrip("\x00") == "DET_RATIO":
            latest.update(_named("det_ratio", (msg.value,)))
        elif kind == "PARAM_VALUE" and msg.param_id.rstrip("\x00") in servo.scale_params:
            servo.scale_params[msg.param_id.rstrip("\x00")] = float(msg.param_value)
        elif kind == "POSITION_TARGET_LOCAL_NED":
            ref = frames.ned_to_enu((msg.x, msg.y, msg.z))
            latest.update(_named("reference_position_enu_m", ref))
            latest.update(_named("reference_velocity_enu_m_s", frames.ned_to_enu((msg.vx, msg.vy, msg.vz))))
            latest.update(_named("reference_yaw_rad", (frames.yaw_ned_to_enu(msg.yaw),)))
        elif kind == "LOCAL_POSITION_NED":
            p = frames.ned_to_enu((msg.x, msg.y, msg.z))
            row = dict(latest)
            row.update(t_us=int(msg.time_boot_ms) * 1000, seq=seq, sysid=msg.get_srcSystem())
            row.update(_named("t_s", (msg.time_boot_ms * 1e-3,)))
            row.update(_named("position_enu_m", p))
            row.update(_named("velocity_enu_m_s", frames.ned_to_enu((msg.vx, msg.vy, msg.vz))))
            if ref is not None:
                e = [float(r) - float(x) for r, x in zip(ref, p)]  # reference - position, as the core's table
                row.update(_named("error_enu_m", e))
                row.update(_named("error_m", (math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]),)))
            seq += 1
            yield {k: (float(x) if hasattr(x, "dtype") else x) for k, x in row.items()}


def mavlink_samples(args: argparse.Namespace, recorder: Recorder, stop: Callable[[], bool]) -> Iterator[None]:
    """A live link or a .tlog: rows built here (pymavlink has checked the CRC), each with the
    logger's own seq, so the sequence accounting counts rows, not MAVLink packets."""
    from pymavlink import mavutil
    source = args.tlog or args.mavlink
    try:
        conn = mavutil.mavlink_connection(source, dialect="common", robust_parsing=True)
    except Exception as exc:
        raise CliError(f"cannot open {source}: {exc}") from None
    try:
        for row in _mavlink_rows(conn, args.sysid if args.sysid != "*" else None, bool(args.tlog)):
            if stop():
                return
            if row is None:
                time.sleep(0.002)
            else:
                recorder.add_state(row)
            yield
    finally:
        recorder.mavlink_loss = int(getattr(conn, "mav_loss", 0))
        conn.close()
