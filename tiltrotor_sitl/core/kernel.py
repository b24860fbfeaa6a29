"""The compiled per-step core: gait alpha(t), reference, FL controller, plant, RK4.

Everything here is a pure function of flat float64 arrays, compiled by numba with
``cache=_CACHE`` (the compiled code is written next to this file, or to
``$NUMBA_CACHE_DIR``, and loaded in well under a second by later runs).  The Python
layer (sim.py) packs the frozen parameter dataclasses into these arrays through
:func:`pack_params`, so the index constants below are the whole contract.

Frames: world ENU (Z up), body FLU, R = R_z(psi) R_y(theta) R_x(phi), quaternion
(w, x, y, z) world <- body (docs/model.md §2).

Why numba: the loop is ~60 small 4x4/3x4 operations per RK4 stage; in NumPy each
costs a microsecond of dispatch, which caps a Python simulator near 10x real time.

Totality: no state, parameter, gait or reference makes :func:`advance` raise.  numba keeps
Python's semantics for float ``/`` and ``%`` (error_model='python': division by exactly
0.0 raises ZeroDivisionError), and we keep that model on purpose, so that a division left
unguarded raises in the property tests (tests/unit/test_kernel_properties.py) instead of hiding as
a NaN.  Every divisor below is therefore one of:

* a parameter that params.py validates as > 0 (mass, inertia, K_f, K_m, arm, gait period,
  det Delta at hover), or a constant;
* tested first, with the meaning of the guarded case stated where it is (``rho``, ``mu``,
  ``cos theta``, the lag time constants, the quaternion norm, det Delta's pivots);
* never zero by construction (``qn`` after the finiteness test).

``math.sqrt``/``asin``/``acos`` in numba return NaN rather than raise; their arguments are
clamped or made non-negative all the same, and whatever is left non-finite (an overflow from
absurd gains, say) or beyond STATE_LIMIT (a numerical blow-up, before its squares overflow)
ends the run as EXIT_NONFINITE with the last good state and diagnostics kept, so that nothing
non-finite is ever logged or reported.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numba import config as _numba_config
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple

from . import layout
from .layout import *  # noqa: F403 - the names numba freezes into the compiled step (layout.py)

#: layout.fingerprint() of the layout this kernel's numba cache is valid for.  numba keys its cache
#: on this file only (its path, size and time stamp), so an edit of layout.py alone would load
#: compiled code with stale offsets; with the fingerprint stale the cache is off (correct, only
#: slower) until this line is updated, which also changes this file and so numba's key.
#: tests/unit/test_kernel_backends.py fails while it is stale.
LAYOUT_SHA256 = "eb8d599c1d64edbd24d5cec74f209060c65f7874169170a0eb26d8d543a9ccab"
_CACHE = layout.fingerprint() == LAYOUT_SHA256
if not _CACHE:
    warnings.warn("tiltrotor-sitl: kernel.LAYOUT_SHA256 is not layout.fingerprint(): numba's cache is off "
                  "(update LAYOUT_SHA256 in tiltrotor_sitl/core/kernel.py)", RuntimeWarning, stacklevel=2)

if _numba_config.DISABLE_JIT:
    # The kernel run as plain Python (NUMBA_DISABLE_JIT=1: tests/integration/test_state_row_insertion.py
    # inserts a state column without a compile). numba's intrinsic exists only in compiled code;
    # this is what it does there: the first ``length`` values as a tuple.
    def to_fixed_tuple(array, length):  # noqa: F811 - the pure-Python stand-in of the intrinsic
        return tuple(array[:length])


# ---------------------------------------------------------------- style of the compiled step
# The step is written in plain scalar style (issue 14): small vectors and matrices are locals
# and tuples, never array slices (each slice is a heap view with reference counting), and the
# trigonometry of the tilts is evaluated once per distinct instant (t, t + h/2, t + h) and
# handed down as an 8-tuple ``tr = (sin a1..a4, cos a1..a4)``.  The only arrays a step touches
# are the caller's (X, P, G, R, D, C, the log) and a few work arrays advance() allocates once
# per call.  Each expression keeps the operation order of the array version it replaced, so the
# trajectories are bit-for-bit those of tests/data/kernel_golden.npz (tests/unit/test_kernel_golden.py).


@njit(cache=_CACHE)
def gait_at(t_s, G):
    """(phase in [0, 1), alpha1, alpha2, alpha3, alpha4) of a gait given as data.

    (alpha1, alpha2) walk a closed, directed path once per period; alpha3 and alpha4
    are the chosen colour's robust partners on plane A or its pi-shifted copies
    (docs/model.md §4): alpha3 = bias (alpha1 + k pi), alpha4 = bias (alpha2 + l pi)."""
    period = G[G_PERIOD]
    s = 0.0
    if period > 0.0:
        s = (t_s / period + G[G_PHASE0]) % 1.0
    kind = int(G[G_KIND])
    c1, c2, h1, h2 = G[G_C1], G[G_C2], G[G_H1], G[G_H2]
    a1 = c1
    a2 = c2
    if kind == GAIT_RECTANGLE:
        u = s if G[G_DIR] >= 0.0 else (1.0 - s) % 1.0
        # counter-clockwise from the (+h1, +h2) corner, at constant speed along the perimeter
        perim = 4.0 * (h1 + h2)
        d = u * perim
        if d < 2.0 * h1:
            a1, a2 = c1 + h1 - d, c2 + h2
        elif d < 2.0 * h1 + 2.0 * h2:
            a1, a2 = c1 - h1, c2 + h2 - (d - 2.0 * h1)
        elif d < 4.0 * h1 + 2.0 * h2:
            a1, a2 = c1 - h1 + (d - 2.0 * h1 - 2.0 * h2), c2 - h2
        else:
            a1, a2 = c1 + h1, c2 - h2 + (d - 4.0 * h1 - 2.0 * h2)
    elif kind == GAIT_CIRCLE:
        ang = 2.0 * math.pi * s * (1.0 if G[G_DIR] >= 0.0 else -1.0)
        a1 = c1 + h1 * math.cos(ang)
        a2 = c2 + h2 * math.sin(ang)
    bias = G[G_BIAS]
    return s, a1, a2, bias * (a1 + G[G_K3] * math.pi), bias * (a2 + G[G_L4] * math.pi)


@njit(cache=_CACHE)
def gait_alpha(t_s, G, alpha_out):
    """alpha(t) into alpha_out (4 long); returns the gait phase in [0, 1) (see gait_at)."""
    s, a1, a2, a3, a4 = gait_at(t_s, G)
    alpha_out[0] = a1
    alpha_out[1] = a2
    alpha_out[2] = a3
    alpha_out[3] = a4
    return s


@njit(cache=_CACHE)
def gait_alpha_many(t_s, G):
    """alpha(t) for an array of instants: shape (n, 4), and the phases (n,)."""
    n = t_s.shape[0]
    out = np.empty((n, 4))
    phase = np.empty(n)
    for i in range(n):
        phase[i] = gait_alpha(t_s[i], G, out[i])
    return out, phase


@njit(cache=_CACHE)
def reference_at(t_s, R):
    """Reference at t: (px, py, pz, vx, vy, vz, ax, ay, az, yaw, yaw_rate) (ENU)."""
    kind = int(R[R_KIND])
    if kind == REF_CIRCLE:
        # paper eqs. (5)-(7): x = cx + r cos(w t + ph), y = cy + r sin(w t + ph), z = cz
        r, w = R[R_RADIUS], R[R_OMEGA]
        ang = w * t_s + R[R_PHASE]
        ca, sa = math.cos(ang), math.sin(ang)
        return (R[R_PX] + r * ca, R[R_PY] + r * sa, R[R_PZ],
                -r * w * sa, r * w * ca, 0.0,
                -r * w * w * ca, -r * w * w * sa, 0.0,
                R[R_YAW], 0.0)
    tau = t_s - R[R_T0]
    if tau < 0.0:
        tau = 0.0
    ax, ay, az = R[R_AX], R[R_AY], R[R_AZ]
    vx, vy, vz = R[R_VX], R[R_VY], R[R_VZ]
    return (R[R_PX] + vx * tau + 0.5 * ax * tau * tau,
            R[R_PY] + vy * tau + 0.5 * ay * tau * tau,
            R[R_PZ] + vz * tau + 0.5 * az * tau * tau,
            vx + ax * tau, vy + ay * tau, vz + az * tau,
            ax, ay, az,
            R[R_YAW] + R[R_YAW_RATE] * tau, R[R_YAW_RATE])


@njit(cache=_CACHE)
def reference(t_s, R, out):
    """Reference at t into out (11 long, the order of reference_at)."""
    ref = reference_at(t_s, R)
    for i in range(11):
        out[i] = ref[i]


@njit(cache=_CACHE, inline="always")
def reference_to_D(t_s, R, D):
    """The reference at t_s (returned, as reference_at) with its position, velocity and yaw
    written into the diagnostics D: what a step reports, flown or idle."""
    ref = reference_at(t_s, R)
    D[D_REF_PX] = ref[0]
    D[D_REF_PX + 1] = ref[1]
    D[D_REF_PX + 2] = ref[2]
    D[D_REF_VX] = ref[3]
    D[D_REF_VX + 1] = ref[4]
    D[D_REF_VX + 2] = ref[5]
    D[D_REF_YAW] = ref[9]
    return ref


@njit(cache=_CACHE)
def report_reference(t_s, R, ref, D):
    """reference_to_D, with the reference also written into ``ref`` (11 long): the
    Simulation's report before its first step."""
    got = reference_to_D(t_s, R, D)
    for i in range(11):
        ref[i] = got[i]


