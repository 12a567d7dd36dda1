/* Composite adaptation of the compiled RD2 law (composite.py): the free-velocity basis of the
 * constrained assembly, the period means of its reduced equations (shared with the disturbance
 * observer, rd2_dob.c), the damping compensation, and the prediction-error term of the update. */
#include "rd2_internal.h"

/* ------------------------------------------------------------------ composite adaptation (composite.py) */
const int I_FREE[NF] = {0, 1, 2, 3, 4, 5, 12, 13, 14};

static int free_basis(const double *J, double *N)
{   /* N (NQ x NF), J N = 0, N = identity on the free rows, -J_c^-1 J_nu on the arm base (composite.free_basis) */
    double Jc[NL * NL], R[NL * NF];
    for (int i = 0; i < NL; i++) {
        for (int j = 0; j < NL; j++) Jc[i * NL + j] = J[i * NQ + 6 + j];
        for (int j = 0; j < NF; j++) R[i * NF + j] = J[i * NQ + I_FREE[j]];
    }
    int err = lu_solve(NL, Jc, NF, R);
    if (err) return err;
    memset(N, 0, sizeof(double) * NQ * NF);
    for (int j = 0; j < NF; j++) N[I_FREE[j] * NF + j] = 1.0;
    for (int i = 0; i < NL; i++)
        for (int j = 0; j < NF; j++) N[(6 + i) * NF + j] = -R[i * NF + j];
    return 0;
}

static void damping_columns(const double *qd, double *C)
{   /* N^T S_g q_dot per damping group (composite.damping_columns): NF x ND */
    memset(C, 0, sizeof(double) * NF * ND);
    for (int g = 0; g < ND; g++)
        for (int r = 3 * g; r < 3 * g + 3; r++) C[r * ND + g] = qd[I_FREE[r]];
}

int damping_in_law(const Config *c, const double *cs, double *b_law)
{   /* the damping estimates projected onto b >= 0 and shrunk by their least-squares variance
     * (composite.damping_in_law): 1 and b_law (ND), or 0 and b_law = 0 before the first estimate */
    const double *Q = cs + C_Q, *b = cs + C_BB;
    double tr = 0.0, A[NE * NE], E[NE * ND] = {0};
    for (int g = 0; g < ND; g++) b_law[g] = 0.0;
    for (int a = 0; a < NE; a++) tr += Q[a * NE + a];
    if (tr <= 0.0 || cs[C_HASBB] == 0.0) return 0;
    memcpy(A, Q, sizeof(A));
    for (int a = 0; a < NE; a++) A[a * NE + a] += c->cp_floor * tr;
    for (int g = 0; g < ND; g++) E[(NTH + g) * ND + g] = 1.0;
    int err = lu_solve(NE, A, ND, E);
    if (err) return -err;
    for (int g = 0; g < ND; g++) {
        double var = (cs[C_R2] / c->cp_n_eff) * E[(NTH + g) * ND + g] * (c->cp_D_damp[g] * c->cp_D_damp[g]);
        double f = 1.0 - var / (b[g] * b[g]);
        b_law[g] = b[g] > 0.0 ? b[g] * (f > 0.0 ? f : 0.0) : 0.0;
    }
    return 1;
}

int compensate_damping(const Config *c, const double *qd, const double *cs, double *H)
{   /* adaptive friction compensation (aerial_update._compensated): H[I_FREE] -= C(q_dot) b_law
     * (composite.damping_force; one nonzero column per row), b_law of damping_in_law */
    double b_law[ND], C[NF * ND];
    int has = damping_in_law(c, cs, b_law);
    if (has <= 0) return -has;
    damping_columns(qd, C);
    for (int i = 0; i < NF; i++) {
        double s = 0.0;
        for (int g = 0; g < ND; g++) s += C[i * ND + g] * b_law[g];
        H[I_FREE[i]] -= s;
    }
    return 0;
}

/* The reduced (virtual-work) terms of the free coordinates (docs/controller.md, composite):
 * A0 = N^T M0, Ak = N^T M_k, h0 = N^T H0, bk = N^T H_k (N: free_basis, NQ x NF). */
