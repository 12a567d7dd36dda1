/* The RD2 law of the aerial manipulator, compiled: one call per control sample (rd2_step, the
 * multi-loop law of aerial.py; the rest of the law is in rd2_loop.c, rd2_composite.c, rd2_dob.c,
 * rd2_acceleration.c, rd2_reference.c and rd2_linalg.h, sharing rd2_internal.h).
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
 * dead zone; leakage; disturbance_observer off / on / matched. Matrices are row-major. Compiled with -ffp-contract=off (no fused
 * multiply-add) so that every process computes bit-identical numbers.
 */
#include "rd2_internal.h"

int rd2_sizeof_config(void) { return (int)sizeof(Config); }
int rd2_state_len(void) { return S_LEN; }
int rd2_telemetry_len(void) { return T_LEN; }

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

/* The attitude reference of the multi-loop law (aerial.py: _step_ua): body z along Eq 70's thrust
 * direction m_hat (r_ddot + psi_2,rho + c_G e_z), tilt-limited, with its analytic derivatives
 * (e1_dot along the ideal loop with the UAV acceleration acc, rd2_acceleration.c; docs/controller.md). */
typedef struct {
    double f_cmd[3], xi_r[4], w_r[3], wd_r[3];
    int tilt_limited;
} AttitudeRef;

static void thrust_attitude_reference(const Config *c, const double *st, double mhat, const double *rp,
                                      const double *ryaw, const Loop *r1, const double *eP1,
                                      const double *eD1, const double *acc, const double *d_F, AttitudeRef *ar)
{   /* d_F: the disturbance observer's UAV force rows (world N) under disturbance_observer on, else
     * NULL: the thrust vector m_hat (r_ddot + psi_2 + g e_z) - d_F and the measured acceleration
     * acc + d_F / m_hat, d_F held in the derivatives (D5, disturbance_observer.py) */
    const double g = c->gravity;
    double fz_min = c->min_lift_fraction * mhat * g;
    double f_raw[3];
    for (int i = 0; i < 3; i++) f_raw[i] = mhat * (rp[6 + i] + r1->psi2[i] + (i == 2 ? g : 0.0));
    if (d_F) for (int i = 0; i < 3; i++) f_raw[i] = f_raw[i] - d_F[i];
    limit_tilt(f_raw, c->max_tilt, fz_min, ar->f_cmd);
    ar->tilt_limited = 0;
    for (int i = 0; i < 3; i++) if (fabs(ar->f_cmd[i] - f_raw[i]) > 1e-12) ar->tilt_limited = 1;
    double e1[18], de[18], dde[18], psi_d[6], psi_dd[6];
    for (int i = 0; i < 6; i++) { e1[i] = st[S_EI1 + i]; e1[6 + i] = eP1[i]; e1[12 + i] = eD1[i]; }
    /* Kpsi e = k_i B e_I + k_p B e_P + B e_D */
    const double ki = c->g1.k[0], kp = c->g1.k[1];
#define KPSI(vec, out) do { double a_[6], b_[6], d_[6]; \
        matvec(6, 6, r1->B, (vec), a_); matvec(6, 6, r1->B, (vec) + 6, b_); matvec(6, 6, r1->B, (vec) + 12, d_); \
        for (int i_ = 0; i_ < 6; i_++) (out)[i_] = (ki * a_[i_] + kp * b_[i_]) + d_[i_]; } while (0)
    double psi_e[6];
    KPSI(e1, psi_e);
    for (int i = 0; i < 6; i++) { de[i] = e1[6 + i]; de[6 + i] = e1[12 + i]; de[12 + i] = psi_e[i]; }
    for (int i = 0; i < 3; i++) de[12 + i] = (d_F ? acc[i] + d_F[i] / mhat : acc[i]) - rp[6 + i];
    KPSI(de, psi_d);
    for (int i = 0; i < 6; i++) { dde[i] = de[6 + i]; dde[6 + i] = de[12 + i]; dde[12 + i] = psi_d[i]; }
    KPSI(dde, psi_dd);
