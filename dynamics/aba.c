/*
 * Articulated-body algorithm (Featherstone, "Rigid Body Dynamics Algorithms", 2008, Table 7.1,
 * with the floating base of Sec. 9.4) for one floating-base tree with revolute joints: the forward
 * dynamics of the fast path (reduced.c) in O(n), without forming the mass matrix.
 *
 * Body coordinates, spatial vectors [angular; linear]. Gravity enters as a fictitious base
 * acceleration (a'_i = a_i - a_g,i, as in the RNEA of kernels.c), so the external forces are the
 * loads only. With S_i = [s_i; 0] the joint axis, X_i the parent -> child motion transform,
 * I_i the body inertia and f_i the external force on body i (docs/dynamics.md, Eq A1-A7):
 *   outward:  v_i = X_i v_p + S_i qd_i,   c_i = v_i x S_i qd_i,                               (A1)
 *             I^A_i = I_i,                p^A_i = v_i x* I_i v_i - f_i                          (A2)
 *   inward:   U_i = I^A_i S_i,  D_i = S_i^T U_i,  u_i = tau_i - S_i^T p^A_i                     (A3)
 *             I^a = I^A_i - U_i U_i^T / D_i,  p^a = p^A_i + I^a c_i + U_i u_i / D_i,
 *             I^A_p += X_i^T I^a X_i,  p^A_p += X_i^T p^a                                      (A4)
 *   base:     a'_0 = -(I^A_0)^-1 p^A_0                                                          (A5)
 *   outward:  a'_i = X_i a'_p + c_i,  qdd_i = (u_i - U_i^T a'_i) / D_i,  a'_i += S_i qdd_i      (A6)
 * and the base acceleration in the paper's coordinates
 *   omega_dot = a'_0,ang,   rho_ddot = R (a'_0,lin + omega x R^T rho_dot) + g.                  (A7)
 */
#include "spatial.h"

/* A symmetric spatial (articulated) inertia [[A, B], [B^T, C]], 3x3 blocks row-major. */
typedef struct { double A[9], B[9], C[9]; } SpI;

static void spi_from_params(const double *in, SpI *I) {
    const double h0 = in[1], h1 = in[2], h2 = in[3], m = in[0];
    double A[9] = {in[4], in[7], in[8], in[7], in[5], in[9], in[8], in[9], in[6]};
    double B[9] = {0, -h2, h1, h2, 0, -h0, -h1, h0, 0}; /* [h]x */
    memcpy(I->A, A, sizeof(A));
    memcpy(I->B, B, sizeof(B));
    memset(I->C, 0, sizeof(I->C));
    I->C[0] = I->C[4] = I->C[8] = m;
}

static void spi_mul(const SpI *I, const double *v, double *f) {
    double a[3], b[3];
    m3v(I->A, v, a);
    m3v(I->B, v + 3, b);
    f[0] = a[0] + b[0]; f[1] = a[1] + b[1]; f[2] = a[2] + b[2];
    m3tv(I->B, v, a);
    m3v(I->C, v + 3, b);
    f[3] = a[0] + b[0]; f[4] = a[1] + b[1]; f[5] = a[2] + b[2];
}

/* E^T M E (a block of an inertia rotated from child to parent coordinates). */
static void rot_congruence(const double *E, const double *M, double *out) {
    double T[9];
    m3m(M, E, T);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            out[3 * i + j] = E[i] * T[j] + E[3 + i] * T[3 + j] + E[6 + i] * T[6 + j];
}
/* [r]x M (left cross product of each column). */
static void cross_left(const double *r, const double *M, double *out) {
    for (int j = 0; j < 3; j++) {
        double c[3] = {M[j], M[3 + j], M[6 + j]}, o[3];
        cross(r, c, o);
        out[j] = o[0]; out[3 + j] = o[1]; out[6 + j] = o[2];
    }
}

/* P += X^T I X for X = [[E, 0], [-E [r]x, E]] (the parent -> child transform of spatial.h):
 * with A' = E^T A E etc. and S = [r]x:  A_p += A' + S B'^T + (S B'^T)^T - S C' S,
 * B_p += B' + S C',  C_p += C'. */
static void spi_add_to_parent(const double *E, const double *r, const SpI *I, SpI *P) {
    double A[9], B[9], C[9], SBt[9], Bt[9], SC[9], SCS[9], SCt[9];
    rot_congruence(E, I->A, A);
    rot_congruence(E, I->B, B);
    rot_congruence(E, I->C, C);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) Bt[3 * i + j] = B[3 * j + i];
    cross_left(r, Bt, SBt);
    cross_left(r, C, SC);
    /* S C' S = -(S (S C')^T) since (S C')^T = C' S^T = -C' S */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) SCt[3 * i + j] = SC[3 * j + i];
    cross_left(r, SCt, SCS);
    for (int k = 0; k < 9; k++) SCS[k] = -SCS[k];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            int k = 3 * i + j;
            P->A[k] += A[k] + SBt[k] + SBt[3 * j + i] - SCS[k];
            P->B[k] += B[k] + SC[k];
            P->C[k] += C[k];
        }
}