static void reduced_terms(const double *N, const double *M0, const double *H0, const double *Mk,
                          const double *Hk, double *A0, double *Ak, double *h0, double *bk)
{
    for (int i = 0; i < NF; i++) {
        for (int j = 0; j < NQ; j++) {
            double s = 0.0;
            for (int r = 0; r < NQ; r++) s += N[r * NF + i] * M0[r * NQ + j];
            A0[i * NQ + j] = s;
            for (int k = 0; k < NTH; k++) {
                double sk = 0.0;
                for (int r = 0; r < NQ; r++) sk += N[r * NF + i] * Mk[(k * NQ + r) * NQ + j];
                Ak[(k * NF + i) * NQ + j] = sk;
            }
        }
        double s = 0.0;
        for (int r = 0; r < NQ; r++) s += N[r * NF + i] * H0[r];
        h0[i] = s;
        for (int k = 0; k < NTH; k++) {
            double sk = 0.0;
            for (int r = 0; r < NQ; r++) sk += N[r * NF + i] * Hk[k * NQ + r];
            bk[i * NTH + k] = sk;
        }
    }
}

/* The period means of [Y, C] and y over [t_k-1, t_k] (composite.period_mean): the A q_ddot terms
 * as A's trapezoid mean times the exact velocity increment, the H terms and J_u^T u (the held
 * command cs + C_UH) as trapezoid means of their end values; cs: the rows of the period's start. */
static void period_mean(const Config *c, const double *N, const double *H0, const double *JuT, int nu,
                        const double *qd, const double *A0, const double *Ak, const double *bk,
                        const double *C, const double *cs, double *Ym, double *ym)
{
    double dqd[NQ], tau[NQ], b_end[NF];
    for (int j = 0; j < NQ; j++) dqd[j] = (qd[j] - cs[C_QD + j]) / c->h;
    matvec(NQ, nu, JuT, cs + C_UH, tau);
    for (int j = 0; j < NQ; j++) tau[j] = H0[j] + tau[j];
    matTvec(NQ, NF, N, tau, b_end);
    for (int i = 0; i < NF; i++) {
        double *Y = Ym + i * NE;
        for (int k = 0; k < NTH; k++) {
            double s = 0.0;
            for (int j = 0; j < NQ; j++) s += (0.5 * (cs[C_AK + (k * NF + i) * NQ + j] + Ak[(k * NF + i) * NQ + j])) * dqd[j];
            Y[k] = s - 0.5 * (cs[C_BK + i * NTH + k] + bk[i * NTH + k]);
        }
        for (int g = 0; g < ND; g++) Y[NTH + g] = 0.5 * (cs[C_C + i * ND + g] + C[i * ND + g]);
        double s = 0.0;
        for (int j = 0; j < NQ; j++) s += (0.5 * (cs[C_A0 + i * NQ + j] + A0[i * NQ + j])) * dqd[j];
        ym[i] = 0.5 * (cs[C_B0 + i] + b_end[i]) - s;
    }
}

int period_rows(const Config *c, const double *J, const double *M0, const double *H0, const double *Mk,
                const double *Hk, const double *JuT, int nu, const double *qd, const double *cs, double *co,
                PeriodMeans *pm)
{   /* composite.sample_rows and composite.period_mean: the free basis, the period means from the
     * rows of the last sample (cs) to this one (pm), and this sample's rows, without its command
     * (composite_command), in co */
    int err = free_basis(J, pm->N);
    if (err) return err;
    double A0[NF * NQ], Ak[NTH * NF * NQ], h0[NF], bk[NF * NTH], C[NF * ND];
    reduced_terms(pm->N, M0, H0, Mk, Hk, A0, Ak, h0, bk);
    damping_columns(qd, C);
    pm->has_mean = cs[C_HAS] != 0.0;
    if (pm->has_mean) period_mean(c, pm->N, H0, JuT, nu, qd, A0, Ak, bk, C, cs, pm->Y, pm->y);
    co[C_HAS] = 1.0;
    memcpy(co + C_A0, A0, sizeof(A0));
    memcpy(co + C_AK, Ak, sizeof(Ak));
    memcpy(co + C_B0, h0, sizeof(h0));
    memcpy(co + C_BK, bk, sizeof(bk));
    memcpy(co + C_QD, qd, sizeof(double) * NQ);
    memcpy(co + C_C, C, sizeof(C));
    return 0;
}

