/* The RD2 law of the aerial manipulator, compiled: one call per control sample.
 *
 * A line-by-line port of controller_service/aerial.py (AerialManipulatorLaw._step_ua / _step_fa)
 * and rd2.py (loop_law), which stay the reference implementation; tests/test_controller_native.py
 * checks that both give the same command, state and telemetry. Equation numbers are the paper's
 * (docs/controller.md). The model terms (M0, H0, J, Jdot q_dot, M_k, H_k) are evaluated by the
 * dynamics kernels beforehand and passed in; everything after that happens here.
 *
 * Supported options (the Python wrapper falls back to the Python law for the others): both
 * variants; laws rd2 / adaptive_pid / pd; adaptation projection / literal / off / composite; the analytic
 * attitude-reference derivative; update_regressor predicted / desired; update_error eps / pd;
 * dead zone; leakage. Matrices are row-major. Compiled with -ffp-contract=off (no fused
 * multiply-add) so that every process computes bit-identical numbers.
 */
#include <math.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#define NQ 15          /* generalised velocities of the aerial manipulator (interfaces.contract) */
#define NL 6           /* constraint rows (the fixture of Eq 69) */
#define NTH 4          /* uncertain parameters theta */
#define NMAX 9         /* largest loop output / input dimension */
#define NX 38
#define BOUND_TIE_RTOL 1e-9   /* rd2.BOUND_TIE_RTOL: the run-time bound scales G G^T only beyond the design tie */
#define NF 9           /* free velocities of the constrained assembly (composite.py: I_FREE) */
#define ND 3           /* damping groups: nuisance parameters of the prediction (composite.py) */
#define NE (NTH + ND)  /* columns of the prediction regressor [Y, C] */

#define FLAG_SATURATED (1 << 0)
#define FLAG_PROJECTED (1 << 1)
#define FLAG_BOUND_EXCEEDED (1 << 2)
#define FLAG_FROZEN (1 << 3)
#define FLAG_TILT_LIMITED (1 << 4)
#define FLAG_G_SCALED (1 << 5)
#define FLAG_TORQUE_LIMITED (1 << 6)

#define ERR_NOT_PD 1
#define ERR_SINGULAR 2

typedef struct {
    int ny;                         /* outputs = inputs of the loop */
    double k[5];                    /* [k_i, k_p, k_1, k_2, k_3] */
    double c1;
    double K[NMAX * NMAX];
    double KK[NMAX * NMAX];         /* K^T K */
    double KKh[NMAX * NMAX];        /* (K^T K)^1/2 */
    double base_Rinv[NMAX * NMAX];  /* (k_p + 1/a3^2)(K^T K)^-1 + C_R (Eq 57 without G G^T) */
    int base_over;                  /* the base gains alone reach the run-time bound */
    double Dm[NMAX * NMAX];         /* (room I - KKh base_Rinv KKh)^-1/2, room = bound / (h c1) (rd2.bound_whitener) */
    double Grow[NMAX];              /* 0/1: the output rows G of Eq 50 covers (LoopGains.robust_rows) */
} Gains;

typedef struct {
    int variant;            /* 0 underactuated (multi-loop), 1 fully actuated */
    int law;                /* 0 rd2, 1 adaptive_pid, 2 pd */
    int adaptation;         /* 0 projection, 1 literal, 2 off */
    int desired_regressor;  /* update_regressor == "desired" */
    int pd_update;          /* update_error == "pd" */
    int enforce;            /* run-time sampling bound on */
    double enforce_bound;
    double h;
    double c_w;             /* effective c_w (0 for adaptive_pid and pd) */
    Gains g1, g2;
    double W[NQ];           /* diagonal of the disturbance mapper W */
    double Gamma_inv[NTH];  /* diagonal */
    double lo[NTH], hi[NTH];
    double theta0[NTH];
    double leakage_sigma, deadzone, leakage_e;
    double m_nominal, gravity, thrust_min, thrust_max;
    double B[6 * 4];        /* rotor wrench map [torque; force] x rotors */
    double a_A[3], omega_c[3];
    double max_tilt, min_lift_fraction;
    double s_W;
    double d_ref;           /* half-width of the attitude-map differencing (reference.py: 1e-3) */
    double blend_T;         /* smooth start over blend_T s (0: the paper's reference from the first sample) */
    double lam_a_max;       /* normalized update: step / (1 + lam_a / lam_a_max) (0: off; aerial.py _adapt) */
    /* adaptation composite (controller_service/composite.py): a_f = 1 - exp(-lambda_f h),
     * a_m = 1 - exp(-h / memory_s), gain, whitening w_inv (free rows), scales D (theta), D_damp, floor */
    double cp_a_f, cp_a_m, cp_gain, cp_w_inv[NF], cp_D[NTH], cp_D_damp[ND], cp_floor;
    int cp_damp_law;        /* composite_damping == "compensate": the shrunk damping estimate in the law's H */
    double cp_n_eff;        /* independent samples of the memory, memory_s lambda_f / 2 (CompositeGains.n_eff) */
    double tau_max;         /* joint torque limit |u_tau_i| <= tau_max (N m; <= 0: off; aerial.py clamp_joint_torques) */
} Config;

/* state layout (doubles): e_I1[9] e_I2[7] theta[4] wd_ref_prev[3] u_prev[7] has_u_prev
 * ref_origin[8] (t0, rho1, delta, yaw) has_ref_origin */
#define S_EI1 0
#define S_EI2 9
#define S_TH 16
#define S_WD 20
#define S_UP 23
#define S_HASUP 30
#define S_RO 31
#define S_HASRO 39
/* adaptation composite: the FilterState of composite.py from S_CP on: has_rows, then the rows of
 * the last sample A0[NF*NQ] Ak[NTH*NF*NQ] b0[NF] bk[NF*NTH] qd[NQ] C[NF*ND], u_held[9], Yf[NF*NE],
 * yf[NF], Q[NE*NE], b_hat[ND], wsum, r2, has_b_bar, b_bar[ND] */
#define S_CP 40
#define C_HAS 0
#define C_A0 1
#define C_AK (C_A0 + NF * NQ)
#define C_B0 (C_AK + NTH * NF * NQ)
#define C_BK (C_B0 + NF)
#define C_QD (C_BK + NF * NTH)
#define C_C (C_QD + NQ)
#define C_UH (C_C + NF * ND)
#define C_YF (C_UH + 9)
#define C_YFV (C_YF + NF * NE)
#define C_Q (C_YFV + NF)
#define C_BH (C_Q + NE * NE)
#define C_WS (C_BH + ND)
#define C_R2 (C_WS + 1)
#define C_HASBB (C_R2 + 1)
#define C_BB (C_HASBB + 1)
#define C_LEN (C_BB + ND)
#define S_LEN (S_CP + C_LEN)
/* telemetry layout: pos_err[3] joint_err[3] att_err[3] theta[4] s_W hg flags xi_ref[4] u_vf[3] eps_norm */
#define T_LEN 24

int rd2_sizeof_config(void) { return (int)sizeof(Config); }
int rd2_state_len(void) { return S_LEN; }
int rd2_telemetry_len(void) { return T_LEN; }

/* ------------------------------------------------------------------ small dense linear algebra */
static void matmul(int n, int m, int p, const double *A, const double *B, double *C)
{   /* C (n x p) = A (n x m) B (m x p) */
    for (int i = 0; i < n; i++)
        for (int j = 0; j < p; j++) {
            double s = 0.0;
            for (int k = 0; k < m; k++) s += A[i * m + k] * B[k * p + j];
            C[i * p + j] = s;
        }
}

static void matvec(int n, int m, const double *A, const double *x, double *y)
{
    for (int i = 0; i < n; i++) {
        double s = 0.0;
        for (int k = 0; k < m; k++) s += A[i * m + k] * x[k];
        y[i] = s;
    }
}

static void matTvec(int n, int m, const double *A, const double *x, double *y)
{   /* y (m) = A^T x, A n x m */
    for (int j = 0; j < m; j++) {
        double s = 0.0;
        for (int i = 0; i < n; i++) s += A[i * m + j] * x[i];
        y[j] = s;
    }
}

