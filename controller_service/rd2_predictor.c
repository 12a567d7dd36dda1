/* The delay predictor's per-step numerics (controller_service/predictor.py, DelayCompensatedLaw):
 * the identification of the prediction model's theta_p (recursive least squares in information
 * form), the model error Q_hat from the prediction residual, and the prediction of the state over
 * the round trip (RK4 of the controller's own model, the Smith predictor in state form). A port of
 * the Python bodies of DelayCompensatedLaw.identify / model_error / predict, equation by equation;
 * they stay the reference (tests/test_predictor_native.py).
 *
 * The model's terms and its integration are the dynamics kernels' (dynamics/kernels.c,
 * reduced.c, comm_step.c), called through the function pointers of PredConfig (the caller takes
 * them from the loaded dynamics library, so both paths run the same machine code). The model
 * assembly is the nominal one (read only); a call builds its theta model in a local copy:
 * M = M0 + sum theta_i M_i exactly, inertias being linear in the element parameters (spec 2.4). */
#include "rd2_internal.h"
#include "../dynamics/kernels.h"

/* Sizes are the law's (rd2_internal.h: NQ, NL, NTH; controller_service/predictor_native.py
 * compiles a predictor only around the compiled law, which checks them). */

typedef int (*tree_step_fn)(const Assembly *A, const Loads *L, double *x, double h, int nsub, double *lam);
typedef int (*terms_fn)(const Assembly *A, const double *x, double *M, double *H, double *J, double *Jdqd, double *r);
typedef int (*terms_elements_fn)(const Assembly *A, const double *x, int nel, const int *mods, const int *bodies,
    const double *el, double *M, double *H, double *J, double *Jdqd, double *r, double *Mk, double *Hk);

/* Mirrored by controller_service/predictor_native.py PredConfigStruct. */
typedef struct {
    int nth;                       /* estimated elements (theta entries) */
    int nsub;                      /* RK4 steps per period */
    int joint_off;                 /* the arm's first joint in q_dot (its torques u_tau) */
    int xi_off;                    /* the UAV quaternion in x */
    double h;                      /* sampling period (s) */
    double lam;                    /* forgetting factor 1 - h / T (identify) */
    double lo[NTH], hi[NTH];   /* the law's projection box */
    double B[6 * 4];               /* rotor wrench map [torque; force] x rotors (row major) */
    double thrust_min, thrust_max;
    int mods[NTH], bodies[NTH];   /* element e sits on body bodies[e] of module mods[e] */
    double el[NTH * 10];    /* unit element parameters (dynamics.modules.theta_elements) */
    double base[NTH * 10];  /* the nominal inertia of element e's body (set before any theta term) */
    int first[NTH];         /* 1: element e is the first on its body (its inertia is written from base) */
    const Assembly *nominal;       /* the controller's nominal assembly (integrated with projection) */
    tree_step_fn tree_step;
    terms_fn terms;
    terms_elements_fn terms_elements;
} PredConfig;

int rd2_pred_sizeof_config(void) { return (int)sizeof(PredConfig); }

/* The model at theta: a copy of the nominal assembly whose estimated bodies' inertias are
 * base + sum_i theta_i el_i (predictor.py set_theta: the sum from 0, then added to the base). */
static void theta_model(const PredConfig *c, const double *theta, Assembly *A)
{
    memcpy(A, c->nominal, sizeof(Assembly));
    for (int e = 0; e < c->nth; e++) {
        if (!c->first[e]) continue;
        double s[10] = {0};
        for (int f = e; f < c->nth; f++)
            if (c->mods[f] == c->mods[e] && c->bodies[f] == c->bodies[e])
                for (int k = 0; k < 10; k++) s[k] += theta[f] * c->el[10 * f + k];
        double *in = A->mod[c->mods[e]].inertia[c->bodies[e]];
        for (int k = 0; k < 10; k++) in[k] = c->base[10 * e + k] + s[k];
    }
}