@njit(cache=_CACHE)
def tilt_trig(a1, a2, a3, a4):
    """(sin a1, sin a2, sin a3, sin a4, cos a1, cos a2, cos a3, cos a4): the trigonometry of one
    instant's tilts, shared by everything evaluated at that instant."""
    return (math.sin(a1), math.sin(a2), math.sin(a3), math.sin(a4),
            math.cos(a1), math.cos(a2), math.cos(a3), math.cos(a4))


@njit(cache=_CACHE)
def wrench_of(tr, w1, w2, w3, w4, P):
    """(f_B, tau_B) = (F(alpha) w, tau(alpha) w), paper eqs. (2) and (4), body FLU, from the
    tilts' trigonometry ``tr`` (tilt_trig) and the inputs w_i = varpi_i |varpi_i|."""
    kf, km, L = P[P_KF], P[P_KM], P[P_L]
    s1, s2, s3, s4, c1, c2, c3, c4 = tr
    return (kf * (s2 * w2 - s4 * w4),
            kf * (s1 * w1 - s3 * w3),
            kf * (-c1 * w1 + c2 * w2 - c3 * w3 + c4 * w4),
            (L * kf * c2 - km * s2) * w2 + (-L * kf * c4 + km * s4) * w4,
            (L * kf * c1 + km * s1) * w1 + (-L * kf * c3 - km * s3) * w3,
            ((L * kf * s1 - km * c1) * w1 + (-L * kf * s2 - km * c2) * w2
             + (L * kf * s3 - km * c3) * w3 + (-L * kf * s4 - km * c4) * w4))


@njit(cache=_CACHE)
def thrust_torque(alpha, w, P, f_out, tau_out):
    """f_B = F(alpha) w (paper eq. 2) and tau_B = tau(alpha) w (paper eq. 4), body FLU."""
    f = wrench_of(tilt_trig(alpha[0], alpha[1], alpha[2], alpha[3]), w[0], w[1], w[2], w[3], P)
    for i in range(3):
        f_out[i] = f[i]
        tau_out[i] = f[3 + i]


@njit(cache=_CACHE, inline="always")
def state_wrench(X, tr, P):
    """(f_B, tau_B) of the rotor speeds in the state X, w_i = varpi_i |varpi_i| (paper eq. 1),
    at the tilts whose trigonometry is ``tr``."""
    o1, o2, o3, o4 = X[X_ROT], X[X_ROT + 1], X[X_ROT + 2], X[X_ROT + 3]
    return wrench_of(tr, o1 * abs(o1), o2 * abs(o2), o3 * abs(o3), o4 * abs(o4), P)


@njit(cache=_CACHE)
def state_trig(X):
    """tilt_trig of the tilts in the state X."""
    return tilt_trig(X[X_TILT], X[X_TILT + 1], X[X_TILT + 2], X[X_TILT + 3])


