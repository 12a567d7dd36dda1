/* The stabilizable model set of the compiled law (controller_service/model_set.py,
 * StabilizableModels; docs/controller.md "A payload of 0 kg"): whether an estimate is in
 *
 *     S_m = {theta in the box : kappa_phys(theta) <= kappa_max},
 *     kappa_phys(theta) = lambda_max(L(theta)^-1 L(light)),   kappa_max = 2 / (m max(h g_joint, a_d)),
 *
 * with L(theta) the joint block of the model's M^-1 Phi_lambda (Eq 5, 6), and the estimate moved
 * to the boundary of S_m by 12 bisection steps on the path toward theta_hat0 (the segment, or the
 * ridge path in composite's information metric, clipped to the box). A port of the Python methods,
 * step by step (the same factorizations, the same closed-form eigenvalue, the same bisection and
 * path formulas); they stay the reference (tests/test_model_set_native.py). The Python calls run
 * LAPACK (dpotrf/dpotrs, dtrtri, dgesv); here the same algorithms in plain loops, so the two agree
 * to round-off, not bit for bit.
 *
 * Sizes are the law's (rd2_internal.h: NQ, NL, NTH); controller_service/model_set_native.py uses
 * this file only around the compiled law, which checks them. */
#include "rd2_internal.h"

#define MS_NJ 3                  /* joints of the arm: the rows of L (aerial_layout.I_DELTA) */
#define MS_NR (MS_NJ + NL)       /* right-hand sides of the M solve: the joint columns and J^T */
#define MS_STEPS 12              /* model_set.BISECTION_STEPS */
#define ERR_MS_NOT_PD 3          /* L(theta) not positive definite (np.linalg.cholesky) */

/* The io vector of rd2_ms_project (controller_service/model_set_native.py mirrors it). */
#define IO_TH 0                          /* theta (NTH), in */
#define IO_Q (IO_TH + NTH)               /* composite's information Q (NTH x NTH) in theta / D, in */
#define IO_D (IO_Q + NTH * NTH)          /* its scales D (NTH), in */
#define IO_FLOOR (IO_D + NTH)            /* its floor, in */
#define IO_OUT (IO_FLOOR + 1)            /* the estimate in S (NTH), out */
#define IO_MOVED (IO_OUT + NTH)          /* 1.0 when it was moved, out */
#define IO_LEN (IO_MOVED + 1)

/* Mirrored by controller_service/model_set_native.py MsConfigStruct. */
typedef struct {
    int joints[MS_NJ];           /* the joint velocities in q_dot (I_DELTA) */
    int move[NTH];               /* 1: the element acts on the joints (StabilizableModels.move) */
    int has_bounds;              /* the information path is clipped to [lo, hi] */
    double kappa_max;            /* StabilizableModels.kappa_max */
    double theta0[NTH];          /* theta_hat0, where the path ends */
    double light[NTH];           /* the arm without a payload: 0 on the moving elements, theta0 elsewhere */
    double lo[NTH], hi[NTH];     /* the projection box */
} MsConfig;

int rd2_ms_sizeof_config(void) { return (int)sizeof(MsConfig); }
int rd2_ms_io_len(void) { return IO_LEN; }

/* B (n x nrhs) <- A^-1 B with A = C C^T (LAPACK dpotrs): forward, then backward substitution, all
 * right-hand sides of a row at once (each entry's sum in the order of the textbook loop). */
static void chol_solve(int n, const double *C, int nrhs, double *B)
{
    for (int i = 0; i < n; i++) {
        double *bi = B + i * nrhs;
        for (int k = 0; k < i; k++) {
            double f = C[i * n + k];
            const double *bk = B + k * nrhs;
            for (int r = 0; r < nrhs; r++) bi[r] -= f * bk[r];
        }
        double d = C[i * n + i];
        for (int r = 0; r < nrhs; r++) bi[r] /= d;
    }
    for (int i = n - 1; i >= 0; i--) {
        double *bi = B + i * nrhs;
        for (int k = i + 1; k < n; k++) {
            double f = C[k * n + i];
            const double *bk = B + k * nrhs;
            for (int r = 0; r < nrhs; r++) bi[r] -= f * bk[r];
        }
        double d = C[i * n + i];
        for (int r = 0; r < nrhs; r++) bi[r] /= d;
    }
}

