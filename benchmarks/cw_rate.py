"""The c_w study of Fig 6 against the control rate (issue 13, item 2; docs/controller.md).

    python benchmarks/cw_rate.py [--rates 200 500 1000 2000] [--c-w 0 0.1 0.2] [--duration 30]
                                 [--shifts 13] [--step 0.25] [--workers 2] [--plot OUT.png]
                                 [--hil-rtf] [--hil-duration 10]

At each control rate the paper scenario is flown in-process (true plant, spec 2.5 disturbance
shifted in time, w(t + phi), phi = 0, step, ...; ``benchmarks/cw_ensemble.py``'s runs) for every
c_w, with every design rule of ControllerParams at that rate: s_W from the sampling rule
(``sampling_bound`` at h = 1 / rate), the joint-rate rule's C_R2 (h g = 1 / kappa), the time-scale
separation. Errors are RMS over the second half of each run (t >= duration / 2). Prints per rate
s_W and per c_w the median and range over the shifts of the joint RMS, the position RMS, the peak
joint torque and the diverged runs; then per rate the ratio of the median joint RMS at the largest
c_w to that at the second largest ("doubling c_w", 0.2 / 0.1) and at how many shifts the larger
c_w gave the smaller joint error. ``--hil-rtf`` then measures each rate's HIL real-time factor with
``benchmarks/hil_speed.py`` (lockstep, ``--hil-duration`` s, no in-process reference). ``--plot``
draws the median joint RMS (bars: range over the shifts) against c_w, one line per rate.
The LAST line is ``cw_rate_best_doubling_ratio: r x`` (the smallest of those ratios over the rates).
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from figure_file import save_figure  # noqa: E402

from disturbance_phase import _one  # noqa: E402


def s_W_at(rate: float) -> float:
    """s_W of the sampling rule at this rate (the law's own design)."""
    from controller_service.aerial import AerialManipulatorLaw, ControllerParams
    return AerialManipulatorLaw(ControllerParams(rate_hz=rate)).s_W


def hil_rtf(rate: float, duration: float) -> float:
    """hil_rtf of benchmarks/hil_speed.py at this rate (its last line)."""
    cmd = [sys.executable, str(ROOT / "benchmarks" / "hil_speed.py"), "--duration", f"{duration:g}", "--no-in-process",
           "--set", f"controller.rate_hz={rate:g}"]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT).stdout
    m = re.search(r"hil_rtf: ([0-9.eE+-]+) x\s*$", out.strip())
    return float(m.group(1)) if m else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[200.0, 500.0, 1000.0, 2000.0])
    ap.add_argument("--c-w", type=float, nargs="+", default=[0.0, 0.1, 0.2])
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run (default 30)")
    ap.add_argument("--shifts", type=int, default=13)
    ap.add_argument("--step", type=float, default=0.25)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--plot", type=Path, default=None, metavar="OUT.png")
    ap.add_argument("--hil-rtf", action="store_true", help="measure each rate's hil_rtf (benchmarks/hil_speed.py)")
    ap.add_argument("--hil-duration", type=float, default=10.0)
    a = ap.parse_args(argv)
    if len(a.c_w) < 2:
        ap.error("--c-w needs at least two values")
    phis = [round(i * a.step, 10) for i in range(a.shifts)]
    print(f"rates {a.rates} x c_w {a.c_w} x {len(phis)} shifts x {a.duration:g} s (errors over t >= {a.duration / 2:g} s)",
          flush=True)
    # the fastest rate's runs are the longest: submitted first, so that both workers end together
    jobs = [(dict(rate_hz=r, c_w=cw), phi, a.duration) for r in sorted(a.rates, reverse=True) for cw in a.c_w for phi in phis]
    with ProcessPoolExecutor(max(1, a.workers)) as ex:
        results = list(ex.map(_one, jobs))
    joint: dict = {}
    for (over, phi, _), (_, failed, m, tau) in zip(jobs, results):
        key = (over["rate_hz"], over["c_w"])
        joint.setdefault(key, []).append((phi, np.nan if failed else m["rms_track_joint_error_rad"],
                                          np.nan if failed else m["rms_track_position_error_m"], tau))
    ratios = {}
    for r in a.rates:
        print(f"rate {r:g} Hz: s_W = {s_W_at(r):.4f}", flush=True)
        for cw in a.c_w:
            rows = np.array([v[1:] for v in sorted(joint[(r, cw)])])
            ok = np.isfinite(rows[:, 0])
            if not ok.any():
                print(f"  c_w {cw:g}: all {len(rows)} runs diverged")
                continue
            j, p, t = rows[ok, 0], rows[ok, 1], rows[ok, 2]
            print(f"  c_w {cw:g}: joint RMS median {np.median(j):.4f} rad (range {j.min():.4f} - {j.max():.4f}), "
                  f"position {np.median(p):.4f} m, peak |u_tau| max {t.max():.2f} N m, diverged {int((~ok).sum())} of {len(rows)}")
        lo, hi = a.c_w[-2], a.c_w[-1]
        jl = np.array([v[1] for v in sorted(joint[(r, lo)])])
        jh = np.array([v[1] for v in sorted(joint[(r, hi)])])
        both = np.isfinite(jl) & np.isfinite(jh)
        ratios[r] = float(np.median(jh[both]) / np.median(jl[both])) if both.any() else float("nan")
        print(f"  c_w {lo:g} -> {hi:g}: median joint RMS ratio {ratios[r]:.3f}, smaller at {int(np.sum(jh[both] < jl[both]))} "
              f"of {int(both.sum())} shifts", flush=True)
    if a.hil_rtf:
        for r in a.rates:
            print(f"rate {r:g} Hz: hil_rtf {hil_rtf(r, a.hil_duration):.2f} x (hil_speed.py, {a.hil_duration:g} s)", flush=True)
    if a.plot is not None:
        _plot(a.plot, a.rates, a.c_w, joint, a.duration)
    good = [r for r in a.rates if ratios[r] <= 0.8]
    print(f"rates where doubling c_w gives <= 0.8x: {', '.join(f'{r:g} Hz' for r in good) or 'none'}")
    print(f"cw_rate_best_doubling_ratio: {np.nanmin(list(ratios.values())):.3f} x", flush=True)
    return 0


def _plot(path: Path, rates, cws, joint: dict, duration: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for i, r in enumerate(rates):
        med, lo, hi = [], [], []
        for cw in cws:
            j = np.array([v[1] for v in joint[(r, cw)]])
            j = j[np.isfinite(j)]
            med.append(np.median(j) if len(j) else np.nan)
            lo.append(np.min(j) if len(j) else np.nan)
            hi.append(np.max(j) if len(j) else np.nan)
        x = np.asarray(cws) + (i - (len(rates) - 1) / 2) * 0.004
        med, lo, hi = map(np.asarray, (med, lo, hi))
        ax.errorbar(x, med, yerr=[med - lo, hi - med], marker="o", capsize=3, label=f"{r:g} Hz")
    ax.set_xlabel("c_w")
    ax.set_ylabel(f"joint-error RMS, t >= {duration / 2:g} s [rad]")
    ax.set_title(f"Fig 6 against the control rate: median and range over {len(next(iter(joint.values())))} disturbance shifts",
                 fontsize=9)
    ax.set_xticks(list(cws))
    ax.legend(title="control rate")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


if __name__ == "__main__":
    sys.exit(main())
