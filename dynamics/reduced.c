/*
 * Fast path of the constrained dynamics: an assembly whose constraints are base-to-base fixtures
 * (Eq 69) is one kinematic tree, integrated on its minimal coordinates (docs/dynamics.md,
 * "The fast path").
 *
 * A fixture makes the two bases coincide (same origin, same orientation), so every module's base
 * is the root module's base. The merged tree has one floating base whose inertia is the sum of the
 * modules' base inertias (all about the same origin in the same frame), and every module's joints
 * hang on it. Its coordinates are the root's [rho_dot (world), omega (body)] and all joint rates:
 * 6 + 3 = 9 for the aerial manipulator instead of 15 constrained ones. With
 *     q_dot = G v,  G = [I6 0; I6 0; 0 I3]   (15 x 9; J_lambda G = 0 on the manifold, G constant)
 * the constrained equations (Eq 5-6) reduce exactly to
 *     (G^T M G) v_dot = G^T (H + Q),                                        (R1)
 * and G^T M G, G^T H are the mass matrix and bias of the merged tree, a one-module assembly
 * without constraints. Its forward dynamics is the articulated-body algorithm (aba.c, O(n), no
 * mass matrix), integrated by the reference's RK4 (am_rk4) with unit quaternions; there is
 * nothing to project.
 * The multipliers follow from the accelerations through the unreduced equation of each module,
 *     J_lambda,m^T lambda = M_m q_ddot_m - H_m - Q_m   (base rows),          (R2)
 * solved constraint by constraint from the leaves of the constraint tree.
 *
 * The reduction holds on the constraint manifold. am_tree_step uses it when the state satisfies
 * the fixtures (positions, orientations and velocities) to TREE_TOL; otherwise (a state off the
 * manifold, e.g. an inconsistent x0) it runs the reference step (Baumgarte terms and projection),
 * which returns the state to the manifold.
 */
#include <math.h>
#include <string.h>

#include "kernels.h"

#define TREE_TOL 1e-12

/* Module index of the merged tree's first joint coordinate, per module. */
typedef struct { int joff[MM]; int sign[MM]; } TreeMap;

/* The merged tree of A as a one-module assembly R. Returns 0 if A is not one tree of floating
 * modules joined by fixtures (or the tree has more than MB bodies). */
static int merge_tree(const Assembly *A, Assembly *R, TreeMap *T) {
    int comp[MM];
    if (A->nmod < 2 || A->ncons != A->nmod - 1) return 0;
    for (int m = 0; m < A->nmod; m++) {
        if (!A->mod[m].floating) return 0;
        comp[m] = m;
    }
    for (int c = 0; c < A->ncons; c++) {
        if (A->ctype[c] != 0) return 0;
        int ka = comp[A->ca[c]], kb = comp[A->cb[c]];
        if (ka == kb) return 0; /* a cycle: then not all modules are joined */
        for (int m = 0; m < A->nmod; m++)
            if (comp[m] == kb) comp[m] = ka;
    }
    memset(R, 0, sizeof(*R));
    R->nmod = 1;
    memcpy(R->gravity, A->gravity, sizeof(R->gravity));
    Module *t = &R->mod[0];
    t->floating = 1;
    t->nb = 1;
    t->parent[0] = -1;
    for (int m = 0; m < A->nmod; m++) {
        const Module *M = &A->mod[m];
        int first = t->nb;
        if (first + M->nb - 1 > MB) return 0;
        T->joff[m] = first - 1;
        for (int k = 0; k < 10; k++) t->inertia[0][k] += M->inertia[0][k];
        for (int b = 1; b < M->nb; b++) {
            int i = first + b - 1;
            t->parent[i] = M->parent[b] == 0 ? 0 : first + M->parent[b] - 1;
            memcpy(t->Rp[i], M->Rp[b], sizeof(t->Rp[i]));
            memcpy(t->pp[i], M->pp[b], sizeof(t->pp[i]));
            memcpy(t->axis[i], M->axis[b], sizeof(t->axis[i]));
            memcpy(t->inertia[i], M->inertia[b], sizeof(t->inertia[i]));
        }
        t->nb += M->nb - 1;
    }
    return am_layout(R);
}

static const double *xi_of(const Assembly *A, const double *x, int m) { return x + 2 * A->nq + A->xioff[m]; }

/* 1 if x satisfies every fixture to TREE_TOL (positions, relative orientations, velocities);
 * T->sign[m] = +1/-1: the sign of module m's quaternion relative to the root's. */
static int on_manifold(const Assembly *A, const double *x, TreeMap *T) {
    int nq = A->nq;
    const double *x0 = xi_of(A, x, 0);
    for (int m = 0; m < A->nmod; m++) {
        const double *xm = xi_of(A, x, m);
        double d = x0[0] * xm[0] + x0[1] * xm[1] + x0[2] * xm[2] + x0[3] * xm[3];
        T->sign[m] = d < 0 ? -1 : 1;
        double dq = 0;
        for (int k = 0; k < 4; k++) dq = fmax(dq, fabs(xm[k] - T->sign[m] * x0[k]));
        if (!(dq <= TREE_TOL)) return 0;
        const double *qa = x + A->qoff[0], *qm = x + A->qoff[m];
        for (int k = 0; k < 3; k++)
            if (!(fabs(qa[k] - qm[k]) <= TREE_TOL)) return 0;
        for (int k = 0; k < 6; k++)
            if (!(fabs(qa[nq + k] - qm[nq + k]) <= TREE_TOL)) return 0;
    }
    return 1;
}

