"""One compiled call per loop iteration: the telemetry fields, payloads and MAVLink 2 frames.

:mod:`.compiled` is the Python side (the input slots filled from the snapshot and the vehicle,
the message layouts derived from pymavlink's definitions, the fall-back to :mod:`.codec`).
Everything here mirrors :class:`.codec.Telemetry` and :mod:`.px4_messages` operation for
operation, in the same order, so every frame is byte-identical to the Python path's
(tests/unit/test_telemetry_kernel.py holds them together over random states, NaN and inf
included).  Where Python would raise (``int(nan)``, ``round(inf)``, ``math.fmod(inf, .)``,
``x ** 2`` overflowing, a value beyond its field's struct range, a double beyond float32),
the builder answers :data:`FAILED` instead, and the Python path builds that message (and
reports the exception once), so the compiled path can never send what Python would not.

Two operations are spelled out because libm's would differ from CPython's:

* ``math.hypot`` is CPython's correctly rounded ``vector_norm`` algorithm (Veltkamp-Dekker
  products, compensated sum, one square-root correction step); libm's hypot differs from it
  in the last bit in ~0.3 % of pairs;
* ``x ** 2`` is libm's ``pow(x, 2.0)`` as CPython calls it, with the exponent read from the
  inputs (:data:`F_TWO`) so that LLVM cannot fold it into ``x * x`` (which differs in ~0.1 %).

No fastmath, so no operation is contracted or reordered (numba's default).  The one thing the
order of operations does not fix is which NaN (sign bit) an operation on two NaNs returns: C
compilers and LLVM may commute an addition, and CPython itself answers differently once it has
specialised an addition (3.11's adaptive interpreter), so a NaN field is "a NaN" on both paths,
not a bit pattern (a state the kernel, which is total, never produces).

One file, like core/kernel.py: numba's cache (``cache=True``) is keyed on the file of the function
it compiles, so a jitted helper in another module could change without ``build``'s cache noticing.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, error_model="numpy")

#: a builder's answer when Python would raise (the Python path builds the message instead)
FAILED = -1
#: a geodetic point outside the anchor (the Python path re-anchors: it runs the iteration)
REANCHOR = -3
#: pln[code] before the payloads of an iteration are built
TO_BUILD = -2

# ------------------------------------------------------------------ input slots (compiled.py fills them)
# float inputs F
F_ACC, F_GYRO, F_MAG, F_GNSS_P, F_GNSS_V = 0, 3, 6, 9, 12
F_PRESS, F_PALT, F_TEMP = 15, 16, 17
F_CELL_V, F_CURR, F_REM, F_CONSUMED, F_ENERGY = 18, 19, 20, 21, 22
F_HOME = 23  # lat, lon, alt of the vehicle's home
F_ORIGIN = 26  # lat, lon, alt of the local frame's origin (geo.home)
F_WMAX, F_TILT_MIN, F_TILT_MAX, F_WIND = 29, 30, 31, 32
F_ANC_ENU, F_ANC_GEO, F_JAC, F_RADIUS = 35, 38, 41, 50
F_TWO = 51
N_F = 52
# integer inputs I
I_T, I_IMU_T, I_GNSS_T, I_BARO_T, I_EPOCH, I_PING = 0, 1, 2, 3, 4, 5
I_BASE_MODE, I_CUSTOM_MODE, I_SYS_STATE, I_LANDED, I_MISSION_MODE = 6, 7, 8, 9, 10
I_PRESENT, I_HEALTH, I_LOAD, I_ERRORS, I_MSEQ, I_MTOTAL, I_MSTATE, I_ACC_MM = 11, 12, 13, 14, 15, 16, 17, 18
# constants of the Python path (pymavlink's enums, codec's and px4_messages' own values), set once
(I_C_TYPE, I_C_AUTOPILOT, I_C_MAVLINK_VERSION, I_C_VTOL, I_C_FIX, I_C_FRAME_LOCAL_NED, I_C_FRAME_BODY_FRD,
 I_C_FRAME_GLOBAL_INT, I_C_TARGET_MASK, I_C_EST_TYPE, I_C_EST_GOOD, I_C_IMU_FIELDS, I_C_BAT_FUNCTION, I_C_BAT_TYPE,
 I_C_BAT_CHARGE, I_C_INT16_MAX, I_C_UINT16_MAX) = range(19, 36)
# the named values' names (char[10], zero padded)
I_NAME_DET, I_NAME_PHASE, I_NAME_SAT = 36, 46, 56
N_I = 66
# where each snapshot group starts in Snapshot.values (ix, from kernel.ROW_GROUPS at run time)
X_POS, X_VEL, X_EULER, X_QUAT, X_OMEGA, X_ROTOR, X_TILT = 0, 1, 2, 3, 4, 5, 6
X_REFPOS, X_REFVEL, X_REFYAW, X_DET, X_PHASE, X_SAT = 7, 8, 9, 10, 11, 12
N_X = 13

# ------------------------------------------------------------------ builder kinds (compiled.CODES order)
(K_HEARTBEAT, K_SYS_STATUS, K_EXTENDED_SYS_STATE, K_ATTITUDE, K_ATTITUDE_QUATERNION, K_LOCAL_POSITION_NED,
 K_GLOBAL_POSITION_INT, K_GPS_RAW_INT, K_HOME_POSITION, K_POSITION_TARGET_LOCAL_NED, K_SERVO_OUTPUT_RAW,
 K_ACTUATOR_OUTPUT_STATUS, K_HIGHRES_IMU, K_VFR_HUD, K_BATTERY_STATUS, K_TIMESYNC, K_SYSTEM_TIME, K_ODOMETRY,
 K_NAMED_VALUE_FLOAT, K_NAMED_VALUE_INT, K_MISSION_CURRENT, K_ALTITUDE, K_ESTIMATOR_STATUS, K_GPS_GLOBAL_ORIGIN,
 K_POSITION_TARGET_GLOBAL_INT, K_SCALED_PRESSURE, K_WIND_COV, K_PING) = range(28)
N_KINDS = 28

# field element types (compiled.py maps pymavlink's type names onto these)
T_U8, T_I8, T_U16, T_I16, T_U32, T_I32, T_U64, T_I64, T_F32, T_F64, T_CHAR = range(11)
_SIZE = np.array([1, 1, 2, 2, 4, 4, 8, 8, 4, 8, 1], dtype=np.int64)
_LO = np.array([0, -128, 0, -32768, 0, -2 ** 31, 0, -2 ** 63, 0, 0, 0], dtype=np.int64)
_HI = np.array([255, 127, 65535, 32767, 2 ** 32 - 1, 2 ** 31 - 1, 2 ** 63 - 1, 2 ** 63 - 1, 0, 0, 255], dtype=np.int64)

#: a payload's room in the scratch buffer (MAVLink 2 payloads are at most 255 bytes)
PAYLOAD_ROOM = 256
#: payloads one builder may produce (NAMED_VALUE_FLOAT: two)
MAX_PAYLOADS = 2
_TWO63 = 9.223372036854775808e18
_PI = math.pi
_TWO_PI = 2.0 * math.pi
_RAD_TO_DEG = 180.0 / math.pi  # CPython's math.degrees multiplies by this constant
_S = math.sqrt(0.5)


# ------------------------------------------------------------------ Python's conversions, or FAILED
@_jit
def _trunc(x):
    """int(x): (ok, value); not ok where Python raises (NaN, inf) or the value fits no field."""
    if not (x == x) or x >= _TWO63 or x < -_TWO63:
        return False, 0
    return True, np.int64(x)


@_jit
def _iround(x):
    """int(round(x)) with round half to even, as Python's round."""
    if not (x == x) or x >= _TWO63 or x < -_TWO63:
        return False, 0
    return True, np.int64(np.rint(x))


