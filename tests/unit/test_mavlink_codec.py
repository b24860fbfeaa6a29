"""Pure pieces of the MAVLink edge: framing against pymavlink, PX4 modes, parameters, geodesy,
frames of the telemetry, stream schedules.  No sockets."""

from __future__ import annotations

import math
import random
import struct

import numpy as np
import pymap3d
import pytest
from pymavlink.dialects.v20 import common as mav

from tiltrotor_sitl.core import frames
from tiltrotor_sitl.service import param_table as vehicle_params
from tiltrotor_sitl.flight.params import FlightParams
from tiltrotor_sitl.core.geodesy import Home, LocalGeodetic
from tiltrotor_sitl.mavlink import codec, px4, setpoints
from tiltrotor_sitl.mavlink.links import FrameSplitter, LinkError, parse_link
from tiltrotor_sitl.mavlink.streams import PROFILE_RATES_HZ, StreamSchedule
from tiltrotor_sitl.mavlink.wire import Framer, packer
from tiltrotor_sitl.core.params import ConfigError, SimConfig


# ------------------------------------------------------------------ framing
def _sample_args(cls, rng):
    """Random values for every field of a message class, in declared order."""
    out = []
    for name in cls.fieldnames:
        ftype = cls.fieldtypes[cls.fieldnames.index(name)]
        n = cls.array_lengths[cls.ordered_fieldnames.index(name)]

        def one():
            if ftype == "float":
                return float(np.float32(rng.uniform(-100, 100)))
            if ftype == "double":
                return rng.uniform(-100, 100)
            bits = int("".join(ch for ch in ftype if ch.isdigit()))
            v = rng.getrandbits(bits)
            return v - (1 << (bits - 1)) if ftype.startswith("int") else v
        if ftype == "char":
            out.append(b"NAME"[: max(1, min(4, n or 1))])
        elif n:
            out.append([one() for _ in range(n)])
        else:
            out.append(one())
    return out


@pytest.mark.parametrize("msgid", sorted(codec.P))
def test_every_packer_matches_pymavlink_byte_for_byte(msgid):
    cls = mav.mavlink_map[msgid]
    rng = random.Random(msgid)
    framer = Framer(7, 1)
    ref = mav.MAVLink(None, srcSystem=7, srcComponent=1)
    for seq in range(3):
        args = _sample_args(cls, rng)
        ours = framer.frame(msgid, cls.crc_extra, packer(cls).payload(*args))
        theirs = cls(*args).pack(ref)
        ref.seq = (ref.seq + 1) % 256
        assert ours == theirs, cls.msgname
        decoded = mav.MAVLink(None).decode(bytearray(ours))
        assert decoded.get_type() == cls.msgname


def test_frame_splitter_resynchronises_on_garbage():
    f = Framer(1)
    hb = f.frame(0, mav.MAVLink_heartbeat_message.crc_extra, codec.P[0].payload(2, 12, 1, 0, 3, 3))
    sp = FrameSplitter(stream=False)
    frames_ = sp.feed(b"\x01\x02garbage" + hb + b"\xfd")
    assert hb in frames_ and sp.garbage_bytes > 0
    tcp = FrameSplitter(stream=True)
    assert tcp.feed(hb[:5]) == [] and tcp.feed(hb[5:]) == [hb]


# ------------------------------------------------------------------ PX4 modes
@pytest.mark.parametrize("mode, pymav", [("POSCTL", "POSCTL"), ("ALTCTL", "ALTCTL"), ("OFFBOARD", "OFFBOARD"), ("AUTO.LOITER", "LOITER"),
                                         ("AUTO.MISSION", "MISSION"), ("AUTO.RTL", "RTL"), ("AUTO.LAND", "LAND"),
                                         ("AUTO.TAKEOFF", "TAKEOFF")])
def test_px4_custom_mode_encoding_is_what_pymavlink_decodes(mode, pymav):
    from pymavlink import mavutil
    cm = px4.custom_mode(mode)
    assert mavutil.interpret_px4_mode(px4.base_mode(mode, True), cm) == pymav
    base, main, sub = mavutil.px4_map[pymav]
    assert px4.decode(main, sub) == mode
    assert px4.base_mode(mode, True) & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert not px4.base_mode(mode, False) & mav.MAV_MODE_FLAG_SAFETY_ARMED


