/*
 * Compiled kernels of the modular dynamics library (paper Sec. 2.1, Eq 1-6).
 *
 * An assembly is a set of modules (kinematic trees with a floating or fixed base, revolute joints)
 * coupled by fixture constraints (Eq 69). Each module's generalised velocity is in the paper's
 * coordinates: floating base [rho_dot (world), omega (base body), delta_dot], fixed base
 * [delta_dot]. The state is x = [q (nq), q_dot (nq), xi (4 per floating module)].
 *
 * Per module the recursive Newton-Euler algorithm (Featherstone, "Rigid Body Dynamics
 * Algorithms", 2008, Table 5.1) in body coordinates gives
 *     tau = M(q, xi) a - H(q, q_dot, xi)     (the paper's sign: M q_ddot = H + ...)
 * from which M (column by column) and H = -tau(q, q_dot, a = 0) follow. Inertial parameters enter
 * linearly (10 per body: m, m*c, inertia about the body origin), so the same routine with a unit
 * inertial element in place of the bodies' inertias gives M_k and H_k exactly (Eq 21-22).
 *
 * The constrained dynamics and the integration are in constrained.c.
 *
 * Spatial vectors are [angular; linear]; 3x3 matrices row-major.
 */
#include <math.h>
#include <string.h>

#include "kernels.h"
#include "spatial.h"

/* ------------------------------------------------------------------ layout */
int am_layout(Assembly *A) {
    int off = 0, xo = 0;
    for (int m = 0; m < A->nmod; m++) {
        Module *M = &A->mod[m];
        int nj = M->nb - 1;
        A->nv[m] = (M->floating ? 6 : 0) + nj;
        A->qoff[m] = off;
        off += A->nv[m];
        A->xioff[m] = M->floating ? xo : -1;
        if (M->floating) xo += 4;
    }
    A->nq = off;
    A->nxi = xo;
    A->nlam = 6 * A->ncons;
    if (off > MQ || A->nlam > ML) return 0;
    return 1;
}


/*
 * RNEA of module m: tau (nv) = M a + C(v) v - G  for the module's own coordinates.
 * v, a: the module's generalised velocity and acceleration (paper coordinates).
 * inertia: nb x 10 parameters (the module's own or a unit element); use_grav: include gravity.
 */
static void rnea(const Assembly *A, int m, const Kin *K, const double *v, const double *a,
                 const double (*inertia)[10], int use_grav, double *tau) {
    const Module *M = &A->mod[m];
    double V[MB][6], Acc[MB][6], F[MB][6];
    const double *R0 = K->R[0];
    double g[3] = {0, 0, 0};
    if (use_grav) { g[0] = A->gravity[0]; g[1] = A->gravity[1]; g[2] = A->gravity[2]; }
    int nb0 = M->floating ? 6 : 0;
    if (M->floating) {
        double vl[3], al[3], wxv[3], ag[3] = {a[0] - g[0], a[1] - g[1], a[2] - g[2]};
        m3tv(R0, v, vl);
        V[0][0] = v[3]; V[0][1] = v[4]; V[0][2] = v[5];
        V[0][3] = vl[0]; V[0][4] = vl[1]; V[0][5] = vl[2];
        m3tv(R0, ag, al);
        cross(v + 3, vl, wxv);
        Acc[0][0] = a[3]; Acc[0][1] = a[4]; Acc[0][2] = a[5];
        Acc[0][3] = al[0] - wxv[0]; Acc[0][4] = al[1] - wxv[1]; Acc[0][5] = al[2] - wxv[2];
    } else {
        double gl[3], mg[3] = {-g[0], -g[1], -g[2]};
        m3tv(R0, mg, gl);
        memset(V[0], 0, sizeof(V[0]));
        Acc[0][0] = Acc[0][1] = Acc[0][2] = 0;
        Acc[0][3] = gl[0]; Acc[0][4] = gl[1]; Acc[0][5] = gl[2];
    }
    for (int i = 1; i < M->nb; i++) {
        int pa = M->parent[i];
        double qd = v[nb0 + i - 1], qdd = a[nb0 + i - 1];
        const double *s = M->axis[i];
        double S[6] = {s[0], s[1], s[2], 0, 0, 0};
        xmot(K->E[i], K->r[i], V[pa], V[i]);
        for (int k = 0; k < 6; k++) V[i][k] += S[k] * qd;
        xmot(K->E[i], K->r[i], Acc[pa], Acc[i]);
        double vs[6], sq[6] = {S[0] * qd, S[1] * qd, S[2] * qd, 0, 0, 0};
        crm(V[i], sq, vs);
        for (int k = 0; k < 6; k++) Acc[i][k] += S[k] * qdd + vs[k];
    }
    for (int i = 0; i < M->nb; i++) {
        double Ia[6], Iv[6], vIv[6];
        inertia_mul(inertia[i], Acc[i], Ia);
        inertia_mul(inertia[i], V[i], Iv);
        crf(V[i], Iv, vIv);
        for (int k = 0; k < 6; k++) F[i][k] = Ia[k] + vIv[k];
    }
    for (int i = M->nb - 1; i >= 1; i--) {
        const double *s = M->axis[i];
        tau[nb0 + i - 1] = s[0] * F[i][0] + s[1] * F[i][1] + s[2] * F[i][2];
        double fp[6];
        xfrc(K->E[i], K->r[i], F[i], fp);
        for (int k = 0; k < 6; k++) F[M->parent[i]][k] += fp[k];
    }
    if (M->floating) {
        double fw[3];
        m3v(R0, F[0] + 3, fw);
        tau[0] = fw[0]; tau[1] = fw[1]; tau[2] = fw[2];
        tau[3] = F[0][0]; tau[4] = F[0][1]; tau[5] = F[0][2];
    }
}