/* L (3 x 3): the joint block of M^-1 Phi_lambda = M^-1 - M^-1 J^T (J M^-1 J^T)^-1 J M^-1 (Eq 5, 6),
 * symmetrized (model_set.joint_inverse_inertia): one Cholesky factor of M solved for the joint
 * columns and J^T, then the NL x NL Schur block. M (NQ x NQ), J (NL x NQ). 0 or ERR_NOT_PD. */
static int joint_inverse_inertia(const MsConfig *c, const double *M, const double *J, double *L)
{
    double C[NQ * NQ], B[NQ * MS_NR], A[NL * NL], CA[NL * NL], X[NL * MS_NJ], Lm[MS_NJ * MS_NJ];
    memset(B, 0, sizeof B);
    for (int j = 0; j < MS_NJ; j++) B[c->joints[j] * MS_NR + j] = 1.0;
    for (int i = 0; i < NQ; i++)
        for (int r = 0; r < NL; r++) B[i * MS_NR + MS_NJ + r] = J[r * NQ + i];
    if (chol_lower(NQ, M, C)) return ERR_NOT_PD;
    chol_solve(NQ, C, MS_NR, B);                        /* B = M^-1 [E_delta, J^T] */
    for (int a = 0; a < MS_NJ; a++)
        for (int b = 0; b < MS_NJ; b++) Lm[a * MS_NJ + b] = B[c->joints[a] * MS_NR + b];
    for (int r = 0; r < NL; r++)                        /* A = J (M^-1 J^T) */
        for (int s = 0; s < NL; s++) {
            double v = 0.0;
            for (int i = 0; i < NQ; i++) v += J[r * NQ + i] * B[i * MS_NR + MS_NJ + s];
            A[r * NL + s] = v;
        }
    for (int r = 0; r < NL; r++)                        /* X = BJd^T, BJd = rows delta of M^-1 J^T */
        for (int a = 0; a < MS_NJ; a++) X[r * MS_NJ + a] = B[c->joints[a] * MS_NR + MS_NJ + r];
    if (chol_lower(NL, A, CA)) return ERR_NOT_PD;
    chol_solve(NL, CA, MS_NJ, X);                       /* X = A^-1 BJd^T */
    for (int a = 0; a < MS_NJ; a++)
        for (int b = 0; b < MS_NJ; b++) {
            double v = 0.0;
            for (int r = 0; r < NL; r++) v += B[c->joints[a] * MS_NR + MS_NJ + r] * X[r * MS_NJ + b];
            Lm[a * MS_NJ + b] -= v;
        }
    for (int a = 0; a < MS_NJ; a++)
        for (int b = 0; b < MS_NJ; b++) L[a * MS_NJ + b] = 0.5 * (Lm[a * MS_NJ + b] + Lm[b * MS_NJ + a]);
    return 0;
}

/* The model's L at theta: M = M0 + sum_k theta_k M_k (StabilizableModels._model). Mk: NTH x NQ x NQ. */
static int model_L(const MsConfig *c, const double *theta, const double *M0, const double *Mk, const double *J, double *L)
{
    double M[NQ * NQ];
    for (int e = 0; e < NQ * NQ; e++) {
        double s = 0.0;
        for (int k = 0; k < NTH; k++) s += theta[k] * Mk[k * NQ * NQ + e];
        M[e] = M0[e] + s;
    }
    return joint_inverse_inertia(c, M, J, L);
}

/* Largest eigenvalue of a symmetric 3 x 3 S in closed form (model_set._lambda_max_sym3: the
 * trigonometric solution of the characteristic cubic; O. K. Smith, CACM 4(4), 1961). */