/* Solve the 6 x 6 SPD system I y = b (Cholesky). Returns 0 if I is not positive definite. */
static int spi_solve(const SpI *I, const double *b, double *y) {
    double M[36];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            M[6 * i + j] = I->A[3 * i + j];
            M[6 * i + 3 + j] = I->B[3 * i + j];
            M[6 * (3 + i) + j] = I->B[3 * j + i];
            M[6 * (3 + i) + 3 + j] = I->C[3 * i + j];
        }
    for (int j = 0; j < 6; j++) {
        double d = M[6 * j + j];
        for (int k = 0; k < j; k++) d -= M[6 * j + k] * M[6 * j + k];
        if (!(d > 0)) return 0;
        d = sqrt(d);
        M[6 * j + j] = d;
        for (int i = j + 1; i < 6; i++) {
            double s = M[6 * i + j];
            for (int k = 0; k < j; k++) s -= M[6 * i + k] * M[6 * j + k];
            M[6 * i + j] = s / d;
        }
    }
    for (int i = 0; i < 6; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++) s -= M[6 * i + k] * y[k];
        y[i] = s / M[6 * i + i];
    }
    for (int i = 5; i >= 0; i--) {
        double s = y[i];
        for (int k = i + 1; k < 6; k++) s -= M[6 * k + i] * y[k];
        y[i] = s / M[6 * i + i];
    }
    return 1;
}

/* Eq A1-A7 for module 0 of R (floating, no constraints): qdd (R->nq) at the state xr. */
static int aba(const Assembly *R, const Loads *L, const double *xr, double *qdd) {
    const Module *M = &R->mod[0];
    int nq = R->nq, nb = M->nb;
    const double *qd = xr + nq;
    double Q[MQ], V[MB][6], c[MB][6], p[MB][6], U[MB][6], D[MB] /* 1 / D_i */, u[MB], a[MB][6];
    SpI IA[MB];
    Kin K;
    kinematics(R, 0, xr, &K);
    am_gen_forces(R, L, xr, Q);
    const double *R0 = K.R[0];
    double vl[3];
    m3tv(R0, qd, vl);
    V[0][0] = qd[3]; V[0][1] = qd[4]; V[0][2] = qd[5];
    V[0][3] = vl[0]; V[0][4] = vl[1]; V[0][5] = vl[2];
    for (int i = 1; i < nb; i++) { /* A1 */
        const double *s = M->axis[i];
        double w = qd[6 + i - 1], sq[6] = {s[0] * w, s[1] * w, s[2] * w, 0, 0, 0};
        xmot(K.E[i], K.r[i], V[M->parent[i]], V[i]);
        for (int k = 0; k < 3; k++) V[i][k] += sq[k];
        crm(V[i], sq, c[i]);
    }
    for (int i = 0; i < nb; i++) { /* A2 */
        double Iv[6];
        spi_from_params(M->inertia[i], &IA[i]);
        spi_mul(&IA[i], V[i], Iv);
        crf(V[i], Iv, p[i]);
    }
    double fl[3];
    m3tv(R0, Q, fl);
    for (int k = 0; k < 3; k++) { p[0][k] -= Q[3 + k]; p[0][3 + k] -= fl[k]; }
    for (int i = nb - 1; i >= 1; i--) { /* A3, A4 */
        const double *s = M->axis[i];
        double S[6] = {s[0], s[1], s[2], 0, 0, 0}, Ic[6], pa[6], fp[6];
        spi_mul(&IA[i], S, U[i]);
        D[i] = s[0] * U[i][0] + s[1] * U[i][1] + s[2] * U[i][2];
        if (!(D[i] > 0)) return 0;
        D[i] = 1.0 / D[i]; /* kept as 1 / D_i */
        u[i] = Q[6 + i - 1] - (s[0] * p[i][0] + s[1] * p[i][1] + s[2] * p[i][2]);
        SpI *I = &IA[i];
        double W[6];
        for (int k = 0; k < 6; k++) W[k] = U[i][k] * D[i];
        for (int r = 0; r < 3; r++)
            for (int k = 0; k < 3; k++) {
                I->A[3 * r + k] -= W[r] * U[i][k];
                I->B[3 * r + k] -= W[r] * U[i][3 + k];
                I->C[3 * r + k] -= W[3 + r] * U[i][3 + k];
            }
        spi_mul(I, c[i], Ic);
        for (int k = 0; k < 6; k++) pa[k] = p[i][k] + Ic[k] + W[k] * u[i];
        spi_add_to_parent(K.E[i], K.r[i], I, &IA[M->parent[i]]);
        xfrc(K.E[i], K.r[i], pa, fp);
        for (int k = 0; k < 6; k++) p[M->parent[i]][k] += fp[k];
    }
    double mp[6] = {-p[0][0], -p[0][1], -p[0][2], -p[0][3], -p[0][4], -p[0][5]};
    if (!spi_solve(&IA[0], mp, a[0])) return 0; /* A5 */
    for (int i = 1; i < nb; i++) { /* A6 */
        const double *s = M->axis[i];
        xmot(K.E[i], K.r[i], a[M->parent[i]], a[i]);
        double Ua = 0;
        for (int k = 0; k < 6; k++) { a[i][k] += c[i][k]; Ua += U[i][k] * a[i][k]; }
        double qddi = (u[i] - Ua) * D[i];
        qdd[6 + i - 1] = qddi;
        for (int k = 0; k < 3; k++) a[i][k] += s[k] * qddi;
    }
    double wxv[3], lin[3], rdd[3]; /* A7 */
    cross(qd + 3, vl, wxv);
    for (int k = 0; k < 3; k++) lin[k] = a[0][3 + k] + wxv[k];
    m3v(R0, lin, rdd);
    for (int k = 0; k < 3; k++) {
        qdd[k] = rdd[k] + R->gravity[k];
        qdd[3 + k] = a[0][k];
    }
    return 1;
}

/* State derivative of the tree R (am_deriv_fn): [q_dot, q_ddot (ABA), xi_dot]. lam is unused. */
int am_tree_deriv(const Assembly *R, const Loads *L, const double *xr, double *xd, double *lam) {
    (void)lam;
    int nq = R->nq;
    memcpy(xd, xr + nq, sizeof(double) * nq);
    if (!aba(R, L, xr, xd + nq)) return 0;
    quat_rates(R, xr, xd);
    return 1;
}
