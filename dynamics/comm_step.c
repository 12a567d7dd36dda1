/*
 * One FMI communication step of a plant in one compiled call (fmu_plant's doStep): the step of
 * am_tree_step (fast path where it applies, else the reference), the divergence check, and the
 * outputs the slave reports: lambda at the end, the constraint residual r_lambda and its
 * max-norm, and the energy. The same entry points the public API uses (Assembly.step, terms,
 * energy), so the results are those of the public API.
 */
#include <math.h>
#include <string.h>

#include "kernels.h"

int am_tree_step(const Assembly *A, const Loads *L, double *x, double h, int nsub, double *lam);

/*
 * Advance x by nsub steps of h under the loads L. On success (return 1) lam, r (nlam), r_norm and
 * energy hold the outputs at the new state. On failure x is restored and only x_max is written:
 * 0 = the integration failed (singular matrix or non-finite state), -1 = *x_max = max |x| > limit.
 */
int am_comm_step(const Assembly *A, const Loads *L, double *x, double h, int nsub, double limit,
                 double *lam, double *r, double *r_norm, double *energy, double *x_max) {
    int n = 2 * A->nq + A->nxi;
    double x0[2 * MQ + 4 * MM], lam1[ML];
    memcpy(x0, x, sizeof(double) * n);
    if (!am_tree_step(A, L, x, h, nsub, lam1)) {
        memcpy(x, x0, sizeof(double) * n);
        return 0;
    }
    double m = 0;
    for (int i = 0; i < n; i++) m = fmax(m, fabs(x[i]));
    *x_max = m;
    if (!(m <= limit)) {
        memcpy(x, x0, sizeof(double) * n);
        return -1;
    }
    memcpy(lam, lam1, sizeof(double) * A->nlam);
    am_terms(A, x, 0, 0, 0, 0, r);
    double rn = 0;
    for (int i = 0; i < A->nlam; i++) rn = fmax(rn, fabs(r[i]));
    *r_norm = rn;
    *energy = am_energy(A, x);
    return 1;
}