@njit(cache=_CACHE)
def body_wrench(X, P, w, f_out, tau_out):
    """f_B and tau_B of the rotor speeds and tilts in the state X (w: scratch for
    w_i = varpi_i |varpi_i|, paper eq. 1; kept for the callers' signature)."""
    f = state_wrench(X, state_trig(X), P)
    for i in range(3):
        f_out[i] = f[i]
        tau_out[i] = f[3 + i]


@njit(cache=_CACHE)
def f_tau_nonzero(tr, P):
    """The non-zero entries of the 3x4 matrices of paper eqs. (2) and (4), written out:
    (F01, F03, F10, F12, F20, F21, F22, F23, T01, T03, T10, T12, T20, T21, T22, T23)."""
    kf, km, L = P[P_KF], P[P_KM], P[P_L]
    s1, s2, s3, s4, c1, c2, c3, c4 = tr
    return (kf * s2, -kf * s4, kf * s1, -kf * s3, -kf * c1, kf * c2, -kf * c3, kf * c4,
            L * kf * c2 - km * s2, -L * kf * c4 + km * s4, L * kf * c1 + km * s1, -L * kf * c3 - km * s3,
            L * kf * s1 - km * c1, -L * kf * s2 - km * c2, L * kf * s3 - km * c3, -L * kf * s4 - km * c4)


@njit(cache=_CACHE)
def fill_F_tau(alpha, P, F, TAU):
    """The 3x4 matrices of paper eqs. (2) and (4) (f_tau_nonzero, zeros elsewhere)."""
    (F01, F03, F10, F12, F20, F21, F22, F23,
     T01, T03, T10, T12, T20, T21, T22, T23) = f_tau_nonzero(tilt_trig(alpha[0], alpha[1], alpha[2], alpha[3]), P)
    F[:, :] = 0.0
    TAU[:, :] = 0.0
    F[0, 1], F[0, 3], F[1, 0], F[1, 2] = F01, F03, F10, F12
    F[2, 0], F[2, 1], F[2, 2], F[2, 3] = F20, F21, F22, F23
    TAU[0, 1], TAU[0, 3], TAU[1, 0], TAU[1, 2] = T01, T03, T10, T12
    TAU[2, 0], TAU[2, 1], TAU[2, 2], TAU[2, 3] = T20, T21, T22, T23


@njit(cache=_CACHE)
def rotate(qw, qx, qy, qz, fx, fy, fz):
    """R f for the unit quaternion (w, x, y, z), world <- body (docs/model.md §2)."""
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    return (r00 * fx + r01 * fy + r02 * fz, r10 * fx + r11 * fy + r12 * fz, r20 * fx + r21 * fy + r22 * fz)


@njit(cache=_CACHE)
def euler_of(w, x, y, z):
    """(phi, theta, psi) of R = R_z(psi) R_y(theta) R_x(phi), from the quaternion (w, x, y, z)."""
    sp = 2.0 * (w * y - z * x)
    if sp > 1.0:
        sp = 1.0
    elif sp < -1.0:
        sp = -1.0
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(sp)
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return phi, theta, psi


@njit(cache=_CACHE)
def euler_zyx(q):
    """euler_of the quaternion array q = (w, x, y, z)."""
    return euler_of(q[0], q[1], q[2], q[3])


@njit(cache=_CACHE)
def state_euler(X):
    """euler_of the attitude in the state X."""
    return euler_of(X[X_Q], X[X_Q + 1], X[X_Q + 2], X[X_Q + 3])


@njit(cache=_CACHE, inline="always")
def all_bounded(a, limit):
    for i in range(a.shape[0]):
        if not abs(a[i]) <= limit:  # False for NaN too
            return False
    return True


@njit(cache=_CACHE)
def chart_cos(theta):
    """cos theta for the 1/cos theta of T(eta), kept at least COS_THETA_FLOOR in magnitude
    (pitch at +-90 deg, the edge of the Euler chart: evaluate T at the edge, keeping the sign)."""
    ct = math.cos(theta)
    if abs(ct) < COS_THETA_FLOOR:
        return COS_THETA_FLOOR if ct >= 0.0 else -COS_THETA_FLOOR
    return ct


@njit(cache=_CACHE)
def clamp(x, limit):
    """(x clipped to [-limit, limit], 1.0 if it was clipped else 0.0)."""
    if x > limit:
        return limit, 1.0
    if x < -limit:
        return -limit, 1.0
    return x, 0.0


@njit(cache=_CACHE)
def wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=_CACHE)
def eliminate_below(row, piv, k):
    """Row ``row`` (a0, a1, a2, a3, b) of an augmented 4x4 system minus f = row[k] / piv[k]
    times the pivot row, in the columns j >= k and the right-hand side."""
    f = row[k] / piv[k]
    return (row[0] - f * piv[0] if k <= 0 else row[0],
            row[1] - f * piv[1] if k <= 1 else row[1],
            row[2] - f * piv[2] if k <= 2 else row[2],
            row[3] - f * piv[3],
            row[4] - f * piv[4])


@njit(cache=_CACHE)
def larger_pivot(best, piv, row, i, k):
    """(|row[k]|, i) when it beats the best pivot so far (strictly: the first largest wins)."""
    a = abs(row[k])
    return (a, i) if a > best else (best, piv)


