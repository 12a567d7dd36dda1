/*
 * Articulated-body algorithm (Featherstone, "Rigid Body Dynamics Algorithms", 2008, Table 7.1,
 * with the floating base of Sec. 9.4) for one floating-base tree with revolute joints: the forward
 * dynamics of the fast path (reduced.c) in O(n), without forming the mass matrix.
 *
 * Every spatial quantity is expressed in base coordinates (the base body frame, origin at the
 * base origin). The algorithm's relations are coordinate-free, and the forward dynamics is an
 * instantaneous computation, so one frame serves all bodies: no transforms between bodies, each
 * body's inertia is expressed in the base frame once (spatial.h inertia_to_parent), and the
 * recursions only add. Gravity enters as a fictitious base acceleration (a'_i = a_i - a_g, as in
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

/* 6 x 6 symmetric spatial inertia of the 10 parameters in[] (about the frame's origin). */
static void spatial_inertia(const double *in, double I[6][6]) {
    const double m = in[0], hx = in[1], hy = in[2], hz = in[3];
    const double v[6][6] = {
        {in[4], in[7], in[8], 0, -hz, hy},
        {in[7], in[5], in[9], hz, 0, -hx},
        {in[8], in[9], in[6], -hy, hx, 0},
        {0, hz, -hy, m, 0, 0},
        {-hz, 0, hx, 0, m, 0},
        {hy, -hx, 0, 0, 0, m},
    };
    memcpy(I, v, sizeof(v));
}

static void mul6(const double I[6][6], const double *v, double *f) {
    for (int r = 0; r < 6; r++)
        f[r] = I[r][0] * v[0] + I[r][1] * v[1] + I[r][2] * v[2] + I[r][3] * v[3] + I[r][4] * v[4] + I[r][5] * v[5];
}

static double dot6(const double *a, const double *b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5];
}

/* Solve the 6 x 6 SPD system I y = b (Cholesky). Returns 0 if I is not positive definite. */
static int solve6(const double I[6][6], const double *b, double *y) {
    double L[6][6];
    for (int j = 0; j < 6; j++) {
        double d = I[j][j];
        for (int k = 0; k < j; k++) d -= L[j][k] * L[j][k];
        if (!(d > 0)) return 0;
        d = sqrt(d);
        L[j][j] = d;
        for (int i = j + 1; i < 6; i++) {
            double s = I[i][j];
            for (int k = 0; k < j; k++) s -= L[i][k] * L[j][k];
            L[i][j] = s / d;
        }
    }
    for (int i = 0; i < 6; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++) s -= L[i][k] * y[k];
        y[i] = s / L[i][i];
    }
    for (int i = 5; i >= 0; i--) {
        double s = y[i];
        for (int k = i + 1; k < 6; k++) s -= L[k][i] * y[k];
        y[i] = s / L[i][i];
    }
    return 1;
}

/* Joint axes S_i and body inertias I_i (10 parameters in10 and 6 x 6 I), base coordinates. */
static void tree_geometry(const Module *M, const double *delta, double S[MB][6], double in10[MB][10], double I[MB][6][6]) {
    double B[MB][9], o[MB][3]; /* body orientation and origin in base coordinates */
    static const double Id[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    memcpy(B[0], Id, sizeof(Id));
    memset(o[0], 0, sizeof(o[0]));
    memcpy(in10[0], M->inertia[0], sizeof(in10[0]));
    spatial_inertia(in10[0], I[0]);
    for (int i = 1; i < M->nb; i++) {
        int pa = M->parent[i];
        double Rj[9], Rpb[9], t[3], z[3], E[9];
        axis_angle_R(M->axis[i], delta[i - 1], Rj);
        m3m(M->Rp[i], Rj, Rpb);
        m3m(B[pa], Rpb, B[i]);
        m3v(B[pa], M->pp[i], t);
        for (int k = 0; k < 3; k++) o[i][k] = o[pa][k] + t[k];
        m3v(B[i], M->axis[i], z);
        cross(o[i], z, t);
        S[i][0] = z[0]; S[i][1] = z[1]; S[i][2] = z[2];
        S[i][3] = t[0]; S[i][4] = t[1]; S[i][5] = t[2];
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++) E[3 * a + b] = B[i][3 * b + a];
        inertia_to_parent(E, o[i], M->inertia[i], in10[i]);
        spatial_inertia(in10[i], I[i]);
    }
}

/* Eq A1-A7 for module 0 of R (floating, no constraints): qdd (R->nq) at the state xr. */
static int aba(const Assembly *R, const Loads *L, const double *xr, double *qdd) {
    const Module *M = &R->mod[0];
    int nq = R->nq, nb = M->nb;
    const double *qd = xr + nq;
    double Q[MQ], S[MB][6], in10[MB][10], IA[MB][6][6], V[MB][6], c[MB][6], p[MB][6], U[MB][6], Dinv[MB], u[MB], a[MB][6];
    double R0[9], vl[3];
    quat_to_R(xr + 2 * nq + R->xioff[0], R0);
    tree_geometry(M, xr + 6, S, in10, IA);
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
        inertia_mul(in10[i], V[i], Iv);
        crf(V[i], Iv, p[i]);
    }
    double fl[3];
    m3tv(R0, Q, fl);
    for (int k = 0; k < 3; k++) { p[0][k] -= Q[3 + k]; p[0][3 + k] -= fl[k]; }
    for (int i = nb - 1; i >= 1; i--) { /* A3, A4 */
        double (*I)[6] = IA[i], (*P)[6] = IA[M->parent[i]], W[6], Ic[6];
        mul6(I, S[i], U[i]);
        double D = dot6(S[i], U[i]);
        if (!(D > 0)) return 0;
        Dinv[i] = 1.0 / D;
        u[i] = Q[6 + i - 1] - dot6(S[i], p[i]);
        for (int k = 0; k < 6; k++) W[k] = U[i][k] * Dinv[i];
        for (int r = 0; r < 6; r++)
            for (int k = 0; k < 6; k++) I[r][k] -= W[r] * U[i][k];
        mul6(I, c[i], Ic);
        for (int r = 0; r < 6; r++)
            for (int k = 0; k < 6; k++) P[r][k] += I[r][k];
        double *pp = p[M->parent[i]];
        for (int k = 0; k < 6; k++) pp[k] += p[i][k] + Ic[k] + W[k] * u[i];
    }
    double mp[6] = {-p[0][0], -p[0][1], -p[0][2], -p[0][3], -p[0][4], -p[0][5]};
    if (!solve6(IA[0], mp, a[0])) return 0; /* A5 */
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