/* M_m (nv x nv, leading dim ld) and H_m (nv) of module m with the given inertia. */

/* Composite-rigid-body algorithm (Featherstone 2008, Table 6.2) in the paper's base coordinates:
 * the base motion subspace maps [rho_dot (world), omega (body)] to [omega; R^T rho_dot]. */
static void crba(const Assembly *A, int m, const Kin *K, const double (*inertia)[10], double *Mo, int ld) {
    const Module *M = &A->mod[m];
    int nb0 = M->floating ? 6 : 0;
    double Ic[MB][10];
    for (int i = 0; i < M->nb; i++) memcpy(Ic[i], inertia[i], sizeof(double) * 10);
    for (int i = M->nb - 1; i >= 1; i--) {
        double t[10];
        inertia_to_parent(K->E[i], K->r[i], Ic[i], t);
        for (int k = 0; k < 10; k++) Ic[M->parent[i]][k] += t[k];
    }
    const double *R0 = K->R[0];
    for (int i = 1; i < M->nb; i++) {
        const double *s = M->axis[i];
        double S[6] = {s[0], s[1], s[2], 0, 0, 0}, F[6], Fp[6];
        inertia_mul(Ic[i], S, F);
        int ci = nb0 + i - 1;
        Mo[ci * ld + ci] = s[0] * F[0] + s[1] * F[1] + s[2] * F[2];
        int j = i;
        while (M->parent[j] >= 0) {
            xfrc(K->E[j], K->r[j], F, Fp);
            memcpy(F, Fp, sizeof(F));
            j = M->parent[j];
            if (j == 0) break;
            const double *sj = M->axis[j];
            int cj = nb0 + j - 1;
            double v = sj[0] * F[0] + sj[1] * F[1] + sj[2] * F[2];
            Mo[cj * ld + ci] = Mo[ci * ld + cj] = v;
        }
        if (M->floating) {
            double fw[3];
            m3v(R0, F + 3, fw);
            for (int k = 0; k < 3; k++) {
                Mo[k * ld + ci] = Mo[ci * ld + k] = fw[k];
                Mo[(3 + k) * ld + ci] = Mo[ci * ld + 3 + k] = F[k];
            }
        }
    }
    if (M->floating) {
        for (int j = 0; j < 6; j++) {
            double col[6] = {0, 0, 0, 0, 0, 0}, F[6], fw[3];
            if (j < 3) { col[3] = R0[3 * j]; col[4] = R0[3 * j + 1]; col[5] = R0[3 * j + 2]; } /* R^T e_j */
            else col[j - 3] = 1.0;
            inertia_mul(Ic[0], col, F);
            m3v(R0, F + 3, fw);
            for (int k = 0; k < 3; k++) { Mo[k * ld + j] = fw[k]; Mo[(3 + k) * ld + j] = F[k]; }
        }
    }
}

static int use_crba = 1;
void am_set_crba(int on) { use_crba = on; }

static void module_MH(const Assembly *A, int m, const Kin *K, const double *qd,
                      const double (*inertia)[10], int use_grav, double *Mout, int ld, double *H) {
    int n = A->nv[m];
    double zero[MQ] = {0}, e[MQ], col[MQ];
    if (H) {
        rnea(A, m, K, qd, zero, inertia, use_grav, col);
        for (int i = 0; i < n; i++) H[i] = -col[i];
    }
    if (Mout && use_crba) {
        crba(A, m, K, inertia, Mout, ld);
    } else if (Mout) {
        for (int j = 0; j < n; j++) {
            memset(e, 0, sizeof(double) * n);
            e[j] = 1.0;
            rnea(A, m, K, zero, e, inertia, 0, col);
            for (int i = 0; i < n; i++) Mout[i * ld + j] = col[i];
        }
        /* symmetrise away round-off */
        for (int i = 0; i < n; i++)
            for (int j = i + 1; j < n; j++) {
                double s = 0.5 * (Mout[i * ld + j] + Mout[j * ld + i]);
                Mout[i * ld + j] = Mout[j * ld + i] = s;
            }
    }
}