/* Reduced state xr = [q_r, v_r, xi_root] of the tree from the full state x (root base, all joints). */
static void to_tree(const Assembly *A, const Assembly *R, const TreeMap *T, const double *x, double *xr) {
    int nq = A->nq, nr = R->nq;
    for (int k = 0; k < 6; k++) {
        xr[k] = x[A->qoff[0] + k];
        xr[nr + k] = x[nq + A->qoff[0] + k];
    }
    for (int m = 0; m < A->nmod; m++)
        for (int j = 0; j < A->nv[m] - 6; j++) {
            xr[6 + T->joff[m] + j] = x[A->qoff[m] + 6 + j];
            xr[nr + 6 + T->joff[m] + j] = x[nq + A->qoff[m] + 6 + j];
        }
    memcpy(xr + 2 * nr, xi_of(A, x, 0), sizeof(double) * 4);
}

/* Full state x from the reduced one: every base is the root's (q_dot = G v). */
static void from_tree(const Assembly *A, const Assembly *R, const TreeMap *T, const double *xr, double *x) {
    int nq = A->nq, nr = R->nq;
    for (int m = 0; m < A->nmod; m++) {
        for (int k = 0; k < 6; k++) {
            x[A->qoff[m] + k] = xr[k];
            x[nq + A->qoff[m] + k] = xr[nr + k];
        }
        for (int j = 0; j < A->nv[m] - 6; j++) {
            x[A->qoff[m] + 6 + j] = xr[6 + T->joff[m] + j];
            x[nq + A->qoff[m] + 6 + j] = xr[nr + 6 + T->joff[m] + j];
        }
        double *xm = x + 2 * nq + A->xioff[m];
        for (int k = 0; k < 4; k++) xm[k] = T->sign[m] * xr[2 * nr + k];
    }
}

/* q_ddot (full) = G v_dot. */
static void accel_from_tree(const Assembly *A, const TreeMap *T, const double *vd, double *qdd) {
    for (int m = 0; m < A->nmod; m++) {
        for (int k = 0; k < 6; k++) qdd[A->qoff[m] + k] = vd[k];
        for (int j = 0; j < A->nv[m] - 6; j++) qdd[A->qoff[m] + 6 + j] = vd[6 + T->joff[m] + j];
    }
}

/* Loads of the tree: G^T Q. The bases coincide, so their body wrenches, world forces and base
 * damping coefficients add; the joints keep theirs. */
static void tree_loads(const Assembly *A, const TreeMap *T, const Loads *L, Loads *Lr) {
    memset(Lr, 0, sizeof(*Lr));
    for (int m = 0; m < A->nmod; m++) {
        int o = A->qoff[m];
        for (int k = 0; k < 6; k++) {
            Lr->base_wrench_body[0][k] += L->base_wrench_body[m][k];
            Lr->gen_force[k] += L->gen_force[o + k];
            Lr->damping[k] += L->damping[o + k];
        }
        for (int k = 0; k < 3; k++) Lr->base_force_world[0][k] += L->base_force_world[m][k];
        for (int j = 0; j < A->nv[m] - 6; j++) {
            Lr->gen_force[6 + T->joff[m] + j] = L->gen_force[o + 6 + j];
            Lr->damping[6 + T->joff[m] + j] = L->damping[o + 6 + j];
        }
    }
}

/* Solve the 6 x 6 system A^T y = b (A row-major with leading dimension ld), partial pivoting. */
static int solve6T(const double *A, int ld, const double *b, double *y) {
    double S[6][7];
    for (int i = 0; i < 6; i++) {
        for (int j = 0; j < 6; j++) S[i][j] = A[j * ld + i];
        S[i][6] = b[i];
    }
    for (int c = 0; c < 6; c++) {
        int p = c;
        for (int i = c + 1; i < 6; i++)
            if (fabs(S[i][c]) > fabs(S[p][c])) p = i;
        if (!(fabs(S[p][c]) > 0)) return 0;
        if (p != c)
            for (int j = 0; j < 7; j++) { double t = S[c][j]; S[c][j] = S[p][j]; S[p][j] = t; }
        for (int i = c + 1; i < 6; i++) {
            double f = S[i][c] / S[c][c];
            for (int j = c; j < 7; j++) S[i][j] -= f * S[c][j];
        }
    }
    for (int i = 5; i >= 0; i--) {
        double s = S[i][6];
        for (int j = i + 1; j < 6; j++) s -= S[i][j] * y[j];
        y[i] = s / S[i][i];
    }
    return 1;
}

