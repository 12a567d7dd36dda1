"""Composite adaptation against the paper's update: estimate, tracking, torque smoothness.

    python benchmarks/composite_estimate.py [--duration 60] [--shifts 13] [--step 0.25] [--workers 2]
                                            [--set KEY=VALUE ...] [--plot DIR]

In process (true plant, 200 Hz, the paper scenario), for ``adaptation: projection`` (the defaults)
and ``adaptation: composite`` (``--set`` overrides apply to the composite runs):

* undisturbed, ``--duration`` s: the window means of theta_hat over t >= duration / 2 against
  theta_true, and the torques' mean second difference ``mean |tau_k+1 - 2 tau_k + tau_k-1|`` over
  t in [20, 30] s (the 14 Hz oscillation of the estimate shows there);
* disturbed (spec 2.5) at the time shifts ``w(t + phi)`` of benchmarks/cw_ensemble.py: per shift the
  window means and the joint / position RMS over t >= duration / 2; medians over the shifts, the
  number of diverged runs.

``--plot DIR`` writes DIR/composite_estimate_undisturbed.png and _disturbed.png (phi = 0): theta_hat
of both updates against theta_true, with the projection box. The LAST line is
``composite_theta_M_rel_error_disturbed_median: r``: the median over the shifts of
|mean theta_M - 2 kg| / 2 kg under composite adaptation.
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

NAMES = ("theta_M", "theta_m1", "theta_m2", "theta_i")


def _run(args):
    """(label, phi, failed, window means (4), joint RMS, position RMS, tau 2nd diff, t, theta_hat)."""
    label, over, phi, duration, keep = args
    import dataclasses
    from controller_service.aerial import ControllerParams
    from cosim.closed_loop import harmonic_disturbance, run_closed_loop, steady_state_metrics
    p = dataclasses.replace(ControllerParams(), **over)
    dist = None if phi is None else (lambda t: harmonic_disturbance(t + phi))
    tr = run_closed_loop(p, duration, disturbance=dist)
    sel = tr.t >= duration / 2
    if tr.failed or not np.any(sel):
        return label, phi, tr.failed or "too short", None, np.nan, np.nan, np.nan, None, None
    m = steady_state_metrics(tr, duration / 2)
    w = (tr.t >= 20.0) & (tr.t <= 30.0)
    d2 = float(np.mean(np.abs(np.diff(tr.u[w][:, 4:7], 2, axis=0)))) if np.count_nonzero(w) > 2 else np.nan
    dec = slice(None, None, 4)
    return (label, phi, None, tr.theta_hat[sel].mean(0), m["rms_track_joint_error_rad"], m["rms_track_position_error_m"], d2,
            tr.t[dec] if keep else None, tr.theta_hat[dec] if keep else None)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--shifts", type=int, default=13)
    ap.add_argument("--step", type=float, default=0.25)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override (composite runs)")
    ap.add_argument("--plot", type=Path, default=None, metavar="DIR")
    a = ap.parse_args(argv)
    from disturbance_phase import parse_overrides
    from dynamics.modules import PlantParams
    over = dict(parse_overrides(ap, a.set), adaptation="composite")
    laws = {"paper (projection, defaults)": {}, "composite": over}
    phis = [round(i * a.step, 10) for i in range(a.shifts)]
    jobs = [(lab, o, None, a.duration, True) for lab, o in laws.items()]
    jobs += [(lab, o, phi, a.duration, phi == 0.0) for lab, o in laws.items() for phi in phis]
    with ProcessPoolExecutor(max(1, a.workers)) as ex:
        res = list(ex.map(_run, jobs))
    th = PlantParams().theta_true()
    print(f"{a.duration:g} s runs, window t >= {a.duration / 2:g} s; theta_true = {np.array2string(th, precision=5)}")
    out = {}
    for lab in laws:
        und = [r for r in res if r[0] == lab and r[1] is None][0]
        dis = [r for r in res if r[0] == lab and r[1] is not None]
        ok = [r for r in dis if r[2] is None]
        print(f"== {lab}")
        if und[2]:
            print(f"  undisturbed: {und[2]}")
        else:
            rel = (und[3] - th) / th
            print("  undisturbed: window means " + ", ".join(f"{n} {v:.4g} ({e:+.1%})" for n, v, e in zip(NAMES, und[3], rel)))
            print(f"  undisturbed: joint RMS {und[4]:.4f} rad, position RMS {und[5]:.4f} m, "
                  f"torque mean second difference [20, 30] s {und[6]:.3g} N m")
        print(f"  disturbed: diverged {len(dis) - len(ok)} of {len(dis)}"
              + "".join(f"; phi = {r[1]:g}: {r[2]}" for r in dis if r[2]))
        if ok:
            M = np.array([r[3] for r in ok])
            relM = np.abs(M[:, 0] - th[0]) / th[0]
            med = np.median(M, 0)
            print("  disturbed: median window means " + ", ".join(f"{n} {v:.4g} ({(v - t) / t:+.1%})"
                                                                for n, v, t in zip(NAMES, med, th)))
            print(f"  disturbed: |theta_M error| median {np.median(relM):.1%}, max {relM.max():.1%}; theta_m2 "
                  f"median {np.median(np.abs(M[:, 2] - th[2]) / th[2]):.1%}")
            print(f"  disturbed: joint RMS median {np.median([r[4] for r in ok]):.4f} rad "
                  f"(range {min(r[4] for r in ok):.4f} - {max(r[4] for r in ok):.4f}), position RMS median "
                  f"{np.median([r[5] for r in ok]):.4f} m")
            out[lab] = float(np.median(relM))
    if a.plot is not None:
        _plot(a.plot, res, laws, th, PlantParams())
    print(f"composite_theta_M_rel_error_disturbed_median: {out.get('composite', float('nan')):.4f}")
    return 0


def _plot(d: Path, res, laws, th, plant) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from controller_service.aerial import ControllerParams
    bounds = np.asarray(ControllerParams().theta_bounds, float)
    d.mkdir(parents=True, exist_ok=True)
    for key, title in ((None, "undisturbed"), (0.0, "disturbed")):
        fig, ax = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
        for lab, col in zip(laws, ("tab:orange", "tab:blue")):
            run = [r for r in res if r[0] == lab and r[1] == key]
            if not run or run[0][7] is None:
                continue
            for i in range(4):
                ax[i].plot(run[0][7], run[0][8][:, i], color=col, lw=0.8, label=lab)
        for i, n in enumerate(NAMES):
            ax[i].axhline(th[i], color="k", lw=1.0, ls="--", label="theta_true")
            ax[i].axhspan(bounds[i, 0], bounds[i, 1], color="0.9", zorder=0)
            ax[i].set_ylim(bounds[i, 0] - 0.05 * np.ptp(bounds[i]), bounds[i, 1] + 0.05 * np.ptp(bounds[i]))
            ax[i].set_ylabel(n)
        ax[0].legend(fontsize=7, loc="upper right")
        ax[-1].set_xlabel("t [s]")
        ax[0].set_title(f"theta_hat, {title} (grey: projection box)", fontsize=9)
        fig.tight_layout()
        p = d / f"composite_estimate_{title}.png"
        fig.savefig(p, dpi=80)
        plt.close(fig)
        print(f"wrote {p}")


if __name__ == "__main__":
    sys.exit(main())
