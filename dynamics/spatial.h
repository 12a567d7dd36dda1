/*
 * Spatial-vector helpers shared by the compiled kernels (kernels.c, aba.c): 3x3 algebra,
 * quaternions, module kinematics, spatial inertia and cross products, motion and force transforms
 * (Featherstone, "Rigid Body Dynamics Algorithms", 2008, ch. 2). Spatial vectors are
 * [angular; linear]; 3x3 matrices row-major. Static: every kernel file gets its own copy.
 */
#ifndef MRS_SPATIAL_H
#define MRS_SPATIAL_H

#include <math.h>
#include <string.h>

#include "kernels.h"

/* ------------------------------------------------------------------ small linear algebra */
static inline void m3v(const double *R, const double *v, double *o) {
    o[0] = R[0] * v[0] + R[1] * v[1] + R[2] * v[2];
    o[1] = R[3] * v[0] + R[4] * v[1] + R[5] * v[2];
    o[2] = R[6] * v[0] + R[7] * v[1] + R[8] * v[2];
}
static inline void m3tv(const double *R, const double *v, double *o) {
    o[0] = R[0] * v[0] + R[3] * v[1] + R[6] * v[2];
    o[1] = R[1] * v[0] + R[4] * v[1] + R[7] * v[2];
    o[2] = R[2] * v[0] + R[5] * v[1] + R[8] * v[2];
}
static inline void m3m(const double *A, const double *B, double *C) {
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            C[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
}
static inline void cross(const double *a, const double *b, double *o) {
    double t0 = a[1] * b[2] - a[2] * b[1], t1 = a[2] * b[0] - a[0] * b[2], t2 = a[0] * b[1] - a[1] * b[0];
    o[0] = t0; o[1] = t1; o[2] = t2;
}
static inline void quat_to_R(const double *q, double *R) {
    double w = q[0], x = q[1], y = q[2], z = q[3];
    R[0] = 1 - 2 * (y * y + z * z); R[1] = 2 * (x * y - w * z);     R[2] = 2 * (x * z + w * y);
    R[3] = 2 * (x * y + w * z);     R[4] = 1 - 2 * (x * x + z * z); R[5] = 2 * (y * z - w * x);
    R[6] = 2 * (x * z - w * y);     R[7] = 2 * (y * z + w * x);     R[8] = 1 - 2 * (x * x + y * y);
}
static inline void qmul(const double *a, const double *b, double *o) {
    double w = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
    double x = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
    double y = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
    double z = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
    o[0] = w; o[1] = x; o[2] = y; o[3] = z;
}
static inline void axis_angle_R(const double *u, double th, double *R) {
    double c = cos(th), s = sin(th), v = 1 - c, x = u[0], y = u[1], z = u[2];
    R[0] = c + x * x * v;     R[1] = x * y * v - z * s; R[2] = x * z * v + y * s;
    R[3] = y * x * v + z * s; R[4] = c + y * y * v;     R[5] = y * z * v - x * s;
    R[6] = z * x * v - y * s; R[7] = z * y * v + x * s; R[8] = c + z * z * v;
}

/* ------------------------------------------------------------------ module kinematics + RNEA */
typedef struct {
    double R[MB][9];    /* body orientation in the world */
    double p[MB][3];    /* body origin in the world */
    double E[MB][9];    /* rotation parent -> body coordinates (R_pb^T) */
    double r[MB][3];    /* body origin in parent coordinates */
} Kin;

/* Base pose of module m from the state x. */
static inline void base_pose(const Assembly *A, int m, const double *x, double *R, double *p, const double **xi_out) {
    const Module *M = &A->mod[m];
    if (M->floating) {
        const double *q = x + A->qoff[m];
        const double *xi = x + 2 * A->nq + A->xioff[m];
        quat_to_R(xi, R);
        p[0] = q[0]; p[1] = q[1]; p[2] = q[2];
        if (xi_out) *xi_out = xi;
    } else {
        memcpy(R, M->base_R, sizeof(double) * 9);
        memcpy(p, M->base_p, sizeof(double) * 3);
        if (xi_out) *xi_out = 0;
    }
}

static inline void kinematics(const Assembly *A, int m, const double *x, Kin *K) {
    const Module *M = &A->mod[m];
    base_pose(A, m, x, K->R[0], K->p[0], 0);
    const double *delta = x + A->qoff[m] + (M->floating ? 6 : 0);
    for (int i = 1; i < M->nb; i++) {
        double Rj[9], Rpb[9];
        axis_angle_R(M->axis[i], delta[i - 1], Rj);
        m3m(M->Rp[i], Rj, Rpb);
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++) K->E[i][3 * a + b] = Rpb[3 * b + a];
        memcpy(K->r[i], M->pp[i], sizeof(double) * 3);
        int pa = M->parent[i];
        m3m(K->R[pa], Rpb, K->R[i]);
        double t[3];
        m3v(K->R[pa], M->pp[i], t);
        for (int a = 0; a < 3; a++) K->p[i][a] = K->p[pa][a] + t[a];
    }
}