static double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* Loads of one period: saturated rotor thrusts through B (column by column, the order of
 * aerial_manipulator.set_plant_loads), joint torques, the model error q_extra (nq or NULL), no
 * disturbance and no dissipation (not in the law's model). */
static void period_loads(const PredConfig *c, int nq, const double *u, const double *q_extra, Loads *L)
{
    memset(L, 0, sizeof(Loads));
    double uf[4];
    for (int r = 0; r < 4; r++) uf[r] = clip(u[r], c->thrust_min, c->thrust_max);
    for (int k = 0; k < 6; k++) {
        const double *b = c->B + 4 * k;
        L->base_wrench_body[0][k] = ((b[0] * uf[0] + b[1] * uf[1]) + b[2] * uf[2]) + b[3] * uf[3];
    }
    for (int k = 0; k < 3; k++) L->base_wrench_body[0][k] += 0.0;      /* + w_1tau (zero) */
    for (int j = 0; j < 3; j++) L->gen_force[c->joint_off + j] = u[4 + j] + 0.0;   /* + w_2tau (zero) */
    if (q_extra)
        for (int i = 0; i < nq; i++) L->gen_force[i] += q_extra[i];
}

/* The entry points take one packed buffer each (one pointer per call; layouts below, mirrored by
 * controller_service/predictor_native.py).
 *
 * predict: buf = [theta (nth), q_extra (nq), u (ncmd x 7), x (nx)]: x in place, the model at theta
 * after ncmd periods of the commands u, with the generalised force q_extra over the horizon when
 * has_q (predictor.py predict). Returns 1, or 0 when the integration failed (x then holds the last
 * good state). */
int rd2_pred_predict(const PredConfig *c, double *buf, int ncmd, int has_q)
{
    Assembly A;
    Loads L;
    int nq = c->nominal->nq;
    const double *theta = buf, *q_extra = has_q ? buf + c->nth : 0, *u = buf + c->nth + nq;
    double *x = buf + c->nth + nq + 7 * ncmd;
    theta_model(c, theta, &A);
    double hs = c->h / c->nsub;
    for (int j = 0; j < ncmd; j++) {
        period_loads(c, A.nq, u + 7 * j, q_extra, &L);
        if (!c->tree_step(&A, &L, x, hs, c->nsub, 0)) return 0;
    }
    return 1;
}

/* model error: buf = [theta (nth), x (nx), q_dot_hat (nq), Q_used (nq), Q_hat (nq, out)]:
 * Q_hat = Q_used + M(x) (q_dot - q_dot_hat) / (d h), M of the model at theta (predictor.py
 * model_error). */
int rd2_pred_model_error(const PredConfig *c, double *buf, int d)
{
    Assembly A;
    double M[NQ * NQ], H[NQ], J[NL * NQ], v[NQ], Mv[NQ];
    int nq = c->nominal->nq, nx = 2 * nq + c->nominal->nxi;
    const double *theta = buf, *x = buf + c->nth, *qd_hat = x + nx, *q_used = qd_hat + nq;
    double *q_hat = buf + c->nth + nx + 2 * nq;
    theta_model(c, theta, &A);
    c->terms(&A, x, M, H, J, 0, 0);
    for (int i = 0; i < nq; i++) v[i] = x[nq + i] - qd_hat[i];
    matvec(nq, nq, M, v, Mv);
    for (int i = 0; i < nq; i++) q_hat[i] = q_used[i] + Mv[i] / (d * c->h);
    return 0;
}

/* [Phi | b] (nq x (nth + 1)) of the period [t_(k-1), t_k] (predictor.py identify):
 * Phi_i = M_i a - H_i, b = J_u^T u + H0 - M0 a, then projected: B -= J^T (J J^T)^-1 J B. */
static int regressor(const PredConfig *c, const double *xp, const double *a, const double *u, double *Bm)
{
    const Assembly *A = c->nominal;
    int nq = A->nq, nl = A->nlam, nth = c->nth, nc = nth + 1;
    double M0[NQ * NQ], H0[NQ], J[NL * NQ], Jd[NL], r[NL], Mk[NTH * NQ * NQ], Hk[NTH * NQ];
    c->terms_elements(A, xp, nth, c->mods, c->bodies, c->el, M0, H0, J, Jd, r, Mk, Hk);
    for (int i = 0; i < nth; i++) {
        double Ma[NQ];
        matvec(nq, nq, Mk + i * nq * nq, a, Ma);
        for (int j = 0; j < nq; j++) Bm[j * nc + i] = Ma[j] - Hk[i * nq + j];
    }
    /* J_u^T u (aerial_manipulator.input_jacobian_T): [T_R B_f u_f; B_tau u_f; 0; u_tau on the joints] */
    double R[9], uf[4], Ju[NQ] = {0}, M0a[NQ];
    to_matrix(xp + c->xi_off, R);
    for (int k = 0; k < 4; k++) uf[k] = clip(u[k], c->thrust_min, c->thrust_max);
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 4; k++) {
            double RB = 0.0;
            for (int l = 0; l < 3; l++) RB += R[3 * i + l] * c->B[4 * (3 + l) + k];
            Ju[i] += RB * uf[k];
            Ju[3 + i] += c->B[4 * i + k] * uf[k];
        }
    for (int j = 0; j < 3; j++) Ju[c->joint_off + j] += u[4 + j];
    matvec(nq, nq, M0, a, M0a);
    for (int j = 0; j < nq; j++) Bm[j * nc + nth] = (Ju[j] + H0[j]) - M0a[j];
    if (nl) {
        double JJ[NL * NL], JB[NL * (NTH + 1)];
        for (int i = 0; i < nl; i++)
            for (int j = 0; j < nl; j++) {
                double s = 0.0;
                for (int k = 0; k < nq; k++) s += J[i * nq + k] * J[j * nq + k];
                JJ[i * nl + j] = s;
            }
        matmul(nl, nq, nc, J, Bm, JB);
        if (lu_solve(nl, JJ, nc, JB)) return ERR_SINGULAR;
        for (int j = 0; j < nq; j++)
            for (int k = 0; k < nc; k++) {
                double s = 0.0;
                for (int i = 0; i < nl; i++) s += J[i * nq + j] * JB[i * nc + k];
                Bm[j * nc + k] -= s;
            }
    }
    return 0;
}

