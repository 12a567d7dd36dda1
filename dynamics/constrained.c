/*
 * Constrained dynamics and integration of the modular dynamics library (kernels.h; the model
 * terms M, H, J, Jdot q_dot, r come from am_terms in kernels.c).
 *
 * The constrained dynamics solve (Eq 5-6)
 *     M q_ddot = H + Q + J_lambda^T lambda,
 *     J_lambda q_ddot = -Jdot_lambda q_dot - 2 alpha J_lambda q_dot - beta^2 r_lambda
 * (the Baumgarte terms stand for r_lambda_ddot), with M block diagonal (Eq 3).
 * Integration: classical RK4, then unit quaternions and a coordinate projection onto the
 * constraint manifold (position and velocity, M-weighted), see docs/dynamics.md.
 */
#include <math.h>
#include <string.h>

#include "kernels.h"
#include "spatial.h"

/* Cholesky of the n x n symmetric matrix A (leading dimension ld) in place; returns 0 if not PD. */
static int chol(double *A, int n, int ld) {
    for (int j = 0; j < n; j++) {
        double d = A[j * ld + j];
        for (int k = 0; k < j; k++) d -= A[j * ld + k] * A[j * ld + k];
        if (!(d > 0)) return 0;
        d = sqrt(d);
        A[j * ld + j] = d;
        for (int i = j + 1; i < n; i++) {
            double s = A[i * ld + j];
            for (int k = 0; k < j; k++) s -= A[i * ld + k] * A[j * ld + k];
            A[i * ld + j] = s / d;
        }
    }
    return 1;
}
static void chol_solve(const double *L, int n, int ld, double *b) {
    for (int i = 0; i < n; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++) s -= L[i * ld + k] * b[k];
        b[i] = s / L[i * ld + i];
    }
    for (int i = n - 1; i >= 0; i--) {
        double s = b[i];
        for (int k = i + 1; k < n; k++) s -= L[k * ld + i] * b[k];
        b[i] = s / L[i * ld + i];
    }
}

/* Generalised external force Q (nq) of the loads at state x. */
static void gen_forces(const Assembly *A, const Loads *L, const double *x, double *Q) {
    int nq = A->nq;
    for (int i = 0; i < nq; i++) Q[i] = L->gen_force[i] - L->damping[i] * x[nq + i];
    for (int m = 0; m < A->nmod; m++) {
        if (!A->mod[m].floating) continue;
        double R[9], p[3], fw[3];
        base_pose(A, m, x, R, p, 0);
        m3v(R, L->base_wrench_body[m] + 3, fw);
        int o = A->qoff[m];
        for (int k = 0; k < 3; k++) {
            Q[o + k] += fw[k] + L->base_force_world[m][k];
            Q[o + 3 + k] += L->base_wrench_body[m][k];
        }
    }
}

void am_gen_forces(const Assembly *A, const Loads *L, const double *x, double *Q) { gen_forces(A, L, x, Q); }

/* Cholesky factor of each module's block of M (in place, block diagonal, Eq 3). */
static int factor_blocks(const Assembly *A, double *M) {
    for (int m = 0; m < A->nmod; m++) {
        int o = A->qoff[m];
        if (!chol(M + o * A->nq + o, A->nv[m], A->nq)) return 0;
    }
    return 1;
}
static void solve_blocks(const Assembly *A, const double *L, double *b) {
    for (int m = 0; m < A->nmod; m++) {
        int o = A->qoff[m];
        chol_solve(L + o * A->nq + o, A->nv[m], A->nq, b + o);
    }
}

static void fwd_blocks(const Assembly *A, const double *L, double *b) {
    int ld = A->nq;
    for (int m = 0; m < A->nmod; m++) {
        int o = A->qoff[m], n = A->nv[m];
        const double *Lm = L + o * ld + o;
        double *bm = b + o;
        for (int i = 0; i < n; i++) {
            double s = bm[i];
            for (int k = 0; k < i; k++) s -= Lm[i * ld + k] * bm[k];
            bm[i] = s / Lm[i * ld + i];
        }
    }
}
static void bwd_blocks(const Assembly *A, const double *L, double *b) {
    int ld = A->nq;
    for (int m = 0; m < A->nmod; m++) {
        int o = A->qoff[m], n = A->nv[m];
        const double *Lm = L + o * ld + o;
        double *bm = b + o;
        for (int i = n - 1; i >= 0; i--) {
            double s = bm[i];
            for (int k = i + 1; k < n; k++) s -= Lm[k * ld + i] * bm[k];
            bm[i] = s / Lm[i * ld + i];
        }
    }
}