@njit(cache=_CACHE)
def solve4_rows(r0, r1, r2, r3):
    """Solve A x = b, the rows of [A | b] given as 5-tuples, by Gaussian elimination with
    partial pivoting (the first largest |pivot| of each column; rows swapped, not reordered).
    Returns (det A, x, solved); x = 0 and solved False when A is exactly singular (det 0).
    Every divisor is a pivot that passed the zero test (a NaN pivot divides quietly and ends
    the run NONFINITE).  The three pivot stages are written out, not looped, so that every
    tuple index is a constant (a loop would index the row tuples at run time)."""
    zero = (0.0, 0.0, 0.0, 0.0)
    det = 1.0
    # column 0: pivot among rows 0-3
    best, piv = larger_pivot(abs(r0[0]), 0, r1, 1, 0)
    best, piv = larger_pivot(best, piv, r2, 2, 0)
    best, piv = larger_pivot(best, piv, r3, 3, 0)
    if best == 0.0:
        return 0.0, zero, False
    if piv == 1:
        r0, r1, det = r1, r0, -det
    elif piv == 2:
        r0, r2, det = r2, r0, -det
    elif piv == 3:
        r0, r3, det = r3, r0, -det
    det *= r0[0]
    r1, r2, r3 = eliminate_below(r1, r0, 0), eliminate_below(r2, r0, 0), eliminate_below(r3, r0, 0)
    # column 1: pivot among rows 1-3
    best, piv = larger_pivot(abs(r1[1]), 1, r2, 2, 1)
    best, piv = larger_pivot(best, piv, r3, 3, 1)
    if best == 0.0:
        return 0.0, zero, False
    if piv == 2:
        r1, r2, det = r2, r1, -det
    elif piv == 3:
        r1, r3, det = r3, r1, -det
    det *= r1[1]
    r2, r3 = eliminate_below(r2, r1, 1), eliminate_below(r3, r1, 1)
    # column 2: pivot among rows 2-3
    best, piv = larger_pivot(abs(r2[2]), 2, r3, 3, 2)
    if best == 0.0:
        return 0.0, zero, False
    if piv == 3:
        r2, r3, det = r3, r2, -det
    det *= r2[2]
    r3 = eliminate_below(r3, r2, 2)
    # column 3
    if abs(r3[3]) == 0.0:
        return 0.0, zero, False
    det *= r3[3]
    # back substitution
    x3 = r3[4] / r3[3]
    x2 = (r2[4] - r2[3] * x3) / r2[2]
    x1 = (r1[4] - r1[2] * x2 - r1[3] * x3) / r1[1]
    x0 = (r0[4] - r0[1] * x1 - r0[2] * x2 - r0[3] * x3) / r0[0]
    return det, (x0, x1, x2, x3), True


@njit(cache=_CACHE)
def solve4(A, b, x, M, r):
    """solve4_rows of the 4x4 array A and b into x (M, r: unused, kept for the callers'
    signature); returns det A.  x is left untouched when A is exactly singular (det 0)."""
    det, sol, solved = solve4_rows((A[0, 0], A[0, 1], A[0, 2], A[0, 3], b[0]), (A[1, 0], A[1, 1], A[1, 2], A[1, 3], b[1]),
                                   (A[2, 0], A[2, 1], A[2, 2], A[2, 3], b[2]), (A[3, 0], A[3, 1], A[3, 2], A[3, 3], b[3]))
    if solved:
        for i in range(4):
            x[i] = sol[i]
    return det


@njit(cache=_CACHE)
def saturate(wi, i, P):
    """(varpi_i, 1.0 if clipped): varpi_i = sign(w_i) sqrt|w_i|, then the non-zero saturation:
    each rotor keeps its spin sign and min <= |varpi| <= max (docs/model.md §3)."""
    wmin, wmax = P[P_WMIN], P[P_WMAX]
    om = math.copysign(math.sqrt(abs(wi)), wi)
    if P[P_REVERSIBLE] > 0.0:
        if om > wmax:
            return wmax, 1.0
        if om < -wmax:
            return -wmax, 1.0
        return om, 0.0
    s = P[P_S1 + i]
    mag = om * s  # positive when the command has the rotor's own spin sign
    if mag < wmin:
        return s * wmin, 1.0
    if mag > wmax:
        return s * wmax, 1.0
    return s * mag, 0.0


