/*
 * One FMI communication step of a plant in one compiled call (fmu_plant's doStep): the inputs to
 * loads (am_set_inputs), the step of am_tree_step (fast path where it applies, else the
 * reference), the divergence check, and the outputs the slave reports every step: the constraint
 * residual r_lambda, its max-norm and the energy. The multipliers lambda are computed when read
 * (am_fmu_lambda: the orchestrator does not read them). The same entry points the public API uses
 * (Assembly.step, terms, energy), so the results are those of the public API.
 */
#include <math.h>
#include <string.h>

#include "kernels.h"

int am_tree_step(const Assembly *A, const Loads *L, double *x, double h, int nsub, double *lam);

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
 * joint torques plus their disturbance. B u_f is summed column by column in order, as
 * set_plant_loads does: the same bits. Returns the number of clipped rotor commands, or -1 - i if
 * z[i] (0 <= i < n_z) is not finite (L untouched).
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
 * The buffers of one plant's communication step, bound once by the caller (dynamics.comm_step.
 * BoundKernel): one pointer per call instead of sixteen arguments. nsat, bad and path are written
 * by am_fmu_step; L_step is the copy of the loads of the last successful step, which lambda
 * (am_fmu_lambda) belongs to.
 */
typedef struct {
    const InputMap *imap;
    const Assembly *A;
    Loads *L;
    const double *z;
    int n_z;
    double *x, *lam, *r, *r_norm, *energy, *x_max;
    int nsat, bad, path;
    Loads L_step;
} FmuStep;

/*
 * The slave's doStep: am_set_inputs, nsub steps of h, the divergence check, then r_lambda, its
 * max-norm and the energy at the new state (one am_terms call for M and r). Returns 1 done
 * (S->nsat: the clipped rotor commands), 0 the integration failed, -1 max |x| (*x_max) > limit,
 * -2 z[S->bad] is not finite (nothing changed). On 0 and -1 x is restored; the loads are the new
 * ones, L_step still those of the last good step.
 */
int am_fmu_step(FmuStep *S, double h, int nsub, double limit) {
    const Assembly *A = S->A;
    int n = 2 * A->nq + A->nxi;
    int s = am_set_inputs(S->imap, S->z, S->n_z, S->L);
    if (s < 0) {
        S->bad = -1 - s;
        return -2;
    }
    double x0[2 * MQ + 4 * MM], M[MQ * MQ];
    double *x = S->x;
    memcpy(x0, x, sizeof(double) * n);
    int path = am_tree_step(A, S->L, x, h, nsub, 0);
    if (!path) {
        memcpy(x, x0, sizeof(double) * n);
        return 0;
    }
    double m = 0;
    for (int i = 0; i < n; i++) m = fmax(m, fabs(x[i]));
    *S->x_max = m;
    if (!(m <= limit)) {
        memcpy(x, x0, sizeof(double) * n);
        return -1;
    }
    S->nsat = s;
    S->path = path;
    memcpy(&S->L_step, S->L, sizeof(Loads));
    am_terms(A, x, M, 0, 0, 0, S->r);
    double rn = 0;
    for (int i = 0; i < A->nlam; i++) rn = fmax(rn, fabs(S->r[i]));
    *S->r_norm = rn;
    *S->energy = am_energy_terms(A, x, M);
    return 1;
}

/*
 * lambda at x under the loads of the last good step, by the method that step used (path 1: the
 * fast path's multipliers, Eq R2, from one am_terms; 2: the reference's am_deriv): the numbers
 * am_tree_step(..., lam) returns. Returns 0 if a matrix is singular (lam untouched).
 */
int am_fmu_lambda(FmuStep *S) {
    const Assembly *A = S->A;
    double M[MQ * MQ], H[MQ], J[ML * MQ], xd[2 * MQ + 4 * MM], lam1[ML];
    int ok;
    if (S->path == 1) {
        am_terms(A, S->x, M, H, J, 0, 0);
        ok = am_tree_lambda(A, &S->L_step, S->x, M, H, J, lam1);
    } else {
        ok = am_deriv(A, &S->L_step, S->x, xd, lam1);
    }
    if (ok) memcpy(S->lam, lam1, sizeof(double) * A->nlam);
    return ok;
}

int am_sizeof_fmu_step(void) { return (int)sizeof(FmuStep); }
int am_sizeof_input_map(void) { return (int)sizeof(InputMap); }
