"""The compiled per-step core: gait alpha(t), reference, FL controller, plant, RK4.

Everything here is a pure function of flat float64 arrays, compiled by numba with
``cache=True`` (the compiled code is written next to this file, or to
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

import numpy as np
from numba import njit

# ---------------------------------------------------------------- parameter array P
(P_M, P_L, P_G, P_IXX, P_IYY, P_IZZ, P_KF, P_KM, P_S1, P_S2, P_S3, P_S4,
 P_GYRO, P_TAU_ROTOR, P_TAU_TILT, P_TILT_RATE, P_DRAG, P_WIND_X, P_WIND_Y, P_WIND_Z, P_GROUND,
 P_WMIN, P_WMAX, P_REVERSIBLE, P_TILT_MIN, P_TILT_MAX,
 P_KP_PHI, P_KP_THETA, P_KP_PSI, P_KD_PHI, P_KD_THETA, P_KD_PSI,
 P_KP_XY, P_KD_XY, P_KP_Z, P_KD_Z, P_TILT_REF_MAX, P_FF_ACC, P_FF_VEL, P_SINGULAR, P_DIVERGE,
 P_DET_HOVER, P_ARMED) = range(43)
N_P = 43

# ---------------------------------------------------------------- gait array G
(G_KIND, G_PERIOD, G_C1, G_C2, G_H1, G_H2, G_DIR, G_K3, G_L4, G_BIAS, G_PHASE0) = range(11)
N_G = 11
GAIT_CONSTANT, GAIT_RECTANGLE, GAIT_CIRCLE = 0, 1, 2

# ---------------------------------------------------------------- reference array R
# kind SEGMENT: p(t) = p0 + v0 tau + a0 tau^2 / 2, tau = t - t0 (held setpoints extrapolate
#   along their own velocity/acceleration, so a 20 Hz position+velocity stream is smooth).
# kind CIRCLE: paper eqs. (5)-(7) generalised: centre + radius (cos, sin)(omega t + phase).
(R_KIND, R_T0, R_PX, R_PY, R_PZ, R_VX, R_VY, R_VZ, R_AX, R_AY, R_AZ, R_YAW, R_YAW_RATE,
 R_RADIUS, R_OMEGA, R_PHASE) = range(16)
N_R = 16
REF_SEGMENT, REF_CIRCLE = 0, 1

# ---------------------------------------------------------------- state X
X_P, X_V, X_Q, X_W, X_ROT, X_TILT = 0, 3, 6, 10, 13, 17
N_X = 21

# ---------------------------------------------------------------- per-step diagnostics D
(D_DET_RATIO, D_CLIPPED, D_PHI_REF, D_THETA_REF, D_REF_CLAMPED, D_REF_PX, D_REF_PY, D_REF_PZ,
 D_REF_VX, D_REF_VY, D_REF_VZ, D_REF_YAW, D_PHASE, D_CMD1, D_CMD2, D_CMD3, D_CMD4) = range(17)
N_D = 17

# ---------------------------------------------------------------- counters C
# C_FIRST_CLIP_US is -1 until a rotor clips; C_PREV_DET is the signed det Delta of the last
# control step (0: none yet, e.g. after arming); C_LOSS_CAUSE is a LOSS_* code once control is lost.
C_SAT_STEPS, C_LAST_CLIP_US, C_CLAMP_STEPS, C_FIRST_CLIP_US, C_PREV_DET, C_LOSS_CAUSE = range(6)
N_C = 6
LOSS_NONE, LOSS_ROLL, LOSS_PITCH, LOSS_DET_SIGN = range(4)

# ---------------------------------------------------------------- exit codes
EXIT_RUNNING, EXIT_SINGULAR, EXIT_SATURATED_SINGULAR, EXIT_DIVERGED, EXIT_NONFINITE, EXIT_LOST_CONTROL = range(6)

# ---------------------------------------------------------------- the state row (ONE definition)
# Every number of the state an edge sees, named once, here: each entry is (group, columns,
# where).  Everything else is derived from it by name: the state table's columns and the
# offsets write_log_row writes at (state.csv, simulate's table), the layout of
# snapshot_values, the Snapshot fields that are row groups (snapshot.py), the Zenoh state sample
# and so the logger's columns (telemetry/zenoh_sink.py, log_schema.py), and the rows the
# logger builds from MAVLink (telemetry/log_sources.py).  A group's columns are contiguous
# by construction.  It lives in this file, not a module of its own, because numba freezes the
# offsets below into its cache, and that cache is keyed on this file only (docs/architecture.md).
#   where TABLE:  in the state table (and so in every snapshot), in this order;
#   where SAMPLE: in the Zenoh state sample (and the logger's table), in this order;
#   a group in neither is a snapshot extra (after the table columns in snapshot_values);
#   INTEGER: a count (the Snapshot field and the sample's value are ints);
#   FLAG: 1.0 or 0.0 (the Snapshot field is a bool, true when > 0).
TABLE, SAMPLE, INTEGER, FLAG = 1, 2, 4, 8
STATE_ROW = (
    ("t_s", ("t_s",), TABLE | SAMPLE),
    ("position_enu_m", ("x_m", "y_m", "z_m"), TABLE | SAMPLE),
    ("velocity_enu_m_s", ("vx_m_s", "vy_m_s", "vz_m_s"), TABLE | SAMPLE),
    ("euler_rad", ("roll_rad", "pitch_rad", "yaw_rad"), TABLE | SAMPLE),
    ("quat_enu_flu", ("qw", "qx", "qy", "qz"), TABLE | SAMPLE),
    ("omega_flu_rad_s", ("p_rad_s", "q_rad_s", "r_rad_s"), TABLE | SAMPLE),
    ("rotor_speed_rad_s", ("rotor1_rad_s", "rotor2_rad_s", "rotor3_rad_s", "rotor4_rad_s"), TABLE | SAMPLE),
    ("tilt_rad", ("tilt1_rad", "tilt2_rad", "tilt3_rad", "tilt4_rad"), TABLE | SAMPLE),
    ("reference_position_enu_m", ("ref_x_m", "ref_y_m", "ref_z_m"), TABLE | SAMPLE),
    ("reference_velocity_enu_m_s", ("ref_vx_m_s", "ref_vy_m_s", "ref_vz_m_s"), TABLE | SAMPLE),
    ("reference_yaw_rad", ("ref_yaw_rad",), SAMPLE),
    ("error_enu_m", ("err_x_m", "err_y_m", "err_z_m"), TABLE | SAMPLE),  # reference - position
    ("error_m", ("err_m",), TABLE | SAMPLE),
    ("det_ratio", ("det_ratio",), TABLE | SAMPLE),  # |det Delta| / |det Delta_hover|
    ("clipped", ("saturated",), TABLE | SAMPLE | FLAG),  # a rotor clipped at this step
    ("saturated_steps", ("saturated_steps",), SAMPLE | INTEGER),  # C_SAT_STEPS
    ("gait_phase", ("gait_phase",), TABLE | SAMPLE),
    ("roll_ref_rad", ("roll_ref_rad",), TABLE),
    ("pitch_ref_rad", ("pitch_ref_rad",), TABLE),
    ("reference_clamped", ("ref_clamped",), FLAG),  # the decoupler clamped the roll/pitch references
    ("specific_force_flu_m_s2", ("fx_flu_m_s2", "fy_flu_m_s2", "fz_flu_m_s2"), 0),  # f_B / m
)


def row_layout(state_row):
    """(table columns, sample columns, snapshot columns, {group: (start, stop)} in the snapshot
    layout) of a state-row definition: the table columns first, then the others in order.
    Pure Python, so a test can derive the layout of an edited definition."""
    table = tuple(c for _, cols, where in state_row if where & TABLE for c in cols)
    sample = tuple(c for _, cols, where in state_row if where & SAMPLE for c in cols)
    order = [g for g in state_row if g[2] & TABLE] + [g for g in state_row if not g[2] & TABLE]
    groups, at = {}, 0
    for name, cols, _ in order:
        groups[name] = (at, at + len(cols))
        at += len(cols)
    snapshot = tuple(c for _, cols, _ in order for c in cols)
    if len(set(snapshot)) != len(snapshot) or len(groups) != len(state_row):
        raise ValueError("a state-row column or group is named twice")
    return table, sample, snapshot, groups


LOG_COLUMNS, SAMPLE_COLUMNS, SNAPSHOT_COLUMNS, ROW_GROUPS = row_layout(STATE_ROW)
N_LOG = len(LOG_COLUMNS)
N_SNAPSHOT = len(SNAPSHOT_COLUMNS)
#: column name -> its index in a snapshot_values array (the same in a state-table row for a TABLE column)
LOG_INDEX = {name: i for i, name in enumerate(SNAPSHOT_COLUMNS)}
#: the columns that hold counts (ints in a Snapshot and a Zenoh sample)
INTEGER_COLUMNS = frozenset(c for _, cols, where in STATE_ROW if where & INTEGER for c in cols)
# the offsets the compiled writers use (numba freezes these module globals at compile time)
ROW_T = ROW_GROUPS["t_s"][0]
ROW_P = ROW_GROUPS["position_enu_m"][0]
ROW_V = ROW_GROUPS["velocity_enu_m_s"][0]
ROW_EULER = ROW_GROUPS["euler_rad"][0]
ROW_Q = ROW_GROUPS["quat_enu_flu"][0]
ROW_W = ROW_GROUPS["omega_flu_rad_s"][0]
ROW_ROT = ROW_GROUPS["rotor_speed_rad_s"][0]
ROW_TILT = ROW_GROUPS["tilt_rad"][0]
ROW_REF_P = ROW_GROUPS["reference_position_enu_m"][0]
ROW_REF_V = ROW_GROUPS["reference_velocity_enu_m_s"][0]
ROW_REF_YAW = ROW_GROUPS["reference_yaw_rad"][0]
ROW_ERR = ROW_GROUPS["error_enu_m"][0]
ROW_ERR_NORM = ROW_GROUPS["error_m"][0]
ROW_DET = ROW_GROUPS["det_ratio"][0]
ROW_CLIPPED = ROW_GROUPS["clipped"][0]
ROW_SAT_STEPS = ROW_GROUPS["saturated_steps"][0]
ROW_PHASE = ROW_GROUPS["gait_phase"][0]
ROW_PHI_REF = ROW_GROUPS["roll_ref_rad"][0]
ROW_THETA_REF = ROW_GROUPS["pitch_ref_rad"][0]
ROW_REF_CLAMPED = ROW_GROUPS["reference_clamped"][0]
ROW_FORCE = ROW_GROUPS["specific_force_flu_m_s2"][0]

# Scratch rows handed down from advance(): control 0-30, derivative 31-38, rk4 39-43,
# ground_contact 44-49, advance 50-54.
SCRATCH_ROWS, SCRATCH_COLS = 55, 24

# A clip within this window before a singular Delta names the failure SATURATED_SINGULAR, and
# makes an attitude crossing Delta's singular set a loss of control (LOST_CONTROL, see advance).
SATURATION_BLAME_WINDOW_US = 1_000_000
# On the gait surface det Delta = cos(phi) D_z / m (docs/model.md §4): zero at roll +-90 deg.
ROLL_LIMIT_RAD = 0.5 * math.pi
# Beyond this pitch the Euler-rate map T(eta) (1/cos theta) is unusable.
PITCH_LIMIT_RAD = math.radians(85.0)
# |cos theta| is never taken below this in T(eta): the controller never sees |theta| > 85 deg
# (advance ends the run DIVERGED first), so the floor only keeps the arithmetic total.
COS_THETA_FLOOR = 1e-9
# No state component of a tilt-rotor comes near this in SI units (m, m/s, rad/s).  A state
# beyond it has blown up numerically (e.g. a rotor lag much shorter than the step, which RK4
# cannot integrate) and ends the run NONFINITE before its squares overflow.
STATE_LIMIT = 1e12


@njit(cache=True)
def gait_alpha(t_s, G, alpha_out):
    """alpha(t) of a gait given as data; returns the gait phase in [0, 1).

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
    alpha_out[0] = a1
    alpha_out[1] = a2
    alpha_out[2] = bias * (a1 + G[G_K3] * math.pi)
    alpha_out[3] = bias * (a2 + G[G_L4] * math.pi)
    return s