@_jit
def _clamp_i(v, lo, hi):
    """codec._clamp_i: int(max(lo, min(hi, v))), 0 for NaN."""
    if v != v:
        return 0
    m = v if v < hi else float(hi)
    m = m if m > lo else float(lo)
    return np.int64(m)


@_jit
def _wrap_pi(a):
    """frames.wrap_pi: (ok, angle); math.fmod raises on an infinite argument."""
    x = a + _PI
    if math.isinf(x):
        return False, 0.0
    r = np.fmod(x, _TWO_PI)
    if r <= 0.0:
        r += _TWO_PI
    return True, r - _PI


@_jit
def _two_prod(a, b):
    p = a * b
    c = 134217729.0 * a  # Veltkamp-Dekker split (2^27 + 1): the product's exact error
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@_jit
def _hypot(x, y):
    """CPython's math.hypot(x, y) (vector_norm: correctly rounded in practice)."""
    x = abs(x)
    y = abs(y)
    if math.isinf(x) or math.isinf(y):
        return math.inf
    if x != x or y != y:
        return math.nan
    m = x if x > y else y
    if m == 0.0:
        return m
    sub = 1.0
    _, e = math.frexp(m)
    if e < -1023:  # subnormal: scaled to normals first (a 1-ulp difference below 1e-307 at most)
        d = 2.2250738585072014e-308
        x /= d
        y /= d
        sub = d
        _, e = math.frexp(m / d)
    scale = math.ldexp(1.0, -e)
    csum, f1, f2 = 1.0, 0.0, 0.0
    for v in (x, y):
        ph, pl = _two_prod(v * scale, v * scale)
        s = csum + ph
        f2 += (csum - s) + ph
        csum = s
        f1 += pl
    h = math.sqrt(csum - 1.0 + (f1 + f2))
    ph, pl = _two_prod(-h, h)
    s = csum + ph
    f2 += (csum - s) + ph
    csum = s
    f1 += pl
    h += (csum - 1.0 + (f1 + f2)) / (2.0 * h)
    return sub * (h / scale)


