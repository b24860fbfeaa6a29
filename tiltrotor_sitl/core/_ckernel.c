/* The compiled per-step core as a C extension: the numba kernel (kernel.py), transcribed.
 *
 * This file is the C backend of tiltrotor_sitl/core/backend.py; kernel.py is the numba one and
 * the fallback (docs/architecture.md "The compiled core, twice").  Every function below is the
 * kernel.py function of the same name, expression for expression and in the same operation
 * order, so that the two backends give the same bits: the golden laps of
 * tests/data/kernel_golden.npz and the hypothesis test tests/unit/test_kernel_backends.py hold
 * them together.  What makes bit-identity possible:
 *
 *   - setup.py compiles with -O2 -ffp-contract=off and no -ffast-math: no fused multiply-add
 *     (numba/LLVM does not contract without fastmath), no reassociation;
 *   - C's precedence and left-to-right associativity of + - * / are Python's, so an expression
 *     copied from kernel.py evaluates in the same order; the two that differ are written out:
 *     Python's float %, py_mod() (numba implements CPython's float_rem), and x ** 2 (numba
 *     unrolls a constant integer power into x * x);
 *   - the same libm functions: sin, cos, asin, atan2, sqrt, fmod, copysign, fabs.
 *
 * Every layout constant (P_*, X_*, D_*, C_*, ROW_*, N_*, EXIT_*, limits) comes from
 * _ckernel_layout.h, which setup.py generates from layout.py at build time (ONE definition).
 *
 * Totality (kernel.py module doc): every guard and named exit of the numba kernel is here; no
 * input makes a function below crash or return garbage out of bounds.  Arrays are checked at
 * the boundary (dtype float64, C-contiguous, exact shape) and refused with a Python exception.
 * The numba kernel raises ZeroDivisionError on an unguarded division by exactly zero; kernel.py
 * guards every divisor, so the same divisions here are never by zero either.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#include "_ckernel_layout.h"

/* ------------------------------------------------------------------ Python's semantics */

/* x % y for floats, as CPython's float_rem and numba's real_mod: the result has y's sign. */
static inline double py_mod(double x, double y)
{
    double mod = fmod(x, y);
    if (mod != 0.0) { /* true for NaN too */
        if ((y < 0.0) != (mod < 0.0))
            mod += y;
    } else {
        mod *= mod; /* +0 */
        if (y < 0.0)
            mod = -mod;
    }
    return mod;
}

/* ------------------------------------------------------------------ gait and reference */

/* gait_at: out = (phase, alpha1..alpha4) */
static void gait_at(double t_s, const double *G, double *out)
{
    double period = G[G_PERIOD];
    double s = 0.0;
    if (period > 0.0)
        s = py_mod(t_s / period + G[G_PHASE0], 1.0);
    double kd = G[G_KIND];
    int kind = (kd >= -2147483648.0 && kd < 2147483648.0) ? (int)kd : -1;
    double c1 = G[G_C1], c2 = G[G_C2], h1 = G[G_H1], h2 = G[G_H2];
    double a1 = c1, a2 = c2;
    if (kind == GAIT_RECTANGLE) {
        double u = G[G_DIR] >= 0.0 ? s : py_mod(1.0 - s, 1.0);
        double perim = 4.0 * (h1 + h2);
        double d = u * perim;
        if (d < 2.0 * h1) {
            a1 = c1 + h1 - d;
            a2 = c2 + h2;
        } else if (d < 2.0 * h1 + 2.0 * h2) {
            a1 = c1 - h1;
            a2 = c2 + h2 - (d - 2.0 * h1);
        } else if (d < 4.0 * h1 + 2.0 * h2) {
            a1 = c1 - h1 + (d - 2.0 * h1 - 2.0 * h2);
            a2 = c2 - h2;
        } else {
            a1 = c1 + h1;
            a2 = c2 - h2 + (d - 4.0 * h1 - 2.0 * h2);
        }
    } else if (kind == GAIT_CIRCLE) {
        double ang = 2.0 * KERNEL_PI * s * (G[G_DIR] >= 0.0 ? 1.0 : -1.0);
        a1 = c1 + h1 * cos(ang);
        a2 = c2 + h2 * sin(ang);
    }
    double bias = G[G_BIAS];
    out[0] = s;
    out[1] = a1;
    out[2] = a2;
    out[3] = bias * (a1 + G[G_K3] * KERNEL_PI);
    out[4] = bias * (a2 + G[G_L4] * KERNEL_PI);
}

/* reference_at: out = (px, py, pz, vx, vy, vz, ax, ay, az, yaw, yaw_rate) */
static void reference_at(double t_s, const double *R, double *out)
{
    double kd = R[R_KIND];
    int kind = (kd >= -2147483648.0 && kd < 2147483648.0) ? (int)kd : -1;
    if (kind == REF_CIRCLE) {
        double r = R[R_RADIUS], w = R[R_OMEGA];
        double ang = w * t_s + R[R_PHASE];
        double ca = cos(ang), sa = sin(ang);
        out[0] = R[R_PX] + r * ca;
        out[1] = R[R_PY] + r * sa;
        out[2] = R[R_PZ];
        out[3] = -r * w * sa;
        out[4] = r * w * ca;
        out[5] = 0.0;
        out[6] = -r * w * w * ca;
        out[7] = -r * w * w * sa;
        out[8] = 0.0;
        out[9] = R[R_YAW];
        out[10] = 0.0;
        return;
    }
    double tau = t_s - R[R_T0];
    if (tau < 0.0)
        tau = 0.0;
    double ax = R[R_AX], ay = R[R_AY], az = R[R_AZ];
    double vx = R[R_VX], vy = R[R_VY], vz = R[R_VZ];
    out[0] = R[R_PX] + vx * tau + 0.5 * ax * tau * tau;
    out[1] = R[R_PY] + vy * tau + 0.5 * ay * tau * tau;
    out[2] = R[R_PZ] + vz * tau + 0.5 * az * tau * tau;
    out[3] = vx + ax * tau;
    out[4] = vy + ay * tau;
    out[5] = vz + az * tau;
    out[6] = ax;
    out[7] = ay;
    out[8] = az;
    out[9] = R[R_YAW] + R[R_YAW_RATE] * tau;
    out[10] = R[R_YAW_RATE];
}

/* what a step reports of its reference (reference_at's order): position, velocity, yaw */
static inline void ref_into_D(const double *ref, double *D)
{
    D[D_REF_PX] = ref[0];
    D[D_REF_PX + 1] = ref[1];
    D[D_REF_PX + 2] = ref[2];
    D[D_REF_VX] = ref[3];
    D[D_REF_VX + 1] = ref[4];
    D[D_REF_VX + 2] = ref[5];
    D[D_REF_YAW] = ref[9];
}