int composite_term(const Config *c, const PeriodMeans *pm, const double *th, const double *cs, double *co,
                   double *td_pred)
{   /* composite.filter_step (lambda_f / (s + lambda_f) on the period means of period_rows) then
     * composite.prediction_update: theta_dot of the prediction term in td_pred, the new filter
     * state in co (which holds a copy of cs with this sample's rows) */
    int err;
    double *Yf = co + C_YF, *yf = co + C_YFV;
    if (pm->has_mean)
        for (int i = 0; i < NF; i++) {
            for (int e = 0; e < NE; e++) Yf[i * NE + e] = Yf[i * NE + e] + c->cp_a_f * (pm->Y[i * NE + e] - Yf[i * NE + e]);
            yf[i] = yf[i] + c->cp_a_f * (pm->y[i] - yf[i]);
        }
    /* the least-squares prediction term (composite.prediction_update) */
    double scale[NE], B[NF * NE], ew[NF], par[NE];
    for (int k = 0; k < NTH; k++) { scale[k] = c->cp_D[k]; par[k] = th[k]; }
    for (int g = 0; g < ND; g++) { scale[NTH + g] = c->cp_D_damp[g]; par[NTH + g] = cs[C_BH + g]; }
    for (int i = 0; i < NF; i++) {
        double s = 0.0;
        for (int e = 0; e < NE; e++) {
            B[i * NE + e] = (c->cp_w_inv[i] * Yf[i * NE + e]) * scale[e];
            s += Yf[i * NE + e] * par[e];
        }
        ew[i] = c->cp_w_inv[i] * (s - yf[i]);
    }
    double wsum = cs[C_WS] + c->cp_a_m * (1.0 - cs[C_WS]);
    double *Q = co + C_Q, tr = 0.0;
    for (int a = 0; a < NE; a++)
        for (int b = 0; b < NE; b++) {
            double s = 0.0;
            for (int i = 0; i < NF; i++) s += B[i * NE + a] * B[i * NE + b];
            Q[a * NE + b] = cs[C_Q + a * NE + b] + (c->cp_a_m / wsum) * (s - cs[C_Q + a * NE + b]);
        }
    co[C_WS] = wsum;
    double e2 = 0.0;
    for (int i = 0; i < NF; i++) e2 += ew[i] * ew[i];
    co[C_R2] = cs[C_R2] + (c->cp_a_m / wsum) * (e2 / NF - cs[C_R2]);
    for (int g = 0; g < ND; g++) {   /* b_bar, the mean of b_hat over the memory (composite.prediction_update) */
        double bp = cs[C_BH + g] > 0.0 ? cs[C_BH + g] : 0.0;   /* projected onto b >= 0 */
        double bb = cs[C_HASBB] != 0.0 ? cs[C_BB + g] : bp;
        co[C_BB + g] = bb + (c->cp_a_m / wsum) * (bp - bb);
    }
    co[C_HASBB] = 1.0;
    for (int a = 0; a < NE; a++) tr += Q[a * NE + a];
    for (int k = 0; k < NTH; k++) td_pred[k] = 0.0;
    if (tr <= 0.0) return 0;
    double A[NE * NE], rhs[NE];
    memcpy(A, Q, sizeof(A));
    for (int a = 0; a < NE; a++) A[a * NE + a] += c->cp_floor * tr;
    matTvec(NF, NE, B, ew, rhs);
    if ((err = lu_solve(NE, A, 1, rhs))) return err;
    for (int e = 0; e < NE; e++) rhs[e] = -c->cp_gain * scale[e] * rhs[e];
    for (int k = 0; k < NTH; k++) td_pred[k] = rhs[k];
    for (int g = 0; g < ND; g++) co[C_BH + g] = cs[C_BH + g] + c->h * rhs[NTH + g];
    return 0;
}

void composite_command(const double *N, const double *JuT, int nu, const double *u, double *co)
{   /* hold this sample's command over the next period (composite.with_command) */
    double tau[NQ], add[NF];
    matvec(NQ, nu, JuT, u, tau);
    matTvec(NQ, NF, N, tau, add);
    for (int i = 0; i < NF; i++) co[C_B0 + i] = co[C_B0 + i] + add[i];
    memset(co + C_UH, 0, 9 * sizeof(double));
    memcpy(co + C_UH, u, nu * sizeof(double));
}