@njit(cache=_CACHE, inline="always")
def control(X, t_s, phi, theta, psi, tr, P, Rf):
    """One control update: modified decoupler + feedback linearisation + saturation.

    X is the state as a tuple (to_fixed_tuple), (phi, theta, psi) its attitude and ``tr`` the trigonometry of its tilts (both
    computed once by advance for the whole step).  Returns (the signed det Delta, for the
    singularity check; the commanded rotor speeds, rad/s, signed; the step's diagnostics
    (det ratio, clipped, roll and pitch references, clamped); the reference of reference_at),
    which advance writes into D: no array is handed down, so nothing is reference-counted."""
    m, g = P[P_M], P[P_G]
    ixx, iyy, izz = P[P_IXX], P[P_IYY], P[P_IZZ]
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), chart_cos(theta)
    tt = st / ct
    p_, q_, r_ = X[X_W], X[X_W + 1], X[X_W + 2]

    # Euler rates: eta_dot = T omega (docs/model.md §2)
    phid = p_ + sf * tt * q_ + cf * tt * r_
    thed = cf * q_ - sf * r_
    psid = (sf * q_ + cf * r_) / ct

    ref = reference_at(t_s, Rf)

    # ---- outer loop: a_d = a_ff + K_dp (v_r - v) + K_pp (p_r - p)   (docs/model.md §6)
    ff_v = P[P_FF_VEL]
    ff_a = P[P_FF_ACC]
    kp, kd = P[P_KP_XY], P[P_KD_XY]
    adx = ff_a * ref[6] + kd * (ff_v * ref[3] - X[X_V]) + kp * (ref[0] - X[X_P])
    ady = ff_a * ref[7] + kd * (ff_v * ref[4] - X[X_V + 1]) + kp * (ref[1] - X[X_P + 1])
    kp, kd = P[P_KP_Z], P[P_KD_Z]
    adz = ff_a * ref[8] + kd * (ff_v * ref[5] - X[X_V + 2]) + kp * (ref[2] - X[X_P + 2])

    # ---- modified attitude-position decoupler (docs/model.md §6).
    # f_B = F(alpha) w with the rotor speeds now applied: it includes the lateral force of
    # the tilted rotors, which a plain quadrotor decoupler would ignore.
    fbx, fby, fbz, _, _, _ = state_wrench(X, tr, P)
    rho = math.sqrt(fby * fby + fbz * fbz)
    if rho < 1e-6 * m * g or fbz <= 0.0:
        # rotors stopped or thrusting downward: plan as if hovering level on pure lift
        fbx = 0.0
        fby = 0.0
        fbz = m * g
        rho = m * g
    # [h_x, h_y] = R_z(-psi) m [a_dx, a_dy]
    cps, sps = math.cos(psi), math.sin(psi)
    hx = m * (cps * adx + sps * ady)
    hy = m * (-sps * adx + cps * ady)
    # asin arguments beyond +-1 ask for more lateral force than the thrust can give
    arg, c1 = clamp(hy / rho, 1.0)
    phi_d = math.atan2(fby, fbz) - math.asin(arg)
    vv = math.sin(phi_d) * fby + math.cos(phi_d) * fbz
    mu = math.sqrt(fbx * fbx + vv * vv)
    if mu > 0.0:
        arg, c2 = clamp(hx / mu, 1.0)
    else:
        # no force left in the pitch plane (the roll demand took all the thrust, vv = 0, and
        # the body x-force is 0): demand beyond thrust, so tilt as far as the limit allows
        # toward h_x -- the limit of clamp(h_x / mu) as mu -> 0+ (level when h_x = 0 too)
        arg = 1.0 if hx > 0.0 else (-1.0 if hx < 0.0 else 0.0)
        c2 = 1.0
    theta_d = math.asin(arg) - math.atan2(fbx, vv)
    lim = P[P_TILT_REF_MAX]
    phi_d, c3 = clamp(phi_d, lim)
    theta_d, c4 = clamp(theta_d, lim)
    clamped = max(c1, c2, c3, c4)

    # ---- feedback linearisation on y = (phi, theta, psi, Z):  y_ddot = b + Delta w  (docs/model.md §3)
    # Delta = [ T I^-1 tau(alpha) ; (1/m) [-s_theta, c_theta s_phi, c_theta c_phi] F(alpha) ],
    # T = [[1, sf tt, cf tt], [0, cf, -sf], [0, sf/ct, cf/ct]]; the structural zeros of T, F and
    # tau are left out of the sums (x * 0 + y == y for the finite x that reach here).
    (F01, F03, F10, F12, F20, F21, F22, F23,
     T01, T03, T10, T12, T20, T21, T22, T23) = f_tau_nonzero(tr, P)
    inv0, inv1, inv2 = 1.0 / ixx, 1.0 / iyy, 1.0 / izz
    # rows of T I^-1 (T_ij / I_j)
    a00, a01, a02 = 1.0 * inv0, sf * tt * inv1, cf * tt * inv2
    a11, a12 = cf * inv1, -sf * inv2
    a21, a22 = sf / ct * inv1, cf / ct * inv2
    r30, r31, r32 = -st, ct * sf, ct * cf
    d30 = (r31 * F10 + r32 * F20) / m
    d31 = (r30 * F01 + r32 * F21) / m
    d32 = (r31 * F12 + r32 * F22) / m
    d33 = (r30 * F03 + r32 * F23) / m

    # b = [ T_dot omega (+ T I^-1 (-omega x I omega) with the gyroscopic option) ; -g (+ drag) ]
    # T_dot = dT/dphi * phi_dot + dT/dtheta * theta_dot
    c2t = ct * ct
    d01 = cf * tt * phid + sf / c2t * thed
    d02 = -sf * tt * phid + cf / c2t * thed
    d11 = -sf * phid
    d12 = -cf * phid
    d21 = cf / ct * phid + sf * st / c2t * thed
    d22 = -sf / ct * phid + cf * st / c2t * thed
    g0 = g1 = g2 = 0.0
    if P[P_GYRO] > 0.0:
        # -I^-1 (omega x I omega); omega x I omega = [(Izz-Iyy) q r, (Ixx-Izz) r p, (Iyy-Ixx) p q]
        g0 = (iyy - izz) * q_ * r_ / ixx
        g1 = (izz - ixx) * r_ * p_ / iyy
        g2 = (ixx - iyy) * p_ * q_ / izz
    b0 = d01 * q_ + d02 * r_ + 1.0 * g0 + sf * tt * g1 + cf * tt * g2
    b1 = d11 * q_ + d12 * r_ + cf * g1 + -sf * g2
    b2 = d21 * q_ + d22 * r_ + sf / ct * g1 + cf / ct * g2
    b3 = -g
    if P[P_DRAG] > 0.0:
        b3 += -P[P_DRAG] / m * (X[X_V + 2] - P[P_WIND_Z])

    # v = y_ddot_ref + K_d (y_dot_ref - y_dot) + K_p (y_ref - y); rhs = v - b
    rhs0 = P[P_KP_PHI] * wrap(phi_d - phi) + P[P_KD_PHI] * (0.0 - phid) - b0
    rhs1 = P[P_KP_THETA] * wrap(theta_d - theta) + P[P_KD_THETA] * (0.0 - thed) - b1
    rhs2 = P[P_KP_PSI] * wrap(ref[9] - psi) + P[P_KD_PSI] * (ref[10] - psid) - b2
    rhs3 = adz - b3
    # Delta w = rhs; Delta's rows: T I^-1 tau(alpha) (the structural zeros left out), then Z
    det, w, _ = solve4_rows(
        (a01 * T10 + a02 * T20, a00 * T01 + a02 * T21, a01 * T12 + a02 * T22, a00 * T03 + a02 * T23, rhs0),
        (a11 * T10 + a12 * T20, a12 * T21, a11 * T12 + a12 * T22, a12 * T23, rhs1),
        (a21 * T10 + a22 * T20, a22 * T21, a21 * T12 + a22 * T22, a22 * T23, rhs2),
        (d30, d31, d32, d33, rhs3))
    # P_DET_HOVER > 0 for every valid vehicle (model.hover_det); 0 would read as "no margin"
    det_ratio = abs(det) / P[P_DET_HOVER] if P[P_DET_HOVER] > 0.0 else 0.0

    # ---- rotor speeds varpi_i = sign(w_i) sqrt|w_i| within the saturation (docs/model.md §3)
    o1, k1 = saturate(w[0], 0, P)
    o2, k2 = saturate(w[1], 1, P)
    o3, k3 = saturate(w[2], 2, P)
    o4, k4 = saturate(w[3], 3, P)
    return det, (o1, o2, o3, o4), (det_ratio, max(k1, k2, k3, k4), phi_d, theta_d, clamped), ref