/* The multipliers of Eq R2 from the accelerations qdd at x: peel the constraint tree from its
 * leaves (a module with one unsolved constraint left gives that constraint's lambda). */
/* multipliers with the terms M, H, J at x given (from am_terms). */
static int multipliers_terms(const Assembly *A, const Loads *L, const double *x, const double *M, const double *H,
                             const double *J, const double *qdd, double *lam) {
    int nq = A->nq;
    double Q[MQ], w[MM][6];
    int done[MC] = {0};
    am_gen_forces(A, L, x, Q);
    for (int m = 0; m < A->nmod; m++)
        for (int k = 0; k < 6; k++) {
            int i = A->qoff[m] + k;
            double s = -H[i] - Q[i];
            for (int j = 0; j < nq; j++) s += M[i * nq + j] * qdd[j];
            w[m][k] = s;
        }
    for (int n = 0; n < A->ncons; n++) {
        int c = -1, m = -1;
        for (int mm = 0; mm < A->nmod && c < 0; mm++) {
            int cnt = 0, last = -1;
            for (int cc = 0; cc < A->ncons; cc++)
                if (!done[cc] && (A->ca[cc] == mm || A->cb[cc] == mm)) { cnt++; last = cc; }
            if (cnt == 1) { c = last; m = mm; }
        }
        if (c < 0) return 0;
        if (!solve6T(J + 6 * c * nq + A->qoff[m], nq, w[m], lam + 6 * c)) return 0;
        done[c] = 1;
        int other = A->ca[c] == m ? A->cb[c] : A->ca[c];
        const double *Jo = J + 6 * c * nq + A->qoff[other];
        for (int k = 0; k < 6; k++)
            for (int i = 0; i < 6; i++) w[other][k] -= Jo[i * nq + k] * lam[6 * c + i];
    }
    return 1;
}

static int multipliers(const Assembly *A, const Loads *L, const double *x, const double *qdd, double *lam) {
    double M[MQ * MQ], H[MQ], J[ML * MQ];
    am_terms(A, x, M, H, J, 0, 0);
    return multipliers_terms(A, L, x, M, H, J, qdd, lam);
}

/*
 * Accelerations q_ddot (nq) and multipliers lambda (nlam) by the fast path (Eq R1, R2).
 * Returns 1, or 0 if A is not one tree, x is off the manifold, or a matrix is singular.
 */
int am_tree_accel(const Assembly *A, const Loads *L, const double *x, double *qdd, double *lam) {
    Assembly R;
    TreeMap T;
    Loads Lr;
    double xr[2 * MQ + 4 * MM], xd[2 * MQ + 4 * MM];
    if (!merge_tree(A, &R, &T) || !on_manifold(A, x, &T)) return 0;
    to_tree(A, &R, &T, x, xr);
    tree_loads(A, &T, L, &Lr);
    if (!am_tree_deriv(&R, &Lr, xr, xd, 0)) return 0;
    accel_from_tree(A, &T, xd + R.nq, qdd);
    return lam ? multipliers(A, L, x, qdd, lam) : 1;
}

/* lambda at x by the fast path (Eq R1, R2) with the terms M, H, J at x given (from am_terms: the
 * FMU's communication step computes them once for lambda, the residual and the energy). Returns 0
 * if the fast path does not apply at x or a matrix is singular. */
int am_tree_lambda(const Assembly *A, const Loads *L, const double *x, const double *M, const double *H,
                   const double *J, double *lam) {
    double qdd[MQ];
    if (!am_tree_accel(A, L, x, qdd, 0)) return 0;
    return multipliers_terms(A, L, x, M, H, J, qdd, lam);
}

/* 1 if the fast path applies to A (one tree of fixtures) at x (on the manifold). */
int am_tree_applies(const Assembly *A, const double *x) {
    Assembly R;
    TreeMap T;
    return merge_tree(A, &R, &T) && on_manifold(A, x, &T);
}

/*
 * am_step by the fast path where it applies (see the top of this file), else by the reference.
 * Returns 1 (fast path), 2 (reference step) or 0 (failure, as am_step: x holds the last good state).
 */
int am_tree_step(const Assembly *A, const Loads *L, double *x, double h, int nsub, double *lam) {
    Assembly R;
    TreeMap T;
    Loads Lr;
    double xr[2 * MQ + 4 * MM], xd[2 * MQ + 4 * MM], qdd[MQ];
    if (!merge_tree(A, &R, &T) || !on_manifold(A, x, &T))
        return am_step(A, L, x, h, nsub, lam) ? 2 : 0;
    to_tree(A, &R, &T, x, xr);
    tree_loads(A, &T, L, &Lr);
    int ok = am_rk4(&R, &Lr, xr, h, nsub, am_tree_deriv);
    from_tree(A, &R, &T, xr, x);
    if (!ok) return 0;
    if (lam) {
        if (!am_tree_deriv(&R, &Lr, xr, xd, 0)) return 0;
        accel_from_tree(A, &T, xd + R.nq, qdd);
        if (!multipliers(A, L, x, qdd, lam)) return 0;
    }
    return 1;
}
