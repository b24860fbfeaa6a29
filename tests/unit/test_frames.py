"""Frame conversions (docs/model.md §7): both directions pinned."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tiltrotor_sitl.core import frames


def test_enu_to_ned_maps_east_north_up():
    np.testing.assert_array_equal(frames.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(frames.ned_to_enu([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])


def test_flu_to_frd_negates_y_and_z():
    np.testing.assert_array_equal(frames.flu_to_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    np.testing.assert_array_equal(frames.frd_to_flu([1.0, -2.0, -3.0]), [1.0, 2.0, 3.0])


@pytest.mark.parametrize("yaw_enu, yaw_ned", [(0.0, math.pi / 2), (math.pi / 2, 0.0), (math.pi, -math.pi / 2),
                                              (-math.pi / 2, math.pi)])
def test_yaw_facing_east_is_90_degrees_in_ned(yaw_enu, yaw_ned):
    assert frames.wrap_pi(frames.yaw_enu_to_ned(yaw_enu) - yaw_ned) == pytest.approx(0.0, abs=1e-12)
    assert frames.wrap_pi(frames.yaw_ned_to_enu(yaw_ned) - yaw_enu) == pytest.approx(0.0, abs=1e-12)


def test_euler_matches_scipy_zyx():
    rng = np.random.default_rng(0)
    for _ in range(50):
        phi, theta, psi = rng.uniform(-1.5, 1.5), rng.uniform(-1.4, 1.4), rng.uniform(-3, 3)
        r = frames.matrix_from_euler_zyx(phi, theta, psi)
        np.testing.assert_allclose(r, Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix(), atol=1e-12)
        assert frames.euler_zyx_from_matrix(r) == pytest.approx((phi, theta, psi), abs=1e-9)
        q = frames.matrix_to_quat(r)
        np.testing.assert_allclose(frames.quat_to_matrix(q), r, atol=1e-12)


def test_attitude_roundtrip_and_meaning_in_ned_frd():
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q_ned = frames.quat_enu_flu_to_ned_frd(q)
        back = frames.quat_ned_frd_to_enu_flu(q_ned)
        assert abs(abs(np.dot(back, q)) - 1.0) < 1e-12
    # level, nose east in ENU/FLU (yaw 0) is level, yaw +90 deg in NED/FRD
    roll, pitch, yaw = frames.euler_ned_frd_from_quat_enu_flu([1.0, 0, 0, 0])
    assert (roll, pitch, yaw) == pytest.approx((0.0, 0.0, math.pi / 2))
    # nose up in FLU (positive pitch about +y left => nose DOWN): theta_FLU > 0 means nose down,
    # which is negative pitch in FRD
    q = frames.matrix_to_quat(frames.matrix_from_euler_zyx(0.0, 0.2, 0.0))
    roll, pitch, yaw = frames.euler_ned_frd_from_quat_enu_flu(q)
    assert pitch == pytest.approx(-0.2) and roll == pytest.approx(0.0, abs=1e-12)
    # right wing down: roll about +x forward. In FLU, +phi lifts the left (y) side... => right side down
    q = frames.matrix_to_quat(frames.matrix_from_euler_zyx(0.3, 0.0, 0.0))
    roll, _, _ = frames.euler_ned_frd_from_quat_enu_flu(q)
    assert roll == pytest.approx(0.3)


def test_body_vector_maps_consistently():
    """A vector expressed in body FLU, rotated to ENU then mapped to NED, equals the same vector
    mapped to FRD and rotated with the NED/FRD attitude."""
    rng = np.random.default_rng(2)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    v_flu = rng.normal(size=3)
    via_world = frames.enu_to_ned(frames.quat_to_matrix(q) @ v_flu)
    via_body = frames.quat_to_matrix(frames.quat_enu_flu_to_ned_frd(q)) @ frames.flu_to_frd(v_flu)
    np.testing.assert_allclose(via_world, via_body, atol=1e-12)


def test_fast_paths_equal_the_matrix_definitions():
    rng = np.random.default_rng(5)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        r_ned = frames.M_NED_ENU @ frames.quat_to_matrix(q) @ frames.M_FRD_FLU
        np.testing.assert_allclose(frames.quat_to_matrix(frames.quat_enu_flu_to_ned_frd(q)), r_ned, atol=1e-12)
        assert frames.quat_enu_flu_to_ned_frd(q)[0] >= 0.0
        phi, theta, psi = frames.euler_zyx_from_matrix(frames.quat_to_matrix(q))
        fast = frames.euler_ned_frd_from_euler_enu_flu(phi, theta, psi)
        slow = frames.euler_zyx_from_matrix(r_ned)
        assert fast[0] == pytest.approx(slow[0], abs=1e-9) and fast[1] == pytest.approx(slow[1], abs=1e-9)
        assert frames.wrap_pi(fast[2] - slow[2]) == pytest.approx(0.0, abs=1e-9)
    assert frames.yaw_rate_ned_to_enu(0.3) == -0.3 and frames.yaw_rate_enu_to_ned(-0.3) == 0.3