@njit(cache=_CACHE, inline="always")
def derivative(Y, ga, tr, rotor_cmd, P, dY):
    """Plant derivative at the state Y, paper eqs. (1) and (3), with the optional effects [ours].

    P_ddot = -g e3 + (1/m) R F(alpha) w  (- c/m (v - v_wind) with drag)
    omega_dot = I^-1 (tau(alpha) w  (- omega x I omega with the gyroscopic option))
    q_dot = 1/2 q (x) (0, omega)

    ``ga`` is the gait's alpha at this instant (the tilt servos' command with the tilt lag
    option), ``tr`` the trigonometry of the gait's alpha without it (the tilts follow the gait
    exactly); with the lag the tilts are the state's, and their trigonometry is taken here."""
    m, g = P[P_M], P[P_G]
    if P[P_TAU_TILT] > 0.0:
        lim = P[P_TILT_RATE]
        for i in range(4):
            rate = (ga[i] - Y[X_TILT + i]) / P[P_TAU_TILT]
            if rate > lim:
                rate = lim
            elif rate < -lim:
                rate = -lim
            dY[X_TILT + i] = rate
        tr = state_trig(Y)
    else:
        for i in range(4):
            dY[X_TILT + i] = 0.0
    # w_i = varpi_i |varpi_i| (paper eq. 1): the lagged speed in the state with the rotor lag
    # option, else the command itself
    lag = P[P_TAU_ROTOR] > 0.0
    for i in range(4):
        if lag:
            om = Y[X_ROT + i]
            dY[X_ROT + i] = (rotor_cmd[i] - om) / P[P_TAU_ROTOR]
        else:
            dY[X_ROT + i] = 0.0
    o1, o2, o3, o4 = (Y[X_ROT], Y[X_ROT + 1], Y[X_ROT + 2], Y[X_ROT + 3]) if lag else rotor_cmd
    fx, fy, fz, mx, my, mz = wrench_of(tr, o1 * abs(o1), o2 * abs(o2), o3 * abs(o3), o4 * abs(o4), P)
    qw, qx, qy, qz = Y[X_Q], Y[X_Q + 1], Y[X_Q + 2], Y[X_Q + 3]
    rf = rotate(qw, qx, qy, qz, fx, fy, fz)
    for i in range(3):
        dY[X_P + i] = Y[X_V + i]
        acc = rf[i] / m
        if P[P_DRAG] > 0.0:
            acc -= P[P_DRAG] / m * (Y[X_V + i] - P[P_WIND_X + i])
        dY[X_V + i] = acc
    dY[X_V + 2] -= g
    p_, q_, r_ = Y[X_W], Y[X_W + 1], Y[X_W + 2]
    ixx, iyy, izz = P[P_IXX], P[P_IYY], P[P_IZZ]
    if P[P_GYRO] > 0.0:
        mx -= (izz - iyy) * q_ * r_
        my -= (ixx - izz) * r_ * p_
        mz -= (iyy - ixx) * p_ * q_
    dY[X_W] = mx / ixx
    dY[X_W + 1] = my / iyy
    dY[X_W + 2] = mz / izz
    dY[X_Q] = -0.5 * (qx * p_ + qy * q_ + qz * r_)
    dY[X_Q + 1] = 0.5 * (qw * p_ + qy * r_ - qz * q_)
    dY[X_Q + 2] = 0.5 * (qw * q_ + qz * p_ - qx * r_)
    dY[X_Q + 3] = 0.5 * (qw * r_ + qx * q_ - qy * p_)


