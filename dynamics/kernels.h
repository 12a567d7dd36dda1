/*
 * Data layout shared by the compiled kernels (kernels.c: the Lagrange-multiplier reference,
 * reduced.c: the fast path on the minimal coordinates of one kinematic tree). Mirrored by the
 * ctypes structures of dynamics/_native.py.
 */
#ifndef MRS_KERNELS_H
#define MRS_KERNELS_H

#define MB 8   /* bodies per module */
#define MM 4   /* modules per assembly */
#define MC 4   /* constraints per assembly (6 rows each) */
#define MQ 48  /* generalised coordinates per assembly */
#define ML 24  /* constraint rows */

typedef struct {
    int floating;               /* 1: floating base (6 dof + joints), 0: fixed base */
    int nb;                     /* bodies, body 0 = base */
    int parent[MB];             /* parent body of body i (i >= 1) */
    double Rp[MB][9];           /* joint frame orientation in the parent frame at zero angle */
    double pp[MB][3];           /* joint frame origin in the parent frame */
    double axis[MB][3];         /* revolute axis in the body (joint) frame */
    double inertia[MB][10];     /* m, hx, hy, hz (= m c), Ixx, Iyy, Izz, Ixy, Ixz, Iyz about the body origin */
    double base_R[9];           /* fixed base: base orientation in the world */
    double base_p[3];           /* fixed base: base origin in the world */
} Module;

typedef struct {
    int nmod, ncons;
    Module mod[MM];
    int ctype[MC];              /* 0: base of module a fixed to base of module b (Eq 69); 1: base of a fixed to the world */
    int ca[MC], cb[MC];
    double ct_p[MC][3];         /* world fixture: target position */
    double ct_q[MC][4];         /* world fixture: target quaternion */
    double gravity[3];
    double alpha, beta;         /* Baumgarte gains */
    int project;                /* coordinate projection after each step */
    /* layout, filled by am_layout */
    int nq, nxi, nlam, qoff[MM], nv[MM], xioff[MM];
} Assembly;

typedef struct {
    double base_wrench_body[MM][6]; /* torque (3), force (3) on the base, base body frame */
    double base_force_world[MM][3]; /* force on the base origin, world frame */
    double gen_force[MQ];           /* generalised forces added directly (joint torques) */
    double damping[MQ];             /* viscous: Q -= damping .* q_dot */
} Loads;


int am_layout(Assembly *A);
int am_terms(const Assembly *A, const double *x, double *M, double *H, double *J, double *Jdqd, double *r);
int am_accel(const Assembly *A, const Loads *Ld, const double *x, double *qdd, double *lam);
int am_step(const Assembly *A, const Loads *L, double *x, double h, int nsub, double *lam);
double am_energy(const Assembly *A, const double *x);
double am_energy_terms(const Assembly *A, const double *x, const double *M);
int am_tree_lambda(const Assembly *A, const Loads *L, const double *x, const double *M, const double *H,
                   const double *J, double *lam);
typedef int (*am_deriv_fn)(const Assembly *A, const Loads *L, const double *x, double *xd, double *lam);
int am_deriv(const Assembly *A, const Loads *L, const double *x, double *xd, double *lam);
int am_rk4(const Assembly *A, const Loads *L, double *x, double h, int nsub, am_deriv_fn f);
void am_gen_forces(const Assembly *A, const Loads *L, const double *x, double *Q);
int am_tree_deriv(const Assembly *R, const Loads *L, const double *xr, double *xd, double *lam);

#endif