# ------------------------------------------------------------------ parameters
def test_parameter_names_are_px4_style_and_cover_every_setting():
    assert vehicle_params.check_names() == []
    names = [p.name for p in vehicle_params.TABLE]
    assert len(names) == len(set(names))
    s = vehicle_params.Settings(SimConfig(), FlightParams())
    store = vehicle_params.ParamStore(s, 3)
    values = store.as_dict()
    assert values["MAV_SYS_ID"] == 3 and values["TR_MASS"] == pytest.approx(0.429)
    assert values["COM_OF_LOSS_T"] == 1.0
    # the wind is NED in the parameters and ENU in the core
    s2 = store.with_value("TR_WIND_N", 2.0)
    assert s2.sim.plant.wind_enu_m_s == (0.0, 2.0, 0.0)
    s3 = store.with_value("TR_WIND_D", 1.0)
    assert s3.sim.plant.wind_enu_m_s == (0.0, 0.0, -1.0)
    # every parameter reads back what was set (a value it accepts)
    for p in vehicle_params.TABLE:
        if p.read_only:
            continue
        v = store.value(p.name)
        assert vehicle_params.ParamStore(store.with_value(p.name, v), 3).value(p.name) == pytest.approx(v), p.name


@pytest.mark.parametrize("name, value", [("TR_MASS", -1.0), ("MPC_XY_CRUISE", 0.0), ("TR_GAIT", 99),
                                         ("TR_W_MAX", 50.0), ("TR_GYRO", 2), ("TR_PHYS_RATE", 500), ("TR_KP_XY", math.nan)])
def test_bad_parameter_values_raise_and_change_nothing(name, value):
    s = vehicle_params.Settings(SimConfig(), FlightParams())
    store = vehicle_params.ParamStore(s, 1)
    before = store.as_dict()
    with pytest.raises(ConfigError):
        store.with_value(name, value)
    assert store.as_dict() == before


def test_int_parameters_use_px4_bytewise_encoding():
    d = vehicle_params.BY_NAME["TR_GAIT"]
    wire = vehicle_params.encode_wire(d, 3)
    assert struct.unpack("<i", struct.pack("<f", wire))[0] == 3
    assert vehicle_params.decode_wire(d, wire, mav.MAV_PARAM_TYPE_INT32) == 3
    assert vehicle_params.decode_wire(d, 3.0, mav.MAV_PARAM_TYPE_REAL32) == 3.0


# ------------------------------------------------------------------ geodesy, frames of telemetry
def test_fast_geodetic_path_agrees_with_pymap3d_to_a_millimetre():
    home = Home(47.397742, 8.545594, 488.0)
    geo = LocalGeodetic(home)
    rng = np.random.default_rng(0)
    worst = 0.0
    p = np.zeros(3)
    for _ in range(3000):
        p += rng.normal(0, 3.0, 3)  # a random walk over kilometres
        lat, lon, alt = geo.enu_to_geodetic(*p)
        e, n, u = pymap3d.geodetic2enu(lat, lon, alt, home.lat_deg, home.lon_deg, home.alt_m)
        worst = max(worst, float(np.max(np.abs(np.array([e, n, u]) - p))))
    assert worst < 1e-3
    assert geo.enu_to_geodetic_exact(0, 0, 0) == pytest.approx((home.lat_deg, home.lon_deg, home.alt_m))


def test_attitude_euler_shortcut_equals_frames():
    rng = np.random.default_rng(4)
    for _ in range(500):
        phi, theta, psi = rng.uniform(-1.4, 1.4), rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi)
        q = frames.matrix_to_quat(frames.matrix_from_euler_zyx(phi, theta, psi))
        ref = frames.euler_ned_frd_from_quat_enu_flu(q)
        got = frames.euler_ned_frd_from_euler_enu_flu(phi, theta, psi)
        assert all(abs(frames.wrap_pi(a - b)) < 1e-9 for a, b in zip(ref, got))


