"""The one place for frame conversions (docs/model.md §2, §7).

Core frames (the paper's):
  * world: ENU, Z up, gravity along -Z (paper eq. 1);
  * body: FLU (x forward, y left, z up);
  * attitude: R = R_z(psi) R_y(theta) R_x(phi), world <- body; quaternion (w, x, y, z).

MAVLink frames:
  * world: NED.  ENU -> NED is north = Y, east = X, down = -Z (the ROS/MAVROS map);
  * body: FRD.  FLU -> FRD negates y and z.

Both maps are their own inverse (a swap and a negation), but each direction has its
own name so call sites read as what they mean.  Tests pin both directions.
"""

from __future__ import annotations

import math

import numpy as np

# ENU -> NED as a matrix: [n, e, d] = M_NED_ENU @ [x_e, y_n, z_u]
M_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
# FLU -> FRD: [f, r, d] = M_FRD_FLU @ [f, l, u]
M_FRD_FLU = np.diag([1.0, -1.0, -1.0])


# The vector maps take any 3-sequence and return a tuple of floats: they run at telemetry
# rates (thousands of times per wall second at high speed-up), where a NumPy round trip
# costs more than the swap itself.
def enu_to_ned(v_enu) -> tuple[float, float, float]:
    return (float(v_enu[1]), float(v_enu[0]), -float(v_enu[2]))


def ned_to_enu(v_ned) -> tuple[float, float, float]:
    return (float(v_ned[1]), float(v_ned[0]), -float(v_ned[2]))


def flu_to_frd(v_flu) -> tuple[float, float, float]:
    return (float(v_flu[0]), -float(v_flu[1]), -float(v_flu[2]))


def frd_to_flu(v_frd) -> tuple[float, float, float]:
    return (float(v_frd[0]), -float(v_frd[1]), -float(v_frd[2]))


def wrap_pi(angle_rad: float) -> float:
    """Wrap to (-pi, pi]."""
    a = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """ENU yaw is measured from east, counter-clockwise (about +Z up); NED yaw from north,
    clockwise (about +Z down).  psi_ned = pi/2 - psi_enu."""
    return wrap_pi(math.pi / 2.0 - yaw_enu_rad)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    return wrap_pi(math.pi / 2.0 - yaw_ned_rad)


def yaw_rate_ned_to_enu(yaw_rate_ned_rad_s: float) -> float:
    """psi_enu = pi/2 - psi_ned, so yaw rates have opposite signs."""
    return -yaw_rate_ned_rad_s


def yaw_rate_enu_to_ned(yaw_rate_enu_rad_s: float) -> float:
    return -yaw_rate_enu_rad_s


def euler_ned_frd_from_euler_enu_flu(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) NED/FRD from the core's ENU/FLU (phi, theta, psi), without a matrix.

    R_ned_frd = M_NED_ENU R_z(psi) R_y(theta) R_x(phi) M_FRD_FLU equals
    R_z(pi/2 - psi) R_y(-theta) R_x(phi): roll keeps its sign (both frames roll about the
    forward axis), pitch flips (FLU's +y is left, FRD's is right), yaw is measured from north
    clockwise instead of from east counter-clockwise.  Tests pin it against the matrix path."""
    return phi, -theta, yaw_enu_to_ned(psi)


def quat_to_matrix(q_wxyz) -> np.ndarray:
    w, x, y, z = (float(c) for c in q_wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def world_to_body(q_wxyz, v) -> tuple[float, float, float]:
    """R(q)^T v: a world vector in the body frame (q world <- body; the transpose of
    quat_to_matrix's rows, in plain floats: a sensor model calls it 50 times a simulated second)."""
    w, x, y, z = q_wxyz
    a, b, c = v
    return ((1 - 2 * (y * y + z * z)) * a + 2 * (x * y + w * z) * b + 2 * (x * z - w * y) * c,
            2 * (x * y - w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z + w * x) * c,
            2 * (x * z + w * y) * a + 2 * (y * z - w * x) * b + (1 - 2 * (x * x + y * y)) * c)


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z) with w >= 0 (Shepperd's method)."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    qa = np.array(q)
    qa /= np.linalg.norm(qa)
    return qa if qa[0] >= 0 else -qa


def euler_zyx_from_matrix(r: np.ndarray) -> tuple[float, float, float]:
    """(roll phi, pitch theta, yaw psi) with R = R_z(psi) R_y(theta) R_x(phi).
    Third row of R is [-s_theta, c_theta s_phi, c_theta c_phi] (docs/model.md §2)."""
    m = np.asarray(r, dtype=float)
    theta = math.asin(max(-1.0, min(1.0, -m[2, 0])))
    phi = math.atan2(m[2, 1], m[2, 2])
    psi = math.atan2(m[1, 0], m[0, 0])
    return phi, theta, psi


def matrix_from_euler_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    rz = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1.0]])
    ry = np.array([[ct, 0, st], [0, 1.0, 0], [-st, 0, ct]])
    rx = np.array([[1.0, 0, 0], [0, cf, -sf], [0, sf, cf]])
    return rz @ ry @ rx


_S = math.sqrt(0.5)


def _swap_quat(q) -> tuple[float, float, float, float]:
    """q_M (x) q (x) q_N with q_M = (0, s, s, 0) (M_NED_ENU: 180 deg about (1, 1, 0)/sqrt 2) and
    q_N = (0, 1, 0, 0) (M_FRD_FLU: 180 deg about x), written out; w >= 0.  Both factors are
    half-turns, so the same product maps NED/FRD back to ENU/FLU (up to the sign of q)."""
    w, x, y, z = (float(c) for c in q)
    out = (-_S * (w + z), -_S * (x + y), _S * (y - x), _S * (z - w))
    return out if out[0] >= 0.0 else (-out[0], -out[1], -out[2], -out[3])


def quat_enu_flu_to_ned_frd(q_enu_flu) -> tuple[float, float, float, float]:
    """Attitude world-ENU <- body-FLU  ->  world-NED <- body-FRD (w, x, y, z), w >= 0.

    R_ned_frd = M_NED_ENU @ R_enu_flu @ M_FRD_FLU^T (M_FRD_FLU is its own inverse)."""
    return _swap_quat(q_enu_flu)


def quat_ned_frd_to_enu_flu(q_ned_frd) -> tuple[float, float, float, float]:
    return _swap_quat(q_ned_frd)


def euler_ned_frd_from_quat_enu_flu(q_enu_flu) -> tuple[float, float, float]:
    """(roll, pitch, yaw) as MAVLink's ATTITUDE reports them, from a core quaternion."""
    r = M_NED_ENU @ quat_to_matrix(q_enu_flu) @ M_FRD_FLU
    return euler_zyx_from_matrix(r)