@njit(cache=True)
def gait_alpha_many(t_s, G):
    """alpha(t) for an array of instants: shape (n, 4), and the phases (n,)."""
    n = t_s.shape[0]
    out = np.empty((n, 4))
    phase = np.empty(n)
    a = np.empty(4)
    for i in range(n):
        phase[i] = gait_alpha(t_s[i], G, a)
        out[i, :] = a
    return out, phase


@njit(cache=True)
def reference(t_s, R, out):
    """Reference at t: out = [px, py, pz, vx, vy, vz, ax, ay, az, yaw, yaw_rate] (ENU)."""
    kind = int(R[R_KIND])
    if kind == REF_CIRCLE:
        # paper eqs. (5)-(7): x = cx + r cos(w t + ph), y = cy + r sin(w t + ph), z = cz
        r, w = R[R_RADIUS], R[R_OMEGA]
        ang = w * t_s + R[R_PHASE]
        ca, sa = math.cos(ang), math.sin(ang)
        out[0] = R[R_PX] + r * ca
        out[1] = R[R_PY] + r * sa
        out[2] = R[R_PZ]
        out[3] = -r * w * sa
        out[4] = r * w * ca
        out[5] = 0.0
        out[6] = -r * w * w * ca
        out[7] = -r * w * w * sa
        out[8] = 0.0
        out[9] = R[R_YAW]
        out[10] = 0.0
    else:
        tau = t_s - R[R_T0]
        if tau < 0.0:
            tau = 0.0
        for i in range(3):
            a = R[R_AX + i]
            v = R[R_VX + i]
            out[i] = R[R_PX + i] + v * tau + 0.5 * a * tau * tau
            out[3 + i] = v + a * tau
            out[6 + i] = a
        out[9] = R[R_YAW] + R[R_YAW_RATE] * tau
        out[10] = R[R_YAW_RATE]