/*
 * Constrained accelerations (Eq 5-6): q_ddot (nq) and lambda (nlam) at state x under loads L.
 * With M = L L^T (block diagonal): Z = L^-1 J^T, Lambda_lambda = Z^T Z, u = L^-1 (H + Q),
 * lambda = Lambda^-1 (b - Z^T u), q_ddot = L^-T (u + Z lambda), where
 * b = -Jdot q_dot - 2 alpha J q_dot - beta^2 r (the Baumgarte form of r_lambda_ddot).
 * Returns 0 if M or Lambda_lambda is not positive definite.
 */
int am_accel(const Assembly *A, const Loads *Ld, const double *x, double *qdd, double *lam) {
    int nq = A->nq, nl = A->nlam;
    double M[MQ * MQ], H[MQ], J[ML * MQ], Jd[ML], r[ML], Q[MQ];
    am_terms(A, x, M, H, J, Jd, r);
    gen_forces(A, Ld, x, Q);
    if (!factor_blocks(A, M)) return 0;
    for (int i = 0; i < nq; i++) qdd[i] = H[i] + Q[i];
    fwd_blocks(A, M, qdd); /* u */
    if (nl > 0) {
        double Z[ML][MQ], Lam[ML * ML], rhs[ML];
        for (int c = 0; c < nl; c++) {
            memcpy(Z[c], J + c * nq, sizeof(double) * nq);
            fwd_blocks(A, M, Z[c]);
        }
        const double *qd = x + nq;
        for (int i = 0; i < nl; i++) {
            double Jqd = 0, Zu = 0;
            for (int k = 0; k < nq; k++) { Jqd += J[i * nq + k] * qd[k]; Zu += Z[i][k] * qdd[k]; }
            rhs[i] = -Jd[i] - 2 * A->alpha * Jqd - A->beta * A->beta * r[i] - Zu;
            for (int j = 0; j <= i; j++) {
                double s = 0;
                for (int k = 0; k < nq; k++) s += Z[i][k] * Z[j][k];
                Lam[i * ML + j] = Lam[j * ML + i] = s;
            }
        }
        if (!chol(Lam, nl, ML)) return 0;
        chol_solve(Lam, nl, ML, rhs);
        for (int c = 0; c < nl; c++)
            for (int k = 0; k < nq; k++) qdd[k] += Z[c][k] * rhs[c];
        if (lam) memcpy(lam, rhs, sizeof(double) * nl);
    }
    bwd_blocks(A, M, qdd);
    return 1;
}

/* State derivative x_dot (Eq 6 with Eq 2 / 67 for the quaternions). */
int am_deriv(const Assembly *A, const Loads *L, const double *x, double *xd, double *lam) {
    int nq = A->nq;
    memcpy(xd, x + nq, sizeof(double) * nq);
    if (!am_accel(A, L, x, xd + nq, lam)) return 0;
    quat_rates(A, x, xd);
    return 1;
}

/*
 * Coordinate projection onto the constraint manifold (one Gauss-Newton step, M-weighted):
 * dq = -M^-1 J^T Lambda^-1 r applied to positions (rotations as small body-frame rotations of the
 * quaternions), then q_dot -= M^-1 J^T Lambda^-1 J q_dot.
 */