/* LU with partial pivoting; solves A X = B in place (A n x n destroyed, B n x nrhs overwritten). */
static int lu_solve(int n, double *A, int nrhs, double *B)
{
    for (int c = 0; c < n; c++) {
        int p = c;
        double best = fabs(A[c * n + c]);
        for (int r = c + 1; r < n; r++)
            if (fabs(A[r * n + c]) > best) { best = fabs(A[r * n + c]); p = r; }
        if (best == 0.0 || !isfinite(best)) return ERR_SINGULAR;
        if (p != c) {
            for (int j = 0; j < n; j++) { double t = A[c * n + j]; A[c * n + j] = A[p * n + j]; A[p * n + j] = t; }
            for (int j = 0; j < nrhs; j++) { double t = B[c * nrhs + j]; B[c * nrhs + j] = B[p * nrhs + j]; B[p * nrhs + j] = t; }
        }
        double d = A[c * n + c];
        for (int r = c + 1; r < n; r++) {
            double f = A[r * n + c] / d;
            if (f == 0.0) continue;
            for (int j = c + 1; j < n; j++) A[r * n + j] -= f * A[c * n + j];
            for (int j = 0; j < nrhs; j++) B[r * nrhs + j] -= f * B[c * nrhs + j];
        }
    }
    for (int c = n - 1; c >= 0; c--)
        for (int j = 0; j < nrhs; j++) {
            double s = B[c * nrhs + j];
            for (int k = c + 1; k < n; k++) s -= A[c * n + k] * B[k * nrhs + j];
            B[c * nrhs + j] = s / A[c * n + c];
        }
    return 0;
}

static int inverse(int n, const double *A, double *Ainv)
{
    double T[NQ * NQ];
    memcpy(T, A, sizeof(double) * n * n);
    for (int i = 0; i < n * n; i++) Ainv[i] = 0.0;
    for (int i = 0; i < n; i++) Ainv[i * n + i] = 1.0;
    return lu_solve(n, T, n, Ainv);
}

/* Inverse of a symmetric positive definite matrix through its Cholesky factor (LAPACK's
 * dpotrf/dpotri in the Python law). Returns ERR_NOT_PD when a pivot is not positive. */
static int inv_spd(int n, const double *A, double *Ainv)
{
    double L[NQ * NQ], Li[NQ * NQ];
    memset(L, 0, sizeof L);
    for (int j = 0; j < n; j++) {
        double s = A[j * n + j];
        for (int k = 0; k < j; k++) s -= L[j * n + k] * L[j * n + k];
        if (!(s > 0.0)) return ERR_NOT_PD;
        double d = sqrt(s);
        L[j * n + j] = d;
        for (int i = j + 1; i < n; i++) {
            double v = A[i * n + j];
            for (int k = 0; k < j; k++) v -= L[i * n + k] * L[j * n + k];
            L[i * n + j] = v / d;
        }
    }
    /* Li = L^-1 (lower triangular) */
    memset(Li, 0, sizeof Li);
    for (int j = 0; j < n; j++) {
        Li[j * n + j] = 1.0 / L[j * n + j];
        for (int i = j + 1; i < n; i++) {
            double s = 0.0;
            for (int k = j; k < i; k++) s -= L[i * n + k] * Li[k * n + j];
            Li[i * n + j] = s / L[i * n + i];
        }
    }
    /* A^-1 = Li^T Li */
    for (int i = 0; i < n; i++)
        for (int j = 0; j <= i; j++) {
            double s = 0.0;
            for (int k = i; k < n; k++) s += Li[k * n + i] * Li[k * n + j];
            Ainv[i * n + j] = Ainv[j * n + i] = s;
        }
    return 0;
}

/* Largest eigenvalue of a symmetric matrix (cyclic Jacobi, to machine precision). */
static double sym_max_eig(int n, const double *S)
{
    double A[NMAX * NMAX];
    memcpy(A, S, sizeof(double) * n * n);
    for (int sweep = 0; sweep < 60; sweep++) {
        double off = 0.0, diag = 0.0;
        for (int i = 0; i < n; i++) {
            diag += A[i * n + i] * A[i * n + i];
            for (int j = i + 1; j < n; j++) off += A[i * n + j] * A[i * n + j];
        }
        if (off <= 1e-30 * diag || off == 0.0) break;
        for (int p = 0; p < n; p++)
            for (int q = p + 1; q < n; q++) {
                double apq = A[p * n + q];
                if (apq == 0.0) continue;
                double theta = (A[q * n + q] - A[p * n + p]) / (2.0 * apq);
                double t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
                for (int k = 0; k < n; k++) {   /* columns p, q */
                    double akp = A[k * n + p], akq = A[k * n + q];
                    A[k * n + p] = c * akp - s * akq;
                    A[k * n + q] = s * akp + c * akq;
                }
                for (int k = 0; k < n; k++) {   /* rows p, q */
                    double apk = A[p * n + k], aqk = A[q * n + k];
                    A[p * n + k] = c * apk - s * aqk;
                    A[q * n + k] = s * apk + c * aqk;
                }
            }
    }
    double m = A[0];
    for (int i = 1; i < n; i++) if (A[i * n + i] > m) m = A[i * n + i];
    return m;
}