/* Spatial inertia times motion vector, inertia params in[10] about the body origin. */
static inline void inertia_mul(const double *in, const double *v, double *f) {
    double m = in[0];
    const double *h = in + 1;
    double w0 = v[0], w1 = v[1], w2 = v[2];
    double Iw0 = in[4] * w0 + in[7] * w1 + in[8] * w2;
    double Iw1 = in[7] * w0 + in[5] * w1 + in[9] * w2;
    double Iw2 = in[8] * w0 + in[9] * w1 + in[6] * w2;
    double hxv[3], hxw[3];
    cross(h, v + 3, hxv);
    cross(h, v, hxw);
    f[0] = Iw0 + hxv[0]; f[1] = Iw1 + hxv[1]; f[2] = Iw2 + hxv[2];
    f[3] = m * v[3] - hxw[0]; f[4] = m * v[4] - hxw[1]; f[5] = m * v[5] - hxw[2];
}
/* motion cross motion: v x u */
static inline void crm(const double *v, const double *u, double *o) {
    double a[3], b[3], c[3];
    cross(v, u, a);
    cross(v, u + 3, b);
    cross(v + 3, u, c);
    o[0] = a[0]; o[1] = a[1]; o[2] = a[2];
    o[3] = b[0] + c[0]; o[4] = b[1] + c[1]; o[5] = b[2] + c[2];
}
/* motion cross force: v x* f */
static inline void crf(const double *v, const double *f, double *o) {
    double a[3], b[3], c[3];
    cross(v, f, a);
    cross(v + 3, f + 3, b);
    cross(v, f + 3, c);
    o[0] = a[0] + b[0]; o[1] = a[1] + b[1]; o[2] = a[2] + b[2];
    o[3] = c[0]; o[4] = c[1]; o[5] = c[2];
}
/* parent -> child motion transform */
static inline void xmot(const double *E, const double *r, const double *vp, double *vc) {
    double t[3];
    cross(vp, r, t); /* omega x r */
    double lin[3] = {vp[3] + t[0], vp[4] + t[1], vp[5] + t[2]};
    m3v(E, vp, vc);
    m3v(E, lin, vc + 3);
}
/* child -> parent force transform (X^T) */
static inline void xfrc(const double *E, const double *r, const double *fc, double *fp) {
    double n[3], f[3], t[3];
    m3tv(E, fc, n);
    m3tv(E, fc + 3, f);
    cross(r, f, t);
    fp[0] = n[0] + t[0]; fp[1] = n[1] + t[1]; fp[2] = n[2] + t[2];
    fp[3] = f[0]; fp[4] = f[1]; fp[5] = f[2];
}

/* Inertia parameters (about the child origin, child coords) expressed about the parent origin in
 * parent coords: h' = R h + m r, I' = R I R^T - [r]x[Rh]x - [Rh]x[r]x - m [r]x[r]x, R = E^T. */
static inline void inertia_to_parent(const double *E, const double *r, const double *in, double *out) {
    double m = in[0], h[3], Rh[3];
    h[0] = in[1]; h[1] = in[2]; h[2] = in[3];
    m3tv(E, h, Rh);
    double I[9] = {in[4], in[7], in[8], in[7], in[5], in[9], in[8], in[9], in[6]}, T[9], RI[9];
    /* R I R^T with R = E^T: T = E^T I, then T E */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            T[3 * i + j] = E[i] * I[j] + E[3 + i] * I[3 + j] + E[6 + i] * I[6 + j];
    m3m(T, E, RI);
    /* -[a]x[b]x = (a.b) I - b a^T */
    double rb = r[0] * Rh[0] + r[1] * Rh[1] + r[2] * Rh[2], rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double d = (i == j);
            RI[3 * i + j] += (rb * d - Rh[i] * r[j]) + (rb * d - r[i] * Rh[j]) + m * (rr * d - r[i] * r[j]);
        }
    out[0] = m;
    out[1] = Rh[0] + m * r[0]; out[2] = Rh[1] + m * r[1]; out[3] = Rh[2] + m * r[2];
    out[4] = RI[0]; out[5] = RI[4]; out[6] = RI[8]; out[7] = RI[1]; out[8] = RI[2]; out[9] = RI[5];
}

/* Quaternion rates xi_dot = 0.5 xi (x) [0, omega] of every floating base (Eq 2 / 67) into xd. */
static inline void quat_rates(const Assembly *A, const double *x, double *xd) {
    int nq = A->nq;
    for (int m = 0; m < A->nmod; m++) {
        if (!A->mod[m].floating) continue;
        const double *xi = x + 2 * nq + A->xioff[m];
        const double *w = x + nq + A->qoff[m] + 3;
        double pw[4] = {0, w[0], w[1], w[2]}, d[4];
        qmul(xi, pw, d);
        for (int k = 0; k < 4; k++) xd[2 * nq + A->xioff[m] + k] = 0.5 * d[k];
    }
}

#endif
