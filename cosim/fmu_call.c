/* One co-simulation step of an FMI 2.0 FMU in one call from Python (cosim/fmu_host.py PlantFmu.step):
 * fmi2SetReal of the inputs, fmi2DoStep, fmi2GetReal of the outputs and fmi2GetInteger of the
 * Integer outputs, with SIGINT and SIGTERM blocked in the calling thread meanwhile (docs/hil.md: the
 * slave is Python, so a KeyboardInterrupt raised inside it would come back as fmi2Fatal; blocked, a
 * signal is delivered when the step has returned). The same calls in the same order as four ctypes
 * calls and two signal.pthread_sigmask calls, without their Python overhead. */
#define _POSIX_C_SOURCE 200809L
#include <pthread.h>
#include <signal.h>
#include <stddef.h>

typedef int (*set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*do_step_fn)(void *, double, double, int);
typedef int (*get_real_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*get_integer_fn)(void *, const unsigned int *, size_t, int *);

/* The layout of cosim/fmu_host.py _StepCall. */
typedef struct {
    void *set_real, *do_step, *get_real, *get_integer;   /* the FMU's fmi2* entry points */
    void *component;
    const unsigned int *in_vr; size_t n_in; const double *in_val;
    const unsigned int *out_vr; size_t n_out; double *out_val;
    const unsigned int *int_vr; size_t n_int; int *int_val;
    int hold_signals;                                    /* block SIGINT/SIGTERM around the calls */
    int stage;                                           /* out: 0 setReal, 1 doStep, 2 getReal */
} StepCall;

/* Returns the status of the failing call (> 1; c->stage says which), fmi2Discard (2) of setReal or
 * doStep, or doStep's status (0 or 1) when every call succeeded. fmi2GetInteger's status is not
 * checked (as before: an optional output). */
int mrs_fmu_step(StepCall *c, double t, double dt)
{
    sigset_t held, old;
    int st;
    if (c->hold_signals) {
        sigemptyset(&held);
        sigaddset(&held, SIGINT);
        sigaddset(&held, SIGTERM);
        pthread_sigmask(SIG_BLOCK, &held, &old);
    }
    c->stage = 0;
    st = ((set_real_fn)c->set_real)(c->component, c->in_vr, c->n_in, c->in_val);
    if (st <= 1) {
        c->stage = 1;
        st = ((do_step_fn)c->do_step)(c->component, t, dt, 1);
        if (st <= 1) {
            int st_get = ((get_real_fn)c->get_real)(c->component, c->out_vr, c->n_out, c->out_val);
            if (st_get > 1) {
                c->stage = 2;
                st = st_get;
            } else if (c->n_int) {
                ((get_integer_fn)c->get_integer)(c->component, c->int_vr, c->n_int, c->int_val);
            }
        }
    }
    if (c->hold_signals) pthread_sigmask(SIG_SETMASK, &old, NULL);
    return st;
}

int mrs_sizeof_step_call(void) { return (int)sizeof(StepCall); }
