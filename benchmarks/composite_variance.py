"""How well the composite prediction identifies each parameter: its least-squares standard deviation.

    python benchmarks/composite_variance.py [--duration 60] [--shifts 13] [--step 0.25] [--workers 2]
                                            [--set KEY=VALUE ...]

In process (true plant, 200 Hz, ``adaptation: composite``), undisturbed and under the spec 2.5
disturbance at the time shifts of benchmarks/cw_ensemble.py. Every 10th sample over t >= duration / 2
the composite state gives, for [theta; b] (b: the viscous damping of the UAV's translation, its
rotation and the joints), the least-squares standard deviation

    sigma_k = sqrt(r2 / n_eff [(Q + floor tr(Q) I)^-1]_kk) scale_k

(``r2``: the residual variance per whitened row, ``Q``: the information, both means over the
memory; ``n_eff = memory_s lambda_f / 2`` independent samples; controller_service/composite.py,
damping_in_law), i.e. the Cramer-Rao bound of the window for the residual actually measured
(Ljung, *System Identification*, 1999, Sec. 9.3). Prints per parameter the median estimate, the
median sigma, sigma relative to the true value and the median |estimate| / sigma (undisturbed; and
the median over the shifts of the per-run medians). The LAST line is
``theta_i_sigma_rel_disturbed: r``: the median sigma of theta_i under the disturbance over its true value.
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

NAMES = ("theta_M", "theta_m1", "theta_m2", "theta_i", "b_translation", "b_rotation", "b_joints")


def _run(args):
    """(phi, failed, median estimate (7), median sigma (7), median |estimate| / sigma (7))."""
    over, phi, duration = args
    import dataclasses
    from controller_service.aerial import AerialManipulatorLaw, ControllerParams
    from observed_run import run_observed
    p = dataclasses.replace(ControllerParams(), **over, adaptation="composite")
    c = AerialManipulatorLaw(p, native=False).comp
    scale = np.concatenate([c.D, c.D_damp])
    rows = []

    def observe(t, x, st):
        fs = st.composite
        if t >= duration / 2 and st.k % 10 == 0 and fs is not None and np.trace(fs.Q) > 0:
            n = fs.Q.shape[0]
            P = np.linalg.inv(fs.Q + c.floor * np.trace(fs.Q) * np.eye(n))
            sig = np.sqrt(fs.r2 / c.n_eff * np.diag(P)) * scale
            rows.append((np.concatenate([st.theta_hat, fs.b_hat]), sig))
    tr = run_observed(p, duration, phi, observe)
    if tr.failed or not rows:
        return phi, tr.failed or "too short", None, None, None
    est = np.array([r[0] for r in rows])
    sig = np.array([r[1] for r in rows])
    return phi, None, np.median(est, 0), np.median(sig, 0), np.median(np.abs(est) / sig, 0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--shifts", type=int, default=13)
    ap.add_argument("--step", type=float, default=0.25)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    from disturbance_phase import parse_overrides
    from dynamics.modules import PlantParams
    over = parse_overrides(ap, a.set)
    over.pop("adaptation", None)
    phis = [None] + [round(i * a.step, 10) for i in range(a.shifts)]
    with ProcessPoolExecutor(max(1, a.workers)) as ex:
        res = list(ex.map(_run, [(over, phi, a.duration) for phi in phis]))
    pl = PlantParams()
    truth = np.concatenate([pl.theta_true(), [pl.damping_force, pl.damping_torque, pl.joint_friction]])
    print(f"adaptation composite, overrides {over or 'none'}, {a.duration:g} s, t >= {a.duration / 2:g} s")
    out = float("nan")
    for label, sel in (("undisturbed", [r for r in res if r[0] is None]), ("disturbed", [r for r in res if r[0] is not None])):
        ok = [r for r in sel if r[1] is None]
        print(f"== {label}: {len(ok)} of {len(sel)} runs" + "".join(f"; phi = {r[0]}: {r[1]}" for r in sel if r[1]))
        if not ok:
            continue
        est, sig, z = (np.median([r[i] for r in ok], 0) for i in (2, 3, 4))
        for k, n in enumerate(NAMES):
            print(f"  {n:14s} true {truth[k]:10.4g}  estimate {est[k]:10.4g}  sigma {sig[k]:9.3g} "
                  f"({sig[k] / abs(truth[k]):7.1%} of true)  |estimate|/sigma {z[k]:7.2f}")
        if label == "disturbed":
            out = float(sig[3] / truth[3])
    print(f"theta_i_sigma_rel_disturbed: {out:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