/* ------------------------------------------------------------------ quaternions (dynamics/quaternion.py) */
static void qmul(const double *a, const double *b, double *o)
{
    double r[4];
    r[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
    r[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
    r[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
    r[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
    memcpy(o, r, sizeof r);
}

static void qconj(const double *q, double *o) { o[0] = q[0]; o[1] = -q[1]; o[2] = -q[2]; o[3] = -q[3]; }

static void to_matrix(const double *q, double *R)
{
    double w = q[0], x = q[1], y = q[2], z = q[3];
    R[0] = 1 - 2 * (y * y + z * z); R[1] = 2 * (x * y - w * z);     R[2] = 2 * (x * z + w * y);
    R[3] = 2 * (x * y + w * z);     R[4] = 1 - 2 * (x * x + z * z); R[5] = 2 * (y * z - w * x);
    R[6] = 2 * (x * z - w * y);     R[7] = 2 * (y * z + w * x);     R[8] = 1 - 2 * (x * x + y * y);
}

static void from_euler_zyx(double roll, double pitch, double yaw, double *q)
{
    double cr = cos(0.5 * roll), sr = sin(0.5 * roll);
    double cp = cos(0.5 * pitch), sp = sin(0.5 * pitch);
    double cy = cos(0.5 * yaw), sy = sin(0.5 * yaw);
    q[0] = cr * cp * cy + sr * sp * sy;
    q[1] = sr * cp * cy - cr * sp * sy;
    q[2] = cr * sp * cy + sr * cp * sy;
    q[3] = cr * cp * sy - sr * sp * cy;
}

/* ------------------------------------------------------------------ reference (reference.py) */
static double dsin(double w, double t, int n) { return pow(w, n) * sin(w * t + n * M_PI / 2); }
static double dcos(double w, double t, int n) { return pow(w, n) * cos(w * t + n * M_PI / 2); }

static void ref_position(const Config *c, double t, int order, double *out /* (order+1) x 3 */)
{
    double a1 = c->a_A[0], a2 = c->a_A[1], w1 = c->omega_c[0], w2 = c->omega_c[1];
    for (int n = 0; n <= order; n++) {
        out[3 * n + 0] = a1 * (dcos(w1, t, n) - 0.5 * dsin(w2, t, n));
        out[3 * n + 1] = a1 * (dsin(w1, t, n) - 0.5 * dsin(w2, t, n));
        out[3 * n + 2] = a2 * dsin(w2, t, n);
    }
}

static void ref_joints(const Config *c, double t, double *out /* 3 x 3 */)
{
    double a3 = c->a_A[2], w2 = c->omega_c[1], w3 = c->omega_c[2];
    memset(out, 0, 9 * sizeof(double));
    out[0] = w3 * t;
    out[3] = w3;
    for (int n = 0; n <= 2; n++) out[3 * n + 1] = out[3 * n + 2] = a3 * dsin(w2, t, n);
}

static void attitude_from_force(const double *f, double yaw, double *q)
{
    double c = cos(yaw), s = sin(yaw);
    double fp0 = c * f[0] + s * f[1], fp1 = -s * f[0] + c * f[1], fp2 = f[2];
    double pitch = atan2(fp0, fp2);
    double roll = atan2(-fp1, hypot(fp0, fp2));
    from_euler_zyx(roll, pitch, yaw, q);
}

static void limit_tilt(const double *f, double max_tilt, double fz_min, double *o)
{
    double fz = f[2] > fz_min ? f[2] : fz_min;
    double r = hypot(f[0], f[1]);
    double lim = fz * tan(max_tilt);
    if (r > lim) { o[0] = f[0] * lim / r; o[1] = f[1] * lim / r; }
    else { o[0] = f[0]; o[1] = f[1]; }
    o[2] = fz;
}

static double dot4(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]; }

/* xi_ref, omega_ref, omega_dot_ref of the attitude map on the local quadratic model of the force
 * and the yaw (reference.py: analytic_attitude_reference, body_rate_and_accel). */
static void analytic_attitude_reference(const Config *c, const double *f, const double *fd, const double *fdd,
                                        const double *yaw, double fz_min, double *x0, double *w, double *wd)
{
    double d = c->d_ref, xm[4], xp[4];
    double *outs[3] = {xm, x0, xp};
    double ss[3] = {-d, 0.0, d};
    for (int i = 0; i < 3; i++) {
        double s = ss[i], v[3], lv[3];
        for (int k = 0; k < 3; k++) v[k] = f[k] + s * fd[k] + 0.5 * s * s * fdd[k];
        limit_tilt(v, c->max_tilt, fz_min, lv);
        attitude_from_force(lv, yaw[0] + s * yaw[1] + 0.5 * s * s * yaw[2], outs[i]);
    }
    if (dot4(xm, x0) < 0) for (int k = 0; k < 4; k++) xm[k] = -xm[k];
    if (dot4(xp, x0) < 0) for (int k = 0; k < 4; k++) xp[k] = -xp[k];
    double xd[4], xdd[4], cj[4], cjd[4], a[4], b[4];
    for (int k = 0; k < 4; k++) {
        xd[k] = (xp[k] - xm[k]) / (2 * d);
        xdd[k] = (xp[k] - 2 * x0[k] + xm[k]) / (d * d);
    }
    qconj(x0, cj);
    qmul(cj, xd, a);
    for (int k = 0; k < 3; k++) w[k] = 2 * a[k + 1];
    qconj(xd, cjd);
    qmul(cjd, xd, a);
    qmul(cj, xdd, b);
    for (int k = 0; k < 3; k++) wd[k] = 2 * (a[k + 1] + b[k + 1]);
}

/* smooth start (reference.py: blend_weights, blend, yaw_of) */
static void blend_weights(double t, double T, double *sg)
{
    for (int k = 0; k < 5; k++) sg[k] = 0.0;
    if (t <= 0.0) return;
    if (t >= T) { sg[0] = 1.0; return; }
    double s = t / T, u = 1.0 - s;
    sg[0] = pow(s, 5) * (126.0 - 420.0 * s + 540.0 * s * s - 315.0 * pow(s, 3) + 70.0 * pow(s, 4));
    sg[1] = 630.0 * pow(s, 4) * pow(u, 4) / T;
    sg[2] = 2520.0 * pow(s, 3) * pow(u, 3) * (1.0 - 2.0 * s) / pow(T, 2);
    sg[3] = 2520.0 * s * s * u * u * (3.0 - 14.0 * s + 14.0 * s * s) / pow(T, 3);
    sg[4] = 5040.0 * s * u * (1.0 - 2.0 * s) * (3.0 - 21.0 * s + 21.0 * s * s) / pow(T, 4);
}

/* r_b = p0 + sigma (R - p0) and derivatives 0..order of column col of R ((order+1) x ncol) */
static void blend_column(double *R, int order, int ncol, int col, double p0, const double *sg)
{
    static const double binom[5][5] = {{1}, {1, 1}, {1, 2, 1}, {1, 3, 3, 1}, {1, 4, 6, 4, 1}};
    double D[5], out[5];
    for (int n = 0; n <= order; n++) D[n] = R[n * ncol + col];
    D[0] = D[0] - p0;
    for (int n = 0; n <= order; n++) {
        double acc = 0.0;
        for (int k = 0; k <= n; k++) acc = acc + binom[n][k] * sg[k] * D[n - k];
        out[n] = acc;
    }
    out[0] = p0 + out[0];
    for (int n = 0; n <= order; n++) R[n * ncol + col] = out[n];
}

static double yaw_of(const double *q, double near)
{
    double w = q[0], x = q[1], y = q[2], z = q[3];
    double yaw = atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z));
    /* Python's round(): half to even; nearbyint in the default rounding mode does the same */
    return yaw + 2.0 * M_PI * nearbyint((near - yaw) / (2.0 * M_PI));
}

/* the references at t (position to pos_order, joints and yaw to 2), blended for a smooth start;
 * ro: the latched origin (read from st or latched now), written to so by the caller */
static void references(const Config *c, double t, const double *x, const double *st, int pos_order,
                       double *rp, double *rj, double *ryaw, double *ro)
{
    ref_position(c, t, pos_order, rp);
    ref_joints(c, t, rj);
    ryaw[0] = c->omega_c[0] * t; ryaw[1] = c->omega_c[0]; ryaw[2] = 0.0;
    if (!(c->blend_T > 0)) { memcpy(ro, st + S_RO, 8 * sizeof(double)); return; }
    if (st[S_HASRO] != 0.0) {
        memcpy(ro, st + S_RO, 8 * sizeof(double));
    } else {
        ro[0] = t;
        for (int i = 0; i < 3; i++) { ro[1 + i] = x[i]; ro[4 + i] = x[12 + i]; }
        ro[7] = yaw_of(x + 30, ryaw[0]);
    }
    double sg[5];
    blend_weights(t - ro[0], c->blend_T, sg);
    if (sg[0] == 1.0) return;
    for (int i = 0; i < 3; i++) {
        blend_column(rp, pos_order, 3, i, ro[1 + i], sg);
        blend_column(rj, 2, 3, i, ro[4 + i], sg);
    }
    blend_column(ryaw, 2, 1, 0, ro[7], sg);
}

/* y = vec(q_e), q_e = conj(xi_r) (x) xi (w_e >= 0): y, y_dot, J_h (wrt body omega), b_h (aerial.py: _att_error) */
static void att_error(const double *xi, const double *xi_r, const double *w, const double *w_r, const double *wd_r,
                      double *y, double *yd, double *Jh /* 3x3 */, double *b)
{
    double cr[4], qe[4], pw[4] = {0, w[0], w[1], w[2]}, pwr[4] = {0, w_r[0], w_r[1], w_r[2]};
    double pwdr[4] = {0, wd_r[0], wd_r[1], wd_r[2]}, t1[4], t2[4], t3[4], qed[4];
    qconj(xi_r, cr);
    qmul(cr, xi, qe);
    if (qe[0] < 0) for (int k = 0; k < 4; k++) qe[k] = -qe[k];
    qmul(qe, pw, t1);
    qmul(pwr, qe, t2);
    for (int k = 0; k < 4; k++) qed[k] = 0.5 * t1[k] - 0.5 * t2[k];
    /* 0.5 (q_e0 I + skew(q_e,v)) */
    Jh[0] = 0.5 * qe[0];   Jh[1] = 0.5 * -qe[3]; Jh[2] = 0.5 * qe[2];
    Jh[3] = 0.5 * qe[3];   Jh[4] = 0.5 * qe[0];  Jh[5] = 0.5 * -qe[1];
    Jh[6] = 0.5 * -qe[2];  Jh[7] = 0.5 * qe[1];  Jh[8] = 0.5 * qe[0];
    qmul(qed, pw, t1);
    qmul(pwdr, qe, t2);
    qmul(pwr, qed, t3);
    for (int k = 0; k < 3; k++) {
        y[k] = qe[k + 1];
        yd[k] = qed[k + 1];
        b[k] = 0.5 * t1[k + 1] - 0.5 * t2[k + 1] - 0.5 * t3[k + 1];
    }
}

/* ------------------------------------------------------------------ one loop (rd2.py: loop_law) */
typedef struct {
    const double *Minv, *H, *J, *Jd;  /* nq x nq, nq, NL x nq, NL */
    const double *JuT;                /* nq x ny (square loops: n_u = n_y) */
    const double *Jh, *bh;            /* ny x nq, ny */
    const double *Si, *qdd_i;         /* ni x nq, ni */
    int ni;
    const double *Hk;                 /* NTH x nq: column k of H_k is row k here */
    const double *Mk;                 /* NTH x nq x nq */
    const double *MinvPhi, *X;        /* nq x nq, nq x NL */
} Model;

typedef struct {
    double u[NMAX], u_f[NMAX], psi[NMAX], psi2[NMAX], theta_dot[NTH], eps[NMAX];
    double hg, G_scale, lam_a;       /* lam_a: gain of the adaptation loop (rd2.loop_law), when asked */
    double B[NMAX * NMAX];            /* psi_PID = B eps, B = -c1 R_eps^-1 K^T K; Kpsi = [k_i B, k_p B, B] */
    double Lud[NMAX * NMAX];
} Loop;

static int loop_law(const Config *c, const Model *m, const Gains *g, const double *e_I, const double *e_P,
                    const double *e_D, const double *r_dd, const double *theta, int literal, int desired,
                    int pd_update, Loop *o)
{
    const int n = NQ, ny = g->ny;
    const double ki = g->k[0], kp = g->k[1];
    double A_h[NMAX * NQ], Lam_u[NMAX * NMAX], tmp[NQ], rhs[NMAX], drift[NMAX];
    int err;
    matmul(ny, n, n, m->Jh, m->MinvPhi, A_h);                         /* J_h M^-1 Phi_lambda */
    matmul(ny, n, ny, A_h, m->JuT, Lam_u);                             /* Lambda_u (Eq 9c) */
    if ((err = inverse(ny, Lam_u, o->Lud))) return err;
    double xj[NQ], mjd[NL];
    for (int i = 0; i < NL; i++) mjd[i] = -m->Jd[i];
    matvec(n, NL, m->X, mjd, xj);
    matvec(ny, n, m->Jh, xj, drift);
    matvec(ny, n, A_h, m->H, tmp);
    for (int i = 0; i < ny; i++) rhs[i] = (r_dd[i] - m->bh[i]) - tmp[i] - drift[i];
    matvec(ny, ny, o->Lud, rhs, o->u_f);                               /* Eq 9b */
    for (int i = 0; i < ny; i++) o->eps[i] = ki * e_I[i] + kp * e_P[i] + e_D[i];   /* Eq 48 */
    double Rinv[NMAX * NMAX];
    o->G_scale = 1.0;
    if (c->c_w > 0) {
        double G[NMAX * NQ], GG[NMAX * NMAX];
        for (int i = 0; i < ny; i++)
            for (int j = 0; j < n; j++) G[i * n + j] = c->c_w * g->Grow[i] * (A_h[i * n + j] * c->W[j]);   /* Eq 50 */
        for (int i = 0; i < ny; i++)
            for (int j = 0; j < ny; j++) {
                double s = 0.0;
                for (int k = 0; k < n; k++) s += G[i * n + k] * G[j * n + k];
                GG[i * ny + j] = s;
            }
        if (c->enforce) {
            /* h c1 lambda_max(R^-1 K^T K) <= bound (spec 3.0 rule 1, at run time), exactly:
               s <= 1 / lambda_max(Dm KKh GG KKh Dm) (rd2.loop_law) */
            if (g->base_over) {
                o->G_scale = 0.0;
            } else {
                double T1[NMAX * NMAX], T2[NMAX * NMAX], S[NMAX * NMAX], tr = 0.0;
                matmul(ny, ny, ny, g->KKh, GG, T1);
                matmul(ny, ny, ny, T1, g->KKh, T2);
                matmul(ny, ny, ny, g->Dm, T2, T1);
                matmul(ny, ny, ny, T1, g->Dm, S);
                for (int i = 0; i < ny; i++) tr += S[i * ny + i];
                if (tr > 1.0) {   /* trace >= lambda_max for a PSD matrix: cheap common case */
                    double l_G = sym_max_eig(ny, S);
                    if (l_G > 1.0 + BOUND_TIE_RTOL) o->G_scale = 1.0 / l_G;   /* rd2.BOUND_TIE_RTOL */
                }
            }
        }
        for (int i = 0; i < ny * ny; i++) Rinv[i] = o->G_scale * GG[i] + g->base_Rinv[i];   /* Eq 57 */
    } else {
        memcpy(Rinv, g->base_Rinv, sizeof(double) * ny * ny);
    }
    double RKK[NMAX * NMAX];
    matmul(ny, ny, ny, Rinv, g->KK, RKK);
    for (int i = 0; i < ny * ny; i++) o->B[i] = -g->c1 * RKK[i];
    matvec(ny, ny, o->B, o->eps, o->psi);                              /* Eq 54 with the c1 of Eq 65 */
    /* accelerations of Eq 25: [J_h; S_i; J_lambda] q_ddot = [r_dd - b_h (+ psi); q_ddot_i; -Jdot q_dot] */
    double C[NQ * NQ], sol[NQ * 2];
    int row = 0;
    for (int i = 0; i < ny; i++, row++) {
        memcpy(C + row * n, m->Jh + i * n, sizeof(double) * n);
        sol[2 * row] = r_dd[i] - m->bh[i]; sol[2 * row + 1] = o->psi[i];
    }
    for (int i = 0; i < m->ni; i++, row++) {
        memcpy(C + row * n, m->Si + i * n, sizeof(double) * n);
        sol[2 * row] = m->qdd_i[i]; sol[2 * row + 1] = 0.0;
    }
    for (int i = 0; i < NL; i++, row++) {
        memcpy(C + row * n, m->J + i * n, sizeof(double) * n);
        sol[2 * row] = -m->Jd[i]; sol[2 * row + 1] = 0.0;
    }
    if (row != n) return ERR_SINGULAR;
    if ((err = lu_solve(n, C, 2, sol))) return err;
    double qdd[NQ], qref[NQ];
    for (int i = 0; i < n; i++) { qref[i] = sol[2 * i]; qdd[i] = sol[2 * i] + sol[2 * i + 1]; }
    /* F + L_1(psi_PID) = J_h M^-1 Phi (H_k - M_k q_ddot) (Eq 28) */
    double Z[NQ * NTH], FL[NMAX * NTH], mq[NQ];
    for (int k = 0; k < NTH; k++) {
        matvec(n, n, m->Mk + k * n * n, qdd, mq);
        for (int i = 0; i < n; i++) Z[i * NTH + k] = m->Hk[k * n + i] - mq[i];
    }
    matmul(ny, n, NTH, A_h, Z, FL);
    if (literal) {                                                     /* Eq 59 */
        double ft[NMAX];
        matvec(ny, NTH, FL, theta, ft);
        for (int i = 0; i < ny; i++) o->psi2[i] = o->psi[i] - ft[i];
    } else {
        memcpy(o->psi2, o->psi, sizeof(double) * ny);
    }
    double lp[NMAX];
    matvec(ny, ny, o->Lud, o->psi2, lp);
    for (int i = 0; i < ny; i++) o->u[i] = o->u_f[i] + lp[i];          /* Eq 60 */
    double eps_a[NMAX], KKe[NMAX], td[NTH];
    for (int i = 0; i < ny; i++) eps_a[i] = pd_update ? kp * e_P[i] + e_D[i] : o->eps[i];
    matvec(ny, ny, g->KK, eps_a, KKe);
    double Fr[NMAX * NTH];
    const double *Reg = FL;
    if (desired) {
        /* desired-compensation form: the regressor on the reference accelerations only */
        double Zr[NQ * NTH];
        for (int k = 0; k < NTH; k++) {
            matvec(n, n, m->Mk + k * n * n, qref, mq);
            for (int i = 0; i < n; i++) Zr[i * NTH + k] = m->Hk[k * n + i] - mq[i];
        }
        matmul(ny, n, NTH, A_h, Zr, Fr);
        Reg = Fr;
    }
    matTvec(ny, NTH, Reg, KKe, td);                                    /* Eq 61 */
    for (int k = 0; k < NTH; k++) o->theta_dot[k] = c->Gamma_inv[k] * td[k];
    o->lam_a = 0.0;
    if (c->lam_a_max > 0) {
        /* lambda_max(Gamma^-1/2 Reg^T K^T K Reg Gamma^-1/2): the adaptation loop's gain */
        double KR[NMAX * NTH], Q[NTH * NTH];
        matmul(ny, ny, NTH, g->KK, Reg, KR);
        for (int k = 0; k < NTH; k++)
            for (int l = 0; l < NTH; l++) {
                double v = 0.0;
                for (int i = 0; i < ny; i++) v += Reg[i * NTH + k] * KR[i * NTH + l];
                Q[k * NTH + l] = sqrt(c->Gamma_inv[k] * c->Gamma_inv[l]) * v;
            }
        o->lam_a = sym_max_eig(NTH, Q);
    }
    double T1[NMAX * NMAX], S[NMAX * NMAX];
    matmul(ny, ny, ny, g->KKh, Rinv, T1);
    matmul(ny, ny, ny, T1, g->KKh, S);
    o->hg = c->h * g->c1 * sym_max_eig(ny, S);
    return 0;
}

/* ------------------------------------------------------------------ helpers of the aerial law */
static double knorm(const Gains *g, const double *eps)
{   /* ||K eps|| */
    double v[NMAX], s = 0.0;
    matvec(g->ny, g->ny, g->K, eps, v);
    for (int i = 0; i < g->ny; i++) s += v[i] * v[i];
    return sqrt(s);
}

static int adapt(const Config *c, const double *th, const double *td_in, double enorm, double lam_a,
                 const double *td_pred, double *th_new)
{   /* dead zone, sigma- and e-modification toward theta_hat0, projection onto the box (aerial.py: _adapt);
     * enorm = ||K1 eps|| of the loop that drives the update; td_pred: the composite prediction term
     * (NULL otherwise; under composite no leakage) */
    double scale = 1.0, td[NTH];
    const int leak = c->adaptation != 3;
    if (c->deadzone > 0)
        scale = enorm > 0 ? (1.0 - c->deadzone / enorm > 0.0 ? 1.0 - c->deadzone / enorm : 0.0) : 0.0;
    for (int k = 0; k < NTH; k++) {
        td[k] = scale * td_in[k];
        if (leak && c->leakage_sigma > 0) td[k] = td[k] - c->leakage_sigma * (th[k] - c->theta0[k]);
        if (leak && c->leakage_e > 0) td[k] = td[k] - (c->leakage_e * enorm) * (th[k] - c->theta0[k]);  /* e-modification */
        if (c->lam_a_max > 0) td[k] = td[k] / (1.0 + lam_a / c->lam_a_max);                     /* normalized update */
        if (td_pred) td[k] = td[k] + td_pred[k];
        th_new[k] = th[k] + c->h * td[k];
    }
    if (c->adaptation == 0 || c->adaptation == 3) {
        int proj = 0;
        for (int k = 0; k < NTH; k++) {
            double v = th_new[k] < c->lo[k] ? c->lo[k] : (th_new[k] > c->hi[k] ? c->hi[k] : th_new[k]);
            if (v != th_new[k]) proj = 1;
            th_new[k] = v;
        }
        if (proj) return FLAG_PROJECTED;
    }
    return 0;
}

/* ------------------------------------------------------------------ composite adaptation (composite.py) */
static const int I_FREE[NF] = {0, 1, 2, 3, 4, 5, 12, 13, 14};

static int free_basis(const double *J, double *N)
{   /* N (NQ x NF), J N = 0, N = identity on the free rows, -J_c^-1 J_nu on the arm base (composite.free_basis) */
    double Jc[NL * NL], R[NL * NF];
    for (int i = 0; i < NL; i++) {
        for (int j = 0; j < NL; j++) Jc[i * NL + j] = J[i * NQ + 6 + j];
        for (int j = 0; j < NF; j++) R[i * NF + j] = J[i * NQ + I_FREE[j]];
    }
    int err = lu_solve(NL, Jc, NF, R);
    if (err) return err;
    memset(N, 0, sizeof(double) * NQ * NF);
    for (int j = 0; j < NF; j++) N[I_FREE[j] * NF + j] = 1.0;
    for (int i = 0; i < NL; i++)
        for (int j = 0; j < NF; j++) N[(6 + i) * NF + j] = -R[i * NF + j];
    return 0;
}

static void damping_columns(const double *qd, double *C)
{   /* N^T S_g q_dot per damping group (composite.damping_columns): NF x ND */
    memset(C, 0, sizeof(double) * NF * ND);
    for (int g = 0; g < ND; g++)
        for (int r = 3 * g; r < 3 * g + 3; r++) C[r * ND + g] = qd[I_FREE[r]];
}

static int compensate_damping(const Config *c, const double *qd, const double *cs, double *H)
{   /* adaptive friction compensation (aerial_update._compensated): the damping estimates projected
     * onto b >= 0 and shrunk by their least-squares variance (composite.damping_in_law), then
     * H[I_FREE] -= C(q_dot) b_law (composite.damping_force; one nonzero column per row) */
    const double *Q = cs + C_Q, *b = cs + C_BB;
    double tr = 0.0, A[NE * NE], E[NE * ND] = {0}, b_law[ND], C[NF * ND];
    for (int a = 0; a < NE; a++) tr += Q[a * NE + a];
    if (tr <= 0.0 || cs[C_HASBB] == 0.0) return 0;
    memcpy(A, Q, sizeof(A));
    for (int a = 0; a < NE; a++) A[a * NE + a] += c->cp_floor * tr;
    for (int g = 0; g < ND; g++) E[(NTH + g) * ND + g] = 1.0;
    int err = lu_solve(NE, A, ND, E);
    if (err) return err;
    for (int g = 0; g < ND; g++) {
        double var = (cs[C_R2] / c->cp_n_eff) * E[(NTH + g) * ND + g] * (c->cp_D_damp[g] * c->cp_D_damp[g]);
        double f = 1.0 - var / (b[g] * b[g]);
        b_law[g] = b[g] > 0.0 ? b[g] * (f > 0.0 ? f : 0.0) : 0.0;
    }
    damping_columns(qd, C);
    for (int i = 0; i < NF; i++) {
        double s = 0.0;
        for (int g = 0; g < ND; g++) s += C[i * ND + g] * b_law[g];
        H[I_FREE[i]] -= s;
    }
    return 0;
}

static int composite_term(const Config *c, const double *J, const double *M0, const double *H0, const double *Mk,
                          const double *Hk, const double *JuT, int nu, const double *qd, const double *th,
                          const double *cs, double *co, double *td_pred, double *N)
{   /* composite.filter_step then composite.prediction_update: theta_dot of the prediction term in
     * td_pred, the new filter state in co (rows without this sample's command: composite_command) */
    int err = free_basis(J, N);
    if (err) return err;
    double A0[NF * NQ], Ak[NTH * NF * NQ], h0[NF], bk[NF * NTH], C[NF * ND];
    for (int i = 0; i < NF; i++) {
        for (int j = 0; j < NQ; j++) {
            double s = 0.0;
            for (int r = 0; r < NQ; r++) s += N[r * NF + i] * M0[r * NQ + j];
            A0[i * NQ + j] = s;
            for (int k = 0; k < NTH; k++) {
                double sk = 0.0;
                for (int r = 0; r < NQ; r++) sk += N[r * NF + i] * Mk[(k * NQ + r) * NQ + j];
                Ak[(k * NF + i) * NQ + j] = sk;
            }
        }
        double s = 0.0;
        for (int r = 0; r < NQ; r++) s += N[r * NF + i] * H0[r];
        h0[i] = s;
        for (int k = 0; k < NTH; k++) {
            double sk = 0.0;
            for (int r = 0; r < NQ; r++) sk += N[r * NF + i] * Hk[k * NQ + r];
            bk[i * NTH + k] = sk;
        }
    }
    damping_columns(qd, C);
    memcpy(co, cs, sizeof(double) * C_LEN);
    double *Yf = co + C_YF, *yf = co + C_YFV;
    if (cs[C_HAS] != 0.0) {
        double dqd[NQ], tau[NQ], b_end[NF];
        for (int j = 0; j < NQ; j++) dqd[j] = (qd[j] - cs[C_QD + j]) / c->h;
        matvec(NQ, nu, JuT, cs + C_UH, tau);
        for (int j = 0; j < NQ; j++) tau[j] = H0[j] + tau[j];
        matTvec(NQ, NF, N, tau, b_end);
        for (int i = 0; i < NF; i++) {
            double Y[NE], y;
            for (int k = 0; k < NTH; k++) {
                double s = 0.0;
                for (int j = 0; j < NQ; j++) s += (0.5 * (cs[C_AK + (k * NF + i) * NQ + j] + Ak[(k * NF + i) * NQ + j])) * dqd[j];
                Y[k] = s - 0.5 * (cs[C_BK + i * NTH + k] + bk[i * NTH + k]);
            }
            for (int g = 0; g < ND; g++) Y[NTH + g] = 0.5 * (cs[C_C + i * ND + g] + C[i * ND + g]);
            double s = 0.0;
            for (int j = 0; j < NQ; j++) s += (0.5 * (cs[C_A0 + i * NQ + j] + A0[i * NQ + j])) * dqd[j];
            y = 0.5 * (cs[C_B0 + i] + b_end[i]) - s;
            for (int e = 0; e < NE; e++) Yf[i * NE + e] = Yf[i * NE + e] + c->cp_a_f * (Y[e] - Yf[i * NE + e]);
            yf[i] = yf[i] + c->cp_a_f * (y - yf[i]);
        }
    }
    co[C_HAS] = 1.0;
    memcpy(co + C_A0, A0, sizeof(A0));
    memcpy(co + C_AK, Ak, sizeof(Ak));
    memcpy(co + C_B0, h0, sizeof(h0));
    memcpy(co + C_BK, bk, sizeof(bk));
    memcpy(co + C_QD, qd, sizeof(double) * NQ);
    memcpy(co + C_C, C, sizeof(C));
    /* the least-squares prediction term (composite.prediction_update) */
    double scale[NE], B[NF * NE], ew[NF], par[NE];
    for (int k = 0; k < NTH; k++) { scale[k] = c->cp_D[k]; par[k] = th[k]; }
    for (int g = 0; g < ND; g++) { scale[NTH + g] = c->cp_D_damp[g]; par[NTH + g] = cs[C_BH + g]; }
    for (int i = 0; i < NF; i++) {
        double s = 0.0;
        for (int e = 0; e < NE; e++) {
            B[i * NE + e] = (c->cp_w_inv[i] * Yf[i * NE + e]) * scale[e];
            s += Yf[i * NE + e] * par[e];
        }
        ew[i] = c->cp_w_inv[i] * (s - yf[i]);
    }
    double wsum = cs[C_WS] + c->cp_a_m * (1.0 - cs[C_WS]);
    double *Q = co + C_Q, tr = 0.0;
    for (int a = 0; a < NE; a++)
        for (int b = 0; b < NE; b++) {
            double s = 0.0;
            for (int i = 0; i < NF; i++) s += B[i * NE + a] * B[i * NE + b];
            Q[a * NE + b] = cs[C_Q + a * NE + b] + (c->cp_a_m / wsum) * (s - cs[C_Q + a * NE + b]);
        }
    co[C_WS] = wsum;
    double e2 = 0.0;
    for (int i = 0; i < NF; i++) e2 += ew[i] * ew[i];
    co[C_R2] = cs[C_R2] + (c->cp_a_m / wsum) * (e2 / NF - cs[C_R2]);
    for (int g = 0; g < ND; g++) {   /* b_bar, the mean of b_hat over the memory (composite.prediction_update) */
        double bp = cs[C_BH + g] > 0.0 ? cs[C_BH + g] : 0.0;   /* projected onto b >= 0 */
        double bb = cs[C_HASBB] != 0.0 ? cs[C_BB + g] : bp;
        co[C_BB + g] = bb + (c->cp_a_m / wsum) * (bp - bb);
    }
    co[C_HASBB] = 1.0;
    for (int a = 0; a < NE; a++) tr += Q[a * NE + a];
    for (int k = 0; k < NTH; k++) td_pred[k] = 0.0;
    if (tr <= 0.0) return 0;
    double A[NE * NE], rhs[NE];
    memcpy(A, Q, sizeof(A));
    for (int a = 0; a < NE; a++) A[a * NE + a] += c->cp_floor * tr;
    matTvec(NF, NE, B, ew, rhs);
    if ((err = lu_solve(NE, A, 1, rhs))) return err;
    for (int e = 0; e < NE; e++) rhs[e] = -c->cp_gain * scale[e] * rhs[e];
    for (int k = 0; k < NTH; k++) td_pred[k] = rhs[k];
    for (int g = 0; g < ND; g++) co[C_BH + g] = cs[C_BH + g] + c->h * rhs[NTH + g];
    return 0;
}

static void composite_command(const double *N, const double *JuT, int nu, const double *u, double *co)
{   /* hold this sample's command over the next period (composite.with_command) */
    double tau[NQ], add[NF];
    matvec(NQ, nu, JuT, u, tau);
    matTvec(NQ, NF, N, tau, add);
    for (int i = 0; i < NF; i++) co[C_B0 + i] = co[C_B0 + i] + add[i];
    memset(co + C_UH, 0, 9 * sizeof(double));
    memcpy(co + C_UH, u, nu * sizeof(double));
}

/* rotor thrusts within [lo, hi] keeping the body torques when possible (aerial.py: desaturate) */
static int desaturate(double *u, double lo, double hi)
{
    int nsat = 0;
    for (int i = 0; i < 4; i++) if (u[i] < lo || u[i] > hi) nsat++;
    if (!nsat) return 0;
    double cm = (u[0] + u[1] + u[2] + u[3]) / 4.0, d[4];
    for (int i = 0; i < 4; i++) d[i] = u[i] - cm;
    double dmax = d[0], dmin = d[0];
    for (int i = 1; i < 4; i++) { if (d[i] > dmax) dmax = d[i]; if (d[i] < dmin) dmin = d[i]; }
    double span = dmax - dmin, band = hi - lo;
    if (span > band) {
        for (int i = 0; i < 4; i++) d[i] = d[i] * (band / span);
        dmax = d[0]; dmin = d[0];
        for (int i = 1; i < 4; i++) { if (d[i] > dmax) dmax = d[i]; if (d[i] < dmin) dmin = d[i]; }
    }
    double cc = lo - dmin > cm ? lo - dmin : cm;
    if (hi - dmax < cc) cc = hi - dmax;
    for (int i = 0; i < 4; i++) {
        double v = cc + d[i];
        u[i] = v < lo ? lo : (v > hi ? hi : v);
    }
    return nsat;
}

static void model_at(const Config *c, const double *M0, const double *H0, const double *Mk, const double *Hk,
                     const double *th, double *M, double *H)
{   /* certainty equivalence: M0 + sum theta_k M_k, H0 + H_k theta (the literal form keeps the nominal) */
    memcpy(M, M0, sizeof(double) * NQ * NQ);
    memcpy(H, H0, sizeof(double) * NQ);
    if (c->adaptation == 1) return;
    /* the Python law computes (theta @ Mk.reshape(4, -1)): the sum over k in order, starting at 0 */
    for (int i = 0; i < NQ * NQ; i++) {
        double s = 0.0;
        for (int k = 0; k < NTH; k++) s += th[k] * Mk[k * NQ * NQ + i];
        M[i] = M0[i] + s;
    }
    for (int i = 0; i < NQ; i++) {
        double s = 0.0;
        for (int k = 0; k < NTH; k++) s += Hk[k * NQ + i] * th[k];
        H[i] = H0[i] + s;
    }
}

static int constrained_inverse(const double *Minv, const double *J, double *MinvPhi, double *X)
{   /* M^-1 Phi_lambda (Eq 6) and X = M^-1 J^T Lambda_lambda^-1 (Eq 5) */
    double MJ[NQ * NL], Lam[NL * NL], XT[NL * NQ];
    for (int i = 0; i < NQ; i++)
        for (int j = 0; j < NL; j++) {
            double s = 0.0;
            for (int k = 0; k < NQ; k++) s += Minv[i * NQ + k] * J[j * NQ + k];
            MJ[i * NL + j] = s;
        }
    matmul(NL, NQ, NL, J, MJ, Lam);
    for (int i = 0; i < NL; i++)
        for (int j = 0; j < NQ; j++) XT[i * NQ + j] = MJ[j * NL + i];
    int err = lu_solve(NL, Lam, NQ, XT);
    if (err) return err;
    for (int i = 0; i < NQ; i++)
        for (int j = 0; j < NL; j++) X[i * NL + j] = XT[j * NQ + i];
    for (int i = 0; i < NQ; i++)
        for (int j = 0; j < NQ; j++) {
            double s = 0.0;
            for (int k = 0; k < NL; k++) s += X[i * NL + k] * MJ[j * NL + k];
            MinvPhi[i * NQ + j] = Minv[i * NQ + j] - s;
        }
    return 0;
}

/* ------------------------------------------------------------------ the multi-loop law (aerial.py: _step_ua) */
/* joint torques clipped to [-tau_max, tau_max] per joint (aerial.py: clamp_joint_torques); the number clipped */
static int clamp_joint_torques(double *u_tau, double tau_max)
{
    int n = 0;
    if (tau_max <= 0) return 0;
    for (int i = 0; i < 3; i++) {
        if (u_tau[i] > tau_max) { u_tau[i] = tau_max; n++; }
        else if (u_tau[i] < -tau_max) { u_tau[i] = -tau_max; n++; }
    }
    return n;
}

static int step_ua(const Config *c, double t, const double *x, const double *M0, const double *H0,
                   const double *Minv, const double *H,
                   const double *J, const double *Jd, const double *Mk, const double *Hk,
                   const double *MinvPhi, const double *X, const double *st, double *so, double *u, double *tel)
{
    const double *q = x, *qd = x + NQ, *xi1 = x + 30;
    const double *th = st + S_TH;
    const double g = c->gravity;
    const int literal = c->adaptation == 1;
    int err;
    double rp[15], rj[9], ryaw[3], ro[8];
    references(c, t, x, st, 4, rp, rj, ryaw, ro);
    /* ---------------- outer loop: y1 = [rho1, delta], u1 = [u_vf, u_tau] */
    static const double zero[NQ] = {0};
    double J1[6 * NQ] = {0}, JuT1[NQ * 6] = {0}, S1[3 * NQ] = {0};
    for (int i = 0; i < 3; i++) {
        J1[i * NQ + i] = 1.0; J1[(3 + i) * NQ + 12 + i] = 1.0;
        JuT1[i * 6 + i] = 1.0; JuT1[(12 + i) * 6 + 3 + i] = 1.0;
        S1[i * NQ + 3 + i] = 1.0;
    }
    Model m1 = {Minv, H, J, Jd, JuT1, J1, zero, S1, st + S_WD, 3, Hk, Mk, MinvPhi, X};
    double eP1[6], eD1[6], rdd1[6];
    for (int i = 0; i < 3; i++) {
        eP1[i] = q[i] - rp[i];           eP1[3 + i] = q[12 + i] - rj[i];
        eD1[i] = qd[i] - rp[3 + i];      eD1[3 + i] = qd[12 + i] - rj[3 + i];
        rdd1[i] = rp[6 + i];             rdd1[3 + i] = rj[6 + i];
    }
    Loop r1;
    if ((err = loop_law(c, &m1, &c->g1, st + S_EI1, eP1, eD1, rdd1, th, literal, c->desired_regressor, c->pd_update, &r1)))
        return err;
    /* ---------------- attitude reference from Eq 70's thrust direction (docs/controller.md) */
    double mhat = c->m_nominal + th[0] + th[1] + th[2];
    double fz_min = c->min_lift_fraction * mhat * g;
    double f_raw[3], f_cmd[3];
    for (int i = 0; i < 3; i++) f_raw[i] = mhat * (rp[6 + i] + r1.psi2[i] + (i == 2 ? g : 0.0));
    limit_tilt(f_raw, c->max_tilt, fz_min, f_cmd);
    int tilt_limited = 0;
    for (int i = 0; i < 3; i++) if (fabs(f_cmd[i] - f_raw[i]) > 1e-12) tilt_limited = 1;
    /* analytic derivatives: e1_dot along the ideal loop with the measured attitude's acceleration */
    double e1[18], de[18], dde[18], psi_d[6], psi_dd[6];
    for (int i = 0; i < 6; i++) { e1[i] = st[S_EI1 + i]; e1[6 + i] = eP1[i]; e1[12 + i] = eD1[i]; }
    /* Kpsi e = k_i B e_I + k_p B e_P + B e_D */
    const double ki = c->g1.k[0], kp = c->g1.k[1];
#define KPSI(vec, out) do { double a_[6], b_[6], d_[6]; \
        matvec(6, 6, r1.B, (vec), a_); matvec(6, 6, r1.B, (vec) + 6, b_); matvec(6, 6, r1.B, (vec) + 12, d_); \
        for (int i_ = 0; i_ < 6; i_++) (out)[i_] = (ki * a_[i_] + kp * b_[i_]) + d_[i_]; } while (0)
    double psi_e[6];
    KPSI(e1, psi_e);
    for (int i = 0; i < 6; i++) { de[i] = e1[6 + i]; de[6 + i] = e1[12 + i]; de[12 + i] = psi_e[i]; }
    double T_prev = st[S_HASUP] != 0.0 ? (st[S_UP] + st[S_UP + 1] + st[S_UP + 2] + st[S_UP + 3]) : mhat * g;
    double R1[9];
    to_matrix(xi1, R1);
    for (int i = 0; i < 3; i++) de[12 + i] = (R1[3 * i + 2] * T_prev / mhat - (i == 2 ? g : 0.0)) - rp[6 + i];
    KPSI(de, psi_d);
    for (int i = 0; i < 6; i++) { dde[i] = de[6 + i]; dde[6 + i] = de[12 + i]; dde[12 + i] = psi_d[i]; }
    KPSI(dde, psi_dd);
#undef KPSI
    double fd[3], fdd[3], xi_r[4], w_r[3], wd_r[3];
    for (int i = 0; i < 3; i++) { fd[i] = mhat * (rp[9 + i] + psi_d[i]); fdd[i] = mhat * (rp[12 + i] + psi_dd[i]); }
    analytic_attitude_reference(c, f_raw, fd, fdd, ryaw, fz_min, xi_r, w_r, wd_r);
    /* ---------------- inner loop: y2 = [z, delta, xi_err], u2 = [u_f, u_tau] */
    double ya[3], yda[3], Ja[9], ba[3];
    att_error(xi1, xi_r, qd + 3, w_r, wd_r, ya, yda, Ja, ba);
    double J2[7 * NQ] = {0}, b2[7] = {0}, JuT2[NQ * 7] = {0}, S2[2 * NQ] = {0};
    J2[2] = 1.0;
    for (int i = 0; i < 3; i++) {
        J2[(1 + i) * NQ + 12 + i] = 1.0;
        for (int j = 0; j < 3; j++) J2[(4 + i) * NQ + 3 + j] = Ja[3 * i + j];
        b2[4 + i] = ba[i];
    }
    /* Eq 70: the x/y accelerations from the thrust direction and the outer loop's z acceleration */
    double rho_dd_z = rp[8] + r1.psi2[2];
    double fz = fabs(f_cmd[2]) > 1e-6 ? f_cmd[2] : 1e-6;
    double qdd_i2[2] = {(rho_dd_z + g) * f_cmd[0] / fz, (rho_dd_z + g) * f_cmd[1] / fz};
    /* J_u^T (Eq 66, 68; dynamics.aerial_manipulator.input_jacobian_T) */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 4; j++) {
            double s = 0.0;
            for (int k = 0; k < 3; k++) s += R1[3 * i + k] * c->B[(3 + k) * 4 + j];
            JuT2[i * 7 + j] = s;
            JuT2[(3 + i) * 7 + j] = c->B[i * 4 + j];
        }
    for (int i = 0; i < 3; i++) JuT2[(12 + i) * 7 + 4 + i] = 1.0;
    S2[0] = 1.0; S2[NQ + 1] = 1.0;
    Model m2 = {Minv, H, J, Jd, JuT2, J2, b2, S2, qdd_i2, 2, Hk, Mk, MinvPhi, X};
    double eP2[7], eD2[7], rdd2[7] = {0};
    eP2[0] = q[2] - rp[2]; eD2[0] = qd[2] - rp[5]; rdd2[0] = rp[8];
    for (int i = 0; i < 3; i++) {
        eP2[1 + i] = q[12 + i] - rj[i]; eD2[1 + i] = qd[12 + i] - rj[3 + i]; rdd2[1 + i] = rj[6 + i];
        eP2[4 + i] = ya[i]; eD2[4 + i] = yda[i];
    }
    Loop r2;
    if ((err = loop_law(c, &m2, &c->g2, st + S_EI2, eP2, eD2, rdd2, th, literal, 0, 0, &r2)))
        return err;
    memcpy(u, r2.u, 7 * sizeof(double));
    if (c->law == 2) {
        /* model-based PD of Eq 10: K_P = c1 R^-1 K^T K k_p, K_D = c1 R^-1 K^T K (aerial.py: _pd) */
        double RK[49], e[7], psi[7], lp[7];
        matmul(7, 7, 7, c->g2.base_Rinv, c->g2.KK, RK);
        for (int i = 0; i < 7; i++) e[i] = c->g2.k[1] * eP2[i] + eD2[i];
        for (int i = 0; i < 49; i++) RK[i] = -c->g2.c1 * RK[i];
        matvec(7, 7, RK, e, psi);
        matvec(7, 7, r2.Lud, psi, lp);
        for (int i = 0; i < 7; i++) u[i] = r2.u_f[i] + lp[i];
    }
    int nsat = desaturate(u, c->thrust_min, c->thrust_max);
    int nclamp = clamp_joint_torques(u + 4, c->tau_max);
    double enorm = knorm(&c->g1, r1.eps);   /* ||K1 eps||: the update (dead zone, e-modification) and telemetry */
    int flags = (nsat ? FLAG_SATURATED : 0) | (nclamp ? FLAG_TORQUE_LIMITED : 0);
    /* ---------------- integrals and parameter update (outer loop only), frozen while an actuator is at its limit */
    memcpy(so, st, S_LEN * sizeof(double));
    double td_pred[NTH], Nb[NQ * NF];
    const double *tdp = NULL;
    if (c->adaptation == 3) {
        if ((err = composite_term(c, J, M0, H0, Mk, Hk, JuT2, 7, qd, th, st + S_CP, so + S_CP, td_pred, Nb))) return err;
        composite_command(Nb, JuT2, 7, u, so + S_CP);
        tdp = td_pred;
    }
    if (tilt_limited) flags |= FLAG_TILT_LIMITED;
    int at_limit = nsat || nclamp || tilt_limited;
    if (!at_limit && c->law != 2) {
        for (int i = 0; i < 6; i++) so[S_EI1 + i] = st[S_EI1 + i] + c->h * eP1[i];
        for (int i = 0; i < 7; i++) so[S_EI2 + i] = st[S_EI2 + i] + c->h * eP2[i];
        if (c->adaptation != 2) flags |= adapt(c, th, r1.theta_dot, enorm, r1.lam_a, tdp, so + S_TH);
    } else if (at_limit) {
        flags |= FLAG_FROZEN;
        if (tdp && c->law != 2) {   /* the tracking term frozen, the prediction term not (aerial.py) */
            static const double z[NTH] = {0};
            flags |= adapt(c, th, z, enorm, r1.lam_a, tdp, so + S_TH);
        }
    }
    double hg = r1.hg > r2.hg ? r1.hg : r2.hg;
    if ((r1.G_scale < r2.G_scale ? r1.G_scale : r2.G_scale) < 1.0) flags |= FLAG_G_SCALED;
    if (hg > 1.0) flags |= FLAG_BOUND_EXCEEDED;
    memcpy(so + S_WD, wd_r, 3 * sizeof(double));
    memcpy(so + S_UP, u, 7 * sizeof(double));
    so[S_HASUP] = 1.0;
    if (c->blend_T > 0) { memcpy(so + S_RO, ro, 8 * sizeof(double)); so[S_HASRO] = 1.0; }
    /* telemetry */
    for (int i = 0; i < 3; i++) { tel[i] = eP1[i]; tel[3 + i] = eP1[3 + i]; tel[6 + i] = 2 * ya[i]; }
    memcpy(tel + 9, so + S_TH, NTH * sizeof(double));
    tel[13] = c->s_W; tel[14] = hg; tel[15] = flags;
    memcpy(tel + 16, xi_r, 4 * sizeof(double));
    memcpy(tel + 20, r1.u, 3 * sizeof(double));
    tel[23] = enorm;
    return 0;
}