@njit(cache=_CACHE, inline="always")
def rk4(X, t_s, h, rotor_cmd, G, P, ga0, tr0, k1, k2, k3, k4, tmp):
    """One classical RK4 step of length h with the rotor command held (zero-order hold).

    ``ga0``/``tr0``: the gait's alpha at t_s and the trigonometry of X's tilts (advance has
    both).  The gait and its trigonometry are evaluated once at t + h/2 (stages 2 and 3) and
    once at t + h; returns (t + h, gait_at(t + h), its trigonometry) so that the next step,
    at the same instant, evaluates neither again."""
    lag = P[P_TAU_TILT] > 0.0
    derivative(X, ga0, tr0, rotor_cmd, P, k1)
    for i in range(N_X):
        tmp[i] = X[i] + 0.5 * h * k1[i]
    t_mid = t_s + 0.5 * h
    _, m1, m2, m3, m4 = gait_at(t_mid, G)
    ga_mid = (m1, m2, m3, m4)
    tr_mid = tr0 if lag else tilt_trig(m1, m2, m3, m4)  # with the lag: taken from each stage's state
    derivative(tmp, ga_mid, tr_mid, rotor_cmd, P, k2)
    for i in range(N_X):
        tmp[i] = X[i] + 0.5 * h * k2[i]
    derivative(tmp, ga_mid, tr_mid, rotor_cmd, P, k3)
    for i in range(N_X):
        tmp[i] = X[i] + h * k3[i]
    t_end = t_s + h
    g_end = gait_at(t_end, G)
    ga_end = (g_end[1], g_end[2], g_end[3], g_end[4])
    tr_end = tr0 if lag else tilt_trig(g_end[1], g_end[2], g_end[3], g_end[4])
    derivative(tmp, ga_end, tr_end, rotor_cmd, P, k4)
    for i in range(N_X):
        X[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return t_end, g_end, tr_end


@njit(cache=_CACHE, inline="always")
def ground_contact(X, P):
    """Z = 0 is solid.  Returns 1.0 while the vehicle rests on it.

    Resting means level on the ground at rest: a landed multicopter cannot roll or
    pitch into a flat floor, so roll and pitch are zeroed and yaw is kept [ours]."""
    if P[P_GROUND] <= 0.0 or X[X_P + 2] > 0.0:
        return 0.0
    X[X_P + 2] = 0.0
    fx, fy, fz, _, _, _ = state_wrench(X, state_trig(X), P)
    lift = rotate(X[X_Q], X[X_Q + 1], X[X_Q + 2], X[X_Q + 3], fx, fy, fz)[2] / P[P_M]
    if X[X_V + 2] > 0.0 and lift > P[P_G]:
        return 0.0  # lifting off
    phi, theta, psi = state_euler(X)
    for i in range(3):
        X[X_V + i] = 0.0
        X[X_W + i] = 0.0
    X[X_Q] = math.cos(0.5 * psi)
    X[X_Q + 1] = 0.0
    X[X_Q + 2] = 0.0
    X[X_Q + 3] = math.sin(0.5 * psi)
    return 1.0


@njit(cache=_CACHE)
def write_log_row(row, t_s, X, D):
    """The state-table row (LOG_COLUMNS, offsets ROW_* from STATE_ROW) of the state X at t_s
    with the diagnostics D of the control step that ended there."""
    row[ROW_T] = t_s
    for i in range(3):
        row[ROW_P + i] = X[X_P + i]
        row[ROW_V + i] = X[X_V + i]
    phi, theta, psi = state_euler(X)
    row[ROW_EULER] = phi
    row[ROW_EULER + 1] = theta
    row[ROW_EULER + 2] = psi
    for i in range(4):
        row[ROW_Q + i] = X[X_Q + i]
    for i in range(3):
        row[ROW_W + i] = X[X_W + i]
    for i in range(4):
        row[ROW_ROT + i] = X[X_ROT + i]
        row[ROW_TILT + i] = X[X_TILT + i]
    e2 = 0.0
    for i in range(3):
        row[ROW_REF_P + i] = D[D_REF_PX + i]
        row[ROW_REF_V + i] = D[D_REF_VX + i]
        e = D[D_REF_PX + i] - X[X_P + i]
        row[ROW_ERR + i] = e
        e2 += e * e
    row[ROW_ERR_NORM] = math.sqrt(e2)  # finite: advance keeps X and D within STATE_LIMIT
    row[ROW_DET] = D[D_DET_RATIO]
    row[ROW_CLIPPED] = D[D_CLIPPED]
    row[ROW_PHASE] = D[D_PHASE]
    row[ROW_PHI_REF] = D[D_PHI_REF]
    row[ROW_THETA_REF] = D[D_THETA_REF]


@njit(cache=_CACHE)
def snapshot_values(t_s, X, D, C, P):
    """Every number of a snapshot.Snapshot in one array, laid out as SNAPSHOT_COLUMNS: the
    state-table row, then the extras of STATE_ROW (the reference yaw, the saturated-step
    count, the clamp flag, and the specific force f_B / m in FLU)."""
    out = np.zeros(N_SNAPSHOT)
    write_log_row(out, t_s, X, D)
    out[ROW_REF_YAW] = D[D_REF_YAW]
    out[ROW_SAT_STEPS] = C[C_SAT_STEPS]
    out[ROW_REF_CLAMPED] = D[D_REF_CLAMPED]
    fx, fy, fz, _, _, _ = state_wrench(X, state_trig(X), P)
    out[ROW_FORCE] = fx / P[P_M]
    out[ROW_FORCE + 1] = fy / P[P_M]
    out[ROW_FORCE + 2] = fz / P[P_M]
    return out


@njit(cache=_CACHE)
def advance(X, t_us, dt_us, n_steps, P_in, G, Rf, D, C, log, log_interval_us):
    """Run up to n_steps physics steps from t_us.  Returns (t_us, exit_code, rows_logged).

    Per step at time t: alpha(t) from the gait, the controller from the state at t, then
    RK4 over [t, t + h] with the rotor command held.  A row is logged for every t that
    is a multiple of log_interval_us (when ``log`` has room), with the state at t and the
    commands computed at t.  A failed step (singular Delta, divergence, non-finite
    numbers) is not integrated: X keeps the last good state, and nothing non-finite is
    ever logged.  ``P_in``, G and Rf are the arrays of pack_params, gait_array and
    reference_array (N_P, N_G and N_R long).

    Work arrays are allocated once per call (one 2-D block), never per step.  Three values carry from one step to the next, each only while it is exactly
    what would be recomputed: the gait at the next instant (when RK4's t + h is the next
    step's t bit for bit), the trigonometry of the next step's tilts (when they are the gait's
    alpha that RK4's last stage used), and the attitude after the step's loss-of-control
    check (the next step's controller reads the same quaternion)."""
    h = dt_us * 1e-6
    work = np.empty((8, N_X))
    k1, k2, k3, k4, tmp, backup = work[0], work[1], work[2], work[3], work[4], work[5]
    d_backup = work[6]  # N_D <= N_X
    rotor_cmd = work[7, :4]
    rows = 0
    max_rows = log.shape[0]
    # the parameters, the gait and the reference as tuples: constant for the call, read by every
    # step without the reference counting an array argument costs at each call
    P = to_fixed_tuple(P_in, N_P)
    Gt = to_fixed_tuple(G, N_G)
    Rt = to_fixed_tuple(Rf, N_R)
    lag_tilt = P[P_TAU_TILT] > 0.0
    armed = P[P_ARMED] > 0.0
    # the carried values (see above); NaN keys never match
    g_t, g_next = math.nan, (0.0, 0.0, 0.0, 0.0, 0.0)
    tr_key, tr_next = (math.nan, math.nan, math.nan, math.nan), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    have_euler, phi, theta, psi = False, 0.0, 0.0, 0.0
    # a state handed in from outside (initial condition, an adapter) must be usable at all
    qn0 = X[X_Q] ** 2 + X[X_Q + 1] ** 2 + X[X_Q + 2] ** 2 + X[X_Q + 3] ** 2
    if n_steps > 0 and not (all_bounded(X, STATE_LIMIT) and qn0 > 0.0):
        return t_us, EXIT_NONFINITE, rows
    for _ in range(n_steps):
        t_s = t_us * 1e-6
        for i in range(N_D):
            d_backup[i] = D[i]
        gt = g_next if t_s == g_t else gait_at(t_s, Gt)
        D[D_PHASE] = gt[0]
        ga = (gt[1], gt[2], gt[3], gt[4])
        if not lag_tilt:
            for i in range(4):
                X[X_TILT + i] = ga[i]
        a1, a2, a3, a4 = X[X_TILT], X[X_TILT + 1], X[X_TILT + 2], X[X_TILT + 3]
        if a1 == tr_key[0] and a2 == tr_key[1] and a3 == tr_key[2] and a4 == tr_key[3]:
            tr = tr_next
        else:
            tr = tilt_trig(a1, a2, a3, a4)
        det = 1.0
        if armed:
            # the controller works in the Euler chart, where |theta| <= 85 deg (T(eta) has
            # 1/cos theta): a state beyond it (only possible as a state handed in; steps end the
            # run before) is not controlled
            if not have_euler:
                phi, theta, psi = euler_of(X[X_Q], X[X_Q + 1], X[X_Q + 2], X[X_Q + 3])
            if abs(theta) > PITCH_LIMIT_RAD:
                return t_us, EXIT_DIVERGED, rows
            det, cmd, diag, ref = control(to_fixed_tuple(X, N_X), t_s, phi, theta, psi, tr, P, Rt)
            for i in range(4):
                rotor_cmd[i] = cmd[i]
            D[D_DET_RATIO], D[D_CLIPPED], D[D_PHI_REF], D[D_THETA_REF], D[D_REF_CLAMPED] = diag
            D[D_REF_PX], D[D_REF_PX + 1], D[D_REF_PX + 2] = ref[0], ref[1], ref[2]
            D[D_REF_VX], D[D_REF_VX + 1], D[D_REF_VX + 2] = ref[3], ref[4], ref[5]
            D[D_REF_YAW] = ref[9]
            if D[D_CLIPPED] > 0.0:
                if C[C_SAT_STEPS] == 0.0:
                    C[C_FIRST_CLIP_US] = t_us
                C[C_SAT_STEPS] += 1.0
                C[C_LAST_CLIP_US] = t_us
            if D[D_REF_CLAMPED] > 0.0:
                C[C_CLAMP_STEPS] += 1.0
        else:
            # disarmed: rotors stopped; the controller is idle but the references still report
            reference_to_D(t_s, Rt, D)
            D[D_CLIPPED] = 0.0
            D[D_REF_CLAMPED] = 0.0
            for i in range(4):
                rotor_cmd[i] = 0.0
            C[C_PREV_DET] = 0.0  # the controller is idle: no sign to compare with when it resumes
        if not (math.isfinite(det) and all_bounded(rotor_cmd, STATE_LIMIT) and all_bounded(D, STATE_LIMIT)):
            # drop the failed step's diagnostics with its command: nothing non-finite is reported
            for i in range(N_D):
                D[i] = d_backup[i]
            return t_us, EXIT_NONFINITE, rows
        if armed:
            saturating = C[C_SAT_STEPS] > 0.0 and t_us - C[C_LAST_CLIP_US] <= SATURATION_BLAME_WINDOW_US
            # det Delta is continuous in the attitude and the tilts: a sign change between two
            # control steps means the attitude crossed Delta's singular set in between, however
            # thin the band below P_SINGULAR is at the step's resolution
            if saturating and C[C_PREV_DET] * det < 0.0:
                C[C_LOSS_CAUSE] = LOSS_DET_SIGN
                return t_us, EXIT_LOST_CONTROL, rows
            C[C_PREV_DET] = det
            if D[D_DET_RATIO] < P[P_SINGULAR]:
                if saturating:
                    return t_us, EXIT_SATURATED_SINGULAR, rows
                return t_us, EXIT_SINGULAR, rows
        for i in range(4):
            D[D_CMD1 + i] = rotor_cmd[i]
        if log_interval_us > 0 and rows < max_rows and t_us % log_interval_us == 0:
            write_log_row(log[rows], t_s, X, D)
            rows += 1
        for i in range(N_X):
            backup[i] = X[i]
        if P[P_TAU_ROTOR] <= 0.0:
            for i in range(4):
                X[X_ROT + i] = rotor_cmd[i]
        cmd = (rotor_cmd[0], rotor_cmd[1], rotor_cmd[2], rotor_cmd[3])
        g_t, g_next, tr_end = rk4(X, t_s, h, cmd, Gt, P, ga, tr, k1, k2, k3, k4, tmp)
        # without the tilt lag the next step's tilts are the gait's alpha at t + h, whose
        # trigonometry RK4's last stage has just taken
        tr_key = (g_next[1], g_next[2], g_next[3], g_next[4]) if not lag_tilt else (math.nan, math.nan, math.nan, math.nan)
        tr_next = tr_end
        have_euler = False
        # keep the attitude orthonormal: renormalise the quaternion
        qn = math.sqrt(X[X_Q] ** 2 + X[X_Q + 1] ** 2 + X[X_Q + 2] ** 2 + X[X_Q + 3] ** 2)
        if not (all_bounded(X, STATE_LIMIT) and qn > 0.0):
            for i in range(N_X):
                X[i] = backup[i]
            return t_us, EXIT_NONFINITE, rows
        for i in range(4):
            X[X_Q + i] /= qn
        ground_contact(X, P)
        t_us += dt_us
        if not lag_tilt:
            t_next = t_us * 1e-6
            gn = g_next if t_next == g_t else gait_at(t_next, Gt)
            g_t, g_next = t_next, gn
            for i in range(4):
                X[X_TILT + i] = gn[1 + i]
        if not armed:
            continue
        # loss of control (LOST_CONTROL): with a rotor held at the non-zero saturation within
        # the blame window, the attitude reached Delta's singular set -- roll +-90 deg, where
        # det Delta = cos(phi) D_z / m on the gait surface -- or left the Euler chart.  The
        # saturated rotors cannot give the linearising input that would bring it back, and on
        # the far side det Delta has the other sign: feedback linearisation cannot recover
        # (paper section 4.1: "the non-zero saturation ... makes the decoupling matrix singular").
        phi, theta, psi = euler_of(X[X_Q], X[X_Q + 1], X[X_Q + 2], X[X_Q + 3])
        have_euler = True  # the next step's controller reads this same attitude
        if C[C_SAT_STEPS] > 0.0 and t_us - C[C_LAST_CLIP_US] <= SATURATION_BLAME_WINDOW_US:
            if abs(phi) >= ROLL_LIMIT_RAD:
                C[C_LOSS_CAUSE] = LOSS_ROLL
                return t_us, EXIT_LOST_CONTROL, rows
            if abs(theta) > PITCH_LIMIT_RAD:
                C[C_LOSS_CAUSE] = LOSS_PITCH
                return t_us, EXIT_LOST_CONTROL, rows
        # divergence: position error or an attitude beyond the Euler-angle chart
        e2 = 0.0
        for i in range(3):
            e = X[X_P + i] - D[D_REF_PX + i]
            e2 += e * e
        if e2 > P[P_DIVERGE] ** 2 or abs(theta) > PITCH_LIMIT_RAD:
            return t_us, EXIT_DIVERGED, rows
    return t_us, EXIT_RUNNING, rows