static void reference_to_D(double t_s, const double *R, double *D, double *ref)
{
    reference_at(t_s, R, ref);
    ref_into_D(ref, D);
}

/* ------------------------------------------------------------------ plant maths */

static inline void tilt_trig(double a1, double a2, double a3, double a4, double *tr)
{
    tr[0] = sin(a1);
    tr[1] = sin(a2);
    tr[2] = sin(a3);
    tr[3] = sin(a4);
    tr[4] = cos(a1);
    tr[5] = cos(a2);
    tr[6] = cos(a3);
    tr[7] = cos(a4);
}

static inline void state_trig(const double *X, double *tr)
{
    tilt_trig(X[X_TILT], X[X_TILT + 1], X[X_TILT + 2], X[X_TILT + 3], tr);
}

/* wrench_of: f = (fx, fy, fz, mx, my, mz) */
static inline void wrench_of(const double *tr, double w1, double w2, double w3, double w4, const double *P,
                             double *f)
{
    double kf = P[P_KF], km = P[P_KM], L = P[P_L];
    double s1 = tr[0], s2 = tr[1], s3 = tr[2], s4 = tr[3], c1 = tr[4], c2 = tr[5], c3 = tr[6], c4 = tr[7];
    f[0] = kf * (s2 * w2 - s4 * w4);
    f[1] = kf * (s1 * w1 - s3 * w3);
    f[2] = kf * (-c1 * w1 + c2 * w2 - c3 * w3 + c4 * w4);
    f[3] = (L * kf * c2 - km * s2) * w2 + (-L * kf * c4 + km * s4) * w4;
    f[4] = (L * kf * c1 + km * s1) * w1 + (-L * kf * c3 - km * s3) * w3;
    f[5] = ((L * kf * s1 - km * c1) * w1 + (-L * kf * s2 - km * c2) * w2
            + (L * kf * s3 - km * c3) * w3 + (-L * kf * s4 - km * c4) * w4);
}

static inline void state_wrench(const double *X, const double *tr, const double *P, double *f)
{
    double o1 = X[X_ROT], o2 = X[X_ROT + 1], o3 = X[X_ROT + 2], o4 = X[X_ROT + 3];
    wrench_of(tr, o1 * fabs(o1), o2 * fabs(o2), o3 * fabs(o3), o4 * fabs(o4), P, f);
}

/* f_tau_nonzero: (F01, F03, F10, F12, F20, F21, F22, F23, T01, T03, T10, T12, T20, T21, T22, T23) */
static inline void f_tau_nonzero(const double *tr, const double *P, double *o)
{
    double kf = P[P_KF], km = P[P_KM], L = P[P_L];
    double s1 = tr[0], s2 = tr[1], s3 = tr[2], s4 = tr[3], c1 = tr[4], c2 = tr[5], c3 = tr[6], c4 = tr[7];
    o[0] = kf * s2;
    o[1] = -kf * s4;
    o[2] = kf * s1;
    o[3] = -kf * s3;
    o[4] = -kf * c1;
    o[5] = kf * c2;
    o[6] = -kf * c3;
    o[7] = kf * c4;
    o[8] = L * kf * c2 - km * s2;
    o[9] = -L * kf * c4 + km * s4;
    o[10] = L * kf * c1 + km * s1;
    o[11] = -L * kf * c3 - km * s3;
    o[12] = L * kf * s1 - km * c1;
    o[13] = -L * kf * s2 - km * c2;
    o[14] = L * kf * s3 - km * c3;
    o[15] = -L * kf * s4 - km * c4;
}

static inline void rotate(double qw, double qx, double qy, double qz, double fx, double fy, double fz, double *out)
{
    double r00 = 1.0 - 2.0 * (qy * qy + qz * qz);
    double r01 = 2.0 * (qx * qy - qw * qz);
    double r02 = 2.0 * (qx * qz + qw * qy);
    double r10 = 2.0 * (qx * qy + qw * qz);
    double r11 = 1.0 - 2.0 * (qx * qx + qz * qz);
    double r12 = 2.0 * (qy * qz - qw * qx);
    double r20 = 2.0 * (qx * qz - qw * qy);
    double r21 = 2.0 * (qy * qz + qw * qx);
    double r22 = 1.0 - 2.0 * (qx * qx + qy * qy);
    out[0] = r00 * fx + r01 * fy + r02 * fz;
    out[1] = r10 * fx + r11 * fy + r12 * fz;
    out[2] = r20 * fx + r21 * fy + r22 * fz;
}

static inline void euler_of(double w, double x, double y, double z, double *phi, double *theta, double *psi)
{
    double sp = 2.0 * (w * y - z * x);
    if (sp > 1.0)
        sp = 1.0;
    else if (sp < -1.0)
        sp = -1.0;
    *phi = atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y));
    *theta = asin(sp);
    *psi = atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z));
}

static inline int all_bounded(const double *a, int n, double limit)
{
    for (int i = 0; i < n; i++)
        if (!(fabs(a[i]) <= limit)) /* false for NaN too */
            return 0;
    return 1;
}

static inline double chart_cos(double theta)
{
    double ct = cos(theta);
    if (fabs(ct) < COS_THETA_FLOOR)
        return ct >= 0.0 ? COS_THETA_FLOOR : -COS_THETA_FLOOR;
    return ct;
}

static inline double clamp(double x, double limit, double *clipped)
{
    if (x > limit) {
        *clipped = 1.0;
        return limit;
    }
    if (x < -limit) {
        *clipped = 1.0;
        return -limit;
    }
    *clipped = 0.0;
    return x;
}

static inline double wrap(double a)
{
    return py_mod(a + KERNEL_PI, 2.0 * KERNEL_PI) - KERNEL_PI;
}

/* eliminate_below: row (5 long) minus row[k] / piv[k] times the pivot row, columns j >= k */
static inline void eliminate_below(double *row, const double *piv, int k)
{
    double f = row[k] / piv[k];
    if (k <= 0)
        row[0] = row[0] - f * piv[0];
    if (k <= 1)
        row[1] = row[1] - f * piv[1];
    if (k <= 2)
        row[2] = row[2] - f * piv[2];
    row[3] = row[3] - f * piv[3];
    row[4] = row[4] - f * piv[4];
}

static inline void swap_rows(double *a, double *b)
{
    double t[5];
    memcpy(t, a, sizeof t);
    memcpy(a, b, sizeof t);
    memcpy(b, t, sizeof t);
}

