"""Paper eqs. (2) and (4) and the determinant decomposition of docs/model.md §4."""

import math

import numpy as np
import pytest

from tiltrotor_sitl.core import kernel
from tiltrotor_sitl.core import model
from tiltrotor_sitl.core.params import VehicleParams
from tiltrotor_sitl.core.sim import pack_params

V = VehicleParams()


def _axis_rotation(axis, angle):
    """Rodrigues: rotation by ``angle`` about unit ``axis``."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def geometric_F_tau(alpha, v=V):
    """F and tau built from the geometry instead of copied from the paper: rotor i sits at
    R_z((i-1) pi/2) [L, 0, 0] and tilts by alpha_i about its own arm; its thrust is
    K_f w_i sigma_i n_i along its tilted axis n_i (sigma = -1, +1, -1, +1: rotors 1 and 3 give
    upward thrust with negative spin), and its drag torque is -K_m w_i n_i."""
    sigma = (-1, 1, -1, 1)
    F = np.zeros((3, 4))
    T = np.zeros((3, 4))
    for i in range(4):
        arm = _axis_rotation([0, 0, 1], i * math.pi / 2) @ np.array([1.0, 0, 0])
        r = v.arm_length_m * arm
        n = _axis_rotation(arm, alpha[i]) @ np.array([0, 0, 1.0])
        f = v.k_f_N_s2_rad2 * sigma[i] * n
        F[:, i] = f
        T[:, i] = np.cross(r, f) - v.k_m_N_m_s2_rad2 * n
    return F, T


@pytest.mark.parametrize("seed", range(5))
def test_F_and_tau_equal_paper_equations_2_and_4(seed):
    rng = np.random.default_rng(seed)
    alpha = rng.uniform(-math.pi, math.pi, 4)
    Fg, Tg = geometric_F_tau(alpha)
    np.testing.assert_allclose(model.thrust_matrix(alpha, V), Fg, rtol=0, atol=1e-18)
    np.testing.assert_allclose(model.torque_matrix(alpha, V), Tg, rtol=0, atol=1e-18)
    # the compiled kernel's copy is the same matrices
    P = pack_params(__import__("tiltrotor_sitl.core.params", fromlist=["SimConfig"]).SimConfig(), True)
    Fk, Tk = np.empty((3, 4)), np.empty((3, 4))
    kernel.fill_F_tau(alpha, P, Fk, Tk)
    np.testing.assert_array_equal(Fk, model.thrust_matrix(alpha, V))
    np.testing.assert_array_equal(Tk, model.torque_matrix(alpha, V))
    w = rng.uniform(-1e5, 1e5, 4)
    f, t = np.empty(3), np.empty(3)
    kernel.thrust_torque(alpha, w, P, f, t)
    np.testing.assert_allclose(f, Fg @ w, rtol=1e-12)
    np.testing.assert_allclose(t, Tg @ w, rtol=1e-12)


def test_hover_speed_is_361_rad_s():
    assert V.hover_rotor_speed_rad_s == pytest.approx(361.4, abs=0.05)
    assert V.gamma_rad == pytest.approx(0.16709, abs=1e-5)


@pytest.mark.parametrize("seed", range(20))
def test_det_delta_direct_equals_decomposition(seed):
    rng = np.random.default_rng(100 + seed)
    alpha = rng.uniform(-math.pi, math.pi, 4)
    phi = rng.uniform(-1.4, 1.4)
    theta = rng.uniform(-1.4, 1.4)
    direct = np.linalg.det(model.decoupling_matrix(alpha, phi, theta, V))
    decomposed = model.det_delta(alpha, phi, theta, V)
    assert decomposed == pytest.approx(direct, rel=1e-9)


def test_closed_forms_of_D_x_and_D_y():
    """D_x ∝ sin(a2 - a4) sin(a1 + a3 - 2 gamma), D_y ∝ sin(a1 - a3) sin(a2 + a4 + 2 gamma),
    sharing one constant K_f^2 L (K_f^2 L^2 + K_m^2) / (Ixx Iyy Izz) up to sign."""
    rng = np.random.default_rng(7)
    alpha = rng.uniform(-math.pi, math.pi, (200, 4))
    dx, dy, _ = model.d_components(alpha, V)
    g = V.gamma_rad
    fx = np.sin(alpha[:, 1] - alpha[:, 3]) * np.sin(alpha[:, 0] + alpha[:, 2] - 2 * g)
    fy = np.sin(alpha[:, 0] - alpha[:, 2]) * np.sin(alpha[:, 1] + alpha[:, 3] + 2 * g)
    kf, km, L = V.k_f_N_s2_rad2, V.k_m_N_m_s2_rad2, V.arm_length_m
    const = kf ** 2 * L * (kf ** 2 * L ** 2 + km ** 2) / np.prod(V.inertia_kg_m2)
    np.testing.assert_allclose(np.abs(dx), const * np.abs(fx), rtol=1e-9, atol=const * 1e-12)
    np.testing.assert_allclose(np.abs(dy), const * np.abs(fy), rtol=1e-9, atol=const * 1e-12)


def test_kernel_solver_matches_numpy():
    rng = np.random.default_rng(3)
    for _ in range(50):
        A = rng.normal(size=(4, 4))
        b = rng.normal(size=4)
        x = np.zeros(4)
        det = kernel.solve4(A, b, x, np.empty((4, 4)), np.empty(4))
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-9, atol=1e-12)
        assert det == pytest.approx(np.linalg.det(A), rel=1e-9)