@njit(cache=True)
def report_reference(t_s, R, ref, D):
    """The reference at t_s into the scratch ``ref`` (11 long), and its position, velocity and
    yaw into the diagnostics D: what a step reports, flown or idle (and the Simulation's state
    before its first step)."""
    reference(t_s, R, ref)
    for i in range(3):
        D[D_REF_PX + i] = ref[i]
        D[D_REF_VX + i] = ref[3 + i]
    D[D_REF_YAW] = ref[9]


@njit(cache=True)
def thrust_torque(alpha, w, P, f_out, tau_out):
    """f_B = F(alpha) w (paper eq. 2) and tau_B = tau(alpha) w (paper eq. 4), body FLU."""
    kf, km, L = P[P_KF], P[P_KM], P[P_L]
    s1, s2, s3, s4 = math.sin(alpha[0]), math.sin(alpha[1]), math.sin(alpha[2]), math.sin(alpha[3])
    c1, c2, c3, c4 = math.cos(alpha[0]), math.cos(alpha[1]), math.cos(alpha[2]), math.cos(alpha[3])
    w1, w2, w3, w4 = w[0], w[1], w[2], w[3]
    f_out[0] = kf * (s2 * w2 - s4 * w4)
    f_out[1] = kf * (s1 * w1 - s3 * w3)
    f_out[2] = kf * (-c1 * w1 + c2 * w2 - c3 * w3 + c4 * w4)
    tau_out[0] = (L * kf * c2 - km * s2) * w2 + (-L * kf * c4 + km * s4) * w4
    tau_out[1] = (L * kf * c1 + km * s1) * w1 + (-L * kf * c3 - km * s3) * w3
    tau_out[2] = ((L * kf * s1 - km * c1) * w1 + (-L * kf * s2 - km * c2) * w2
                  + (L * kf * s3 - km * c3) * w3 + (-L * kf * s4 - km * c4) * w4)