/* ------------------------------------------------------------------ constraints (Eq 4, 69) */
/* Rows 6c..6c+5 of r, J (nlam x nq, row-major), Jdot q_dot. Jacobians are exact (docs/dynamics.md). */
static void constraints(const Assembly *A, const double *x, double *r, double *J, double *Jdqd) {
    int nq = A->nq;
    const double *qd = x + nq;
    if (J) memset(J, 0, sizeof(double) * A->nlam * nq);
    for (int c = 0; c < A->ncons; c++) {
        int a = A->ca[c], b = A->cb[c];
        double Ra[9], pa[3], Rb[9], pb[3], qb[4];
        const double *xa, *xb;
        base_pose(A, a, x, Ra, pa, &xa);
        const double *wa = qd + A->qoff[a] + 3, *va = qd + A->qoff[a];
        double wb[3] = {0, 0, 0}, vb[3] = {0, 0, 0};
        if (A->ctype[c] == 0) {
            base_pose(A, b, x, Rb, pb, &xb);
            memcpy(qb, xb, sizeof(qb));
            memcpy(wb, qd + A->qoff[b] + 3, sizeof(wb));
            memcpy(vb, qd + A->qoff[b], sizeof(vb));
        } else {
            memcpy(pb, A->ct_p[c], sizeof(pb));
            memcpy(qb, A->ct_q[c], sizeof(qb));
        }
        double qbc[4] = {qb[0], -qb[1], -qb[2], -qb[3]}, e[4];
        qmul(xa, qbc, e);
        int r0 = 6 * c;
        if (r) {
            for (int k = 0; k < 3; k++) r[r0 + k] = pa[k] - pb[k];
            for (int k = 0; k < 3; k++) r[r0 + 3 + k] = e[1 + k];
        }
        /* B = 0.5 (e0 I - [ev]x) Ra ; rotational rows: B (wa - wb) */
        double C[9] = {e[0], e[3], -e[2], -e[3], e[0], e[1], e[2], -e[1], e[0]};
        double B[9];
        m3m(C, Ra, B);
        for (int k = 0; k < 9; k++) B[k] *= 0.5;
        if (J) {
            for (int k = 0; k < 3; k++) J[(r0 + k) * nq + A->qoff[a] + k] = 1.0;
            if (A->ctype[c] == 0)
                for (int k = 0; k < 3; k++) J[(r0 + k) * nq + A->qoff[b] + k] = -1.0;
            for (int i = 0; i < 3; i++)
                for (int k = 0; k < 3; k++) {
                    J[(r0 + 3 + i) * nq + A->qoff[a] + 3 + k] = B[3 * i + k];
                    if (A->ctype[c] == 0) J[(r0 + 3 + i) * nq + A->qoff[b] + 3 + k] = -B[3 * i + k];
                }
        }
        if (Jdqd) {
            (void)va; (void)vb;
            for (int k = 0; k < 3; k++) Jdqd[r0 + k] = 0.0;
            double dw[3] = {wa[0] - wb[0], wa[1] - wb[1], wa[2] - wb[2]};
            double Rdw[3];
            m3v(Ra, dw, Rdw);
            /* e_dot = 0.5 [0, Ra dw] (x) e */
            double pq[4] = {0, Rdw[0], Rdw[1], Rdw[2]}, ed[4];
            qmul(pq, e, ed);
            for (int k = 0; k < 4; k++) ed[k] *= 0.5;
            double Cd[9] = {ed[0], ed[3], -ed[2], -ed[3], ed[0], ed[1], ed[2], -ed[1], ed[0]};
            double t1[3], wxdw[3], t2[3], t3[3];
            m3v(Cd, Rdw, t1);
            cross(wa, dw, wxdw);
            m3v(Ra, wxdw, t2);
            m3v(C, t2, t3);
            for (int k = 0; k < 3; k++) Jdqd[r0 + 3 + k] = 0.5 * (t1[k] + t3[k]);
        }
    }
}

/* ------------------------------------------------------------------ public: model terms */
/*
 * Assembled terms at state x: M (nq x nq), H (nq), J (nlam x nq), Jdqd (nlam), r (nlam).
 * Any output pointer may be NULL. Returns 1.
 */
