/*
 * Articulated-body algorithm (Featherstone, "Rigid Body Dynamics Algorithms", 2008, Table 7.1,
 * with the floating base of Sec. 9.4) for one floating-base tree with revolute joints: the forward
 * dynamics of the fast path (reduced.c) in O(n), without forming the mass matrix.
 *
 * Every spatial quantity is expressed in base coordinates (the base body frame, origin at the
 * base origin). The algorithm's relations are coordinate-free, and the forward dynamics is an
 * instantaneous computation, so one frame serves all bodies: no transforms between bodies, each
 * body's inertia is expressed in the base frame once (body_inertia, the parallel-axis rule), and
 * the recursions only add. Articulated inertias are kept as their 21 distinct numbers (SymI). Gravity enters as a fictitious base acceleration (a'_i = a_i - a_g, as in
 * the RNEA of kernels.c), so the external forces are the loads only. With S_i the joint axis
 * [z_i; o_i x z_i] (z_i its direction, o_i the joint origin, base coordinates), I_i the body
 * inertia and f_0 the load on the base (docs/dynamics.md, Eq A1-A7):
 *   outward:  v_i = v_p + S_i qd_i,   c_i = v_i x S_i qd_i,                                   (A1)
 *             I^A_i = I_i,            p^A_i = v_i x* I_i v_i  (- f_0 for the base)             (A2)
 *   inward:   U_i = I^A_i S_i,  D_i = S_i^T U_i,  u_i = tau_i - S_i^T p^A_i                     (A3)
 *             I^a = I^A_i - U_i U_i^T / D_i,  p^a = p^A_i + I^a c_i + U_i u_i / D_i,
 *             I^A_p += I^a,  p^A_p += p^a                                                      (A4)
 *   base:     a'_0 = -(I^A_0)^-1 p^A_0                                                          (A5)
 *   outward:  a'_i = a'_p + c_i,  qdd_i = (u_i - U_i^T a'_i) / D_i,  a'_i += S_i qdd_i          (A6)
 * and the base acceleration in the paper's coordinates
 *   omega_dot = a'_0,ang,   rho_ddot = R (a'_0,lin + omega x R^T rho_dot) + g.                  (A7)
 */
#include "spatial.h"

/* A symmetric spatial inertia [[A, B], [B^T, C]] about the base origin in base coordinates:
 * A, C symmetric as (xx, yy, zz, xy, xz, yz) (the order of the 10 inertial parameters), B 3x3
 * row-major. 21 numbers instead of 36. */
typedef struct { double A[6], B[9], C[6]; } SymI;

static void sym3_mul(const double *S, const double *w, double *o) {
    o[0] = S[0] * w[0] + S[3] * w[1] + S[4] * w[2];
    o[1] = S[3] * w[0] + S[1] * w[1] + S[5] * w[2];
    o[2] = S[4] * w[0] + S[5] * w[1] + S[2] * w[2];
}

/* f = I v */
static void symi_mul(const SymI *I, const double *v, double *f) {
    double a[3], c[3];
    const double *B = I->B;
    sym3_mul(I->A, v, a);
    sym3_mul(I->C, v + 3, c);
    f[0] = a[0] + B[0] * v[3] + B[1] * v[4] + B[2] * v[5];
    f[1] = a[1] + B[3] * v[3] + B[4] * v[4] + B[5] * v[5];
    f[2] = a[2] + B[6] * v[3] + B[7] * v[4] + B[8] * v[5];
    f[3] = c[0] + B[0] * v[0] + B[3] * v[1] + B[6] * v[2];
    f[4] = c[1] + B[1] * v[0] + B[4] * v[1] + B[7] * v[2];
    f[5] = c[2] + B[2] * v[0] + B[5] * v[1] + B[8] * v[2];
}

/* B = [h]x, written in place (a local array copied in stalls the loads that follow). */
static void skew_into(const double *h, double *B) {
    B[0] = 0; B[1] = -h[2]; B[2] = h[1];
    B[3] = h[2]; B[4] = 0; B[5] = -h[0];
    B[6] = -h[1]; B[7] = h[0]; B[8] = 0;
}

/* f = I v for a rigid-body inertia (C = m 1, B = [h]x: the zeros of symi_mul skipped, the other
 * terms added in its order, so the same bits). */