#undef KPSI
    double fd[3], fdd[3];
    for (int i = 0; i < 3; i++) { fd[i] = mhat * (rp[9 + i] + psi_d[i]); fdd[i] = mhat * (rp[12 + i] + psi_dd[i]); }
    analytic_attitude_reference(c, f_raw, fd, fdd, ryaw, fz_min, ar->xi_r, ar->w_r, ar->wd_r);
}

/* The inner loop's output Jacobian J2 / b2 (y2 = [z, delta, xi_err]), its input Jacobian J_u^T
 * (Eq 66, 68; dynamics.aerial_manipulator.input_jacobian_T), the selector S2 of its internal states
 * [rho_x, rho_y] and their accelerations from Eq 70 (aerial.py: _step_ua). */
static void ua_input_jacobian_T(const Config *c, const double *R1, double *JuT2)
{   /* J_u^T of the rotor thrusts and joint torques (NQ x 7, zero-initialised; Eq 66, 68) */
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 4; j++) {
            double s = 0.0;
            for (int k = 0; k < 3; k++) s += R1[3 * i + k] * c->B[(3 + k) * 4 + j];
            JuT2[i * 7 + j] = s;
            JuT2[(3 + i) * 7 + j] = c->B[i * 4 + j];
        }
    for (int i = 0; i < 3; i++) JuT2[(12 + i) * 7 + 4 + i] = 1.0;
}

static void fa_input_jacobian_T(double *JuT)
{   /* J_u^T of the fully actuated law's [u_vf, u_vtau, u_tau] (NQ x 9, zero-initialised) */
    for (int i = 0; i < 3; i++) { JuT[i * 9 + i] = 1.0; JuT[(3 + i) * 9 + 3 + i] = 1.0; JuT[(12 + i) * 9 + 6 + i] = 1.0; }
}

static int input_jacobian_T(const Config *c, const double *x, double *JuT)
{   /* J_u^T of the applied command at x (NQ x nu, zero-initialised): nu (disturbance_observer._dob_input_T) */
    if (c->variant == 1) { fa_input_jacobian_T(JuT); return 9; }
    double R1[9];
    to_matrix(x + 30, R1);
    ua_input_jacobian_T(c, R1, JuT);
    return 7;
}

/* d_F (NULL: observer off): the observer's UAV force rows (world N); the horizontal accelerations of
 * the tilted thrust become (rho_dd_z + g - d_F,z / m_hat) f_xy / f_z + d_F,xy / m_hat
 * (disturbance_observer.xy_acceleration). */
static void inner_loop_maps(const Config *c, const double *R1, const double *Ja, const double *ba,
                            const double *f_cmd, double rho_dd_z, const double *d_F, double mhat, double *J2,
                            double *b2, double *JuT2, double *S2, double *qdd_i2)
{
    const double g = c->gravity;
    J2[2] = 1.0;
    for (int i = 0; i < 3; i++) {
        J2[(1 + i) * NQ + 12 + i] = 1.0;
        for (int j = 0; j < 3; j++) J2[(4 + i) * NQ + 3 + j] = Ja[3 * i + j];
        b2[4 + i] = ba[i];
    }
    /* Eq 70: the x/y accelerations from the thrust direction and the outer loop's z acceleration */
    double fz = fabs(f_cmd[2]) > 1e-6 ? f_cmd[2] : 1e-6;
    if (d_F) {
        qdd_i2[0] = (rho_dd_z + g - d_F[2] / mhat) * f_cmd[0] / fz + d_F[0] / mhat;
        qdd_i2[1] = (rho_dd_z + g - d_F[2] / mhat) * f_cmd[1] / fz + d_F[1] / mhat;
    } else {
        qdd_i2[0] = (rho_dd_z + g) * f_cmd[0] / fz;
        qdd_i2[1] = (rho_dd_z + g) * f_cmd[1] / fz;
    }
    ua_input_jacobian_T(c, R1, JuT2);
    S2[0] = 1.0; S2[NQ + 1] = 1.0;
}

