"""One in-process closed-loop run with an observer called before every law step (benchmarks only).

    tr = run_observed(params, duration, phi, observe)

``observe(t, x, st)`` sees the time, the plant state the law steps from and the law's state (its
``theta_hat`` is the estimate the step uses). ``phi``: the time shift of the spec 2.5 disturbance,
``None`` for an undisturbed run. The closed loop is cosim/closed_loop.run_closed_loop; the observer is
wrapped around its bound step (cosim.closed_loop.bound_step) for the run and put back after it.
"""
from __future__ import annotations


def run_observed(params, duration: float, phi, observe):
    import cosim.closed_loop as cl
    from cosim.closed_loop import harmonic_disturbance, run_closed_loop
    bound = cl.bound_step

    def observed(law):
        step = bound(law)

        def f(t, x, st):
            observe(t, x, st)
            return step(t, x, st)
        return f
    cl.bound_step = observed
    try:
        dist = None if phi is None else (lambda t: harmonic_disturbance(t + phi))
        return run_closed_loop(params, duration, disturbance=dist)
    finally:
        cl.bound_step = bound
