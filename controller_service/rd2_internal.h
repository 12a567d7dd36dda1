/* Internal header of the compiled RD2 law (rd2_kernel.c and the files it is split into):
 * sizes, option flags, the Config struct (controller_service/_native.py mirrors it), the state
 * and telemetry layouts, the loop's Model and Loop, and the functions shared between the files
 * (hidden: the library exports only rd2_*). */
#ifndef MRS_RD2_INTERNAL_H
#define MRS_RD2_INTERNAL_H

#include <math.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#define NQ 15          /* generalised velocities of the aerial manipulator (interfaces.contract) */
#define NL 6           /* constraint rows (the fixture of Eq 69) */
#define NTH 4          /* uncertain parameters theta */
#define NMAX 9         /* largest loop output / input dimension */
#define NX 38
#define BOUND_TIE_RTOL 1e-9   /* rd2.BOUND_TIE_RTOL: the run-time bound scales G G^T only beyond the design tie */
#define NF 9           /* free velocities of the constrained assembly (composite.py: I_FREE) */
#define ND 3           /* damping groups: nuisance parameters of the prediction (composite.py) */
#define NE (NTH + ND)  /* columns of the prediction regressor [Y, C] */

#define FLAG_SATURATED (1 << 0)
#define FLAG_PROJECTED (1 << 1)
#define FLAG_BOUND_EXCEEDED (1 << 2)
#define FLAG_FROZEN (1 << 3)
#define FLAG_TILT_LIMITED (1 << 4)
#define FLAG_G_SCALED (1 << 5)
#define FLAG_TORQUE_LIMITED (1 << 6)

#define ERR_NOT_PD 1
#define ERR_SINGULAR 2

typedef struct {
    int ny;                         /* outputs = inputs of the loop */
    double k[5];                    /* [k_i, k_p, k_1, k_2, k_3] */
    double c1;
    double K[NMAX * NMAX];
    double KK[NMAX * NMAX];         /* K^T K */
    double KKh[NMAX * NMAX];        /* (K^T K)^1/2 */
    double base_Rinv[NMAX * NMAX];  /* (k_p + 1/a3^2)(K^T K)^-1 + C_R (Eq 57 without G G^T) */
    int base_over;                  /* the base gains alone reach the run-time bound */
    double Dm[NMAX * NMAX];         /* (room I - KKh base_Rinv KKh)^-1/2, room = bound / (h c1) (rd2.bound_whitener) */
    double Grow[NMAX];              /* 0/1: the output rows G of Eq 50 covers (LoopGains.robust_rows) */
} Gains;

typedef struct {
    int variant;            /* 0 underactuated (multi-loop), 1 fully actuated */
    int law;                /* 0 rd2, 1 adaptive_pid, 2 pd */
    int adaptation;         /* 0 projection, 1 literal, 2 off */
    int desired_regressor;  /* update_regressor == "desired" */
    int pd_update;          /* update_error == "pd" */
    int enforce;            /* run-time sampling bound on */
    double enforce_bound;
    double h;
    double c_w;             /* effective c_w (0 for adaptive_pid and pd) */
    Gains g1, g2;
    double W[NQ];           /* diagonal of the disturbance mapper W */
    double Gamma_inv[NTH];  /* diagonal */
    double lo[NTH], hi[NTH];
    double theta0[NTH];
    double leakage_sigma, deadzone, leakage_e;
    double m_nominal, gravity, thrust_min, thrust_max;
    double B[6 * 4];        /* rotor wrench map [torque; force] x rotors */
    double a_A[3], omega_c[3];
    double max_tilt, min_lift_fraction;
    double s_W;
    double d_ref;           /* half-width of the attitude-map differencing (reference.py: 1e-3) */
    double blend_T;         /* smooth start over blend_T s (0: the paper's reference from the first sample) */
    double lam_a_max;       /* normalized update: step / (1 + lam_a / lam_a_max) (0: off; aerial.py _adapt) */
    /* adaptation composite (controller_service/composite.py): a_f = 1 - exp(-lambda_f h),
     * a_m = 1 - exp(-h / memory_s), gain, whitening w_inv (free rows), scales D (theta), D_damp, floor */
    double cp_a_f, cp_a_m, cp_gain, cp_w_inv[NF], cp_D[NTH], cp_D_damp[ND], cp_floor;
    int cp_damp_law;        /* composite_damping == "compensate": the shrunk damping estimate in the law's H */
    double cp_n_eff;        /* independent samples of the memory, memory_s lambda_f / 2 (CompositeGains.n_eff) */
    double tau_max;         /* joint torque limit |u_tau_i| <= tau_max (N m; <= 0: off; aerial.py clamp_joint_torques) */
    int att_acc;            /* attitude_reference_acceleration: 0 thrust, 1 uav_model (rd2_acceleration.c) */
    /* disturbance observer (controller_service/disturbance_observer.py, rd2_dob.c) */
    int dob;                /* disturbance_observer: 0 off, 1 on (D4 and D5), 2 matched (D4) */
    double dob_a_d;         /* a_d = 1 - exp(-lambda_d h) of the Q-filter (D3) */
} Config;

/* state layout (doubles): e_I1[9] e_I2[7] theta[4] wd_ref_prev[3] u_prev[7] has_u_prev
 * ref_origin[8] (t0, rho1, delta, yaw) has_ref_origin */
