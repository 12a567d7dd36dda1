/* The disturbance observer of the compiled RD2 law (controller_service/disturbance_observer.py,
 * docs/controller.md "Disturbance observer"): the lumped disturbance of the 9 free rows of the
 * reduced equations, estimated from the period means of rd2_composite.c (period_rows, the same
 * rows composite adaptation filters) through a sampled first-order Q-filter, and cancelled by
 * certainty equivalence in the law's model. D5 (the horizontal force through the attitude
 * reference, ``disturbance_observer: on``) is in rd2_kernel.c, where the attitude reference is. */
#include "rd2_internal.h"

int dob_observe(const Config *c, const PeriodMeans *pm, const double *st, double *so)
{   /* D2, D3 (disturbance_observer.observe): the period residual r_k = [Y, C]_k [theta; b_law] - y_k
     * with the law's own model (theta = 0 under adaptation literal; b_law: damping_in_law under
     * composite_damping compensate, else 0), then d_hat_k = d_hat_k-1 + a_d (r_k - d_hat_k-1) in
     * so + S_DOB (NF). The first sample has no period: d_hat unchanged. 0 or an ERR_ code. */
    if (!pm->has_mean) return 0;
    double par[NE];
    for (int k = 0; k < NTH; k++) par[k] = c->adaptation == 1 ? 0.0 : st[S_TH + k];
    if (c->adaptation == 3 && c->cp_damp_law) {
        int has = damping_in_law(c, st + S_CP, par + NTH);
        if (has < 0) return -has;
    } else {
        for (int g = 0; g < ND; g++) par[NTH + g] = 0.0;
    }
    const double *d = st + S_DOB;
    for (int i = 0; i < NF; i++) {
        double r = 0.0;
        for (int e = 0; e < NE; e++) r += pm->Y[i * NE + e] * par[e];
        r = r - pm->y[i];
        so[S_DOB + i] = d[i] + c->dob_a_d * (r - d[i]);
    }
    return 0;
}

void dob_cancel(const double *d_hat, double *H)
{   /* D4 (disturbance_observer.generalized_force): H_law = H + S_free^T d_hat */
    for (int i = 0; i < NF; i++) H[I_FREE[i]] += d_hat[i];
}
