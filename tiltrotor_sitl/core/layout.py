"""The layout of the compiled core's arrays and state row, and its limits: pure Python, ONE definition.

Both backends of the 1 kHz step read these names: the numba kernel (kernel.py imports them, and
numba freezes them into its compiled code) and the C extension (_ckernel.c, whose header
``_ckernel_layout.h`` setup.py generates from this file at build time: tiltrotor_sitl/core/layout_header.py).
Everything the Python layer needs to pack, unpack and name the kernel's arrays is here, so the
C path never imports numba (docs/architecture.md "The compiled core, twice").

Each backend checks it was built from these very values (:func:`fingerprint`, a SHA-256 of the
constants both freeze): the extension carries the fingerprint it was compiled with, kernel.py the
fingerprint its numba cache is valid for; on a mismatch the extension is not used, and numba's
cache is off.
"""

from __future__ import annotations

import hashlib
import math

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
# by construction.  Both compiled backends freeze the offsets below (numba into its cache, the
# C extension into its build); each is checked against this file's digest (module doc).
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
# the offsets the compiled writers use (both backends freeze them: module doc)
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



def compiled_constants(namespace: dict | None = None) -> dict[str, int | float]:
    """The upper-case int and float names of this module (or of ``namespace``, a copy of it that
    setup.py loads), sorted: exactly what the compiled backends freeze (the C header's #defines)."""
    ns = globals() if namespace is None else namespace
    return {k: v for k, v in sorted(ns.items()) if k.isupper() and type(v) in (int, float)}


def fingerprint(namespace: dict | None = None) -> str:
    """SHA-256 of :func:`compiled_constants` (floats by their exact hex form): the key both
    compiled backends are checked against (module doc)."""
    consts = compiled_constants(namespace)
    text = ";".join(f"{k}={v.hex() if isinstance(v, float) else v}" for k, v in consts.items())
    return hashlib.sha256(text.encode()).hexdigest()