/* solve4_rows: rows r[4][5] of [A | b] (overwritten); x = 0 and *solved = 0 when A is exactly
 * singular.  Returns det A (0 when singular).  The pivot order is kernel.py's: the first largest
 * |pivot| of each column (a strict >, so NaN never wins), rows swapped. */
static double solve4_rows(double r[4][5], double *x, int *solved)
{
    double det = 1.0, best, a;
    int piv;
    x[0] = x[1] = x[2] = x[3] = 0.0;
    *solved = 0;
    for (int k = 0; k < 3; k++) {
        best = fabs(r[k][k]);
        piv = k;
        for (int i = k + 1; i < 4; i++) {
            a = fabs(r[i][k]);
            if (a > best) {
                best = a;
                piv = i;
            }
        }
        if (best == 0.0)
            return 0.0;
        if (piv != k) {
            swap_rows(r[k], r[piv]);
            det = -det;
        }
        det *= r[k][k];
        for (int i = k + 1; i < 4; i++)
            eliminate_below(r[i], r[k], k);
    }
    if (fabs(r[3][3]) == 0.0)
        return 0.0;
    det *= r[3][3];
    double x3 = r[3][4] / r[3][3];
    double x2 = (r[2][4] - r[2][3] * x3) / r[2][2];
    double x1 = (r[1][4] - r[1][2] * x2 - r[1][3] * x3) / r[1][1];
    double x0 = (r[0][4] - r[0][1] * x1 - r[0][2] * x2 - r[0][3] * x3) / r[0][0];
    x[0] = x0;
    x[1] = x1;
    x[2] = x2;
    x[3] = x3;
    *solved = 1;
    return det;
}

static inline double saturate(double wi, int i, const double *P, double *clipped)
{
    double wmin = P[P_WMIN], wmax = P[P_WMAX];
    double om = copysign(sqrt(fabs(wi)), wi);
    if (P[P_REVERSIBLE] > 0.0) {
        *clipped = 1.0;
        if (om > wmax)
            return wmax;
        if (om < -wmax)
            return -wmax;
        *clipped = 0.0;
        return om;
    }
    double s = P[P_S1 + i];
    double mag = om * s;
    *clipped = 1.0;
    if (mag < wmin)
        return s * wmin;
    if (mag > wmax)
        return s * wmax;
    *clipped = 0.0;
    return s * mag;
}

static inline double max2(double a, double b) { return b > a ? b : a; }

/* control: returns det; cmd[4]; diag = (det_ratio, clipped, phi_d, theta_d, clamped); ref[11] */
static double control(const double *X, double t_s, double phi, double theta, double psi, const double *tr,
                      const double *P, const double *Rf, double *cmd, double *diag, double *ref)
{
    double m = P[P_M], g = P[P_G];
    double ixx = P[P_IXX], iyy = P[P_IYY], izz = P[P_IZZ];
    double sf = sin(phi), cf = cos(phi);
    double st = sin(theta), ct = chart_cos(theta);
    double tt = st / ct;
    double p_ = X[X_W], q_ = X[X_W + 1], r_ = X[X_W + 2];

    double phid = p_ + sf * tt * q_ + cf * tt * r_;
    double thed = cf * q_ - sf * r_;
    double psid = (sf * q_ + cf * r_) / ct;

    reference_at(t_s, Rf, ref);

    double ff_v = P[P_FF_VEL];
    double ff_a = P[P_FF_ACC];
    double kp = P[P_KP_XY], kd = P[P_KD_XY];
    double adx = ff_a * ref[6] + kd * (ff_v * ref[3] - X[X_V]) + kp * (ref[0] - X[X_P]);
    double ady = ff_a * ref[7] + kd * (ff_v * ref[4] - X[X_V + 1]) + kp * (ref[1] - X[X_P + 1]);
    kp = P[P_KP_Z];
    kd = P[P_KD_Z];
    double adz = ff_a * ref[8] + kd * (ff_v * ref[5] - X[X_V + 2]) + kp * (ref[2] - X[X_P + 2]);

    double fw[6];
    state_wrench(X, tr, P, fw);
    double fbx = fw[0], fby = fw[1], fbz = fw[2];
    double rho = sqrt(fby * fby + fbz * fbz);
    if (rho < 1e-6 * m * g || fbz <= 0.0) {
        fbx = 0.0;
        fby = 0.0;
        fbz = m * g;
        rho = m * g;
    }
    double cps = cos(psi), sps = sin(psi);
    double hx = m * (cps * adx + sps * ady);
    double hy = m * (-sps * adx + cps * ady);
    double c1, c2, c3, c4;
    double arg = clamp(hy / rho, 1.0, &c1);
    double phi_d = atan2(fby, fbz) - asin(arg);
    double vv = sin(phi_d) * fby + cos(phi_d) * fbz;
    double mu = sqrt(fbx * fbx + vv * vv);
    if (mu > 0.0) {
        arg = clamp(hx / mu, 1.0, &c2);
    } else {
        arg = hx > 0.0 ? 1.0 : (hx < 0.0 ? -1.0 : 0.0);
        c2 = 1.0;
    }
    double theta_d = asin(arg) - atan2(fbx, vv);
    double lim = P[P_TILT_REF_MAX];
    phi_d = clamp(phi_d, lim, &c3);
    theta_d = clamp(theta_d, lim, &c4);
    double clamped = max2(max2(max2(c1, c2), c3), c4);

    double ft[16];
    f_tau_nonzero(tr, P, ft);
    double F01 = ft[0], F03 = ft[1], F10 = ft[2], F12 = ft[3], F20 = ft[4], F21 = ft[5], F22 = ft[6], F23 = ft[7];
    double T01 = ft[8], T03 = ft[9], T10 = ft[10], T12 = ft[11], T20 = ft[12], T21 = ft[13], T22 = ft[14],
           T23 = ft[15];
    double inv0 = 1.0 / ixx, inv1 = 1.0 / iyy, inv2 = 1.0 / izz;
    double a00 = 1.0 * inv0, a01 = sf * tt * inv1, a02 = cf * tt * inv2;
    double a11 = cf * inv1, a12 = -sf * inv2;
    double a21 = sf / ct * inv1, a22 = cf / ct * inv2;
    double r30 = -st, r31 = ct * sf, r32 = ct * cf;
    double d30 = (r31 * F10 + r32 * F20) / m;
    double d31 = (r30 * F01 + r32 * F21) / m;
    double d32 = (r31 * F12 + r32 * F22) / m;
    double d33 = (r30 * F03 + r32 * F23) / m;

    double c2t = ct * ct;
    double d01 = cf * tt * phid + sf / c2t * thed;
    double d02 = -sf * tt * phid + cf / c2t * thed;
    double d11 = -sf * phid;
    double d12 = -cf * phid;
    double d21 = cf / ct * phid + sf * st / c2t * thed;
    double d22 = -sf / ct * phid + cf * st / c2t * thed;
    double g0 = 0.0, g1 = 0.0, g2 = 0.0;
    if (P[P_GYRO] > 0.0) {
        g0 = (iyy - izz) * q_ * r_ / ixx;
        g1 = (izz - ixx) * r_ * p_ / iyy;
        g2 = (ixx - iyy) * p_ * q_ / izz;
    }
    double b0 = d01 * q_ + d02 * r_ + 1.0 * g0 + sf * tt * g1 + cf * tt * g2;
    double b1 = d11 * q_ + d12 * r_ + cf * g1 + -sf * g2;
    double b2 = d21 * q_ + d22 * r_ + sf / ct * g1 + cf / ct * g2;
    double b3 = -g;
    if (P[P_DRAG] > 0.0)
        b3 += -P[P_DRAG] / m * (X[X_V + 2] - P[P_WIND_Z]);

    double rhs0 = P[P_KP_PHI] * wrap(phi_d - phi) + P[P_KD_PHI] * (0.0 - phid) - b0;
    double rhs1 = P[P_KP_THETA] * wrap(theta_d - theta) + P[P_KD_THETA] * (0.0 - thed) - b1;
    double rhs2 = P[P_KP_PSI] * wrap(ref[9] - psi) + P[P_KD_PSI] * (ref[10] - psid) - b2;
    double rhs3 = adz - b3;
    double rows[4][5] = {
        {a01 * T10 + a02 * T20, a00 * T01 + a02 * T21, a01 * T12 + a02 * T22, a00 * T03 + a02 * T23, rhs0},
        {a11 * T10 + a12 * T20, a12 * T21, a11 * T12 + a12 * T22, a12 * T23, rhs1},
        {a21 * T10 + a22 * T20, a22 * T21, a21 * T12 + a22 * T22, a22 * T23, rhs2},
        {d30, d31, d32, d33, rhs3}};
    double w[4];
    int solved;
    double det = solve4_rows(rows, w, &solved);
    double det_ratio = P[P_DET_HOVER] > 0.0 ? fabs(det) / P[P_DET_HOVER] : 0.0;

    double k1, k2, k3, k4;
    cmd[0] = saturate(w[0], 0, P, &k1);
    cmd[1] = saturate(w[1], 1, P, &k2);
    cmd[2] = saturate(w[2], 2, P, &k3);
    cmd[3] = saturate(w[3], 3, P, &k4);
    diag[0] = det_ratio;
    diag[1] = max2(max2(max2(k1, k2), k3), k4);
    diag[2] = phi_d;
    diag[3] = theta_d;
    diag[4] = clamped;
    return det;
}

