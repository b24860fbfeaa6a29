"""scene.py, the one definition of what the view and the MCAP log draw: each rotor disc's
normal is the plant's thrust direction (paper eq. 2, core.model.thrust_matrix), the tilt
reads back from the orientation, the arrow has K_f w^2; the view's thinning counts in
vehicle time."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings, strategies as st

from tiltrotor_sitl.core.model import thrust_matrix
from tiltrotor_sitl.core.params import VehicleParams
from tiltrotor_sitl.telemetry.live_view import Thinner
from tiltrotor_sitl.telemetry.scene import (ARROW_M_PER_N, SceneBuilder, rotor_orientation, status_log,
                                            tilt_from_orientation)

ANGLE = st.floats(-3.0, 3.0, allow_nan=False)


def _z_axis(q):
    w, x, y, z = q
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


@settings(max_examples=200, deadline=None)
@given(st.tuples(ANGLE, ANGLE, ANGLE, ANGLE))
def test_disc_normals_are_the_models_thrust_directions(alpha):
    v = VehicleParams()
    F = thrust_matrix(np.array(alpha), v)
    for i in range(4):
        want = F[:, i] / v.k_f_N_s2_rad2 * v.spin_signs[i]
        q = rotor_orientation(i, alpha[i])
        assert np.allclose(_z_axis(q), want, atol=1e-12)
        back = tilt_from_orientation(i, dict(zip("wxyz", q)))
        assert math.isclose(back, alpha[i], abs_tol=1e-12)


def test_arrows_have_k_f_w_squared_and_slow_entities_come_once_a_second():
    b = SceneBuilder()
    row = {"t_us": 0, "sysid": 3, "rotor1_rad_s": -400.0, "rotor2_rad_s": 300.0, "rotor3_rad_s": None,
           "rotor4_rad_s": 0.0, "qw": 1.0, "qx": 0.0, "qy": 0.0, "qz": 0.0}
    ids = []
    for k in range(0, 2_000_001, 20_000):
        tf, scene = b.update(dict(row, t_us=k))
        ids.append([e["id"] for e in scene["entities"]])
    air = scene["entities"][0]
    assert air["id"] == "vehicle3/airframe" and tf["child_frame_id"] == "vehicle3"
    kf = VehicleParams().k_f_N_s2_rad2
    lengths = [a["shaft_length"] for a in air["arrows"]]
    assert np.allclose(lengths, [ARROW_M_PER_N * kf * 400.0 ** 2, ARROW_M_PER_N * kf * 300.0 ** 2, 0.0, 0.0], rtol=1e-12)
    assert sum("ground_grid" in i for i in ids) == 3  # t = 0, 1 s, 2 s


def test_thinner_counts_in_vehicle_time():
    t = Thinner(25.0)
    taken = [k for k in range(0, 10_000_000, 20_000) if t.take(1, k)]  # 50 Hz samples for 10 s
    assert len(taken) == 250 and all(b - a == 40_000 for a, b in zip(taken, taken[1:]))
    assert t.take(1, 0)  # the clock went back (a restart): a new schedule


def test_status_log_levels_and_refusals():
    assert status_log({"event": "statustext", "t_us": 5, "severity": 3, "text": "x", "sysid": 1})["level"] == 4
    assert "mode=HOLD" in status_log({"event": "state_change", "t_us": 1, "mode": "HOLD", "changed": ["mode"]})["message"]
    assert status_log({"event": "statustext", "t_us": True}) is None
    assert status_log({"event": "other", "t_us": 1}) is None


def test_the_readme_picture_draws_the_builders_entities(tmp_path):
    from tiltrotor_sitl.telemetry.scene_picture import draw
    b = SceneBuilder()
    row = {"t_us": 0, "sysid": 1, "x_m": 1.0, "y_m": 2.0, "z_m": 0.5, "tilt1_rad": 0.6, "rotor1_rad_s": -360.0,
           "qw": 1.0, "qx": 0.0, "qy": 0.0, "qz": 0.0}
    tf, scene = b.update(row)
    draw(tf, scene, tmp_path / "scene.png")
    assert (tmp_path / "scene.png").stat().st_size > 10_000