/* ------------------------------------------------------------------ fully actuated (aerial.py: _step_fa) */
static int step_fa(const Config *c, double t, const double *x, const double *M0, const double *H0,
                   const double *Minv, const double *H,
                   const double *J, const double *Jd, const double *Mk, const double *Hk,
                   const double *MinvPhi, const double *X, const double *st, double *so, double *u, double *tel)
{
    const double *q = x, *qd = x + NQ;
    const double *th = st + S_TH;
    int err;
    double rp[15], rj[9], ryaw[3], ro[8];
    references(c, t, x, st, 2, rp, rj, ryaw, ro);
    double xi_r[4] = {cos(0.5 * ryaw[0]), 0.0, 0.0, sin(0.5 * ryaw[0])};   /* roll = pitch = 0, the yaw reference */
    double w_r[3] = {0.0, 0.0, ryaw[1]}, wd_r[3] = {0.0, 0.0, ryaw[2]};
    double ya[3], yda[3], Ja[9], ba[3];
    att_error(x + 30, xi_r, qd + 3, w_r, wd_r, ya, yda, Ja, ba);
    double Jh[9 * NQ] = {0}, bh[9] = {0}, JuT[NQ * 9] = {0};
    for (int i = 0; i < 3; i++) {
        Jh[i * NQ + i] = 1.0;
        for (int j = 0; j < 3; j++) Jh[(3 + i) * NQ + 3 + j] = Ja[3 * i + j];
        Jh[(6 + i) * NQ + 12 + i] = 1.0;
        bh[3 + i] = ba[i];
        JuT[i * 9 + i] = 1.0; JuT[(3 + i) * 9 + 3 + i] = 1.0; JuT[(12 + i) * 9 + 6 + i] = 1.0;
    }
    Model m = {Minv, H, J, Jd, JuT, Jh, bh, NULL, NULL, 0, Hk, Mk, MinvPhi, X};
    double eP[9], eD[9], rdd[9];
    for (int i = 0; i < 3; i++) {
        eP[i] = q[i] - rp[i];          eD[i] = qd[i] - rp[3 + i];        rdd[i] = rp[6 + i];
        eP[3 + i] = ya[i];             eD[3 + i] = yda[i];               rdd[3 + i] = 0.0;
        eP[6 + i] = q[12 + i] - rj[i]; eD[6 + i] = qd[12 + i] - rj[3 + i]; rdd[6 + i] = rj[6 + i];
    }
    Loop r;
    if ((err = loop_law(c, &m, &c->g1, st + S_EI1, eP, eD, rdd, th, c->adaptation == 1, c->desired_regressor,
                        c->pd_update, &r)))
        return err;
    memcpy(so, st, S_LEN * sizeof(double));
    memcpy(u, r.u, 9 * sizeof(double));
    int nclamp = clamp_joint_torques(u + 6, c->tau_max);
    int flags = nclamp ? (FLAG_TORQUE_LIMITED | FLAG_FROZEN) : 0;
    double enorm = knorm(&c->g1, r.eps);
    double td_pred[NTH], Nb[NQ * NF];
    const double *tdp = NULL;
    if (c->adaptation == 3) {
        if ((err = composite_term(c, J, M0, H0, Mk, Hk, JuT, 9, qd, th, st + S_CP, so + S_CP, td_pred, Nb))) return err;
        composite_command(Nb, JuT, 9, u, so + S_CP);
        tdp = td_pred;
    }
    if (c->adaptation != 2) {
        static const double z[NTH] = {0};   /* clamped: the tracking term frozen, the prediction term not (aerial.py) */
        if (!nclamp) flags |= adapt(c, th, r.theta_dot, enorm, r.lam_a, tdp, so + S_TH);
        else if (tdp) flags |= adapt(c, th, z, enorm, r.lam_a, tdp, so + S_TH);
    }
    if (r.hg > 1.0) flags |= FLAG_BOUND_EXCEEDED;
    if (!nclamp) for (int i = 0; i < 9; i++) so[S_EI1 + i] = st[S_EI1 + i] + c->h * eP[i];
    if (c->blend_T > 0) { memcpy(so + S_RO, ro, 8 * sizeof(double)); so[S_HASRO] = 1.0; }
    for (int i = 0; i < 3; i++) { tel[i] = eP[i]; tel[3 + i] = eP[6 + i]; tel[6 + i] = 2 * ya[i]; }
    memcpy(tel + 9, so + S_TH, NTH * sizeof(double));
    tel[13] = c->s_W; tel[14] = r.hg; tel[15] = flags;
    memcpy(tel + 16, xi_r, 4 * sizeof(double));
    memcpy(tel + 20, r.u, 3 * sizeof(double));
    tel[23] = enorm;
    return 0;
}

