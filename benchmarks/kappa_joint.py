"""How much lighter than the control model the plant is, per loop block, along flown runs.

    python benchmarks/kappa_joint.py [--adaptation composite] [--duration 60] [--shifts 13] [--step 0.25]
                                     [--every 10] [--workers 2] [--set KEY=VALUE ...]

In process (true plant, 200 Hz, the paper scenario, spec 2.5 disturbance at the time shifts of
benchmarks/cw_ensemble.py). Along each run, every ``--every``-th sample (transient included), at
the measured state x and the estimate theta_hat the law used:

* ``kappa_joint``: the largest eigenvalue of ``Lambda_u(theta_true) Lambda_u(theta_hat)^-1``
  restricted to the inner loop's joint rows and the joint torques, ``Lambda_u = S_delta M^-1
  Phi_lambda J_u^T S_tau`` (Eq 6, 9c). A row's sampled fast pole on such a plant is
  ``1 - h g kappa`` (docs/controller.md, the joint-rate rule), so its maximum is the ``kappa`` the
  rule ``h g = 1 / kappa_d`` must cover.
* ``kappa_position``: the same for the outer loop's position rows and ``u_vf``.

theta_hat here is the estimate in the controller state the law steps from (the model it uses).

The model at theta_true is the plant (docs/controller.md, composite adaptation: the regressor
holds against the plant to 1e-11). Prints per run and over all runs the median, 99th percentile and
maximum of both. The LAST line is ``kappa_joint_max: v`` (the maximum over all runs and samples).
"""
from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # one BLAS thread per run (2-core machine)
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


def block_kappa(law, ws, x, theta_hat, theta_true):
    """(kappa_joint, kappa_position) at state x: the largest eigenvalue of
    Lambda_true Lambda_hat^-1 on the joint block (S_delta, u_tau) and the position block (S_rho1, u_vf)."""
    from controller_service.aerial import I_DELTA, I_RHO1, U_TAU
    from controller_service.rd2 import constrained_inverse
    from dynamics import aerial_manipulator as am
    JuT = am.input_jacobian_T(law.asm, law.plant, x)
    out = []
    for rows, cols in ((I_DELTA, JuT[:, U_TAU]), (I_RHO1, law.JuT1[:, 0:3])):
        lam = []
        for th in (theta_true, theta_hat):
            mt = law._model(ws, x, th)
            MinvPhi, _ = constrained_inverse(np.linalg.inv(mt.M), mt.J)
            lam.append(MinvPhi[rows] @ cols)
        ev = np.linalg.eigvals(lam[0] @ np.linalg.inv(lam[1]))
        out.append(float(np.max(ev.real)))
    return out


def _run(args):
    over, phi, duration, every = args
    import dataclasses
    from controller_service.aerial import AerialManipulatorLaw, ControllerParams
    from observed_run import run_observed
    from dynamics.modules import PlantParams
    p = dataclasses.replace(ControllerParams(), **over)
    law = AerialManipulatorLaw(p, native=False)
    seen = []        # (t, x, the theta_hat the law uses at that sample) every ``every``-th sample

    def observe(t, x, st):
        if st.k % every == 0:
            seen.append((t, x.copy(), st.theta_hat.copy()))
    tr = run_observed(p, duration, phi, observe)
    ws = law.workspace()
    th_true = PlantParams().theta_true()
    kap = np.array([block_kappa(law, ws, x, th, th_true) for _, x, th in seen])
    return phi, tr.failed, np.array([s[0] for s in seen]), kap


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--adaptation", default="composite")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--shifts", type=int, default=13)
    ap.add_argument("--step", type=float, default=0.25)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--undisturbed", action="store_true", help="one undisturbed run instead of the shifts")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    from disturbance_phase import parse_overrides
    over = dict(parse_overrides(ap, a.set), adaptation=a.adaptation)
    phis = [None] if a.undisturbed else [round(i * a.step, 10) for i in range(a.shifts)]
    with ProcessPoolExecutor(max(1, a.workers)) as ex:
        res = list(ex.map(_run, [(over, phi, a.duration, a.every) for phi in phis]))
    print(f"adaptation {a.adaptation}, overrides {over}, {a.duration:g} s, every {a.every}th sample")
    allk = []
    for phi, failed, t, kap in res:
        pct = np.percentile(kap, [50, 99, 100], axis=0)
        early = kap[t < 5.0].max(0) if np.any(t < 5.0) else [np.nan, np.nan]
        print(f"phi {phi}: {'diverged: ' + failed if failed else 'ok'}; kappa_joint median {pct[0, 0]:.2f} p99 {pct[1, 0]:.2f} "
              f"max {pct[2, 0]:.2f} (t < 5 s: {early[0]:.2f}); kappa_position median {pct[0, 1]:.2f} p99 {pct[1, 1]:.2f} "
              f"max {pct[2, 1]:.2f}")
        allk.append(kap)
    K = np.vstack(allk)
    pct = np.percentile(K, [50, 99, 100], axis=0)
    print(f"all: kappa_joint median {pct[0, 0]:.3f} p99 {pct[1, 0]:.3f} max {pct[2, 0]:.3f}; "
          f"kappa_position median {pct[0, 1]:.3f} p99 {pct[1, 1]:.3f} max {pct[2, 1]:.3f}")
    print(f"kappa_joint_max: {pct[2, 0]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