/* The model-based PD of Eq 10 (law pd): K_P = c1 R^-1 K^T K k_p, K_D = c1 R^-1 K^T K (aerial.py: _pd). */
static void pd_command(const Config *c, const Loop *r2, const double *eP2, const double *eD2, double *u)
{
    double RK[49], e[7], psi[7], lp[7];
    matmul(7, 7, 7, c->g2.base_Rinv, c->g2.KK, RK);
    for (int i = 0; i < 7; i++) e[i] = c->g2.k[1] * eP2[i] + eD2[i];
    for (int i = 0; i < 49; i++) RK[i] = -c->g2.c1 * RK[i];
    matvec(7, 7, RK, e, psi);
    matvec(7, 7, r2->Lud, psi, lp);
    for (int i = 0; i < 7; i++) u[i] = r2->u_f[i] + lp[i];
}

/* The outer loop's maps (y1 = [rho1, delta], u1 = [u_vf, u_tau]): output Jacobian J1, input
 * Jacobian JuT1 and the selector S1 of its internal states (the UAV attitude); zero-initialised. */
static void outer_loop_maps(double *J1, double *JuT1, double *S1)
{
    for (int i = 0; i < 3; i++) {
        J1[i * NQ + i] = 1.0; J1[(3 + i) * NQ + 12 + i] = 1.0;
        JuT1[i * 6 + i] = 1.0; JuT1[(12 + i) * 6 + 3 + i] = 1.0;
        S1[i * NQ + 3 + i] = 1.0;
    }
}

/* The multi-loop law's telemetry record (T_LEN entries; aerial.py: Telemetry). */
static void ua_telemetry(const Config *c, const double *eP1, const double *ya, const double *so, double hg,
                         int flags, const double *xi_r, const Loop *r1, double enorm, double *tel)
{
    for (int i = 0; i < 3; i++) { tel[i] = eP1[i]; tel[3 + i] = eP1[3 + i]; tel[6 + i] = 2 * ya[i]; }
    memcpy(tel + 9, so + S_TH, NTH * sizeof(double));
    tel[13] = c->s_W; tel[14] = hg; tel[15] = flags;
    memcpy(tel + 16, xi_r, 4 * sizeof(double));
    memcpy(tel + 20, r1->u, 3 * sizeof(double));
    tel[23] = enorm;
}

static int step_ua(const Config *c, double t, const double *x, const double *M0, const double *Minv, const double *H,
                   const double *J, const double *Jd, const double *Mk, const double *Hk,
                   const double *MinvPhi, const double *X, const PeriodMeans *pm, const double *st, double *so,
                   double *u, double *tel)
{
    const double *q = x, *qd = x + NQ, *xi1 = x + 30;
    const double *th = st + S_TH;
    const int literal = c->adaptation == 1;
    int err;
    double rp[15], rj[9], ryaw[3], ro[8];
    references(c, t, x, st, 4, rp, rj, ryaw, ro);
    /* ---------------- outer loop: y1 = [rho1, delta], u1 = [u_vf, u_tau] */
    static const double zero[NQ] = {0};
    double J1[6 * NQ] = {0}, JuT1[NQ * 6] = {0}, S1[3 * NQ] = {0};
    outer_loop_maps(J1, JuT1, S1);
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
    double R1[9];
    to_matrix(xi1, R1);
    AttitudeRef ar;
    double acc[3];
    if ((err = position_acceleration(c, st, mhat, R1, rj, M0, Mk, H, J, Jd, acc))) return err;
    /* the observer's UAV force rows: in the attitude reference under on (D5), in the inner loop's
     * horizontal accelerations under on and matched (aerial.py: _attitude_reference, _inner_loop) */
    const double *d_F = c->dob ? so + S_DOB : NULL;
    thrust_attitude_reference(c, st, mhat, rp, ryaw, &r1, eP1, eD1, acc, c->dob == 1 ? d_F : NULL, &ar);
    const double *f_cmd = ar.f_cmd, *xi_r = ar.xi_r, *w_r = ar.w_r, *wd_r = ar.wd_r;
    const int tilt_limited = ar.tilt_limited;
    /* ---------------- inner loop: y2 = [z, delta, xi_err], u2 = [u_f, u_tau] */
    double ya[3], yda[3], Ja[9], ba[3];
    att_error(xi1, xi_r, qd + 3, w_r, wd_r, ya, yda, Ja, ba);
    double J2[7 * NQ] = {0}, b2[7] = {0}, JuT2[NQ * 7] = {0}, S2[2 * NQ] = {0}, qdd_i2[2];
    inner_loop_maps(c, R1, Ja, ba, f_cmd, rp[8] + r1.psi2[2], d_F, mhat, J2, b2, JuT2, S2, qdd_i2);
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
    if (c->law == 2) pd_command(c, &r2, eP2, eD2, u);
    int nsat = desaturate(u, c->thrust_min, c->thrust_max);
    int nclamp = clamp_joint_torques(u + 4, c->tau_max);
    double enorm = knorm(&c->g1, r1.eps);   /* ||K1 eps||: the update (dead zone, e-modification) and telemetry */
    int flags = (nsat ? FLAG_SATURATED : 0) | (nclamp ? FLAG_TORQUE_LIMITED : 0);
    /* ---------------- integrals and parameter update (outer loop only), frozen while an actuator is at its limit */
    double td_pred[NTH];
    const double *tdp = NULL;
    if (c->adaptation == 3) {
        if ((err = composite_term(c, pm, th, st + S_CP, so + S_CP, td_pred))) return err;
        tdp = td_pred;
    }
    if (c->adaptation == 3 || c->dob) composite_command(pm->N, JuT2, 7, u, so + S_CP);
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
    ua_telemetry(c, eP1, ya, so, hg, flags, xi_r, &r1, enorm, tel);
    return 0;
}