static void rigid_mul(const SymI *I, const double *v, double *f) {
    double a[3];
    const double *B = I->B, m = I->C[0];
    sym3_mul(I->A, v, a);
    f[0] = a[0] + B[1] * v[4] + B[2] * v[5];
    f[1] = a[1] + B[3] * v[3] + B[5] * v[5];
    f[2] = a[2] + B[6] * v[3] + B[7] * v[4];
    f[3] = m * v[3] + B[3] * v[1] + B[6] * v[2];
    f[4] = m * v[4] + B[1] * v[0] + B[7] * v[2];
    f[5] = m * v[5] + B[2] * v[0] + B[5] * v[1];
}

/* body_inertia at the base itself (Rb = 1, o = 0): the parameters as they are (the same bits). */
static void base_inertia(const double *in, SymI *I) {
    const double m = in[0], *h = in + 1;
    memcpy(I->A, in + 4, sizeof(I->A));
    skew_into(h, I->B);
    I->C[0] = I->C[1] = I->C[2] = m;
    I->C[3] = I->C[4] = I->C[5] = 0;
}

/* The rigid-body inertia of the 10 parameters in[] (about the body origin, body coordinates)
 * about the base origin in base coordinates, for the body at orientation Rb and origin o in the
 * base: h' = Rb h + m o, I' = Rb I Rb^T - [o]x[Rb h]x - [Rb h]x[o]x - m [o]x[o]x (the parallel-axis
 * rule, as spatial.h inertia_to_parent), C = m 1, B = [h']x. */
static void body_inertia(const double *Rb, const double *o, const double *in, SymI *I) {
    const double m = in[0];
    double Rh[3], T[9], hp[3];
    m3v(Rb, in + 1, Rh);
    const double *J = in + 4; /* xx yy zz xy xz yz */
    for (int r = 0; r < 3; r++) { /* T = Rb J */
        const double *R = Rb + 3 * r;
        T[3 * r + 0] = R[0] * J[0] + R[1] * J[3] + R[2] * J[4];
        T[3 * r + 1] = R[0] * J[3] + R[1] * J[1] + R[2] * J[5];
        T[3 * r + 2] = R[0] * J[4] + R[1] * J[5] + R[2] * J[2];
    }
    const double rb = o[0] * Rh[0] + o[1] * Rh[1] + o[2] * Rh[2], rr = o[0] * o[0] + o[1] * o[1] + o[2] * o[2];
    const double dg = 2 * rb, md = m * rr;
#define TRT(j, k) (T[3 * (j)] * Rb[3 * (k)] + T[3 * (j) + 1] * Rb[3 * (k) + 1] + T[3 * (j) + 2] * Rb[3 * (k) + 2])
#define SHIFT(j, k) (-Rh[j] * o[k] - o[j] * Rh[k] - m * (o[j] * o[k]))
    I->A[0] = TRT(0, 0) + (dg + SHIFT(0, 0)) + md;
    I->A[1] = TRT(1, 1) + (dg + SHIFT(1, 1)) + md;
    I->A[2] = TRT(2, 2) + (dg + SHIFT(2, 2)) + md;
    I->A[3] = TRT(0, 1) + SHIFT(0, 1);
    I->A[4] = TRT(0, 2) + SHIFT(0, 2);
    I->A[5] = TRT(1, 2) + SHIFT(1, 2);
#undef TRT
#undef SHIFT
    for (int k = 0; k < 3; k++) hp[k] = Rh[k] + m * o[k];
    skew_into(hp, I->B);
    I->C[0] = I->C[1] = I->C[2] = m;
    I->C[3] = I->C[4] = I->C[5] = 0;
}

/* a . b for spatial 6-vectors: angular and linear halves summed apart, then added (two short
 * dependency chains instead of one of six). */
static double dot6(const double *a, const double *b) {
    return (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) + (a[3] * b[3] + a[4] * b[4] + a[5] * b[5]);
}

/* The inverse of the symmetric positive definite 3 x 3 S (packed xx, yy, zz, xy, xz, yz) by its
 * adjugate, into Si (packed). Returns 0 if S is not positive definite (a leading minor <= 0). */