@njit(cache=True)
def body_wrench(X, P, w, f_out, tau_out):
    """f_B and tau_B of the rotor speeds and tilts in the state X (w: scratch for
    w_i = varpi_i |varpi_i|, paper eq. 1)."""
    for i in range(4):
        om = X[X_ROT + i]
        w[i] = om * abs(om)
    thrust_torque(X[X_TILT:X_TILT + 4], w, P, f_out, tau_out)


@njit(cache=True)
def fill_F_tau(alpha, P, F, TAU):
    """The 3x4 matrices of paper eqs. (2) and (4), written out."""
    kf, km, L = P[P_KF], P[P_KM], P[P_L]
    s1, s2, s3, s4 = math.sin(alpha[0]), math.sin(alpha[1]), math.sin(alpha[2]), math.sin(alpha[3])
    c1, c2, c3, c4 = math.cos(alpha[0]), math.cos(alpha[1]), math.cos(alpha[2]), math.cos(alpha[3])
    F[:, :] = 0.0
    TAU[:, :] = 0.0
    F[0, 1] = kf * s2
    F[0, 3] = -kf * s4
    F[1, 0] = kf * s1
    F[1, 2] = -kf * s3
    F[2, 0] = -kf * c1
    F[2, 1] = kf * c2
    F[2, 2] = -kf * c3
    F[2, 3] = kf * c4
    TAU[0, 1] = L * kf * c2 - km * s2
    TAU[0, 3] = -L * kf * c4 + km * s4
    TAU[1, 0] = L * kf * c1 + km * s1
    TAU[1, 2] = -L * kf * c3 - km * s3
    TAU[2, 0] = L * kf * s1 - km * c1
    TAU[2, 1] = -L * kf * s2 - km * c2
    TAU[2, 2] = L * kf * s3 - km * c3
    TAU[2, 3] = -L * kf * s4 - km * c4