static int project(const Assembly *A, double *x) {
    int nq = A->nq, nl = A->nlam;
    if (nl == 0) return 1;
    double M[MQ * MQ], J[ML * MQ], r[ML];
    am_terms(A, x, M, 0, J, 0, r);
    if (!factor_blocks(A, M)) return 0;
    double Y[ML][MQ], Lam[ML * ML];
    for (int c = 0; c < nl; c++) {
        memcpy(Y[c], J + c * nq, sizeof(double) * nq);
        solve_blocks(A, M, Y[c]);
    }
    for (int i = 0; i < nl; i++)
        for (int j = 0; j < nl; j++) {
            double s = 0;
            for (int k = 0; k < nq; k++) s += J[i * nq + k] * Y[j][k];
            Lam[i * ML + j] = s;
        }
    if (!chol(Lam, nl, ML)) return 0;
    double y[ML], dq[MQ];
    memcpy(y, r, sizeof(double) * nl);
    chol_solve(Lam, nl, ML, y);
    for (int k = 0; k < nq; k++) {
        double s = 0;
        for (int c = 0; c < nl; c++) s += Y[c][k] * y[c];
        dq[k] = -s;
    }
    for (int m = 0; m < A->nmod; m++) {
        int o = A->qoff[m];
        int s = 0;
        if (A->mod[m].floating) {
            for (int k = 0; k < 3; k++) x[o + k] += dq[o + k];
            double *xi = x + 2 * nq + A->xioff[m];
            double dp[4] = {1.0, 0.5 * dq[o + 3], 0.5 * dq[o + 4], 0.5 * dq[o + 5]}, n[4];
            qmul(xi, dp, n);
            double nn = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2] + n[3] * n[3]);
            for (int k = 0; k < 4; k++) xi[k] = n[k] / nn;
            s = 6;
        }
        for (int k = s; k < A->nv[m]; k++) x[o + k] += dq[o + k];
    }
    /* velocity projection at the corrected position */
    am_terms(A, x, M, 0, J, 0, 0);
    if (!factor_blocks(A, M)) return 0;
    for (int c = 0; c < nl; c++) {
        memcpy(Y[c], J + c * nq, sizeof(double) * nq);
        solve_blocks(A, M, Y[c]);
    }
    for (int i = 0; i < nl; i++) {
        double s = 0;
        for (int k = 0; k < nq; k++) s += J[i * nq + k] * x[nq + k];
        y[i] = s;
        for (int j = 0; j < nl; j++) {
            double t = 0;
            for (int k = 0; k < nq; k++) t += J[i * nq + k] * Y[j][k];
            Lam[i * ML + j] = t;
        }
    }
    if (!chol(Lam, nl, ML)) return 0;
    chol_solve(Lam, nl, ML, y);
    for (int k = 0; k < nq; k++) {
        double s = 0;
        for (int c = 0; c < nl; c++) s += Y[c][k] * y[c];
        x[nq + k] -= s;
    }
    return 1;
}

static void normalise_quats(const Assembly *A, double *x) {
    for (int m = 0; m < A->nmod; m++) {
        if (!A->mod[m].floating) continue;
        double *xi = x + 2 * A->nq + A->xioff[m];
        double n = sqrt(xi[0] * xi[0] + xi[1] * xi[1] + xi[2] * xi[2] + xi[3] * xi[3]);
        for (int k = 0; k < 4; k++) xi[k] /= n;
    }
}

/*
 * Advance x by nsub RK4 steps of size h under constant loads L (zero-order hold).
 * lam (nlam, may be NULL) receives the constraint force at the final state.
 * Returns 1 on success, 0 on a singular system or a non-finite state (x then holds the last good state).
 */
int am_step(const Assembly *A, const Loads *L, double *x, double h, int nsub, double *lam) {
    if (!am_rk4(A, L, x, h, nsub, am_deriv)) return 0;
    if (lam) {
        double xd[2 * MQ + 4 * MM];
        if (!am_deriv(A, L, x, xd, lam)) return 0;
    }
    return 1;
}

/* nsub classical RK4 steps of x_dot = f(x) (unit quaternions after each, projection after the last
 * if A->project). Returns 0 on a failed evaluation or a non-finite state (x: the last good state). */
int am_rk4(const Assembly *A, const Loads *L, double *x, double h, int nsub, am_deriv_fn f) {
    int n = 2 * A->nq + A->nxi;
    double k1[2 * MQ + 4 * MM], k2[2 * MQ + 4 * MM], k3[2 * MQ + 4 * MM], k4[2 * MQ + 4 * MM], xt[2 * MQ + 4 * MM], x0[2 * MQ + 4 * MM];
    for (int s = 0; s < nsub; s++) {
        memcpy(x0, x, sizeof(double) * n);
        if (!f(A, L, x, k1, 0)) return 0;
        for (int i = 0; i < n; i++) xt[i] = x[i] + 0.5 * h * k1[i];
        if (!f(A, L, xt, k2, 0)) return 0;
        for (int i = 0; i < n; i++) xt[i] = x[i] + 0.5 * h * k2[i];
        if (!f(A, L, xt, k3, 0)) return 0;
        for (int i = 0; i < n; i++) xt[i] = x[i] + h * k3[i];
        if (!f(A, L, xt, k4, 0)) return 0;
        for (int i = 0; i < n; i++) xt[i] = x[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
        normalise_quats(A, xt);
        if (A->project && s == nsub - 1 && !project(A, xt)) return 0;
        for (int i = 0; i < n; i++)
            if (!isfinite(xt[i])) { memcpy(x, x0, sizeof(double) * n); return 0; }
        memcpy(x, xt, sizeof(double) * n);
    }
    return 1;
}
