"""The sampled adaptation loop theta -> eps -> theta along the undisturbed paper run, per update.

    python benchmarks/adaptation_loop_gain.py [--duration 30] [--window 20 30]

docs/controller.md ("What it is: the sampled adaptation loop at its stability limit"): with the
tracking term of Eq 61 the loop's natural frequency is omega_a = sqrt(lam_a),
lam_a = lambda_max(Gamma^-1/2 R^T K^T K R Gamma^-1/2) (R = F + L_1, the outer loop's regressor),
and the sampled loop is stable while h lam_a < g_min (g_min the outer loop's slowest eps-loop gain).
Flies the paper scenario undisturbed (Python law, in process) with ``adaptation: projection``
(the defaults) and ``composite``, records lam_a of the outer loop at every sample, and prints over
the window: the 5th / 50th / 95th percentile and maximum of omega_a, the limit sqrt(g_min / h),
the fraction of samples beyond it, and the torques' mean second difference. The LAST line is
``adaptation_loop_beyond_limit_composite: f``: that fraction under composite adaptation.
"""
from __future__ import annotations

import argparse
import os
from dataclasses import replace
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def measure(adaptation: str, duration: float, window) -> dict:
    from controller_service import aerial, rd2
    from controller_service.aerial import ControllerParams
    from cosim.closed_loop import run_closed_loop

    lam = []

    def recording_loop_law(m, g, inp, opt):
        # the outer loop's call (y1 = [rho1, delta], 6 outputs; the inner loop has 7) drives the update
        if g.K.shape[0] == aerial.Y1["delta"].stop:
            # adaptation_gain: compute lam_a (it does not change the law)
            res = rd2.loop_law(m, g, inp, replace(opt, adaptation_gain=True))
            lam.append(res.lam_a)
            return res
        return rd2.loop_law(m, g, inp, opt)

    aerial.loop_law = recording_loop_law
    try:
        p = ControllerParams(adaptation=adaptation)
        os.environ["MRS_COSIM_PYTHON_LAW"] = "1"
        tr = run_closed_loop(p, duration)
    finally:
        aerial.loop_law = rd2.loop_law
        os.environ.pop("MRS_COSIM_PYTHON_LAW", None)
    law = aerial.AerialManipulatorLaw(p, native=False)
    g_min = p.c1 * float(np.linalg.eigvalsh(law.g1.base_KRK)[0])
    lam = np.asarray(lam[: len(tr.t)])
    sel = (tr.t >= window[0]) & (tr.t <= window[1])
    w = np.sqrt(np.maximum(lam[sel], 0.0))
    d2 = float(np.mean(np.abs(np.diff(tr.u[sel][:, 4:7], 2, axis=0))))
    return dict(pct=np.percentile(w, [5, 50, 95]), max=float(w.max()), limit=float(np.sqrt(g_min / p.h)),
                beyond=float(np.mean(p.h * lam[sel] > g_min)), d2=d2, failed=tr.failed)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--window", type=float, nargs=2, default=[20.0, 30.0])
    a = ap.parse_args(argv)
    out = {}
    for ad in ("projection", "composite"):
        r = measure(ad, a.duration, a.window)
        out[ad] = r
        print(f"{ad}: omega_a p5 / p50 / p95 / max = {' / '.join(f'{v:.0f}' for v in r['pct'])} / {r['max']:.0f} rad/s, "
              f"limit sqrt(g_min / h) = {r['limit']:.0f} rad/s, beyond the limit in {r['beyond']:.1%} of the samples, "
              f"torque mean second difference {r['d2']:.3g} N m over t in [{a.window[0]:g}, {a.window[1]:g}] s"
              + (f" ({r['failed']})" if r["failed"] else ""))
    print(f"adaptation_loop_beyond_limit_composite: {out['composite']['beyond']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
