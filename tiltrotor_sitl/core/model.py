"""The plant's matrices, vectorised with NumPy: F(alpha), tau(alpha), D_x, D_y, D_z, det Delta.

These are the readable, array-valued statements of paper eqs. (2) and (4) and of
docs/model.md §4.  The compiled per-step kernel (kernel.py) has its own scalar copy
for speed; tests hold the two equal.

Pure: no I/O, no clocks.
"""

from __future__ import annotations

import functools

import numpy as np

from .params import VehicleParams


def thrust_matrix(alpha: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """F(alpha), paper eq. (2): body force (FLU) = F(alpha) @ w, w_i = varpi_i |varpi_i|.

    ``alpha`` has shape (..., 4); the result has shape (..., 3, 4)."""
    a = np.asarray(alpha, dtype=float)
    s, c = np.sin(a), np.cos(a)
    kf = vehicle.k_f_N_s2_rad2
    z = np.zeros(a.shape[:-1])
    row_x = np.stack([z, kf * s[..., 1], z, -kf * s[..., 3]], axis=-1)
    row_y = np.stack([kf * s[..., 0], z, -kf * s[..., 2], z], axis=-1)
    row_z = np.stack([-kf * c[..., 0], kf * c[..., 1], -kf * c[..., 2], kf * c[..., 3]], axis=-1)
    return np.stack([row_x, row_y, row_z], axis=-2)


def torque_matrix(alpha: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """tau(alpha), paper eq. (4): body torque (FLU) = tau(alpha) @ w.  Shape (..., 3, 4)."""
    a = np.asarray(alpha, dtype=float)
    s, c = np.sin(a), np.cos(a)
    kf, km, L = vehicle.k_f_N_s2_rad2, vehicle.k_m_N_m_s2_rad2, vehicle.arm_length_m
    z = np.zeros(a.shape[:-1])
    row_x = np.stack([z, L * kf * c[..., 1] - km * s[..., 1], z, -L * kf * c[..., 3] + km * s[..., 3]], axis=-1)
    row_y = np.stack([L * kf * c[..., 0] + km * s[..., 0], z, -L * kf * c[..., 2] - km * s[..., 2], z], axis=-1)
    row_z = np.stack([
        L * kf * s[..., 0] - km * c[..., 0],
        -L * kf * s[..., 1] - km * c[..., 1],
        L * kf * s[..., 2] - km * c[..., 2],
        -L * kf * s[..., 3] - km * c[..., 3],
    ], axis=-1)
    return np.stack([row_x, row_y, row_z], axis=-2)


def inverse_inertia(vehicle: VehicleParams) -> np.ndarray:
    return np.diag(1.0 / np.asarray(vehicle.inertia_kg_m2))


def d_components(alpha: np.ndarray, vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """D_j(alpha) = det[ I_B^-1 tau(alpha) ; F_j(alpha) ] for j = x, y, z (docs/model.md §4).

    Computed as determinants, not from the closed forms, so the closed forms can be
    checked against them.  Shape (...,) each."""
    a = np.asarray(alpha, dtype=float)
    top = inverse_inertia(vehicle) @ torque_matrix(a, vehicle)  # (...,3,4)
    f = thrust_matrix(a, vehicle)
    out = []
    for j in range(3):
        m = np.concatenate([top, f[..., j:j + 1, :]], axis=-2)
        out.append(np.linalg.det(m))
    return out[0], out[1], out[2]


def det_delta(alpha: np.ndarray, phi: np.ndarray, theta: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """det Delta = (1/m)(-tan(theta) D_x + sin(phi) D_y + cos(phi) D_z) (docs/model.md §4).

    Broadcasts ``alpha`` (...,4) against ``phi`` and ``theta``.  Yaw never enters."""
    dx, dy, dz = d_components(alpha, vehicle)
    return (-np.tan(theta) * dx + np.sin(phi) * dy + np.cos(phi) * dz) / vehicle.mass_kg


def euler_rate_matrix(phi: float, theta: float) -> np.ndarray:
    """T(eta): eta_dot = T omega_B (docs/model.md §2)."""
    sf, cf, tt, ct = np.sin(phi), np.cos(phi), np.tan(theta), np.cos(theta)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])


def decoupling_matrix(alpha: np.ndarray, phi: float, theta: float, vehicle: VehicleParams) -> np.ndarray:
    """Delta = [ T I_B^-1 tau(alpha) ; (1/m) [-s_theta, c_theta s_phi, c_theta c_phi] F(alpha) ]
    (docs/model.md §3), computed directly (4x4) for one attitude."""
    t = euler_rate_matrix(phi, theta)
    top = t @ inverse_inertia(vehicle) @ torque_matrix(alpha, vehicle)
    r3 = np.array([-np.sin(theta), np.cos(theta) * np.sin(phi), np.cos(theta) * np.cos(phi)])
    bottom = r3 @ thrust_matrix(alpha, vehicle) / vehicle.mass_kg
    return np.vstack([top, bottom[None, :]])


@functools.lru_cache(maxsize=32)
def hover_det(vehicle: VehicleParams) -> float:
    """|det Delta| at alpha = 0, level attitude: the reference for the decoupling margin."""
    return float(abs(det_delta(np.zeros(4), 0.0, 0.0, vehicle)))