static double lambda_max_sym3(const double *S)
{
    double q = (S[0] + S[4] + S[8]) / 3.0;
    double p1 = S[1] * S[1] + S[2] * S[2] + S[5] * S[5];
    double p2 = (S[0] - q) * (S[0] - q) + (S[4] - q) * (S[4] - q) + (S[8] - q) * (S[8] - q) + 2.0 * p1;
    if (p2 <= 1e-300) return q;
    double p = sqrt(p2 / 6.0), B[9];
    for (int i = 0; i < 9; i++) B[i] = (S[i] - (i % 4 == 0 ? q : 0.0)) / p;
    double r = 0.5 * (B[0] * (B[4] * B[8] - B[5] * B[7]) - B[1] * (B[3] * B[8] - B[5] * B[6])
                      + B[2] * (B[3] * B[7] - B[4] * B[6]));
    double phi = acos(fmin(1.0, fmax(-1.0, r))) / 3.0;
    return q + 2.0 * p * cos(phi);
}

/* lambda_max(L_model^-1 L_light) = lambda_max(Ci L_light Ci^T), L_model = C C^T, Ci = C^-1
 * (model_set.plant_to_model_ratio); ERR_MS_NOT_PD when L_model is not positive definite. */
static int ratio(const double *L_light, const double *L_model, double *kappa)
{
    double C[9], Ci[9] = {0}, T[9], S[9];
    if (chol_lower(3, L_model, C)) return ERR_MS_NOT_PD;
    for (int j = 0; j < 3; j++) {                       /* Ci = C^-1, lower (LAPACK dtrtri) */
        Ci[j * 3 + j] = 1.0 / C[j * 3 + j];
        for (int i = j + 1; i < 3; i++) {
            double s = 0.0;
            for (int k = j; k < i; k++) s -= C[i * 3 + k] * Ci[k * 3 + j];
            Ci[i * 3 + j] = s / C[i * 3 + i];
        }
    }
    matmul(3, 3, 3, Ci, L_light, T);
    for (int i = 0; i < 3; i++)                         /* S = T Ci^T */
        for (int j = 0; j < 3; j++) {
            double s = 0.0;
            for (int k = 0; k < 3; k++) s += T[i * 3 + k] * Ci[j * 3 + k];
            S[i * 3 + j] = s;
        }
    *kappa = lambda_max_sym3(S);
    return 0;
}

/* The path from theta (s = 0) to theta_hat0 (s = 1) on the moving elements (StabilizableModels._path):
 * the segment theta - s d, or (ridge) the scaled moving block phi_j(lam) = (Q_jj + lam I)^-1
 * (Q_jj phi_hat + lam phi_0), lam = tr(Q_jj) s / (1 - s), Q_jj with the floor floor tr(Q) I, clipped. */
typedef struct {
    int ridge, nj, idx[NTH];     /* idx: the moving elements, in order */
    double theta[NTH], d[NTH];   /* segment: theta - s d */
    double Qjj[NTH * NTH], tr, Dj[NTH], b[NTH], phi0[NTH];
} Path;

static void make_path(const MsConfig *c, const double *theta, const double *io, int info, Path *p)
{
    p->ridge = 0;
    p->nj = 0;
    for (int k = 0; k < NTH; k++) {
        p->theta[k] = theta[k];
        p->d[k] = c->move[k] ? theta[k] - c->theta0[k] : 0.0;
        if (c->move[k]) p->idx[p->nj++] = k;
    }
    if (!info) return;
    const double *Q = io + IO_Q;
    int n = p->nj;
    double tr = 0.0, trQ = 0.0;
    for (int a = 0; a < n; a++) tr += Q[p->idx[a] * NTH + p->idx[a]];
    if (!(tr > 0.0)) return;
    for (int k = 0; k < NTH; k++) trQ += Q[k * NTH + k];
    for (int a = 0; a < n; a++)
        for (int b = 0; b < n; b++)
            p->Qjj[a * n + b] = Q[p->idx[a] * NTH + p->idx[b]] + (a == b ? io[IO_FLOOR] * trQ : 0.0);
    double phi_hat[NTH];
    for (int a = 0; a < n; a++) {
        p->Dj[a] = io[IO_D + p->idx[a]];
        phi_hat[a] = theta[p->idx[a]] / p->Dj[a];
        p->phi0[a] = c->theta0[p->idx[a]] / p->Dj[a];
    }
    matvec(n, n, p->Qjj, phi_hat, p->b);
    p->tr = tr;
    p->ridge = 1;
}