def test_setpoint_frames_and_masks():
    from tiltrotor_sitl.core.sim import Simulation
    snap = Simulation(SimConfig()).snapshot()  # at the ENU origin

    class Msg:
        coordinate_frame = mav.MAV_FRAME_LOCAL_NED
        type_mask = 0b0000_1001_1100_0000  # position + velocity + yaw (2496)
        x, y, z, vx, vy, vz, afx, afy, afz, yaw, yaw_rate = 1.0, 2.0, -3.0, 0.1, 0.2, 0.0, 0, 0, 0, 0.5, 0
    sp = setpoints.setpoint_from_local(Msg, snap, 0.0)  # the codec hands the flight logic ENU (north 1 = y 1)
    assert frames.enu_to_ned(sp.position_enu_m) == (1.0, 2.0, -3.0)
    assert frames.enu_to_ned(sp.velocity_enu_m_s) == (0.1, 0.2, 0.0)
    assert all(math.isnan(c) for c in sp.acceleration_enu_m_s2) and frames.yaw_enu_to_ned(sp.yaw_enu_rad) == 0.5
    assert math.isnan(sp.yaw_rate_enu_rad_s)
    Msg.coordinate_frame = mav.MAV_FRAME_BODY_OFFSET_NED  # 1 m forward with heading east = 1 m east
    sp = setpoints.setpoint_from_local(Msg, snap, math.pi / 2)
    Msg.x, Msg.y = 1.0, 0.0
    sp = setpoints.setpoint_from_local(Msg, snap, math.pi / 2)
    north, east, _ = frames.enu_to_ned(sp.position_enu_m)
    assert north == pytest.approx(0.0, abs=1e-12) and east == pytest.approx(1.0)
    Msg.coordinate_frame = mav.MAV_FRAME_GLOBAL
    with pytest.raises(setpoints.SetpointError):
        setpoints.setpoint_from_local(Msg, snap, 0.0)
    Msg.coordinate_frame = mav.MAV_FRAME_LOCAL_NED
    Msg.x = math.inf
    with pytest.raises(setpoints.SetpointError):
        setpoints.setpoint_from_local(Msg, snap, 0.0)
    Msg.type_mask |= 0b111  # position ignored: its Inf no longer matters
    assert all(math.isnan(c) for c in setpoints.setpoint_from_local(Msg, snap, 0.0).position_enu_m)


# ------------------------------------------------------------------ streams
@pytest.mark.parametrize("profile", ["gcs", "api"])
def test_stream_counts_are_exact_over_60_s_on_the_telemetry_grid(profile):
    sched = StreamSchedule(profile, 0)
    grid = sched.min_interval_us()
    counts: dict[int, int] = {}
    t = 0
    while t < 60_000_000:
        for m in sched.due(t):
            counts[m] = counts.get(m, 0) + 1
        nxt = sched.next_due_us()
        t = -(-nxt // grid) * grid
    for msgid, hz in PROFILE_RATES_HZ[profile].items():
        assert abs(counts[msgid] - 60 * hz) <= 1, (mav.mavlink_map[msgid].msgname, counts[msgid], 60 * hz)


def test_set_interval_semantics():
    s = StreamSchedule("gcs", 0)
    s.set_interval(mav.MAVLINK_MSG_ID_ATTITUDE, -1, 0)
    assert s.interval(mav.MAVLINK_MSG_ID_ATTITUDE) == -1
    s.set_interval(mav.MAVLINK_MSG_ID_ATTITUDE, 0, 0)  # back to the default 50 Hz
    assert s.interval(mav.MAVLINK_MSG_ID_ATTITUDE) == 20_000
    s.set_interval(mav.MAVLINK_MSG_ID_HIGHRES_IMU, 5000, 0)
    assert s.interval(mav.MAVLINK_MSG_ID_HIGHRES_IMU) == 5000


def test_link_urls():
    spec = parse_link("api@udpin:127.0.0.1:14541")
    assert (spec.scheme, spec.port, spec.profile) == ("udpin", 14541, "api")
    assert parse_link("udp:localhost:14550").scheme == "udpin"
    with pytest.raises(LinkError):
        parse_link("udpout:192.168.1.10:14550")
    assert parse_link("udpout:192.168.1.10:14550", allow_remote=True).host == "192.168.1.10"


def test_severities_and_mode_table_are_mavlinks_and_px4s():
    """The pure logic's Severity is MAV_SEVERITY number for number; the PX4 table is PX4's."""
    from tiltrotor_sitl.flight.severity import SEVERITY_NAMES, Severity, severity_name
    for s in Severity:
        assert getattr(mav, f"MAV_SEVERITY_{s.name}") == s
    assert SEVERITY_NAMES[Severity.WARNING] == "WARNING" and severity_name(9) == "9"
    assert px4.custom_mode("AUTO.LOITER") == (4 << 16) | (3 << 24)
    assert px4.mode_name(px4.custom_mode("OFFBOARD")) == "OFFBOARD"
    assert set(px4.MODES) | set(px4.KNOWN_UNSUPPORTED.values()) == set(px4.PX4_MODES)
    st = mav.MAVLink_statustext_message
    assert codec.STATUSTEXT_CHUNK_BYTES == st.array_lengths[st.ordered_fieldnames.index("text")]