@_jit
def _geo(F, e, n, u):
    """LocalGeodetic.enu_to_geodetic's fast path: (code, lat, lon, alt); REANCHOR outside it."""
    de = e - F[F_ANC_ENU]
    dn = n - F[F_ANC_ENU + 1]
    du = u - F[F_ANC_ENU + 2]
    r = F[F_RADIUS]
    if de * de + dn * dn + du * du > r * r:
        return REANCHOR, 0.0, 0.0, 0.0
    j = F_JAC
    lat = F[F_ANC_GEO] + F[j] * de + F[j + 1] * dn + F[j + 2] * du
    lon = F[F_ANC_GEO + 1] + F[j + 3] * de + F[j + 4] * dn + F[j + 5] * du
    alt = F[F_ANC_GEO + 2] + F[j + 6] * de + F[j + 7] * dn + F[j + 8] * du
    return 0, lat, lon, alt


# ------------------------------------------------------------------ packing and framing
@_jit
def _pack(fields, f0, f1, vf, vi, buf, base, room, sf, su, sd, sq):
    """The payload of one message from its slot values (declared order) at buf[base:]: its
    MAVLink 2 length (trailing zeros trimmed, at least one byte), or FAILED where
    struct.pack would raise.  Every byte of ``room`` belongs to one field element (compiled.field_rows
    checks the sizes), so nothing needs clearing first."""
    k = 0
    for f in range(f0, f1):
        t = fields[f, 1]
        size = _SIZE[t]
        for e in range(fields[f, 2]):
            o = base + fields[f, 0] + e * size
            if t == T_F32:
                x = vf[k]
                sf[0] = x
                if math.isinf(sf[0]) and not math.isinf(x):
                    return FAILED  # struct: float too large to pack with f format
                bits = np.int64(su[0])
            elif t == T_F64:
                sd[0] = vf[k]
                bits = np.int64(sq[0])
            else:
                bits = vi[k]
                if bits < _LO[t] or bits > _HI[t]:
                    return FAILED  # struct.error: argument out of range
            for b in range(size):
                buf[o + b] = (bits >> (8 * b)) & 0xFF
            k += 1
    n = room
    while n > 1 and buf[base + n - 1] == 0:
        n -= 1
    return n


@_jit
def _x25(buf, a, b, crc):
    for i in range(a, b):
        tmp = buf[i] ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@_jit
def _frame(out, pos, seq, sysid, compid, msgid, crc_extra, pl, pbase, plen):
    """One unsigned MAVLink 2 frame at out[pos:]; its end."""
    out[pos] = 0xFD
    out[pos + 1] = plen
    out[pos + 2] = 0
    out[pos + 3] = 0
    out[pos + 4] = seq
    out[pos + 5] = sysid
    out[pos + 6] = compid
    out[pos + 7] = msgid & 0xFF
    out[pos + 8] = (msgid >> 8) & 0xFF
    out[pos + 9] = (msgid >> 16) & 0xFF
    for i in range(plen):
        out[pos + 10 + i] = pl[pbase + i]
    end = pos + 10 + plen
    crc = _x25(out, pos + 1, end, 0xFFFF)
    tmp = crc_extra ^ (crc & 0xFF)
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    out[end] = crc & 0xFF
    out[end + 1] = crc >> 8
    return end + 2