static int sym3_inverse(const double *S, double *Si) {
    const double a00 = S[1] * S[2] - S[5] * S[5], a01 = S[4] * S[5] - S[3] * S[2], a02 = S[3] * S[5] - S[4] * S[1];
    const double a11 = S[0] * S[2] - S[4] * S[4], a12 = S[3] * S[4] - S[0] * S[5], a22 = S[0] * S[1] - S[3] * S[3];
    const double det = S[0] * a00 + S[3] * a01 + S[4] * a02;
    if (!(S[0] > 0 && a22 > 0 && det > 0)) return 0;
    const double r = 1.0 / det;
    Si[0] = a00 * r; Si[1] = a11 * r; Si[2] = a22 * r; Si[3] = a01 * r; Si[4] = a02 * r; Si[5] = a12 * r;
    return 1;
}

/* Solve I y = b for the 6 x 6 SPD I = [[A, B], [B^T, C]] by blocks (the Schur complement of C):
 *   K = B C^-1,  S = A - K B^T,  y_ang = S^-1 (b_ang - K b_lin),  y_lin = C^-1 (b_lin - B^T y_ang),
 * with the 3 x 3 inverses by their adjugates: two divisions and short dependency chains instead of
 * a 6 x 6 factorisation. I is SPD iff C and S are; returns 0 otherwise. */
static int symi_solve(const SymI *I, const double *b, double *y) {
    double Ci[6], K[9], S[6], Si[6], r[3], t[3];
    const double *B = I->B;
    if (!sym3_inverse(I->C, Ci)) return 0;
    for (int i = 0; i < 3; i++) { /* K = B C^-1 */
        const double *Bi = B + 3 * i;
        K[3 * i + 0] = Bi[0] * Ci[0] + Bi[1] * Ci[3] + Bi[2] * Ci[4];
        K[3 * i + 1] = Bi[0] * Ci[3] + Bi[1] * Ci[1] + Bi[2] * Ci[5];
        K[3 * i + 2] = Bi[0] * Ci[4] + Bi[1] * Ci[5] + Bi[2] * Ci[2];
    }
#define KBT(i, j) (K[3 * (i)] * B[3 * (j)] + K[3 * (i) + 1] * B[3 * (j) + 1] + K[3 * (i) + 2] * B[3 * (j) + 2])
    S[0] = I->A[0] - KBT(0, 0); S[1] = I->A[1] - KBT(1, 1); S[2] = I->A[2] - KBT(2, 2);
    S[3] = I->A[3] - KBT(0, 1); S[4] = I->A[4] - KBT(0, 2); S[5] = I->A[5] - KBT(1, 2);
#undef KBT
    if (!sym3_inverse(S, Si)) return 0;
    m3v(K, b + 3, r);
    for (int k = 0; k < 3; k++) r[k] = b[k] - r[k];
    sym3_mul(Si, r, y);
    m3tv(B, y, t);
    for (int k = 0; k < 3; k++) t[k] = b[3 + k] - t[k];
    sym3_mul(Ci, t, y + 3);
    return 1;
}

static int is_identity(const double *R) {
    return R[0] == 1 && R[4] == 1 && R[8] == 1 && R[1] == 0 && R[2] == 0 && R[3] == 0 && R[5] == 0 && R[6] == 0 && R[7] == 0;
}

