/* One loop of the RD2 law (rd2.py: loop_law, Eq 50-61) and its parameter adaptation
 * (aerial.py: _adapt: dead zone, leakage, projection onto the box). */
#include "rd2_internal.h"

/* R^-1 of Eq 57 with the robust term: G = c_w S_rows J_h M^-1 Phi W (Eq 50), scaled at run time so
 * that h c1 lambda_max(R^-1 K^T K) <= bound (spec 3.0 rule 1), exactly: s <= 1 / lambda_max(Dm KKh GG
 * KKh Dm) (rd2.loop_law). Returns the scale s of G G^T (1 when c_w = 0 or the bound holds). */
static double robust_Rinv(const Config *c, const Gains *g, const double *A_h, double *Rinv)
{
    const int n = NQ, ny = g->ny;
    double G_scale = 1.0;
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
            if (g->base_over) {
                G_scale = 0.0;
            } else {
                double T1[NMAX * NMAX], T2[NMAX * NMAX], S[NMAX * NMAX], tr = 0.0;
                matmul(ny, ny, ny, g->KKh, GG, T1);
                matmul(ny, ny, ny, T1, g->KKh, T2);
                matmul(ny, ny, ny, g->Dm, T2, T1);
                matmul(ny, ny, ny, T1, g->Dm, S);
                for (int i = 0; i < ny; i++) tr += S[i * ny + i];
                if (tr > 1.0) {   /* trace >= lambda_max for a PSD matrix: cheap common case */
                    double l_G = sym_max_eig(ny, S);
                    if (l_G > 1.0 + BOUND_TIE_RTOL) G_scale = 1.0 / l_G;   /* rd2.BOUND_TIE_RTOL */
                }
            }
        }
        for (int i = 0; i < ny * ny; i++) Rinv[i] = G_scale * GG[i] + g->base_Rinv[i];   /* Eq 57 */
    } else {
        memcpy(Rinv, g->base_Rinv, sizeof(double) * ny * ny);
    }
    return G_scale;
}

/* The accelerations of Eq 25: [J_h; S_i; J_lambda] q_ddot = [r_dd - b_h (+ psi); q_ddot_i; -Jdot q_dot],
 * solved for the reference part qref (without psi) and the whole qdd. */
static int loop_accelerations(const Model *m, int ny, const double *r_dd, const double *psi, double *qref,
                              double *qdd)
{
    const int n = NQ;
    double C[NQ * NQ], sol[NQ * 2];
    int row = 0, err;
    for (int i = 0; i < ny; i++, row++) {
        memcpy(C + row * n, m->Jh + i * n, sizeof(double) * n);
        sol[2 * row] = r_dd[i] - m->bh[i]; sol[2 * row + 1] = psi[i];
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
    for (int i = 0; i < n; i++) { qref[i] = sol[2 * i]; qdd[i] = sol[2 * i] + sol[2 * i + 1]; }
    return 0;
}

/* The regressor of Eq 28 at the accelerations qdd: J_h M^-1 Phi (H_k - M_k q_ddot), ny x NTH. */
static void loop_regressor(const Model *m, const double *A_h, int ny, const double *qdd, double *FL)
{
    const int n = NQ;
    double Z[NQ * NTH], mq[NQ];
    for (int k = 0; k < NTH; k++) {
        matvec(n, n, m->Mk + k * n * n, qdd, mq);
        for (int i = 0; i < n; i++) Z[i * NTH + k] = m->Hk[k * n + i] - mq[i];
    }
    matmul(ny, n, NTH, A_h, Z, FL);
}

/* lambda_max(Gamma^-1/2 Reg^T K^T K Reg Gamma^-1/2): the adaptation loop's gain. */
static double adaptation_gain(const Config *c, const Gains *g, const double *Reg)
{
    const int ny = g->ny;
    double KR[NMAX * NTH], Q[NTH * NTH];
    matmul(ny, ny, NTH, g->KK, Reg, KR);
    for (int k = 0; k < NTH; k++)
        for (int l = 0; l < NTH; l++) {
            double v = 0.0;
            for (int i = 0; i < ny; i++) v += Reg[i * NTH + k] * KR[i * NTH + l];
            Q[k * NTH + l] = sqrt(c->Gamma_inv[k] * c->Gamma_inv[l]) * v;
        }
    return sym_max_eig(NTH, Q);
}

int loop_law(const Config *c, const Model *m, const Gains *g, const double *e_I, const double *e_P,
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
    o->G_scale = robust_Rinv(c, g, A_h, Rinv);
    double RKK[NMAX * NMAX];
    matmul(ny, ny, ny, Rinv, g->KK, RKK);
    for (int i = 0; i < ny * ny; i++) o->B[i] = -g->c1 * RKK[i];
    matvec(ny, ny, o->B, o->eps, o->psi);                              /* Eq 54 with the c1 of Eq 65 */
    double qdd[NQ], qref[NQ];
    if ((err = loop_accelerations(m, ny, r_dd, o->psi, qref, qdd))) return err;
    /* F + L_1(psi_PID) = J_h M^-1 Phi (H_k - M_k q_ddot) (Eq 28) */
    double FL[NMAX * NTH];
    loop_regressor(m, A_h, ny, qdd, FL);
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
        loop_regressor(m, A_h, ny, qref, Fr);
        Reg = Fr;
    }
    matTvec(ny, NTH, Reg, KKe, td);                                    /* Eq 61 */
    for (int k = 0; k < NTH; k++) o->theta_dot[k] = c->Gamma_inv[k] * td[k];
    o->lam_a = 0.0;
    if (c->lam_a_max > 0) o->lam_a = adaptation_gain(c, g, Reg);
    double T1[NMAX * NMAX], S[NMAX * NMAX];
    matmul(ny, ny, ny, g->KKh, Rinv, T1);
    matmul(ny, ny, ny, T1, g->KKh, S);
    o->hg = c->h * g->c1 * sym_max_eig(ny, S);
    return 0;
}

/* ------------------------------------------------------------------ helpers of the aerial law */
double knorm(const Gains *g, const double *eps)
{   /* ||K eps|| */
    double v[NMAX], s = 0.0;
    matvec(g->ny, g->ny, g->K, eps, v);
    for (int i = 0; i < g->ny; i++) s += v[i] * v[i];
    return sqrt(s);
}

int adapt(const Config *c, const double *th, const double *td_in, double enorm, double lam_a,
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