/* The model at s on the path into out (NTH): 0 or ERR_SINGULAR. */
static int path_at(const MsConfig *c, const Path *p, double s, double *out)
{
    if (!p->ridge) {
        for (int k = 0; k < NTH; k++) out[k] = p->theta[k] - s * p->d[k];
        return 0;
    }
    memcpy(out, p->theta, sizeof(double) * NTH);
    int n = p->nj;
    if (s >= 1.0) {
        for (int a = 0; a < n; a++) out[p->idx[a]] = c->theta0[p->idx[a]];
        return 0;
    }
    double lam = p->tr * s / (1.0 - s), A[NTH * NTH], x[NTH];
    for (int a = 0; a < n; a++) {
        for (int b = 0; b < n; b++) A[a * n + b] = p->Qjj[a * n + b] + (a == b ? lam : 0.0);
        x[a] = p->b[a] + lam * p->phi0[a];
    }
    if (lu_solve(n, A, 1, x)) return ERR_SINGULAR;      /* np.linalg.solve: LU with partial pivoting */
    for (int a = 0; a < n; a++) out[p->idx[a]] = p->Dj[a] * x[a];
    if (c->has_bounds)
        for (int k = 0; k < NTH; k++) out[k] = fmin(fmax(out[k], c->lo[k]), c->hi[k]);   /* np.clip */
    return 0;
}

/* Whether L(theta) is inside: kappa_phys(theta) <= kappa_max (0 or an error code in *err). */
static int inside(const MsConfig *c, const double *L_light, const double *theta, const double *M0, const double *Mk,
                  const double *J, int *err)
{
    double L[9], kappa;
    if ((*err = model_L(c, theta, M0, Mk, J, L))) return 0;
    if ((*err = ratio(L_light, L, &kappa))) return 0;
    return kappa <= c->kappa_max;
}

int rd2_ms_contains(const MsConfig *c, const double *M0, const double *Mk, const double *J, const double *theta,
                    int *in)
{   /* StabilizableModels.contains: *in = 1 when theta is in S at this configuration; 0 or an error code */
    double L_light[9];
    int err = model_L(c, c->light, M0, Mk, J, L_light);
    if (err) return err;
    *in = inside(c, L_light, theta, M0, Mk, J, &err);
    return err;
}

int rd2_ms_project(const MsConfig *c, const double *M0, const double *Mk, const double *J, double *io, int info)
{   /* StabilizableModels.project: io[IO_OUT..] the estimate in S, io[IO_MOVED] 1 when moved; info: the
     * information path with io's Q, D, floor (else the segment). 0 or an error code. */
    const double *theta = io + IO_TH;
    double L_light[9];
    int err = model_L(c, c->light, M0, Mk, J, L_light);
    if (err) return err;
    int in = inside(c, L_light, theta, M0, Mk, J, &err);
    if (err) return err;
    if (in) {
        memcpy(io + IO_OUT, theta, sizeof(double) * NTH);
        io[IO_MOVED] = 0.0;
        return 0;
    }
    Path p;
    make_path(c, theta, io, info, &p);
    double lo = 0.0, hi = 1.0, th[NTH];                 /* path(0) = theta outside S, path(1) = theta_hat0 */
    for (int i = 0; i < MS_STEPS; i++) {
        double mid = 0.5 * (lo + hi);
        if ((err = path_at(c, &p, mid, th))) return err;
        in = inside(c, L_light, th, M0, Mk, J, &err);
        if (err) return err;
        if (in) hi = mid; else lo = mid;
    }
    if ((err = path_at(c, &p, hi, io + IO_OUT))) return err;
    io[IO_MOVED] = 1.0;
    return 0;
}
