/* References of the compiled RD2 law (reference.py, aerial.py): the position and joint
 * trajectories, the attitude reference from the thrust direction (with the tilt limit and its
 * analytic derivative), the start-up blend, and the attitude error. */
#include "rd2_internal.h"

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

void limit_tilt(const double *f, double max_tilt, double fz_min, double *o)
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
void analytic_attitude_reference(const Config *c, const double *f, const double *fd, const double *fdd,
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
void references(const Config *c, double t, const double *x, const double *st, int pos_order,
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
void att_error(const double *xi, const double *xi_r, const double *w, const double *w_r, const double *wd_r,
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