#define S_EI1 0
#define S_EI2 9
#define S_TH 16
#define S_WD 20
#define S_UP 23
#define S_HASUP 30
#define S_RO 31
#define S_HASRO 39
/* adaptation composite: the FilterState of composite.py from S_CP on: has_rows, then the rows of
 * the last sample A0[NF*NQ] Ak[NTH*NF*NQ] b0[NF] bk[NF*NTH] qd[NQ] C[NF*ND], u_held[9], Yf[NF*NE],
 * yf[NF], Q[NE*NE], b_hat[ND], wsum, r2, has_b_bar, b_bar[ND] */
#define S_CP 40
#define C_HAS 0
#define C_A0 1
#define C_AK (C_A0 + NF * NQ)
#define C_B0 (C_AK + NTH * NF * NQ)
#define C_BK (C_B0 + NF)
#define C_QD (C_BK + NF * NTH)
#define C_C (C_QD + NQ)
#define C_UH (C_C + NF * ND)
#define C_YF (C_UH + 9)
#define C_YFV (C_YF + NF * NE)
#define C_Q (C_YFV + NF)
#define C_BH (C_Q + NE * NE)
#define C_WS (C_BH + ND)
#define C_R2 (C_WS + 1)
#define C_HASBB (C_R2 + 1)
#define C_BB (C_HASBB + 1)
#define C_LEN (C_BB + ND)
/* disturbance observer: its estimate d_hat[NF] (D3); its period rows are the composite block's
 * (has_rows .. u_held above), kept whenever adaptation is composite or the observer is on */
#define S_DOB (S_CP + C_LEN)
#define S_LEN (S_DOB + NF)
/* telemetry layout: pos_err[3] joint_err[3] att_err[3] theta[4] s_W hg flags xi_ref[4] u_vf[3] eps_norm */
#define T_LEN 24

typedef struct {
    const double *Minv, *H, *J, *Jd;  /* nq x nq, nq, NL x nq, NL */
    const double *JuT;                /* nq x ny (square loops: n_u = n_y) */
    const double *Jh, *bh;            /* ny x nq, ny */
    const double *Si, *qdd_i;         /* ni x nq, ni */
    int ni;
    const double *Hk;                 /* NTH x nq: column k of H_k is row k here */
    const double *Mk;                 /* NTH x nq x nq */
    const double *MinvPhi, *X;        /* nq x nq, nq x NL */
} Model;

typedef struct {
    double u[NMAX], u_f[NMAX], psi[NMAX], psi2[NMAX], theta_dot[NTH], eps[NMAX];
    double hg, G_scale, lam_a;       /* lam_a: gain of the adaptation loop (rd2.loop_law), when asked */
    double B[NMAX * NMAX];            /* psi_PID = B eps, B = -c1 R_eps^-1 K^T K; Kpsi = [k_i B, k_p B, B] */
    double Lud[NMAX * NMAX];
} Loop;

#define RD2_INTERNAL __attribute__((visibility("hidden")))

#include "rd2_linalg.h"

/* rd2_reference.c */
RD2_INTERNAL void limit_tilt(const double *f, double max_tilt, double fz_min, double *o);
RD2_INTERNAL void analytic_attitude_reference(const Config *c, const double *f, const double *fd, const double *fdd,
    const double *yaw, double fz_min, double *x0, double *w, double *wd);
RD2_INTERNAL void references(const Config *c, double t, const double *x, const double *st, int pos_order,
    double *rp, double *rj, double *ryaw, double *ro);
RD2_INTERNAL void att_error(const double *xi, const double *xi_r, const double *w, const double *w_r, const double *wd_r,
    double *y, double *yd, double *Jh /* 3x3 */, double *b);

/* rd2_loop.c */
RD2_INTERNAL int loop_law(const Config *c, const Model *m, const Gains *g, const double *e_I, const double *e_P,
    const double *e_D, const double *r_dd, const double *theta, int literal, int desired,
    int pd_update, Loop *o);
RD2_INTERNAL double knorm(const Gains *g, const double *eps);
RD2_INTERNAL int adapt(const Config *c, const double *th, const double *td_in, double enorm, double lam_a,
    const double *td_pred, double *th_new);

/* rd2_acceleration.c: the UAV acceleration (3, world) of the analytic attitude-reference derivatives */
RD2_INTERNAL int position_acceleration(const Config *c, const double *st, double mhat, const double *R1,
    const double *rj, const double *M0, const double *Mk, const double *H, const double *J,
    const double *Jd, double *acc);

/* The period means of the reduced equations of the free coordinates over [t_k-1, t_k] (composite.period_mean):
 * the free basis N (NQ x NF) at this sample, [Y, C] (NF x NE) and y (NF); has_mean = 0 at the first sample. */
typedef struct {
    double N[NQ * NF], Y[NF * NE], y[NF];
    int has_mean;
} PeriodMeans;

/* rd2_composite.c */
RD2_INTERNAL extern const int I_FREE[NF];
RD2_INTERNAL int damping_in_law(const Config *c, const double *cs, double *b_law);
RD2_INTERNAL int compensate_damping(const Config *c, const double *qd, const double *cs, double *H);
RD2_INTERNAL int period_rows(const Config *c, const double *J, const double *M0, const double *H0, const double *Mk,
    const double *Hk, const double *JuT, int nu, const double *qd, const double *cs, double *co, PeriodMeans *pm);
RD2_INTERNAL int composite_term(const Config *c, const PeriodMeans *pm, const double *th, const double *cs, double *co,
    double *td_pred);
RD2_INTERNAL void composite_command(const double *N, const double *JuT, int nu, const double *u, double *co);

/* rd2_dob.c: the disturbance observer (D2-D4) */
RD2_INTERNAL int dob_observe(const Config *c, const PeriodMeans *pm, const double *st, double *so);
RD2_INTERNAL void dob_cancel(const double *d_hat, double *H);

#endif
