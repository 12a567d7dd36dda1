"""The c_w study of Fig 6 over time shifts of the disturbance (docs/controller.md).

    python benchmarks/cw_ensemble.py [--c-w 0 0.1 0.2] [--duration 60] [--shifts 13] [--step 0.25]
                                     [--workers 2] [--set KEY=VALUE ...] [--plot OUT.png]

One run of the paper scenario (in-process closed loop, true plant, spec 2.5 disturbance) per c_w
and time shift ``w(t + phi)``, phi = 0, step, ... The joint-error RMS of one run moves by about -20% to
+30% around its median with phi (the disturbance meets the reference in another configuration),
more than c_w changes it (a few percent per doubling, docs/controller.md), so one run per c_w cannot
order them. This prints per c_w the median
and range over the shifts of the joint, position and attitude RMS (t >= duration / 2), the peak
joint torque and the number of diverged runs, and for consecutive c_w the shifts at which the larger c_w gave the smaller joint
error (a paired comparison). ``--set adaptation=off --set 'theta_hat0=[2,-0.0625,0.3125,7.8125e-4]'``
flies the exact model without adaptation. ``--plot`` draws the joint RMS and the peak joint torque
of every run against the shift, one line per c_w. The LAST line is
``cw_joint_rms_median_ratio: r x``: median joint RMS at the largest c_w over that at the second
largest.
"""
from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from figure_file import save_figure  # noqa: E402

from disturbance_phase import _one, parse_overrides  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--c-w", type=float, nargs="+", default=[0.0, 0.1, 0.2], help="c_w values (default 0 0.1 0.2)")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run (default 60)")
    ap.add_argument("--shifts", type=int, default=13, help="number of time shifts (default 13)")
    ap.add_argument("--step", type=float, default=0.25, help="spacing of the shifts in s (default 0.25)")
    ap.add_argument("--workers", type=int, default=2, help="parallel processes (default 2)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a ControllerParams field")
    ap.add_argument("--plot", type=Path, default=None, metavar="OUT.png", help="write a figure of the runs")
    a = ap.parse_args(argv)
    if len(a.c_w) < 2:
        ap.error("--c-w needs at least two values")
    over = parse_overrides(ap, a.set)
    if "c_w" in over:
        ap.error("give c_w with --c-w")
    phis = [round(i * a.step, 10) for i in range(a.shifts)]
    print(f"c_w {a.c_w} x {len(phis)} shifts x {a.duration:g} s, overrides {over or 'none'}", flush=True)
    jobs = [(dict(over, c_w=cw), phi, a.duration) for cw in a.c_w for phi in phis]
    joint = {cw: np.full(len(phis), np.nan) for cw in a.c_w}
    torque = {cw: np.full(len(phis), np.nan) for cw in a.c_w}
    with ProcessPoolExecutor(max(1, a.workers)) as ex:
        results = list(ex.map(_one, jobs))
    for i, cw in enumerate(a.c_w):
        res = results[i * len(phis):(i + 1) * len(phis)]
        ok = [(j, r) for j, r in enumerate(res) if not r[1]]
        for j, r in ok:
            joint[cw][j] = r[2]["rms_track_joint_error_rad"]
            torque[cw][j] = r[3]
        if not ok:
            print(f"c_w = {cw:g}: all {len(phis)} runs diverged", flush=True)
            continue
        m = np.array([[r[2]["rms_track_joint_error_rad"], r[2]["rms_track_position_error_m"], r[2]["rms_track_attitude_error_rad"], r[3]]
                      for _, r in ok])
        med = np.median(m, 0)
        print(f"c_w = {cw:g}: joint RMS median {med[0]:.4f} rad (range {m[:, 0].min():.4f} - {m[:, 0].max():.4f}), "
              f"position {med[1]:.4f} m, attitude {med[2]:.4f} rad, peak |u_tau| median {med[3]:.2f} max "
              f"{m[:, 3].max():.2f} N m, diverged {len(phis) - len(ok)} of {len(phis)}", flush=True)
    for lo, hi in zip(a.c_w[:-1], a.c_w[1:]):
        both = np.isfinite(joint[lo]) & np.isfinite(joint[hi])
        better = int(np.sum(joint[hi][both] < joint[lo][both]))
        print(f"c_w {lo:g} -> {hi:g}: smaller joint RMS at {better} of {int(both.sum())} shifts")
    if a.plot is not None:
        _plot(a.plot, phis, joint, torque, over)
    a1, a2 = joint[a.c_w[-2]], joint[a.c_w[-1]]
    ratio = float(np.nanmedian(a2) / np.nanmedian(a1)) if np.isfinite(a1).any() and np.isfinite(a2).any() else float("nan")
    print(f"cw_joint_rms_median_ratio: {ratio:.3f} x", flush=True)
    return 0


def _plot(path: Path, phis, joint: dict, torque: dict, over: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for cw in joint:
        ax[0].plot(phis, joint[cw], "o-", label=f"c_w = {cw:g}")
        ax[1].semilogy(phis, torque[cw], "o-", label=f"c_w = {cw:g}")
    ax[0].set_ylabel("joint-error RMS, t >= T/2 [rad]")
    ax[1].axhline(2.0, color="k", lw=0.8, ls="--", label="2 N m (Fig 5)")
    ax[1].set_ylabel("peak |u_tau| [N m]")
    ax[1].set_xlabel("time shift phi of the disturbance [s]")
    ax[0].legend()
    ax[1].legend(fontsize=8)
    ax[0].set_title("c_w over disturbance shifts" + (f" ({', '.join(f'{k}={v}' for k, v in over.items())})" if over else
                                                      " (defaults)"), fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)


if __name__ == "__main__":
    sys.exit(main())