/* derivative: dY of the state Y (kernel.py derivative; tr is replaced by the state's tilts'
 * trigonometry with the tilt lag) */
static void derivative(const double *Y, const double *ga, const double *tr_in, const double *rotor_cmd,
                       const double *P, double *dY)
{
    double m = P[P_M], g = P[P_G];
    double tr_state[8];
    const double *tr = tr_in;
    if (P[P_TAU_TILT] > 0.0) {
        double lim = P[P_TILT_RATE];
        for (int i = 0; i < 4; i++) {
            double rate = (ga[i] - Y[X_TILT + i]) / P[P_TAU_TILT];
            if (rate > lim)
                rate = lim;
            else if (rate < -lim)
                rate = -lim;
            dY[X_TILT + i] = rate;
        }
        state_trig(Y, tr_state);
        tr = tr_state;
    } else {
        for (int i = 0; i < 4; i++)
            dY[X_TILT + i] = 0.0;
    }
    int lag = P[P_TAU_ROTOR] > 0.0;
    for (int i = 0; i < 4; i++) {
        if (lag) {
            double om = Y[X_ROT + i];
            dY[X_ROT + i] = (rotor_cmd[i] - om) / P[P_TAU_ROTOR];
        } else {
            dY[X_ROT + i] = 0.0;
        }
    }
    const double *o = lag ? Y + X_ROT : rotor_cmd;
    double o1 = o[0], o2 = o[1], o3 = o[2], o4 = o[3];
    double f[6];
    wrench_of(tr, o1 * fabs(o1), o2 * fabs(o2), o3 * fabs(o3), o4 * fabs(o4), P, f);
    double mx = f[3], my = f[4], mz = f[5];
    double qw = Y[X_Q], qx = Y[X_Q + 1], qy = Y[X_Q + 2], qz = Y[X_Q + 3];
    double rf[3];
    rotate(qw, qx, qy, qz, f[0], f[1], f[2], rf);
    for (int i = 0; i < 3; i++) {
        dY[X_P + i] = Y[X_V + i];
        double acc = rf[i] / m;
        if (P[P_DRAG] > 0.0)
            acc -= P[P_DRAG] / m * (Y[X_V + i] - P[P_WIND_X + i]);
        dY[X_V + i] = acc;
    }
    dY[X_V + 2] -= g;
    double p_ = Y[X_W], q_ = Y[X_W + 1], r_ = Y[X_W + 2];
    double ixx = P[P_IXX], iyy = P[P_IYY], izz = P[P_IZZ];
    if (P[P_GYRO] > 0.0) {
        mx -= (izz - iyy) * q_ * r_;
        my -= (ixx - izz) * r_ * p_;
        mz -= (iyy - ixx) * p_ * q_;
    }
    dY[X_W] = mx / ixx;
    dY[X_W + 1] = my / iyy;
    dY[X_W + 2] = mz / izz;
    dY[X_Q] = -0.5 * (qx * p_ + qy * q_ + qz * r_);
    dY[X_Q + 1] = 0.5 * (qw * p_ + qy * r_ - qz * q_);
    dY[X_Q + 2] = 0.5 * (qw * q_ + qz * p_ - qx * r_);
    dY[X_Q + 3] = 0.5 * (qw * r_ + qx * q_ - qy * p_);
}

/* rk4: one RK4 step of X; returns t + h, with the gait at t + h in g_end[5] and the
 * trigonometry the last stage used in tr_end[8] */