# ------------------------------------------------------------------ the builders (codec.Telemetry's, in order)
# Each fills the slots vf (float fields) / vi (integer and char fields) in pymavlink's declared
# order and answers 0, FAILED or REANCHOR.  ``which`` picks a builder's second payload.
@_jit
def _ned_attitude(S, ix):
    """codec.Telemetry.euler(): (ok, roll, pitch, yaw) NED/FRD and body rates FRD."""
    e = ix[X_EULER]
    ok, yaw = _wrap_pi(_PI / 2.0 - S[e + 2])
    w = ix[X_OMEGA]
    return ok, S[e], -S[e + 1], yaw, S[w], -S[w + 1], -S[w + 2]


@_jit
def _quat_ned(S, ix):
    """frames.quat_enu_flu_to_ned_frd (w >= 0)."""
    q = ix[X_QUAT]
    w, x, y, z = S[q], S[q + 1], S[q + 2], S[q + 3]
    a, b, c, d = -_S * (w + z), -_S * (x + y), _S * (y - x), _S * (z - w)
    if a >= 0.0:
        return a, b, c, d
    return -a, -b, -c, -d


@_jit
def _put_latlon(vi, k, lat, lon, alt_mm_of):
    ok1, a = _iround(lat * 1e7)
    ok2, b = _iround(lon * 1e7)
    ok3, c = _iround(alt_mm_of * 1000)
    vi[k] = a
    vi[k + 1] = b
    vi[k + 2] = c
    return ok1 and ok2 and ok3


