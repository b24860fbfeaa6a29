"""The compiled telemetry path (mavlink/compiled.py, telemetry_kernel.py) against the Python
path (codec.Telemetry + wire.Framer) and pymavlink's own encoder: byte for byte, over random
states with NaN, inf and values beyond every field's range.  No sockets."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from pymavlink.dialects.v20 import common as mav

from tiltrotor_sitl.cli.run import load_settings
from tiltrotor_sitl.core import kernel
from tiltrotor_sitl.core.geodesy import Home, LocalGeodetic
from tiltrotor_sitl.core.sensors import Measured
from tiltrotor_sitl.core.snapshot import ExitReason, build_snapshot
from tiltrotor_sitl.mavlink import compiled
from tiltrotor_sitl.mavlink.codec import P, Telemetry
from tiltrotor_sitl.mavlink.streams import PROFILE_RATES_HZ
from tiltrotor_sitl.mavlink.wire import Framer
from tiltrotor_sitl.service.vehicle import Vehicle

pytestmark = pytest.mark.unit

_ODD = [math.nan, math.inf, -math.inf, 1e39, -1e39, 3.4028235e38, 3.4028236e38, 1e300, -1e300, 0.5, 2.5, -0.0,
        1e-310, 2.0 ** 31, 1e19]
#: mostly ordinary values, often one that Python cannot pack
NUM = st.one_of(st.floats(-50.0, 50.0), st.floats(-1e6, 1e6), st.sampled_from(_ODD))
#: near home (inside the geodetic anchor), sometimes far (the Python path re-anchors)
POS = st.one_of(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), NUM)
VEC3 = st.tuples(NUM, NUM, NUM)
T_US = st.integers(0, 2 ** 40)

#: every streamable message, in each default profile's order and in id order (both orders of a link)
DUES = [list(PROFILE_RATES_HZ["gcs"]), sorted(compiled.CODE)]

_G = kernel.ROW_GROUPS


@st.composite
def states(draw):
    v = [0.0] * len(kernel.SNAPSHOT_COLUMNS)
    for group, elem in (("position_enu_m", POS), ("velocity_enu_m_s", NUM), ("euler_rad", NUM),
                        ("quat_enu_flu", NUM), ("omega_flu_rad_s", NUM), ("rotor_speed_rad_s", NUM), ("tilt_rad", NUM),
                        ("reference_position_enu_m", POS), ("reference_velocity_enu_m_s", NUM),
                        ("reference_yaw_rad", NUM), ("det_ratio", NUM), ("gait_phase", NUM)):
        a, b = _G[group]
        for i in range(a, b):
            v[i] = draw(elem)
    v[_G["saturated_steps"][0]] = float(draw(st.one_of(st.integers(0, 10 ** 6), st.integers(-2 ** 40, 2 ** 70))))
    m = Measured(draw(T_US), draw(VEC3), draw(VEC3), draw(T_US), draw(st.tuples(POS, POS, POS)), draw(VEC3),
                 draw(T_US), draw(NUM), draw(NUM), draw(NUM), draw(T_US), draw(VEC3))
    t_us = draw(T_US)
    return build_snapshot(v, t_us, draw(st.booleans()), False, ExitReason.RUNNING, m), draw(st.integers(0, 255))


@pytest.fixture(scope="module")
def vehicle():
    return Vehicle(load_settings(None, None), Home(), 1)


def _name(frame: bytes) -> str:
    return mav.mavlink_map[frame[7] | frame[8] << 8 | frame[9] << 16].msgname


def _same_fields_nan_aside(ref, x: bytes, y: bytes) -> bool:
    """Frames that differ only in a NaN's sign bit, which neither path fixes (CPython's own
    arithmetic answers either NaN of two: telemetry_kernel's module doc)."""
    mx, my = ref.decode(bytearray(x)), ref.decode(bytearray(y))
    nan = False
    for name in mx.get_fieldnames():
        a, b = getattr(mx, name), getattr(my, name)
        for u, w in zip(a if isinstance(a, list) else [a], b if isinstance(b, list) else [b]):
            if isinstance(u, float) and u != u and w != w:
                nan = True
            elif u != w:
                return False
    return nan


def _python_frames(tel, framer, due):
    return [framer.frame(m, P[m].crc_extra, p) for m in due for p in tel.payloads(m)]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(drawn=st.lists(states(), min_size=1, max_size=4))
def test_compiled_frames_equal_the_python_path_and_pymavlink(vehicle, drawn):
    home = vehicle.home
    fast, slow = (Telemetry(vehicle, LocalGeodetic(home), 1_700_000_000_000_000) for _ in range(2))
    ct = compiled.CompiledTelemetry(fast, len(DUES))
    framers = {k: [Framer(vehicle.system_id) for _ in DUES] for k in ("fast", "slow")}
    ref = mav.MAVLink(None, srcSystem=vehicle.system_id, srcComponent=1)
    status = vehicle.status()
    for snap, seq in drawn:
        for fr in (*framers["fast"], *framers["slow"]):
            fr.seq = seq
        try:
            fast.begin(snap, status)
        except OverflowError:  # the battery's |w|^3 beyond a double: the endpoint's publish raises (both paths)
            with pytest.raises(OverflowError):
                slow.begin(snap, status)
            continue
        slow.begin(snap, status)
        got = ct.frames(snap, DUES, framers["fast"])
        if got is None:  # a point outside the geodetic anchor: the Python path runs the iteration
            assert ct.python_iterations
            got = [_python_frames(fast, fr, due) for fr, due in zip(framers["fast"], DUES)]
        want = [_python_frames(slow, fr, due) for fr, due in zip(framers["slow"], DUES)]
        assert [[_name(f) for f in fs] for fs in got] == [[_name(f) for f in fs] for fs in want]
        for a, b in zip(got, want):
            for x, y in zip(a, b):
                assert x == y or _same_fields_nan_aside(ref, x, y), _name(x)
        assert [f.seq for f in framers["fast"]] == [f.seq for f in framers["slow"]]
        assert fast._ping_seq == slow._ping_seq
        for frames in got:
            for frame in frames:  # pymavlink decodes every frame and encodes the same bytes from its fields
                msg = ref.decode(bytearray(frame))
                ref.seq = frame[4]
                assert msg.pack(ref, force_mavlink1=False) == frame, msg.get_type()


def test_every_streamable_message_has_a_code_and_layouts_come_from_pymavlink():
    assert set(compiled.CODE) == Telemetry(None, None, 0).streamable
    for k, cls in enumerate(compiled.COMPILED):
        rows = compiled.field_rows(cls)
        assert len(rows) == len(cls.fieldnames)
        assert compiled.LAYOUT[k, 1] == cls.id and compiled.LAYOUT[k, 2] == cls.crc_extra