static double rk4(double *X, double t_s, double h, const double *cmd, const double *G, const double *P,
                  const double *ga0, const double *tr0, double *g_end, double *tr_end)
{
    double k1[N_X], k2[N_X], k3[N_X], k4[N_X], tmp[N_X];
    int lag = P[P_TAU_TILT] > 0.0;
    derivative(X, ga0, tr0, cmd, P, k1);
    for (int i = 0; i < N_X; i++)
        tmp[i] = X[i] + 0.5 * h * k1[i];
    double t_mid = t_s + 0.5 * h;
    double gm[5], tr_mid[8];
    gait_at(t_mid, G, gm);
    const double *ga_mid = gm + 1;
    if (lag)
        memcpy(tr_mid, tr0, sizeof tr_mid);
    else
        tilt_trig(gm[1], gm[2], gm[3], gm[4], tr_mid);
    derivative(tmp, ga_mid, tr_mid, cmd, P, k2);
    for (int i = 0; i < N_X; i++)
        tmp[i] = X[i] + 0.5 * h * k2[i];
    derivative(tmp, ga_mid, tr_mid, cmd, P, k3);
    for (int i = 0; i < N_X; i++)
        tmp[i] = X[i] + h * k3[i];
    double t_end = t_s + h;
    gait_at(t_end, G, g_end);
    if (lag)
        memcpy(tr_end, tr0, 8 * sizeof(double));
    else
        tilt_trig(g_end[1], g_end[2], g_end[3], g_end[4], tr_end);
    derivative(tmp, g_end + 1, tr_end, cmd, P, k4);
    for (int i = 0; i < N_X; i++)
        X[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    return t_end;
}

static double ground_contact(double *X, const double *P)
{
    if (P[P_GROUND] <= 0.0 || X[X_P + 2] > 0.0)
        return 0.0;
    X[X_P + 2] = 0.0;
    double tr[8], f[6], rf[3];
    state_trig(X, tr);
    state_wrench(X, tr, P, f);
    rotate(X[X_Q], X[X_Q + 1], X[X_Q + 2], X[X_Q + 3], f[0], f[1], f[2], rf);
    double lift = rf[2] / P[P_M];
    if (X[X_V + 2] > 0.0 && lift > P[P_G])
        return 0.0;
    double phi, theta, psi;
    euler_of(X[X_Q], X[X_Q + 1], X[X_Q + 2], X[X_Q + 3], &phi, &theta, &psi);
    for (int i = 0; i < 3; i++) {
        X[X_V + i] = 0.0;
        X[X_W + i] = 0.0;
    }
    X[X_Q] = cos(0.5 * psi);
    X[X_Q + 1] = 0.0;
    X[X_Q + 2] = 0.0;
    X[X_Q + 3] = sin(0.5 * psi);
    return 1.0;
}

static void write_log_row(double *row, double t_s, const double *X, const double *D)
{
    row[ROW_T] = t_s;
    for (int i = 0; i < 3; i++) {
        row[ROW_P + i] = X[X_P + i];
        row[ROW_V + i] = X[X_V + i];
    }
    double phi, theta, psi;
    euler_of(X[X_Q], X[X_Q + 1], X[X_Q + 2], X[X_Q + 3], &phi, &theta, &psi);
    row[ROW_EULER] = phi;
    row[ROW_EULER + 1] = theta;
    row[ROW_EULER + 2] = psi;
    for (int i = 0; i < 4; i++)
        row[ROW_Q + i] = X[X_Q + i];
    for (int i = 0; i < 3; i++)
        row[ROW_W + i] = X[X_W + i];
    for (int i = 0; i < 4; i++) {
        row[ROW_ROT + i] = X[X_ROT + i];
        row[ROW_TILT + i] = X[X_TILT + i];
    }
    double e2 = 0.0;
    for (int i = 0; i < 3; i++) {
        row[ROW_REF_P + i] = D[D_REF_PX + i];
        row[ROW_REF_V + i] = D[D_REF_VX + i];
        double e = D[D_REF_PX + i] - X[X_P + i];
        row[ROW_ERR + i] = e;
        e2 += e * e;
    }
    row[ROW_ERR_NORM] = sqrt(e2);
    row[ROW_DET] = D[D_DET_RATIO];
    row[ROW_CLIPPED] = D[D_CLIPPED];
    row[ROW_PHASE] = D[D_PHASE];
    row[ROW_PHI_REF] = D[D_PHI_REF];
    row[ROW_THETA_REF] = D[D_THETA_REF];
}

/* advance: kernel.py advance, step for step.  Returns the exit code; *t_io and *rows_out. */
static int advance(double *X, long long *t_io, long long dt_us, long long n_steps, const double *P_in,
                   const double *G_in, const double *R_in, double *D, double *C, double *log,
                   Py_ssize_t max_rows, long long log_interval_us, Py_ssize_t *rows_out)
{
    long long t_us = *t_io;
    double h = dt_us * 1e-6;
    double backup[N_X], d_backup[N_D], rotor_cmd[4];
    double P[N_P], G[N_G], Rt[N_R];
    Py_ssize_t rows = 0;
    int code = EXIT_RUNNING;
    memcpy(P, P_in, sizeof P);
    memcpy(G, G_in, sizeof G);
    memcpy(Rt, R_in, sizeof Rt);
    int lag_tilt = P[P_TAU_TILT] > 0.0;
    int armed = P[P_ARMED] > 0.0;
    double g_t = NAN, g_next[5] = {0.0, 0.0, 0.0, 0.0, 0.0};
    double tr_key[4] = {NAN, NAN, NAN, NAN}, tr_next[8] = {0.0};
    int have_euler = 0;
    double phi = 0.0, theta = 0.0, psi = 0.0;
    double qn0 = X[X_Q] * X[X_Q] + X[X_Q + 1] * X[X_Q + 1] + X[X_Q + 2] * X[X_Q + 2] + X[X_Q + 3] * X[X_Q + 3];
    if (n_steps > 0 && !(all_bounded(X, N_X, STATE_LIMIT) && qn0 > 0.0)) {
        code = EXIT_NONFINITE;
        goto done;
    }
    for (long long step = 0; step < n_steps; step++) {
        double t_s = t_us * 1e-6;
        memcpy(d_backup, D, sizeof d_backup);
        double gt[5];
        if (t_s == g_t)
            memcpy(gt, g_next, sizeof gt);
        else
            gait_at(t_s, G, gt);
        D[D_PHASE] = gt[0];
        const double *ga = gt + 1;
        if (!lag_tilt)
            for (int i = 0; i < 4; i++)
                X[X_TILT + i] = ga[i];
        double a1 = X[X_TILT], a2 = X[X_TILT + 1], a3 = X[X_TILT + 2], a4 = X[X_TILT + 3];
        double tr[8];
        if (a1 == tr_key[0] && a2 == tr_key[1] && a3 == tr_key[2] && a4 == tr_key[3])
            memcpy(tr, tr_next, sizeof tr);
        else
            tilt_trig(a1, a2, a3, a4, tr);
        double det = 1.0;
        if (armed) {
            if (!have_euler)
                euler_of(X[X_Q], X[X_Q + 1], X[X_Q + 2], X[X_Q + 3], &phi, &theta, &psi);
            if (fabs(theta) > PITCH_LIMIT_RAD) {
                code = EXIT_DIVERGED;
                goto done;
            }
            double diag[5], ref[11];
            det = control(X, t_s, phi, theta, psi, tr, P, Rt, rotor_cmd, diag, ref);
            D[D_DET_RATIO] = diag[0];
            D[D_CLIPPED] = diag[1];
            D[D_PHI_REF] = diag[2];
            D[D_THETA_REF] = diag[3];
            D[D_REF_CLAMPED] = diag[4];
            ref_into_D(ref, D);
            if (D[D_CLIPPED] > 0.0) {
                if (C[C_SAT_STEPS] == 0.0)
                    C[C_FIRST_CLIP_US] = (double)t_us;
                C[C_SAT_STEPS] += 1.0;
                C[C_LAST_CLIP_US] = (double)t_us;
            }
            if (D[D_REF_CLAMPED] > 0.0)
                C[C_CLAMP_STEPS] += 1.0;
        } else {
            double ref[11];
            reference_to_D(t_s, Rt, D, ref);
            D[D_CLIPPED] = 0.0;
            D[D_REF_CLAMPED] = 0.0;
            for (int i = 0; i < 4; i++)
                rotor_cmd[i] = 0.0;
            C[C_PREV_DET] = 0.0;
        }
        if (!(isfinite(det) && all_bounded(rotor_cmd, 4, STATE_LIMIT) && all_bounded(D, N_D, STATE_LIMIT))) {
            memcpy(D, d_backup, sizeof d_backup);
            code = EXIT_NONFINITE;
            goto done;
        }
        if (armed) {
            int saturating = C[C_SAT_STEPS] > 0.0
                             && (double)t_us - C[C_LAST_CLIP_US] <= (double)SATURATION_BLAME_WINDOW_US;
            if (saturating && C[C_PREV_DET] * det < 0.0) {
                C[C_LOSS_CAUSE] = LOSS_DET_SIGN;
                code = EXIT_LOST_CONTROL;
                goto done;
            }
            C[C_PREV_DET] = det;
            if (D[D_DET_RATIO] < P[P_SINGULAR]) {
                code = saturating ? EXIT_SATURATED_SINGULAR : EXIT_SINGULAR;
                goto done;
            }
        }
        for (int i = 0; i < 4; i++)
            D[D_CMD1 + i] = rotor_cmd[i];
        if (log_interval_us > 0 && rows < max_rows && t_us % log_interval_us == 0) {
            write_log_row(log + rows * N_LOG, t_s, X, D);
            rows += 1;
        }
        memcpy(backup, X, sizeof backup);
        if (P[P_TAU_ROTOR] <= 0.0)
            for (int i = 0; i < 4; i++)
                X[X_ROT + i] = rotor_cmd[i];
        double cmd[4] = {rotor_cmd[0], rotor_cmd[1], rotor_cmd[2], rotor_cmd[3]};
        double tr_end[8];
        g_t = rk4(X, t_s, h, cmd, G, P, ga, tr, g_next, tr_end);
        if (!lag_tilt) {
            tr_key[0] = g_next[1];
            tr_key[1] = g_next[2];
            tr_key[2] = g_next[3];
            tr_key[3] = g_next[4];
        } else {
            tr_key[0] = tr_key[1] = tr_key[2] = tr_key[3] = NAN;
        }
        memcpy(tr_next, tr_end, sizeof tr_next);
        have_euler = 0;
        double qn = sqrt(X[X_Q] * X[X_Q] + X[X_Q + 1] * X[X_Q + 1] + X[X_Q + 2] * X[X_Q + 2]
                         + X[X_Q + 3] * X[X_Q + 3]);
        if (!(all_bounded(X, N_X, STATE_LIMIT) && qn > 0.0)) {
            memcpy(X, backup, sizeof backup);
            code = EXIT_NONFINITE;
            goto done;
        }
        for (int i = 0; i < 4; i++)
            X[X_Q + i] /= qn;
        ground_contact(X, P);
        t_us = (long long)((unsigned long long)t_us + (unsigned long long)dt_us); /* int64 wraps, as numba's */
        if (!lag_tilt) {
            double t_next = t_us * 1e-6;
            if (!(t_next == g_t))
                gait_at(t_next, G, g_next);
            g_t = t_next;
            for (int i = 0; i < 4; i++)
                X[X_TILT + i] = g_next[1 + i];
        }
        if (!armed)
            continue;
        euler_of(X[X_Q], X[X_Q + 1], X[X_Q + 2], X[X_Q + 3], &phi, &theta, &psi);
        have_euler = 1;
        if (C[C_SAT_STEPS] > 0.0 && (double)t_us - C[C_LAST_CLIP_US] <= (double)SATURATION_BLAME_WINDOW_US) {
            if (fabs(phi) >= ROLL_LIMIT_RAD) {
                C[C_LOSS_CAUSE] = LOSS_ROLL;
                code = EXIT_LOST_CONTROL;
                goto done;
            }
            if (fabs(theta) > PITCH_LIMIT_RAD) {
                C[C_LOSS_CAUSE] = LOSS_PITCH;
                code = EXIT_LOST_CONTROL;
                goto done;
            }
        }
        double e2 = 0.0;
        for (int i = 0; i < 3; i++) {
            double e = X[X_P + i] - D[D_REF_PX + i];
            e2 += e * e;
        }
        if (e2 > P[P_DIVERGE] * P[P_DIVERGE] || fabs(theta) > PITCH_LIMIT_RAD) {
            code = EXIT_DIVERGED;
            goto done;
        }
    }
done:
    *t_io = t_us;
    *rows_out = rows;
    return code;
}

/* ------------------------------------------------------------------ the Python boundary */

/* A float64, C-contiguous array of ``ndim`` dimensions: shape[0] == n0 (any length when n0 < 0,
 * at least n0 when min0), shape[1] == n1 for 2-D.  Raises TypeError/ValueError naming the
 * argument; on success the caller releases ``view``. */
static int get_f64(PyObject *obj, const char *name, int ndim, Py_ssize_t n0, Py_ssize_t n1, int min0,
                   int writable, Py_buffer *view)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) {
        PyObject *type, *value, *tb;
        PyErr_Fetch(&type, &value, &tb);
        PyErr_Format(PyExc_TypeError, "%s: a%s C-contiguous float64 array is needed, got %.80s (%S)", name,
                     writable ? " writable" : "", Py_TYPE(obj)->tp_name, value ? value : Py_None);
        Py_XDECREF(type);
        Py_XDECREF(value);
        Py_XDECREF(tb);
        return -1;
    }
    const char *fmt = view->format ? view->format : "B";
    if (view->itemsize != 8 || !(strcmp(fmt, "d") == 0 || strcmp(fmt, "<d") == 0 || strcmp(fmt, "=d") == 0)) {
        PyErr_Format(PyExc_TypeError, "%s: a float64 array is needed, got item format '%s'", name, fmt);
        PyBuffer_Release(view);
        return -1;
    }
    if (view->ndim != ndim) {
        PyErr_Format(PyExc_ValueError, "%s: a %d-D array is needed, got %d-D", name, ndim, view->ndim);
        PyBuffer_Release(view);
        return -1;
    }
    Py_ssize_t s0 = ndim >= 1 ? view->shape[0] : 1;
    if ((min0 && s0 < n0) || (!min0 && n0 >= 0 && s0 != n0) || (ndim == 2 && view->shape[1] != n1)) {
        if (ndim == 2)
            PyErr_Format(PyExc_ValueError, "%s: shape (%zd, %zd) is needed%s, got (%zd, %zd)", name, n0, n1,
                         min0 ? " (or more rows)" : "", s0, view->shape[1]);
        else
            PyErr_Format(PyExc_ValueError, "%s: length %zd is needed%s, got %zd", name, n0,
                         min0 ? " (or more)" : "", s0);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* One array argument: args[index], ``ndim``-D, shape[0] == n0 (any length when n0 < 0, at least
 * n0 when min0), shape[1] == n1 for 2-D, writable or not. */
typedef struct {
    int index;
    const char *name;
    int ndim;
    Py_ssize_t n0, n1;
    int min0, writable;
} ArraySpec;

static void release_all(Py_buffer *v, int n)
{
    for (int i = 0; i < n; i++)
        PyBuffer_Release(&v[i]);
}

static int get_double(PyObject *obj, double *out)
{
    *out = PyFloat_AsDouble(obj);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

/* Checks the argument count, reads args[t_index] as a float into *t_s (unless t_index < 0), then
 * acquires every array of ``spec`` into v (all of them, or none with a Python exception set). */
static int get_arrays(const char *fn, PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want, const ArraySpec *spec,
                      int n, Py_buffer *v, int t_index, double *t_s)
{
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s() takes %zd arguments (%zd given)", fn, want, nargs);
        return -1;
    }
    if (t_index >= 0 && get_double(args[t_index], t_s) < 0)
        return -1;
    for (int i = 0; i < n; i++) {
        const ArraySpec *a = &spec[i];
        if (get_f64(args[a->index], a->name, a->ndim, a->n0, a->n1, a->min0, a->writable, &v[i]) < 0) {
            release_all(v, i);
            return -1;
        }
    }
    return 0;
}

static int get_int64(PyObject *obj, long long *out)
{
    *out = PyLong_AsLongLong(obj);
    return (*out == -1 && PyErr_Occurred()) ? -1 : 0;
}

/* Distinct arrays: advance writes X, D, C and the log, and reads P, G, R once; the same
 * memory as two of them would make the result depend on the order of the writes. */
static int check_distinct(Py_buffer *v, int n, const char *fn)
{
    for (int i = 0; i < n; i++)
        for (int j = i + 1; j < n; j++) {
            const char *a = v[i].buf, *b = v[j].buf;
            if (v[i].len && v[j].len && a < b + v[j].len && b < a + v[i].len) {
                PyErr_Format(PyExc_ValueError, "%s: two of the arrays share memory", fn);
                return -1;
            }
        }
    return 0;
}

/* Steps at or above this count release the GIL (a sweep's worker threads, a fleet). */
#define GIL_RELEASE_STEPS 64

static const ArraySpec ADVANCE_ARRAYS[7] = {
    {0, "X", 1, N_X, 0, 0, 1}, {4, "P", 1, N_P, 0, 0, 0}, {5, "G", 1, N_G, 0, 0, 0}, {6, "R", 1, N_R, 0, 0, 0},
    {7, "D", 1, N_D, 0, 0, 1}, {8, "C", 1, N_C, 0, 0, 1}, {9, "log", 2, -1, N_LOG, 0, 1}};

static PyObject *py_advance(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    long long t_us, dt_us, n_steps, log_interval_us;
    Py_buffer v[7];
    if (get_arrays("advance", args, nargs, 11, ADVANCE_ARRAYS, 7, v, -1, NULL) < 0)
        return NULL;
    if (get_int64(args[1], &t_us) < 0 || get_int64(args[2], &dt_us) < 0 || get_int64(args[3], &n_steps) < 0
        || get_int64(args[10], &log_interval_us) < 0 || check_distinct(v, 7, "advance") < 0) {
        release_all(v, 7);
        return NULL;
    }
    Py_ssize_t rows = 0;
    int code;
    Py_ssize_t max_rows = v[6].shape[0];
    if (n_steps >= GIL_RELEASE_STEPS) {
        Py_BEGIN_ALLOW_THREADS
        code = advance(v[0].buf, &t_us, dt_us, n_steps, v[1].buf, v[2].buf, v[3].buf, v[4].buf, v[5].buf, v[6].buf,
                       max_rows, log_interval_us, &rows);
        Py_END_ALLOW_THREADS
    } else {
        code = advance(v[0].buf, &t_us, dt_us, n_steps, v[1].buf, v[2].buf, v[3].buf, v[4].buf, v[5].buf, v[6].buf,
                       max_rows, log_interval_us, &rows);
    }
    release_all(v, 7);
    return Py_BuildValue("(Lin)", t_us, code, rows);
}

/* gait_alpha_many(t_s, G, alpha_out (n, 4), phase_out (n,)) */
static PyObject *py_gait_alpha_many(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer v[4];
    const ArraySpec first[1] = {{0, "t_s", 1, -1, 0, 0, 0}};
    if (get_arrays("gait_alpha_many", args, nargs, 4, first, 1, v, -1, NULL) < 0)
        return NULL;
    Py_ssize_t n = v[0].shape[0];
    const ArraySpec rest[3] = {{1, "G", 1, N_G, 0, 0, 0}, {2, "alpha", 2, n, 4, 0, 1}, {3, "phase", 1, n, 0, 0, 1}};
    if (get_arrays("gait_alpha_many", args, nargs, 4, rest, 3, v + 1, -1, NULL) < 0) {
        release_all(v, 1);
        return NULL;
    }
    const double *t = v[0].buf, *G = v[1].buf;
    double *alpha = v[2].buf, *phase = v[3].buf, g[5];
    for (Py_ssize_t i = 0; i < n; i++) {
        gait_at(t[i], G, g);
        phase[i] = g[0];
        for (int j = 0; j < 4; j++)
            alpha[4 * i + j] = g[1 + j];
    }
    release_all(v, 4);
    Py_RETURN_NONE;
}

static const ArraySpec REPORT_REFERENCE_ARRAYS[3] = {
    {1, "R", 1, N_R, 0, 0, 0}, {2, "ref", 1, 11, 0, 0, 1}, {3, "D", 1, N_D, 0, 0, 1}};

/* report_reference(t_s, R, ref (11,), D) */
static PyObject *py_report_reference(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer v[3];
    double t_s, ref[11];
    if (get_arrays("report_reference", args, nargs, 4, REPORT_REFERENCE_ARRAYS, 3, v, 0, &t_s) < 0)
        return NULL;
    reference_to_D(t_s, v[0].buf, v[2].buf, ref);
    memcpy(v[1].buf, ref, sizeof ref);
    release_all(v, 3);
    Py_RETURN_NONE;
}

static const ArraySpec WRITE_LOG_ROW_ARRAYS[3] = {
    {0, "row", 1, N_LOG, 0, 1, 1}, {2, "X", 1, N_X, 0, 0, 0}, {3, "D", 1, N_D, 0, 0, 0}};

/* write_log_row(row (>= N_LOG,), t_s, X, D) */
static PyObject *py_write_log_row(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer v[3];
    double t_s;
    if (get_arrays("write_log_row", args, nargs, 4, WRITE_LOG_ROW_ARRAYS, 3, v, 1, &t_s) < 0)
        return NULL;
    write_log_row(v[0].buf, t_s, v[1].buf, v[2].buf);
    release_all(v, 3);
    Py_RETURN_NONE;
}

static const ArraySpec SNAPSHOT_ARRAYS[5] = {{0, "out", 1, N_SNAPSHOT, 0, 0, 1}, {2, "X", 1, N_X, 0, 0, 0},
                                             {3, "D", 1, N_D, 0, 0, 0}, {4, "C", 1, N_C, 0, 0, 0},
                                             {5, "P", 1, N_P, 0, 0, 0}};

/* snapshot_values(out (N_SNAPSHOT,), t_s, X, D, C, P): kernel.snapshot_values into out */
static PyObject *py_snapshot_values(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer v[5];
    double t_s;
    if (get_arrays("snapshot_values", args, nargs, 6, SNAPSHOT_ARRAYS, 5, v, 1, &t_s) < 0)
        return NULL;
    double *out = v[0].buf;
    const double *X = v[1].buf, *D = v[2].buf, *C = v[3].buf, *P = v[4].buf;
    memset(out, 0, N_SNAPSHOT * sizeof(double));
    write_log_row(out, t_s, X, D);
    out[ROW_REF_YAW] = D[D_REF_YAW];
    out[ROW_SAT_STEPS] = C[C_SAT_STEPS];
    out[ROW_REF_CLAMPED] = D[D_REF_CLAMPED];
    double tr[8], f[6];
    state_trig(X, tr);
    state_wrench(X, tr, P, f);
    out[ROW_FORCE] = f[0] / P[P_M];
    out[ROW_FORCE + 1] = f[1] / P[P_M];
    out[ROW_FORCE + 2] = f[2] / P[P_M];
    release_all(v, 5);
    Py_RETURN_NONE;
}

static const ArraySpec BODY_WRENCH_ARRAYS[4] = {
    {0, "X", 1, N_X, 0, 0, 0}, {1, "P", 1, N_P, 0, 0, 0}, {2, "f_out", 1, 3, 0, 0, 1}, {3, "tau_out", 1, 3, 0, 0, 1}};

/* body_wrench(X, P, f_out (3,), tau_out (3,)) */
static PyObject *py_body_wrench(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer v[4];
    if (get_arrays("body_wrench", args, nargs, 4, BODY_WRENCH_ARRAYS, 4, v, -1, NULL) < 0)
        return NULL;
    double tr[8], f[6];
    state_trig(v[0].buf, tr);
    state_wrench(v[0].buf, tr, v[1].buf, f);
    double *fo = v[2].buf, *to = v[3].buf;
    for (int i = 0; i < 3; i++) {
        fo[i] = f[i];
        to[i] = f[3 + i];
    }
    release_all(v, 4);
    Py_RETURN_NONE;
}

/* euler_zyx(q (4,)) -> (phi, theta, psi) */
static PyObject *py_euler_zyx(PyObject *self, PyObject *q)
{
    Py_buffer v[1];
    if (get_f64(q, "q", 1, 4, 0, 0, 0, &v[0]) < 0)
        return NULL;
    const double *a = v[0].buf;
    double phi, theta, psi;
    euler_of(a[0], a[1], a[2], a[3], &phi, &theta, &psi);
    release_all(v, 1);
    return Py_BuildValue("(ddd)", phi, theta, psi);
}

static PyMethodDef methods[] = {
    {"advance", (PyCFunction)(void (*)(void))py_advance, METH_FASTCALL,
     "advance(X, t_us, dt_us, n_steps, P, G, R, D, C, log, log_interval_us) -> (t_us, exit_code, rows)"},
    {"gait_alpha_many", (PyCFunction)(void (*)(void))py_gait_alpha_many, METH_FASTCALL,
     "gait_alpha_many(t_s, G, alpha_out, phase_out): alpha(t) and the phases into the out arrays"},
    {"report_reference", (PyCFunction)(void (*)(void))py_report_reference, METH_FASTCALL,
     "report_reference(t_s, R, ref, D)"},
    {"write_log_row", (PyCFunction)(void (*)(void))py_write_log_row, METH_FASTCALL, "write_log_row(row, t_s, X, D)"},
    {"snapshot_values", (PyCFunction)(void (*)(void))py_snapshot_values, METH_FASTCALL,
     "snapshot_values(out, t_s, X, D, C, P): the snapshot's numbers into out"},
    {"body_wrench", (PyCFunction)(void (*)(void))py_body_wrench, METH_FASTCALL, "body_wrench(X, P, f_out, tau_out)"},
    {"euler_zyx", py_euler_zyx, METH_O, "euler_zyx(q) -> (phi, theta, psi)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_ckernel",
                                    "The 1 kHz step compiled from C (tiltrotor_sitl/core/_ckernel.c).", -1, methods};

PyMODINIT_FUNC PyInit__ckernel(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddStringConstant(m, "LAYOUT_SHA256", LAYOUT_SHA256) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