int am_terms(const Assembly *A, const double *x, double *M, double *H, double *J, double *Jdqd, double *r) {
    int nq = A->nq;
    if (M) memset(M, 0, sizeof(double) * nq * nq);
    for (int m = 0; m < A->nmod; m++) {
        Kin K;
        kinematics(A, m, x, &K);
        int o = A->qoff[m];
        module_MH(A, m, &K, x + nq + o, (const double (*)[10])A->mod[m].inertia, 1,
                  M ? M + o * nq + o : 0, nq, H ? H + o : 0);
    }
    if (J || Jdqd || r) constraints(A, x, r, J, Jdqd);
    return 1;
}

/*
 * Contribution of a unit inertial element (params el[10] about the origin of body `body` of
 * module `mod`) to M and H: M_k (nq x nq), H_k (nq), zero outside the module's block.
 */
int am_element_terms(const Assembly *A, int mod, int body, const double *el, const double *x, double *Mk, double *Hk) {
    int nq = A->nq, o = A->qoff[mod];
    double in[MB][10];
    memset(in, 0, sizeof(in));
    memcpy(in[body], el, sizeof(double) * 10);
    Kin K;
    kinematics(A, mod, x, &K);
    if (Mk) memset(Mk, 0, sizeof(double) * nq * nq);
    if (Hk) memset(Hk, 0, sizeof(double) * nq);
    module_MH(A, mod, &K, x + nq + o, (const double (*)[10])in, 1, Mk ? Mk + o * nq + o : 0, nq, Hk ? Hk + o : 0);
    return 1;
}

/* World pose of every body: out[m][b] = R (9), p (3), 12 doubles each, modules in order. */
int am_body_poses(const Assembly *A, const double *x, double *out) {
    int k = 0;
    for (int m = 0; m < A->nmod; m++) {
        Kin K;
        kinematics(A, m, x, &K);
        for (int b = 0; b < A->mod[m].nb; b++) {
            memcpy(out + 12 * k, K.R[b], sizeof(double) * 9);
            memcpy(out + 12 * k + 9, K.p[b], sizeof(double) * 3);
            k++;
        }
    }
    return k;
}

/* Total mechanical energy: 0.5 q_dot^T M q_dot - sum_b m_b g . p_com,b */
double am_energy(const Assembly *A, const double *x) {
    double M[MQ * MQ];
    am_terms(A, x, M, 0, 0, 0, 0);
    return am_energy_terms(A, x, M);
}

/* am_energy with the mass matrix M at x given (from am_terms). */
double am_energy_terms(const Assembly *A, const double *x, const double *M) {
    int nq = A->nq;
    const double *qd = x + nq;
    double T = 0;
    for (int i = 0; i < nq; i++)
        for (int j = 0; j < nq; j++) T += 0.5 * qd[i] * M[i * nq + j] * qd[j];
    double U = 0;
    for (int m = 0; m < A->nmod; m++) {
        Kin K;
        kinematics(A, m, x, &K);
        for (int b = 0; b < A->mod[m].nb; b++) {
            const double *in = A->mod[m].inertia[b];
            double hw[3];
            m3v(K.R[b], in + 1, hw);
            for (int k = 0; k < 3; k++) U -= A->gravity[k] * (in[0] * K.p[b][k] + hw[k]);
        }
    }
    return T + U;
}

int am_sizeof_assembly(void) { return (int)sizeof(Assembly); }
int am_sizeof_loads(void) { return (int)sizeof(Loads); }

/*
 * Model terms and the contributions of nel unit inertial elements in one call (the controller's
 * per-sample need): as am_terms, plus Mk (nel x nq x nq) and Hk (nel x nq); element e is the
 * 10-parameter set el[10 e] on body bodies[e] of module mods[e].
 */
int am_terms_elements(const Assembly *A, const double *x, int nel, const int *mods, const int *bodies, const double *el,
                      double *M, double *H, double *J, double *Jdqd, double *r, double *Mk, double *Hk) {
    int nq = A->nq;
    am_terms(A, x, M, H, J, Jdqd, r);
    Kin K[MM];
    for (int m = 0; m < A->nmod; m++) kinematics(A, m, x, &K[m]);
    memset(Mk, 0, sizeof(double) * nel * nq * nq);
    memset(Hk, 0, sizeof(double) * nel * nq);
    for (int e = 0; e < nel; e++) {
        int m = mods[e], o = A->qoff[m];
        double in[MB][10];
        memset(in, 0, sizeof(in));
        memcpy(in[bodies[e]], el + 10 * e, sizeof(double) * 10);
        module_MH(A, m, &K[m], x + nq + o, (const double (*)[10])in, 1, Mk + e * nq * nq + o * nq + o, nq, Hk + e * nq + o);
    }
    return 1;
}
