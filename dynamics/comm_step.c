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
 *
 * The outputs take one am_terms call at the new state (M, H, J and r): lambda by the method the
 * step used (the fast path's multipliers, Eq R2, or the reference's am_deriv), the residual, and
 * the energy from the same M; the same numbers as am_tree_step(..., lam), am_terms(..., r) and
 * am_energy called one by one.
 */
int am_comm_step(const Assembly *A, const Loads *L, double *x, double h, int nsub, double limit,
                 double *lam, double *r, double *r_norm, double *energy, double *x_max) {
    int n = 2 * A->nq + A->nxi;
    double x0[2 * MQ + 4 * MM], lam1[ML], M[MQ * MQ], H[MQ], J[ML * MQ], xd[2 * MQ + 4 * MM];
    memcpy(x0, x, sizeof(double) * n);
    int path = am_tree_step(A, L, x, h, nsub, 0);
    if (!path) {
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
    am_terms(A, x, M, H, J, 0, r);
    int ok = path == 1 ? am_tree_lambda(A, L, x, M, H, J, lam1) : am_deriv(A, L, x, xd, lam1);
    if (!ok) {
        memcpy(x, x0, sizeof(double) * n);
        return 0;
    }
    memcpy(lam, lam1, sizeof(double) * A->nlam);
    double rn = 0;
    for (int i = 0; i < A->nlam; i++) rn = fmax(rn, fabs(r[i]));
    *r_norm = rn;
    *energy = am_energy_terms(A, x, M);
    return 1;
}

/*
 * Where the plant's inputs z sit (interfaces/contract.py INPUTS; the slave fills it from
 * contract.input_slice) and what they drive: first index of each group, the generalised
 * coordinate of the arm's first joint, the rotor map B (6 x 4, row-major, TreeModule.
 * rotor_wrench_map) and the thrust limits.
 */
typedef struct {
    int u_f, u_tau, w_1f, w_1tau, w_2tau, arm_joint;
    double B[24], thrust_min, thrust_max;
} InputMap;

/*
 * The loads of dynamics.aerial_manipulator.set_plant_loads for z = [u_f (4), u_tau (3), w (9)]
 * (its damping is constant: the slave sets it once): the rotor thrusts clipped to the limits
 * (np.clip), the body wrench B u_f plus the torque disturbance, the world force disturbance, the
 * joint torques plus their disturbance. B u_f is summed column by column in order (numpy's matmul
 * may sum in another order: the loads then differ in the last bit). Returns the number of clipped
 * rotor commands, or -1 - i if z[i] (0 <= i < n_z) is not finite (L untouched).
 */
int am_set_inputs(const InputMap *I, const double *z, int n_z, Loads *L) {
    for (int i = 0; i < n_z; i++)
        if (!isfinite(z[i])) return -1 - i;
    double c[4];
    int nsat = 0;
    for (int j = 0; j < 4; j++) {
        double f = z[I->u_f + j];
        c[j] = f < I->thrust_min ? I->thrust_min : (f > I->thrust_max ? I->thrust_max : f);
        nsat += c[j] != f;
    }
    double t[6];
    for (int k = 0; k < 6; k++) t[k] = I->B[4 * k] * c[0] + I->B[4 * k + 1] * c[1] + I->B[4 * k + 2] * c[2] + I->B[4 * k + 3] * c[3];
    double *bw = L->base_wrench_body[0];
    for (int k = 0; k < 3; k++) {
        bw[k] = t[k] + z[I->w_1tau + k];
        bw[3 + k] = t[3 + k];
        L->base_force_world[0][k] = z[I->w_1f + k];
        L->gen_force[I->arm_joint + k] = z[I->u_tau + k] + z[I->w_2tau + k];
    }
    return nsat;
}

/*
 * The slave's doStep in one call: am_set_inputs, then am_comm_step. Returns what am_comm_step
 * returns (1 done, 0 failed, -1 diverged), or -2 with *bad = the index of a non-finite input
 * (nothing changed). *nsat: the clipped rotor commands (on 1).
 */
int am_fmu_step(const InputMap *I, const double *z, int n_z, Loads *L, const Assembly *A, double *x, double h,
                int nsub, double limit, double *lam, double *r, double *r_norm, double *energy, double *x_max,
                int *nsat, int *bad) {
    int s = am_set_inputs(I, z, n_z, L);
    if (s < 0) {
        *bad = -1 - s;
        return -2;
    }
    *nsat = s;
    return am_comm_step(A, L, x, h, nsub, limit, lam, r, r_norm, energy, x_max);
}