/* Joint axes S_i and body inertias I_i in base coordinates (body 0 is the base). */
static void tree_geometry(const Module *M, const double *delta, double S[MB][6], SymI I[MB]) {
    double B[MB][9], o[MB][3]; /* body orientation and origin in base coordinates */
    static const double Id[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    memcpy(B[0], Id, sizeof(Id));
    memset(o[0], 0, sizeof(o[0]));
    base_inertia(M->inertia[0], &I[0]);
    for (int i = 1; i < M->nb; i++) {
        int pa = M->parent[i];
        double Rj[9], Rpb[9], t[3], z[3];
        axis_angle_R(M->axis[i], delta[i - 1], Rj);
        if (is_identity(M->Rp[i])) memcpy(Rpb, Rj, sizeof(Rj));
        else m3m(M->Rp[i], Rj, Rpb);
        if (pa == 0) memcpy(B[i], Rpb, sizeof(Rpb));
        else m3m(B[pa], Rpb, B[i]);
        m3v(B[pa], M->pp[i], t);
        for (int k = 0; k < 3; k++) o[i][k] = o[pa][k] + t[k];
        m3v(B[i], M->axis[i], z);
        cross(o[i], z, t);
        S[i][0] = z[0]; S[i][1] = z[1]; S[i][2] = z[2];
        S[i][3] = t[0]; S[i][4] = t[1]; S[i][5] = t[2];
        body_inertia(B[i], o[i], M->inertia[i], &I[i]);
    }
}

/* Eq A1-A7 for module 0 of R (floating, no constraints): qdd (R->nq) at the state xr. */
static int aba(const Assembly *R, const Loads *L, const double *xr, double *qdd) {
    const Module *M = &R->mod[0];
    int nq = R->nq, nb = M->nb;
    const double *qd = xr + nq;
    double Q[MQ], S[MB][6], V[MB][6], c[MB][6], p[MB][6], U[MB][6], Dinv[MB], u[MB], a[MB][6];
    SymI IA[MB];
    double R0[9], vl[3];
    quat_to_R(xr + 2 * nq + R->xioff[0], R0);
    tree_geometry(M, xr + 6, S, IA);
    am_gen_forces(R, L, xr, Q);
    m3tv(R0, qd, vl);
    V[0][0] = qd[3]; V[0][1] = qd[4]; V[0][2] = qd[5];
    V[0][3] = vl[0]; V[0][4] = vl[1]; V[0][5] = vl[2];
    for (int i = 1; i < nb; i++) { /* A1 */
        double w = qd[6 + i - 1], sq[6];
        for (int k = 0; k < 6; k++) { sq[k] = S[i][k] * w; V[i][k] = V[M->parent[i]][k] + sq[k]; }
        crm(V[i], sq, c[i]);
    }
    for (int i = 0; i < nb; i++) { /* A2 */
        double Iv[6];
        rigid_mul(&IA[i], V[i], Iv); /* IA is still the rigid-body inertia here */
        crf(V[i], Iv, p[i]);
    }
    double fl[3];
    m3tv(R0, Q, fl);
    for (int k = 0; k < 3; k++) { p[0][k] -= Q[3 + k]; p[0][3 + k] -= fl[k]; }
    for (int i = nb - 1; i >= 1; i--) { /* A3, A4 */
        SymI *I = &IA[i], *P = &IA[M->parent[i]];
        double W[6], Ic[6];
        symi_mul(I, S[i], U[i]);
        double D = dot6(S[i], U[i]);
        if (!(D > 0)) return 0;
        Dinv[i] = 1.0 / D;
        u[i] = Q[6 + i - 1] - dot6(S[i], p[i]);
        for (int k = 0; k < 6; k++) W[k] = U[i][k] * Dinv[i];
        const double *Ui = U[i];
        I->A[0] -= W[0] * Ui[0]; I->A[1] -= W[1] * Ui[1]; I->A[2] -= W[2] * Ui[2];
        I->A[3] -= W[0] * Ui[1]; I->A[4] -= W[0] * Ui[2]; I->A[5] -= W[1] * Ui[2];
        I->C[0] -= W[3] * Ui[3]; I->C[1] -= W[4] * Ui[4]; I->C[2] -= W[5] * Ui[5];
        I->C[3] -= W[3] * Ui[4]; I->C[4] -= W[3] * Ui[5]; I->C[5] -= W[4] * Ui[5];
        for (int r = 0; r < 3; r++)
            for (int k = 0; k < 3; k++) I->B[3 * r + k] -= W[r] * U[i][3 + k];
        symi_mul(I, c[i], Ic);
        for (int e = 0; e < 6; e++) { P->A[e] += I->A[e]; P->C[e] += I->C[e]; }
        for (int k = 0; k < 9; k++) P->B[k] += I->B[k];
        double *pp = p[M->parent[i]];
        for (int k = 0; k < 6; k++) pp[k] += p[i][k] + Ic[k] + W[k] * u[i];
    }
    double mp[6] = {-p[0][0], -p[0][1], -p[0][2], -p[0][3], -p[0][4], -p[0][5]};
    if (!symi_solve(&IA[0], mp, a[0])) return 0; /* A5 */
    for (int i = 1; i < nb; i++) { /* A6 */
        const double *ap = a[M->parent[i]];
        for (int k = 0; k < 6; k++) a[i][k] = ap[k] + c[i][k];
        double qddi = (u[i] - dot6(U[i], a[i])) * Dinv[i];
        qdd[6 + i - 1] = qddi;
        for (int k = 0; k < 6; k++) a[i][k] += S[i][k] * qddi;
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