@njit(cache=True)
def rotation_matrix(q, Rm):
    w, x, y, z = q[0], q[1], q[2], q[3]
    Rm[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    Rm[0, 1] = 2.0 * (x * y - w * z)
    Rm[0, 2] = 2.0 * (x * z + w * y)
    Rm[1, 0] = 2.0 * (x * y + w * z)
    Rm[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    Rm[1, 2] = 2.0 * (y * z - w * x)
    Rm[2, 0] = 2.0 * (x * z - w * y)
    Rm[2, 1] = 2.0 * (y * z + w * x)
    Rm[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True)
def euler_zyx(q):
    """(phi, theta, psi) of R = R_z(psi) R_y(theta) R_x(phi), from the quaternion."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    sp = 2.0 * (w * y - z * x)
    if sp > 1.0:
        sp = 1.0
    elif sp < -1.0:
        sp = -1.0
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(sp)
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return phi, theta, psi


@njit(cache=True)
def all_bounded(a, limit):
    for i in range(a.shape[0]):
        if not abs(a[i]) <= limit:  # False for NaN too
            return False
    return True


@njit(cache=True)
def chart_cos(theta):
    """cos theta for the 1/cos theta of T(eta), kept at least COS_THETA_FLOOR in magnitude
    (pitch at +-90 deg, the edge of the Euler chart: evaluate T at the edge, keeping the sign)."""
    ct = math.cos(theta)
    if abs(ct) < COS_THETA_FLOOR:
        return COS_THETA_FLOOR if ct >= 0.0 else -COS_THETA_FLOOR
    return ct


@njit(cache=True)
def clamp(x, limit):
    """(x clipped to [-limit, limit], 1.0 if it was clipped else 0.0)."""
    if x > limit:
        return limit, 1.0
    if x < -limit:
        return -limit, 1.0
    return x, 0.0


@njit(cache=True)
def wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def solve4(A, b, x, M, r):
    """Gaussian elimination with partial pivoting on a 4x4 copy (M, r are scratch);
    returns det A.  x is left untouched when A is exactly singular (det 0)."""
    M[:, :] = A
    r[:] = b
    det = 1.0
    for k in range(4):
        piv = k
        best = abs(M[k, k])
        for i in range(k + 1, 4):
            if abs(M[i, k]) > best:
                best = abs(M[i, k])
                piv = i
        if best == 0.0:
            # exactly singular: no pivot to divide by.  Every divisor below is a pivot that
            # passed this test (a NaN pivot divides quietly and ends the run NONFINITE).
            return 0.0
        if piv != k:
            for j in range(4):
                tmp = M[k, j]
                M[k, j] = M[piv, j]
                M[piv, j] = tmp
            tmp = r[k]
            r[k] = r[piv]
            r[piv] = tmp
            det = -det
        det *= M[k, k]
        for i in range(k + 1, 4):
            f = M[i, k] / M[k, k]
            for j in range(k, 4):
                M[i, j] -= f * M[k, j]
            r[i] -= f * r[k]
    for i in range(3, -1, -1):
        acc = r[i]
        for j in range(i + 1, 4):
            acc -= M[i, j] * x[j]
        x[i] = acc / M[i, i]
    return det


@njit(cache=True)
def control(X, t_s, P, G, Rf, rotor_cmd, D, S):
    """One control update: modified decoupler + feedback linearisation + saturation.

    Writes the commanded rotor speeds (rad/s, signed) into ``rotor_cmd`` and the
    diagnostics into D.  S is preallocated scratch (see SCRATCH_*): numba would otherwise
    heap-allocate every small temporary on every step, which costs more than the maths.
    Returns the signed det Delta (for the singularity check)."""
    m, g = P[P_M], P[P_G]
    ixx, iyy, izz = P[P_IXX], P[P_IYY], P[P_IZZ]
    q = X[X_Q:X_Q + 4]
    alpha = X[X_TILT:X_TILT + 4]
    phi, theta, psi = euler_zyx(q)
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), chart_cos(theta)
    tt = st / ct
    p_, q_, r_ = X[X_W], X[X_W + 1], X[X_W + 2]

    # Euler rates: eta_dot = T omega (docs/model.md §2)
    phid = p_ + sf * tt * q_ + cf * tt * r_
    thed = cf * q_ - sf * r_
    psid = (sf * q_ + cf * r_) / ct

    ref = S[0, :11]
    report_reference(t_s, Rf, ref, D)

    # ---- outer loop: a_d = a_ff + K_dp (v_r - v) + K_pp (p_r - p)   (docs/model.md §6)
    ff_v = P[P_FF_VEL]
    ff_a = P[P_FF_ACC]
    ad = S[1, :3]
    for i in range(3):
        kp = P[P_KP_XY] if i < 2 else P[P_KP_Z]
        kd = P[P_KD_XY] if i < 2 else P[P_KD_Z]
        ad[i] = ff_a * ref[6 + i] + kd * (ff_v * ref[3 + i] - X[X_V + i]) + kp * (ref[i] - X[X_P + i])

    # ---- modified attitude-position decoupler (docs/model.md §6).
    # f_B = F(alpha) w with the rotor speeds now applied: it includes the lateral force of
    # the tilted rotors, which a plain quadrotor decoupler would ignore.
    fB = S[3, :3]
    tB = S[4, :3]
    body_wrench(X, P, S[2, :4], fB, tB)
    rho = math.sqrt(fB[1] * fB[1] + fB[2] * fB[2])
    if rho < 1e-6 * m * g or fB[2] <= 0.0:
        # rotors stopped or thrusting downward: plan as if hovering level on pure lift
        fB[0] = 0.0
        fB[1] = 0.0
        fB[2] = m * g
        rho = m * g
    # [h_x, h_y] = R_z(-psi) m [a_dx, a_dy]
    cps, sps = math.cos(psi), math.sin(psi)
    hx = m * (cps * ad[0] + sps * ad[1])
    hy = m * (-sps * ad[0] + cps * ad[1])
    # asin arguments beyond +-1 ask for more lateral force than the thrust can give
    arg, c1 = clamp(hy / rho, 1.0)
    phi_d = math.atan2(fB[1], fB[2]) - math.asin(arg)
    vv = math.sin(phi_d) * fB[1] + math.cos(phi_d) * fB[2]
    mu = math.sqrt(fB[0] * fB[0] + vv * vv)
    if mu > 0.0:
        arg, c2 = clamp(hx / mu, 1.0)
    else:
        # no force left in the pitch plane (the roll demand took all the thrust, vv = 0, and
        # the body x-force is 0): demand beyond thrust, so tilt as far as the limit allows
        # toward h_x -- the limit of clamp(h_x / mu) as mu -> 0+ (level when h_x = 0 too)
        arg = 1.0 if hx > 0.0 else (-1.0 if hx < 0.0 else 0.0)
        c2 = 1.0
    theta_d = math.asin(arg) - math.atan2(fB[0], vv)
    lim = P[P_TILT_REF_MAX]
    phi_d, c3 = clamp(phi_d, lim)
    theta_d, c4 = clamp(theta_d, lim)
    clamped = max(c1, c2, c3, c4)
    D[D_PHI_REF] = phi_d
    D[D_THETA_REF] = theta_d
    D[D_REF_CLAMPED] = clamped

    # ---- feedback linearisation on y = (phi, theta, psi, Z):  y_ddot = b + Delta w
    # Delta = [ T I^-1 tau(alpha) ; (1/m) [-s_theta, c_theta s_phi, c_theta c_phi] F(alpha) ]
    F = S[5:8, :4]
    TAU = S[8:11, :4]
    fill_F_tau(alpha, P, F, TAU)
    T = S[11:14, :3]
    T[0, 0], T[0, 1], T[0, 2] = 1.0, sf * tt, cf * tt
    T[1, 0], T[1, 1], T[1, 2] = 0.0, cf, -sf
    T[2, 0], T[2, 1], T[2, 2] = 0.0, sf / ct, cf / ct
    inv_i = (1.0 / ixx, 1.0 / iyy, 1.0 / izz)
    Delta = S[14:18, :4]
    for i in range(3):
        for j in range(4):
            Delta[i, j] = (T[i, 0] * inv_i[0] * TAU[0, j] + T[i, 1] * inv_i[1] * TAU[1, j]
                           + T[i, 2] * inv_i[2] * TAU[2, j])
    r30, r31, r32 = -st, ct * sf, ct * cf
    for j in range(4):
        Delta[3, j] = (r30 * F[0, j] + r31 * F[1, j] + r32 * F[2, j]) / m

    # b = [ T_dot omega (+ T I^-1 (-omega x I omega) with the gyroscopic option) ; -g (+ drag) ]
    # T_dot = dT/dphi * phi_dot + dT/dtheta * theta_dot
    c2t = ct * ct
    Td = S[18:21, :3]
    Td[0, 0] = 0.0
    Td[0, 1] = cf * tt * phid + sf / c2t * thed
    Td[0, 2] = -sf * tt * phid + cf / c2t * thed
    Td[1, 0] = 0.0
    Td[1, 1] = -sf * phid
    Td[1, 2] = -cf * phid
    Td[2, 0] = 0.0
    Td[2, 1] = cf / ct * phid + sf * st / c2t * thed
    Td[2, 2] = -sf / ct * phid + cf * st / c2t * thed
    b = S[21, :4]
    gyro = S[22, :3]
    gyro[:] = 0.0
    if P[P_GYRO] > 0.0:
        # -I^-1 (omega x I omega); omega x I omega = [(Izz-Iyy) q r, (Ixx-Izz) r p, (Iyy-Ixx) p q]
        gyro[0] = (iyy - izz) * q_ * r_ / ixx
        gyro[1] = (izz - ixx) * r_ * p_ / iyy
        gyro[2] = (ixx - iyy) * p_ * q_ / izz
    for i in range(3):
        b[i] = (Td[i, 0] * p_ + Td[i, 1] * q_ + Td[i, 2] * r_
                + T[i, 0] * gyro[0] + T[i, 1] * gyro[1] + T[i, 2] * gyro[2])
    b[3] = -g
    if P[P_DRAG] > 0.0:
        b[3] += -P[P_DRAG] / m * (X[X_V + 2] - P[P_WIND_Z])

    v = S[23, :4]
    v[0] = P[P_KP_PHI] * wrap(phi_d - phi) + P[P_KD_PHI] * (0.0 - phid)
    v[1] = P[P_KP_THETA] * wrap(theta_d - theta) + P[P_KD_THETA] * (0.0 - thed)
    v[2] = P[P_KP_PSI] * wrap(ref[9] - psi) + P[P_KD_PSI] * (ref[10] - psid)
    v[3] = ad[2]
    rhs = S[24, :4]
    for i in range(4):
        rhs[i] = v[i] - b[i]
    w_cmd = S[25, :4]
    w_cmd[:] = 0.0
    det = solve4(Delta, rhs, w_cmd, S[26:30, :4], S[30, :4])
    # P_DET_HOVER > 0 for every valid vehicle (model.hover_det); 0 would read as "no margin"
    D[D_DET_RATIO] = abs(det) / P[P_DET_HOVER] if P[P_DET_HOVER] > 0.0 else 0.0

    # ---- rotor speeds varpi_i = sign(w_i) sqrt|w_i|, then the non-zero saturation:
    # each rotor keeps its spin sign and min <= |varpi| <= max (docs/model.md §3).
    wmin, wmax = P[P_WMIN], P[P_WMAX]
    clipped = 0.0
    for i in range(4):
        wi = w_cmd[i]
        om = math.copysign(math.sqrt(abs(wi)), wi)
        if P[P_REVERSIBLE] > 0.0:
            if om > wmax:
                om = wmax
                clipped = 1.0
            elif om < -wmax:
                om = -wmax
                clipped = 1.0
        else:
            s = P[P_S1 + i]
            mag = om * s  # positive when the command has the rotor's own spin sign
            if mag < wmin:
                mag = wmin
                clipped = 1.0
            elif mag > wmax:
                mag = wmax
                clipped = 1.0
            om = s * mag
        rotor_cmd[i] = om
    D[D_CLIPPED] = clipped
    return det


@njit(cache=True)
def derivative(X, t_s, rotor_cmd, G, P, dX, S):
    """Plant derivative, paper eqs. (1) and (3), with the optional effects [ours].

    P_ddot = -g e3 + (1/m) R F(alpha) w  (- c/m (v - v_wind) with drag)
    omega_dot = I^-1 (tau(alpha) w  (- omega x I omega with the gyroscopic option))
    q_dot = 1/2 q (x) (0, omega)"""
    m, g = P[P_M], P[P_G]
    alpha = S[31, :4]
    if P[P_TAU_TILT] > 0.0:
        acmd = S[32, :4]
        gait_alpha(t_s, G, acmd)
        for i in range(4):
            alpha[i] = X[X_TILT + i]
            rate = (acmd[i] - alpha[i]) / P[P_TAU_TILT]
            lim = P[P_TILT_RATE]
            if rate > lim:
                rate = lim
            elif rate < -lim:
                rate = -lim
            dX[X_TILT + i] = rate
    else:
        gait_alpha(t_s, G, alpha)
        for i in range(4):
            dX[X_TILT + i] = 0.0
    w = S[33, :4]
    for i in range(4):
        if P[P_TAU_ROTOR] > 0.0:
            om = X[X_ROT + i]
            dX[X_ROT + i] = (rotor_cmd[i] - om) / P[P_TAU_ROTOR]
        else:
            om = rotor_cmd[i]
            dX[X_ROT + i] = 0.0
        w[i] = om * abs(om)
    fB = S[34, :3]
    tB = S[35, :3]
    thrust_torque(alpha, w, P, fB, tB)
    q = X[X_Q:X_Q + 4]
    Rm = S[36:39, :3]
    rotation_matrix(q, Rm)
    for i in range(3):
        dX[X_P + i] = X[X_V + i]
        acc = (Rm[i, 0] * fB[0] + Rm[i, 1] * fB[1] + Rm[i, 2] * fB[2]) / m
        if P[P_DRAG] > 0.0:
            acc -= P[P_DRAG] / m * (X[X_V + i] - P[P_WIND_X + i])
        dX[X_V + i] = acc
    dX[X_V + 2] -= g
    p_, q_, r_ = X[X_W], X[X_W + 1], X[X_W + 2]
    ixx, iyy, izz = P[P_IXX], P[P_IYY], P[P_IZZ]
    mx, my, mz = tB[0], tB[1], tB[2]
    if P[P_GYRO] > 0.0:
        mx -= (izz - iyy) * q_ * r_
        my -= (ixx - izz) * r_ * p_
        mz -= (iyy - ixx) * p_ * q_
    dX[X_W] = mx / ixx
    dX[X_W + 1] = my / iyy
    dX[X_W + 2] = mz / izz
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    dX[X_Q] = -0.5 * (qx * p_ + qy * q_ + qz * r_)
    dX[X_Q + 1] = 0.5 * (qw * p_ + qy * r_ - qz * q_)
    dX[X_Q + 2] = 0.5 * (qw * q_ + qz * p_ - qx * r_)
    dX[X_Q + 3] = 0.5 * (qw * r_ + qx * q_ - qy * p_)


@njit(cache=True)
def rk4(X, t_s, h, rotor_cmd, G, P, S):
    """One classical RK4 step of length h with the rotor command held (zero-order hold)."""
    k1 = S[39, :N_X]
    k2 = S[40, :N_X]
    k3 = S[41, :N_X]
    k4 = S[42, :N_X]
    tmp = S[43, :N_X]
    derivative(X, t_s, rotor_cmd, G, P, k1, S)
    for i in range(N_X):
        tmp[i] = X[i] + 0.5 * h * k1[i]
    derivative(tmp, t_s + 0.5 * h, rotor_cmd, G, P, k2, S)
    for i in range(N_X):
        tmp[i] = X[i] + 0.5 * h * k2[i]
    derivative(tmp, t_s + 0.5 * h, rotor_cmd, G, P, k3, S)
    for i in range(N_X):
        tmp[i] = X[i] + h * k3[i]
    derivative(tmp, t_s + h, rotor_cmd, G, P, k4, S)
    for i in range(N_X):
        X[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def ground_contact(X, P, S):
    """Z = 0 is solid.  Returns 1.0 while the vehicle rests on it.

    Resting means level on the ground at rest: a landed multicopter cannot roll or
    pitch into a flat floor, so roll and pitch are zeroed and yaw is kept [ours]."""
    if P[P_GROUND] <= 0.0 or X[X_P + 2] > 0.0:
        return 0.0
    X[X_P + 2] = 0.0
    fB = S[45, :3]
    tB = S[46, :3]
    body_wrench(X, P, S[44, :4], fB, tB)
    Rm = S[47:50, :3]
    rotation_matrix(X[X_Q:X_Q + 4], Rm)
    lift = (Rm[2, 0] * fB[0] + Rm[2, 1] * fB[1] + Rm[2, 2] * fB[2]) / P[P_M]
    if X[X_V + 2] > 0.0 and lift > P[P_G]:
        return 0.0  # lifting off
    phi, theta, psi = euler_zyx(X[X_Q:X_Q + 4])
    for i in range(3):
        X[X_V + i] = 0.0
        X[X_W + i] = 0.0
    X[X_Q] = math.cos(0.5 * psi)
    X[X_Q + 1] = 0.0
    X[X_Q + 2] = 0.0
    X[X_Q + 3] = math.sin(0.5 * psi)
    return 1.0


@njit(cache=True)
def write_log_row(row, t_s, X, D):
    """The state-table row (LOG_COLUMNS, offsets ROW_* from STATE_ROW) of the state X at t_s
    with the diagnostics D of the control step that ended there."""
    row[ROW_T] = t_s
    for i in range(3):
        row[ROW_P + i] = X[X_P + i]
        row[ROW_V + i] = X[X_V + i]
    phi, theta, psi = euler_zyx(X[X_Q:X_Q + 4])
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


@njit(cache=True)
def snapshot_values(t_s, X, D, C, P):
    """Every number of a snapshot.Snapshot in one array, laid out as SNAPSHOT_COLUMNS: the
    state-table row, then the extras of STATE_ROW (the reference yaw, the saturated-step
    count, the clamp flag, and the specific force f_B / m in FLU)."""
    out = np.zeros(N_SNAPSHOT)
    write_log_row(out, t_s, X, D)
    out[ROW_REF_YAW] = D[D_REF_YAW]
    out[ROW_SAT_STEPS] = C[C_SAT_STEPS]
    out[ROW_REF_CLAMPED] = D[D_REF_CLAMPED]
    fB = np.empty(3)
    tB = np.empty(3)
    body_wrench(X, P, np.empty(4), fB, tB)
    for i in range(3):
        out[ROW_FORCE + i] = fB[i] / P[P_M]
    return out


@njit(cache=True)
def advance(X, t_us, dt_us, n_steps, P, G, Rf, D, C, log, log_interval_us):
    """Run up to n_steps physics steps from t_us.  Returns (t_us, exit_code, rows_logged).

    Per step at time t: alpha(t) from the gait, the controller from the state at t, then
    RK4 over [t, t + h] with the rotor command held.  A row is logged for every t that
    is a multiple of log_interval_us (when ``log`` has room), with the state at t and the
    commands computed at t.  A failed step (singular Delta, divergence, non-finite
    numbers) is not integrated: X keeps the last good state, and nothing non-finite is
    ever logged."""
    h = dt_us * 1e-6
    S = np.empty((SCRATCH_ROWS, SCRATCH_COLS))
    rotor_cmd = S[50, :4]
    alpha = S[51, :4]
    backup = S[52, :N_X]
    d_backup = S[54, :N_D]
    rows = 0
    max_rows = log.shape[0]
    # a state handed in from outside (initial condition, an adapter) must be usable at all
    qn0 = X[X_Q] ** 2 + X[X_Q + 1] ** 2 + X[X_Q + 2] ** 2 + X[X_Q + 3] ** 2
    if n_steps > 0 and not (all_bounded(X, STATE_LIMIT) and qn0 > 0.0):
        return t_us, EXIT_NONFINITE, rows
    for _ in range(n_steps):
        t_s = t_us * 1e-6
        for i in range(N_D):
            d_backup[i] = D[i]
        D[D_PHASE] = gait_alpha(t_s, G, alpha)
        if P[P_TAU_TILT] <= 0.0:
            for i in range(4):
                X[X_TILT + i] = alpha[i]
        det = 1.0
        if P[P_ARMED] > 0.0:
            # the controller works in the Euler chart, where |theta| <= 85 deg (T(eta) has
            # 1/cos theta): a state beyond it (only possible as a state handed in; steps end the
            # run before) is not controlled
            phi, theta, psi = euler_zyx(X[X_Q:X_Q + 4])
            if abs(theta) > PITCH_LIMIT_RAD:
                return t_us, EXIT_DIVERGED, rows
            det = control(X, t_s, P, G, Rf, rotor_cmd, D, S)
            if D[D_CLIPPED] > 0.0:
                if C[C_SAT_STEPS] == 0.0:
                    C[C_FIRST_CLIP_US] = t_us
                C[C_SAT_STEPS] += 1.0
                C[C_LAST_CLIP_US] = t_us
            if D[D_REF_CLAMPED] > 0.0:
                C[C_CLAMP_STEPS] += 1.0
        else:
            # disarmed: rotors stopped; the controller is idle but the references still report
            report_reference(t_s, Rf, S[53, :11], D)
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
        if P[P_ARMED] > 0.0:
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
        rk4(X, t_s, h, rotor_cmd, G, P, S)
        # keep the attitude orthonormal: renormalise the quaternion
        qn = math.sqrt(X[X_Q] ** 2 + X[X_Q + 1] ** 2 + X[X_Q + 2] ** 2 + X[X_Q + 3] ** 2)
        if not (all_bounded(X, STATE_LIMIT) and qn > 0.0):
            for i in range(N_X):
                X[i] = backup[i]
            return t_us, EXIT_NONFINITE, rows
        for i in range(4):
            X[X_Q + i] /= qn
        ground_contact(X, P, S)
        t_us += dt_us
        if P[P_TAU_TILT] <= 0.0:
            gait_alpha(t_us * 1e-6, G, alpha)
            for i in range(4):
                X[X_TILT + i] = alpha[i]
        if P[P_ARMED] <= 0.0:
            continue
        # loss of control (LOST_CONTROL): with a rotor held at the non-zero saturation within
        # the blame window, the attitude reached Delta's singular set -- roll +-90 deg, where
        # det Delta = cos(phi) D_z / m on the gait surface -- or left the Euler chart.  The
        # saturated rotors cannot give the linearising input that would bring it back, and on
        # the far side det Delta has the other sign: feedback linearisation cannot recover
        # (paper section 4.1: "the non-zero saturation ... makes the decoupling matrix singular").
        phi, theta, psi = euler_zyx(X[X_Q:X_Q + 4])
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