/* ------------------------------------------------------------------ fully actuated (aerial.py: _step_fa) */
static int step_fa(const Config *c, double t, const double *x, const double *Minv, const double *H,
                   const double *J, const double *Jd, const double *Mk, const double *Hk,
                   const double *MinvPhi, const double *X, const PeriodMeans *pm, const double *st, double *so,
                   double *u, double *tel)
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
    }
    fa_input_jacobian_T(JuT);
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
    memcpy(u, r.u, 9 * sizeof(double));
    int nclamp = clamp_joint_torques(u + 6, c->tau_max);
    int flags = nclamp ? (FLAG_TORQUE_LIMITED | FLAG_FROZEN) : 0;
    double enorm = knorm(&c->g1, r.eps);
    double td_pred[NTH];
    const double *tdp = NULL;
    if (c->adaptation == 3) {
        if ((err = composite_term(c, pm, th, st + S_CP, so + S_CP, td_pred))) return err;
        tdp = td_pred;
    }
    if (c->adaptation == 3 || c->dob) composite_command(pm->N, JuT, 9, u, so + S_CP);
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
    PeriodMeans pm;
    int err;
    memcpy(so, st, S_LEN * sizeof(double));
    model_at(c, M0, H0, Mk, Hk, st + S_TH, M, H);
    if (c->adaptation == 3 && c->cp_damp_law && (err = compensate_damping(c, x + NQ, st + S_CP, H))) return err;
    if (c->adaptation == 3 || c->dob) {   /* the reduced equations' period means: composite and the observer */
        double JuT[NQ * NMAX] = {0};
        int nu = input_jacobian_T(c, x, JuT);
        if ((err = period_rows(c, J, M0, H0, Mk, Hk, JuT, nu, x + NQ, st + S_CP, so + S_CP, &pm))) return err;
    }
    if (c->dob) {   /* D2-D4: the estimate of this sample in the law's model (aerial.py: _observed) */
        if ((err = dob_observe(c, &pm, st, so))) return err;
        dob_cancel(so + S_DOB, H);
    }
    if ((err = inv_spd(NQ, M, Minv))) return err;
    if ((err = constrained_inverse(Minv, J, MinvPhi, X))) return err;
    if (c->variant == 0) return step_ua(c, t, x, M0, Minv, H, J, Jd, Mk, Hk, MinvPhi, X, &pm, st, so, u, tel);
    return step_fa(c, t, x, Minv, H, J, Jd, Mk, Hk, MinvPhi, X, &pm, st, so, u, tel);
}