/* identify: buf = [xp (nx), x (nx), u (7), theta (nth), P (nth x nth)]. One recursive
 * least-squares step (predictor.py identify) from the previous measured state xp, the state x and
 * the command u applied over the period between: theta and P in place. Information form: G = Phi^T B_Phi, r = Phi^T B_b (N N^T idempotent),
 * P+ = (lambda I + P G)^-1 P, theta+ = theta + P+ (r - G theta), clipped to the box, P+ symmetrised.
 * Returns 0, or ERR_SINGULAR. */
int rd2_pred_identify(const PredConfig *c, double *buf)
{
    int nq = c->nominal->nq, nth = c->nth, nc = nth + 1, nx = 2 * nq + c->nominal->nxi;
    const double *xp = buf, *x = buf + nx, *u = buf + 2 * nx;
    double *theta = buf + 2 * nx + 7, *P = theta + nth;
    double a[NQ], Bm[NQ * (NTH + 1)], Gr[NTH * (NTH + 1)];
    for (int j = 0; j < nq; j++) a[j] = (x[nq + j] - xp[nq + j]) / c->h;
    int err = regressor(c, xp, a, u, Bm);
    if (err) return err;
    for (int i = 0; i < nth; i++)
        for (int k = 0; k < nc; k++) {
            double s = 0.0;
            for (int j = 0; j < nq; j++) s += Bm[j * nc + i] * Bm[j * nc + k];
            Gr[i * nc + k] = s;
        }
    double S[NTH * NTH], Pn[NTH * NTH], e[NTH];
    for (int i = 0; i < nth; i++)
        for (int j = 0; j < nth; j++) {
            double s = 0.0;
            for (int k = 0; k < nth; k++) s += P[i * nth + k] * Gr[k * nc + j];
            S[i * nth + j] = (i == j ? c->lam : 0.0) + s;
        }
    memcpy(Pn, P, sizeof(double) * nth * nth);
    if (lu_solve(nth, S, nth, Pn)) return ERR_SINGULAR;
    for (int i = 0; i < nth; i++) {
        double s = 0.0;
        for (int k = 0; k < nth; k++) s += Gr[i * nc + k] * theta[k];
        e[i] = Gr[i * nc + nth] - s;
    }
    for (int i = 0; i < nth; i++) {
        double s = 0.0;
        for (int k = 0; k < nth; k++) s += Pn[i * nth + k] * e[k];
        theta[i] = clip(theta[i] + s, c->lo[i], c->hi[i]);
    }
    for (int i = 0; i < nth; i++)
        for (int j = 0; j < nth; j++) P[i * nth + j] = 0.5 * (Pn[i * nth + j] + Pn[j * nth + i]);
    return 0;
}