@_jit
def _fill(kind, which, F, S, ix, I, vf, vi):
    t_us = I[I_T]
    tbm = (t_us // 1000) & 0xFFFFFFFF
    p, v = ix[X_POS], ix[X_VEL]
    if kind == K_HEARTBEAT:
        vi[0], vi[1], vi[2] = I[I_C_TYPE], I[I_C_AUTOPILOT], I[I_BASE_MODE]
        vi[3], vi[4], vi[5] = I[I_CUSTOM_MODE], I[I_SYS_STATE], I[I_C_MAVLINK_VERSION]
        return 0
    if kind == K_SYS_STATUS:
        vi[0], vi[1], vi[2], vi[3] = I[I_PRESENT], I[I_PRESENT], I[I_HEALTH], I[I_LOAD]
        ok1, vi[4] = _trunc(F[F_CELL_V] * 3 * 1000)
        vi[5] = _clamp_i(F[F_CURR] * 100, -1, 32767)
        ok2, vi[6] = _iround(F[F_REM] * 100)
        vi[7], vi[8] = 0, I[I_ERRORS]
        for k in range(9, 16):
            vi[k] = 0
        return 0 if ok1 and ok2 else FAILED
    if kind == K_EXTENDED_SYS_STATE:
        vi[0], vi[1] = I[I_C_VTOL], I[I_LANDED]
        return 0
    if kind == K_ATTITUDE or kind == K_ATTITUDE_QUATERNION or kind == K_ODOMETRY:
        ok, r, pi, y, wr, wp, wy = _ned_attitude(S, ix)
        if kind == K_ATTITUDE:
            vi[0] = tbm
            vf[1], vf[2], vf[3], vf[4], vf[5], vf[6] = r, pi, y, wr, wp, wy
            return 0 if ok else FAILED
        qw, qx, qy, qz = _quat_ned(S, ix)
        if kind == K_ATTITUDE_QUATERNION:
            vi[0] = tbm
            vf[1], vf[2], vf[3], vf[4], vf[5], vf[6], vf[7] = qw, qx, qy, qz, wr, wp, wy
            for k in range(8, 12):
                vf[k] = 0.0
            return 0 if ok else FAILED
        # ODOMETRY: the NED velocity in the body frame FRD, frames.world_to_body(q_ned_frd, v_ned)
        a, b, c = S[v + 1], S[v], -S[v + 2]
        w, x, y_, z = qw, qx, qy, qz
        bx = (1 - 2 * (y_ * y_ + z * z)) * a + 2 * (x * y_ + w * z) * b + 2 * (x * z - w * y_) * c
        by = 2 * (x * y_ - w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y_ * z + w * x) * c
        bz = 2 * (x * z + w * y_) * a + 2 * (y_ * z - w * x) * b + (1 - 2 * (x * x + y_ * y_)) * c
        vi[0], vi[1], vi[2] = t_us, I[I_C_FRAME_LOCAL_NED], I[I_C_FRAME_BODY_FRD]
        vf[3], vf[4], vf[5] = S[p + 1], S[p], -S[p + 2]
        vf[6], vf[7], vf[8], vf[9] = qw, qx, qy, qz
        vf[10], vf[11], vf[12], vf[13], vf[14], vf[15] = bx, by, bz, wr, wp, wy
        for k in range(16, 58):  # pose and velocity covariance: NaN first (unknown), then zeros
            vf[k] = 0.0
        vf[16] = math.nan
        vf[37] = math.nan
        vi[58], vi[59], vi[60] = 0, I[I_C_EST_TYPE], 100  # reset_counter, estimator_type, quality
        return 0 if ok else FAILED
    if kind == K_LOCAL_POSITION_NED:
        vi[0] = tbm
        vf[1], vf[2], vf[3], vf[4], vf[5], vf[6] = S[p + 1], S[p], -S[p + 2], S[v + 1], S[v], -S[v + 2]
        return 0
    if kind == K_GLOBAL_POSITION_INT:
        code, lat, lon, alt = _geo(F, S[p], S[p + 1], S[p + 2])
        if code != 0:
            return code
        ok, _, _, yaw, _, _, _ = _ned_attitude(S, ix)
        okh, hdg = _iround(yaw * _RAD_TO_DEG * 100.0)
        vi[0] = tbm
        ok1 = _put_latlon(vi, 1, lat, lon, alt)
        ok2, vi[4] = _iround(S[p + 2] * 1000)
        vi[5] = _clamp_i(S[v + 1] * 100, -32768, 32767)
        vi[6] = _clamp_i(S[v] * 100, -32768, 32767)
        vi[7] = _clamp_i(-S[v + 2] * 100, -32768, 32767)
        vi[8] = hdg % 36000
        return 0 if ok and okh and ok1 and ok2 else FAILED
    if kind == K_GPS_RAW_INT:
        g = F_GNSS_P
        code, lat, lon, alt = _geo(F, F[g], F[g + 1], F[g + 2])
        if code != 0:
            return code
        vn, ve = F[F_GNSS_V + 1], F[F_GNSS_V]
        speed = _hypot(vn, ve)
        okc, cog = True, I[I_C_UINT16_MAX]
        if speed > 0.2:
            okc, cog = _iround(math.atan2(ve, vn) * _RAD_TO_DEG * 100)
            cog = cog % 36000
        vi[0], vi[1] = I[I_GNSS_T], I[I_C_FIX]
        ok1 = _put_latlon(vi, 2, lat, lon, alt)
        vi[5], vi[6] = 80, 120
        vi[7] = _clamp_i(speed * 100, 0, 65534)
        vi[8], vi[9], vi[10] = cog, 12, vi[4]  # 12 satellites
        vi[11], vi[12], vi[13], vi[14], vi[15] = I[I_ACC_MM], I[I_ACC_MM], 10, 0, 0
        return 0 if okc and ok1 else FAILED
    if kind == K_HOME_POSITION:
        ok = _put_latlon(vi, 0, F[F_HOME], F[F_HOME + 1], F[F_HOME + 2])
        vf[3], vf[4], vf[5] = 0.0, 0.0, 0.0
        vf[6], vf[7], vf[8], vf[9] = 1.0, 0.0, 0.0, 0.0
        vf[10], vf[11], vf[12] = 0.0, 0.0, 0.0
        vi[13] = t_us
        return 0 if ok else FAILED
    if kind == K_POSITION_TARGET_LOCAL_NED or kind == K_POSITION_TARGET_GLOBAL_INT:
        rp, rv = ix[X_REFPOS], ix[X_REFVEL]
        ok, yaw = _wrap_pi(_PI / 2.0 - S[ix[X_REFYAW]])
        vi[0], vi[2] = tbm, I[I_C_TARGET_MASK]
        if kind == K_POSITION_TARGET_LOCAL_NED:
            vi[1] = I[I_C_FRAME_LOCAL_NED]
            vf[3], vf[4], vf[5] = S[rp + 1], S[rp], -S[rp + 2]
        else:
            code, lat, lon, alt = _geo(F, S[rp], S[rp + 1], S[rp + 2])
            if code != 0:
                return code
            vi[1] = I[I_C_FRAME_GLOBAL_INT]
            ok1, vi[3] = _iround(lat * 1e7)
            ok2, vi[4] = _iround(lon * 1e7)
            ok = ok and ok1 and ok2
            vf[5] = alt
        vf[6], vf[7], vf[8] = S[rv + 1], S[rv], -S[rv + 2]
        vf[9], vf[10], vf[11], vf[12], vf[13] = 0.0, 0.0, 0.0, yaw, 0.0
        return 0 if ok else FAILED
    if kind == K_SERVO_OUTPUT_RAW:
        wmax = F[F_WMAX]
        a, b = abs(F[F_TILT_MIN]), abs(F[F_TILT_MAX])
        tmax = b if b > a else a
        if wmax == 0.0 or tmax == 0.0:
            return FAILED  # ZeroDivisionError
        kw = 1000.0 / wmax
        ka = 500.0 / tmax
        vi[0], vi[1] = t_us & 0xFFFFFFFF, 0
        r, tl = ix[X_ROTOR], ix[X_TILT]
        ok = True
        for i in range(4):
            oki, n = _trunc(1000 + kw * abs(S[r + i]))
            ok = ok and oki
            vi[2 + i] = n if n < 2000 else 2000
            vi[6 + i] = _clamp_i(1500 + ka * S[tl + i], 1000, 2000)
        for k in range(10, 18):
            vi[k] = 0
        return 0 if ok else FAILED
    if kind == K_ACTUATOR_OUTPUT_STATUS:
        vi[0], vi[1] = t_us, 8
        r, tl = ix[X_ROTOR], ix[X_TILT]
        for i in range(4):
            vf[2 + i] = S[r + i]
            vf[6 + i] = S[tl + i]
        for k in range(10, 34):
            vf[k] = 0.0
        return 0
    if kind == K_HIGHRES_IMU:
        vi[0] = I[I_IMU_T]
        for j, base in ((1, F_ACC), (4, F_GYRO), (7, F_MAG)):
            vf[j], vf[j + 1], vf[j + 2] = F[base], -F[base + 1], -F[base + 2]
        vf[10], vf[11], vf[12], vf[13] = F[F_PRESS], 0.0, F[F_PALT], F[F_TEMP]
        vi[14], vi[15] = I[I_C_IMU_FIELDS], 0
        return 0
    if kind == K_VFR_HUD:
        ok, _, _, yaw, _, _, _ = _ned_attitude(S, ix)
        two = F[F_TWO]
        air = 0.0
        for k in range(3):
            d = S[v + k] - F[F_WIND + k]
            sq = math.pow(d, two)  # Python's d ** 2 is libm's pow (module doc)
            if math.isinf(sq) and not math.isinf(d):
                return FAILED  # OverflowError: (34, 'Numerical result out of range')
            air += sq
        air = math.sqrt(air)
        wmax = F[F_WMAX]
        if 4 * wmax == 0.0:
            return FAILED
        rr = ix[X_ROTOR]
        thr = (abs(S[rr]) + abs(S[rr + 1]) + abs(S[rr + 2]) + abs(S[rr + 3])) / (4 * wmax) * 100
        okh, hd = _iround(yaw * _RAD_TO_DEG)
        vf[0], vf[1] = air, _hypot(S[v + 1], S[v])
        vi[2], vi[3] = hd % 360, _clamp_i(thr, 0, 100)
        vf[4], vf[5] = F[F_HOME + 2] + S[p + 2], -(-S[v + 2])
        return 0 if ok and okh else FAILED
    if kind == K_BATTERY_STATUS:
        ok1, cell = _trunc(F[F_CELL_V] * 1000)
        cur, rem = F[F_CURR], F[F_REM]
        vi[0], vi[1], vi[2], vi[3] = 0, I[I_C_BAT_FUNCTION], I[I_C_BAT_TYPE], I[I_C_INT16_MAX]
        for k in range(10):
            vi[4 + k] = cell if k < 3 else I[I_C_UINT16_MAX]  # 3 cells
        vi[14] = _clamp_i(cur * 100, -1, 32767)
        ok2, vi[15] = _trunc(F[F_CONSUMED])
        ok3, vi[16] = _trunc(F[F_ENERGY] / 100)
        ok4, vi[17] = _iround(rem * 100)
        t_rem = 0
        ok5 = True
        if cur > 0.1:
            ok5, t_rem = _trunc(rem * 5000.0 * 3.6 / (1e-3 if 1e-3 > cur else cur))
        vi[18] = t_rem if t_rem < 2 ** 31 - 1 else 2 ** 31 - 1
        vi[19] = I[I_C_BAT_CHARGE]
        vi[20], vi[21], vi[22], vi[23], vi[24], vi[25] = 0, 0, 0, 0, 0, 0
        return 0 if ok1 and ok2 and ok3 and ok4 and ok5 else FAILED
    if kind == K_TIMESYNC:
        vi[0], vi[1], vi[2], vi[3] = 0, t_us * 1000, 0, 0
        return 0
    if kind == K_SYSTEM_TIME:
        vi[0], vi[1] = I[I_EPOCH] + t_us, tbm
        return 0
    if kind == K_NAMED_VALUE_FLOAT:
        vi[0] = tbm
        name = I_NAME_DET if which == 0 else I_NAME_PHASE
        for k in range(10):
            vi[1 + k] = I[name + k]
        vf[11] = S[ix[X_DET]] if which == 0 else S[ix[X_PHASE]]
        return 0
    if kind == K_NAMED_VALUE_INT:
        vi[0] = tbm
        for k in range(10):
            vi[1 + k] = I[I_NAME_SAT + k]
        x = S[ix[X_SAT]]  # Snapshot.saturated_steps is int() of it
        if x >= 2147483647.0:
            vi[11] = 2147483647
            return 0
        ok, vi[11] = _trunc(x)
        return 0 if ok else FAILED
    if kind == K_MISSION_CURRENT:
        vi[0], vi[1], vi[2], vi[3] = I[I_MSEQ], I[I_MTOTAL], I[I_MSTATE], I[I_MISSION_MODE]
        return 0
    if kind == K_ALTITUDE or kind == K_WIND_COV:
        code, _, _, amsl = _geo(F, S[p], S[p + 1], S[p + 2])
        if code != 0:
            return code
        vi[0] = t_us
        if kind == K_ALTITUDE:
            up, home = S[p + 2], F[F_HOME + 2]
            vf[1], vf[2], vf[3], vf[4], vf[5], vf[6] = F[F_PALT], amsl, up, amsl - home, home, up
        else:
            vf[1], vf[2], vf[3] = F[F_WIND + 1], F[F_WIND], -F[F_WIND + 2]
            vf[4], vf[5], vf[6], vf[7], vf[8] = 0.0, 0.0, amsl, 0.0, 0.0
        return 0
    if kind == K_ESTIMATOR_STATUS:
        vi[0], vi[1] = t_us, I[I_C_EST_GOOD]
        for k in range(2, 10):
            vf[k] = 0.0
        return 0
    if kind == K_GPS_GLOBAL_ORIGIN:
        ok = _put_latlon(vi, 0, F[F_ORIGIN], F[F_ORIGIN + 1], F[F_ORIGIN + 2])
        vi[3] = t_us
        return 0 if ok else FAILED
    if kind == K_SCALED_PRESSURE:
        t_c = F[F_TEMP]
        ok, cdeg = True, 0
        if math.isfinite(t_c):
            ok, cdeg = _iround(t_c * 100)
            cdeg = -32768 if cdeg < -32768 else (32767 if cdeg > 32767 else cdeg)
        vi[0] = (I[I_BARO_T] // 1000) & 0xFFFFFFFF
        vf[1], vf[2] = F[F_PRESS], 0.0
        vi[3], vi[4] = cdeg, 0
        return 0 if ok else FAILED
    if kind == K_PING:
        vi[0], vi[1], vi[2], vi[3] = t_us, (I[I_PING] + 1) & 0xFFFFFFFF, 0, 0
        I[I_PING] = vi[1]
        return 0
    return FAILED


# ------------------------------------------------------------------ one iteration
# lay[code] = (kind or -1 for a payload the Python side supplies, msgid, crc_extra, first field, end field, room)
L_KIND, L_MSGID, L_CRC, L_F0, L_F1, L_ROOM = range(6)
# meta[link] = (system id, component id, sequence in/out, frames out, end of the link's bytes out)
M_SYSID, M_COMPID, M_SEQ, M_FRAMES, M_END = range(5)
#: a frame's room in ``out``: header, the longest payload, CRC
FRAME_ROOM = 12 + 255


@_jit
def views(ST, Wf, Wi, Wb):
    """The named arrays inside the four the kernel is called with (one numba argument each: the
    dispatcher's cost is per argument).  ST (static): code count, field count, the layout rows,
    the field rows, the snapshot offsets; Wf: F, S; Wi: link count, I, pln, pll, meta, plan,
    ends; Wb: payload scratch, frames out."""
    nc, nf = ST[0], ST[1]
    a = 2
    lay = ST[a:a + nc * 6].reshape((nc, 6))
    a += nc * 6
    fields = ST[a:a + nf * 3].reshape((nf, 3))
    a += nf * 3
    ix = ST[a:a + N_X]
    F = Wf[:N_F]
    S = Wf[N_F:]
    nl = Wi[0]
    a = 1
    I = Wi[a:a + N_I]
    a += N_I
    pln = Wi[a:a + nc]
    a += nc
    pll = Wi[a:a + nc * MAX_PAYLOADS].reshape((nc, MAX_PAYLOADS))
    a += nc * MAX_PAYLOADS
    meta = Wi[a:a + nl * 5].reshape((nl, 5))
    a += nl * 5
    plan = Wi[a:a + nl * (1 + nc)].reshape((nl, 1 + nc))
    a += nl * (1 + nc)
    ends = Wi[a:a + nl * nc * MAX_PAYLOADS].reshape((nl, nc * MAX_PAYLOADS))
    pl = Wb[:nc * MAX_PAYLOADS * PAYLOAD_ROOM]
    out = Wb[nc * MAX_PAYLOADS * PAYLOAD_ROOM:]
    return lay, fields, ix, F, S, I, pln, pll, meta, plan, ends, pl, out


@_jit
def work_sizes(nc, nf, nl, ns):
    """The lengths of ST, Wf, Wi and Wb for :func:`views`."""
    return (2 + nc * 6 + nf * 3 + N_X, N_F + ns, 1 + N_I + nc + nc * MAX_PAYLOADS + nl * 5 + nl * (1 + nc)
            + nl * nc * MAX_PAYLOADS, nc * MAX_PAYLOADS * PAYLOAD_ROOM + nl * nc * MAX_PAYLOADS * FRAME_ROOM)


@_jit
def build(ST, Wf, Wi, Wb):
    """The payloads of every code due on any link (``plan[l] = n, codes...``), each built once,
    then every link's frames.  0: framed; 1: a payload FAILED (``pln`` names it; nothing is
    framed: the caller supplies Python's payloads and calls :func:`frame_links`); 2: a
    geodetic point needs re-anchoring (nothing done: the Python path runs the iteration)."""
    lay, fields, ix, F, S, I, pln, pll, meta, plan, ends, pl, out = views(ST, Wf, Wi, Wb)
    vf = np.zeros(64)
    vi = np.zeros(64, dtype=np.int64)
    sf = np.zeros(1, dtype=np.float32)
    su = sf.view(np.uint32)
    sd = np.zeros(1)
    sq = sd.view(np.uint64)
    failed = False
    for li in range(plan.shape[0]):
        for j in range(plan[li, 0]):
            c = plan[li, 1 + j]
            if pln[c] != TO_BUILD:
                continue
            kind = lay[c, L_KIND]
            if kind < 0:  # the Python side supplies it; none this time
                pln[c] = 0
                continue
            n = 2 if kind == K_NAMED_VALUE_FLOAT else 1
            pln[c] = n
            for w in range(n):
                r = _fill(kind, w, F, S, ix, I, vf, vi)
                if r == 0:
                    r = _pack(fields, lay[c, L_F0], lay[c, L_F1], vf, vi, pl, (c * MAX_PAYLOADS + w) * PAYLOAD_ROOM,
                              lay[c, L_ROOM], sf, su, sd, sq)
                if r == REANCHOR:
                    pln[:] = TO_BUILD
                    return 2
                if r == FAILED:
                    pln[c] = FAILED
                    failed = True
                    break
                pll[c, w] = r
    if failed:
        return 1
    _frame_links(lay, pl, pln, pll, out, ends, meta, plan)
    return 0


@_jit
def frame_links(ST, Wf, Wi, Wb):
    """:func:`build`'s second half, after the caller supplied the FAILED codes' payloads."""
    lay, fields, ix, F, S, I, pln, pll, meta, plan, ends, pl, out = views(ST, Wf, Wi, Wb)
    _frame_links(lay, pl, pln, pll, out, ends, meta, plan)


@_jit
def _frame_links(lay, pl, pln, pll, out, ends, meta, plan):
    """Every link's frames, in its due order, one after the other in ``out`` (a FAILED
    payload sends nothing); ``pln`` is reset for the next iteration."""
    pos = 0
    for li in range(plan.shape[0]):
        seq = meta[li, M_SEQ]
        k = 0
        for j in range(plan[li, 0]):
            c = plan[li, 1 + j]
            for w in range(pln[c] if pln[c] > 0 else 0):
                pos = _frame(out, pos, seq, meta[li, M_SYSID], meta[li, M_COMPID], lay[c, L_MSGID], lay[c, L_CRC],
                             pl, (c * MAX_PAYLOADS + w) * PAYLOAD_ROOM, pll[c, w])
                seq = (seq + 1) & 0xFF
                ends[li, k] = pos
                k += 1
        meta[li, M_SEQ] = seq
        meta[li, M_FRAMES] = k
        meta[li, M_END] = pos
    pln[:] = TO_BUILD