/* One control sample. M0 .. Hk are the dynamics kernels' element terms at x (ElementTerms):
 * M0 (nq x nq), H0 (nq), J (NL x nq), Jd (NL), Mk (NTH x nq x nq), Hk rows (NTH x nq).
 * Returns 0, ERR_NOT_PD (the model's mass matrix at theta_hat is not positive definite) or
 * ERR_SINGULAR (a singular matrix in the law). */
int rd2_step(const Config *c, double t, const double *x, const double *M0, const double *H0, const double *J,
             const double *Jd, const double *Mk, const double *Hk, const double *st, double *so, double *u,
             double *tel)
{
    double M[NQ * NQ], H[NQ], Minv[NQ * NQ], MinvPhi[NQ * NQ], X[NQ * NL];
    int err;
    model_at(c, M0, H0, Mk, Hk, st + S_TH, M, H);
    if (c->adaptation == 3 && c->cp_damp_law && (err = compensate_damping(c, x + NQ, st + S_CP, H))) return err;
    if ((err = inv_spd(NQ, M, Minv))) return err;
    if ((err = constrained_inverse(Minv, J, MinvPhi, X))) return err;
    if (c->variant == 0) return step_ua(c, t, x, M0, H0, Minv, H, J, Jd, Mk, Hk, MinvPhi, X, st, so, u, tel);
    return step_fa(c, t, x, M0, H0, Minv, H, J, Jd, Mk, Hk, MinvPhi, X, st, so, u, tel);
}
