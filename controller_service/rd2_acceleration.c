/* The UAV acceleration the multi-loop law's analytic attitude-reference derivatives use
 * (attitude_reference_acceleration; controller_service/aerial_acceleration.py, Eq 70, Remark 3.2):
 * thrust (the last thrust over the total mass m_hat), uav_model (the UAV's own acceleration from
 * the model's constrained dynamics at theta_hat, the joints at their reference's acceleration, the
 * UAV's rotation at none). */
#include "rd2_internal.h"

/* q_dot offsets (interfaces.contract: [rho1_dot, omega1, rho2_dot, omega2, delta_dot]) */
#define V_RHO1 0
#define V_OMEGA1 3
#define V_RHO2 6
#define V_DELTA 12

/* Row r of the law's mass matrix M0 + sum_k theta_k M_k (the nominal M0 under adaptation literal),
 * summed as rd2_kernel.c: model_at sums it. */
static void model_row(const Config *c, const double *M0, const double *Mk, const double *th, int r, double *row)
{
    for (int j = 0; j < NQ; j++) {
        int i = r * NQ + j;
        if (c->adaptation == 1) { row[j] = M0[i]; continue; }
        double s = 0.0;
        for (int k = 0; k < NTH; k++) s += th[k] * Mk[k * NQ * NQ + i];
        row[j] = M0[i] + s;
    }
}

/* rho1_ddot (3) of M q_ddot = H + J_u^T u + J^T lambda, J q_ddot = -Jd under the UAV force f
 * (world), omega1_dot and delta_ddot prescribed: the momentum rows (rho1 + rho2) of the free
 * translation of UAV and arm base (aerial_acceleration.py: uav_model_acceleration). */
static int uav_model_acceleration(const Config *c, const double *M0, const double *Mk, const double *th,
                                  const double *H, const double *J, const double *Jd, const double *f,
                                  const double *omega1_dot, const double *delta_ddot, double *a)
{
    double A[NQ * NQ] = {0}, b[NQ], r1[NQ], r2[NQ];
    for (int i = 0; i < 3; i++) {
        model_row(c, M0, Mk, th, V_RHO1 + i, r1);
        model_row(c, M0, Mk, th, V_RHO2 + i, r2);
        for (int j = 0; j < NQ; j++) A[i * NQ + j] = r1[j] + r2[j];
        b[i] = (H[V_RHO1 + i] + H[V_RHO2 + i]) + f[i];
        A[(3 + i) * NQ + V_OMEGA1 + i] = 1.0; b[3 + i] = omega1_dot[i];
        A[(6 + i) * NQ + V_DELTA + i] = 1.0;  b[6 + i] = delta_ddot[i];
    }
    for (int r = 0; r < NL; r++) {
        for (int j = 0; j < NQ; j++) A[(9 + r) * NQ + j] = J[r * NQ + j];
        b[9 + r] = -Jd[r];
    }
    int err = lu_solve(NQ, A, 1, b);
    if (err) return err;
    for (int i = 0; i < 3; i++) a[i] = b[V_RHO1 + i];
    return 0;
}

int position_acceleration(const Config *c, const double *st, double mhat, const double *R1, const double *rj,
                          const double *M0, const double *Mk, const double *H, const double *J,
                          const double *Jd, double *acc)
{
    const double g = c->gravity;
    double T_prev = st[S_HASUP] != 0.0 ? (st[S_UP] + st[S_UP + 1] + st[S_UP + 2] + st[S_UP + 3]) : mhat * g;
    double f[3];
    for (int i = 0; i < 3; i++) f[i] = R1[3 * i + 2] * T_prev;
    if (c->att_acc == 0) {
        for (int i = 0; i < 3; i++) acc[i] = f[i] / mhat - (i == 2 ? g : 0.0);
        return 0;
    }
    static const double zero[3] = {0.0, 0.0, 0.0};
    return uav_model_acceleration(c, M0, Mk, st + S_TH, H, J, Jd, f, zero, rj + 6, acc);
}
