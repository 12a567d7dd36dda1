"""Fully actuated aerial manipulator (Fig 8): how close the estimate gets (issue 3, acceptance 5).

    python benchmarks/fully_actuated_estimate.py [--duration 600] [--rate 2000] [--verify 0.5]
                                                 [--set KEY=VALUE ...]

``ControllerParams(variant="fully_actuated", rate_hz=2000, leakage_sigma=0, leakage_e=0)`` (adaptation with projection,
theta_hat(0) = 0), the true plant of spec 2, w = 0, the paper reference, in process: the plant
integrated by RK4 at 0.5 ms under zero-order-hold inputs. The loop is the one of
``cosim.closed_loop.run_closed_loop`` (same calls, same order) but keeps only running
sums, so 600 s at 2000 Hz (1.2 M samples) needs no trace in memory; ``--verify S`` first checks
that it reproduces ``run_closed_loop`` bit for bit over S seconds. ``--set`` overrides ControllerParams fields (e.g.
``--set adaptation=composite``; ``--set 'omega_c=[0.5,2.0,1.5]'`` another reference).

Prints progress, then for t in [T/2, T]: the mean of each estimate, its mean error
``mean(theta_hat - theta)`` per component and relative to the true value, the mean absolute
error, and the relative errors of ``theta_M`` and of the payload mass ``theta_m1 + theta_m2``.
The LAST line is ``fa_theta_mass_error_rel: N``: the larger of those two relative mean errors.
Exit status 1 if it exceeds 0.05 (Fig 8: each within 5 %), or if the run failed.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

NAMES = ("theta_M", "theta_m1", "theta_m2", "theta_i")
TOLERANCE = 0.05


def run(params, duration: float, plant_step: float = 0.5e-3, progress_every_s: float = 10.0, trace: bool = False):
    """Same loop as run_closed_loop (w = 0); returns window statistics (and the estimates if trace)."""
    from controller_service.aerial import AerialManipulatorLaw
    from cosim.closed_loop import plant_inputs
    from dynamics import aerial_manipulator as am
    from dynamics.modules import PlantParams

    plant = PlantParams()
    law = AerialManipulatorLaw(params, plant)
    asm = am.true_assembly(plant)
    loads = asm.loads()
    h = params.h
    nsub = int(round(h / plant_step))
    x = asm.initial_state()
    st = law.initial_state()
    n = int(round(duration / h))
    k_half = n // 2
    w = np.zeros(9)
    s1 = np.zeros(4); sabs = np.zeros(4); s_mass = 0.0; s_mass_abs = 0.0; cnt = 0
    th_true = plant.theta_true()
    m_true = th_true[1] + th_true[2]
    sq_pos = sq_joint = 0.0
    out = [] if trace else None
    t0 = time.perf_counter()
    next_report = progress_every_s
    failed = None
    for k in range(n):
        t = k * h
        u, st, tel = law.step(t, x, st)
        if trace:
            out.append(tel.theta_hat.copy())
        if k >= k_half:
            d = tel.theta_hat - th_true
            s1 += d; sabs += np.abs(d)
            dm = tel.theta_hat[1] + tel.theta_hat[2] - m_true
            s_mass += dm; s_mass_abs += abs(dm)
            sq_pos += float(tel.position_error @ tel.position_error)
            sq_joint += float(tel.joint_error @ tel.joint_error)
            cnt += 1
        act, dist = plant_inputs(params.variant, u, w)
        am.set_plant_loads(loads, asm, plant, act, dist)
        if asm.step(x, loads, plant_step, nsub) is None or np.max(np.abs(x)) > 1e6:
            failed = f"plant diverged at t = {t:.3f} s"
            break
        if progress_every_s and t + h >= next_report - 1e-9:
            wall = time.perf_counter() - t0
            print(f"  t = {t + h:7.1f} s  wall {wall:7.1f} s  theta_hat = {np.array2string(tel.theta_hat, precision=5)}", flush=True)
            next_report += progress_every_s
    res = dict(cnt=cnt, mean_err=s1 / max(cnt, 1), mean_abs_err=sabs / max(cnt, 1), mass_err=s_mass / max(cnt, 1),
               mass_abs_err=s_mass_abs / max(cnt, 1), theta=th_true, mass=m_true,
               rms_pos=np.sqrt(sq_pos / max(cnt, 1)), rms_joint=np.sqrt(sq_joint / max(cnt, 1)),
               wall=time.perf_counter() - t0, failed=failed, samples=n)
    if trace:
        res["theta_hat"] = np.array(out)
    return res


def verify(params, seconds: float) -> None:
    from cosim.closed_loop import run_closed_loop
    ref = run_closed_loop(params, seconds)
    mine = run(params, seconds, progress_every_s=0, trace=True)
    if not np.array_equal(ref.theta_hat, mine["theta_hat"]):
        raise SystemExit("this loop does not reproduce cosim.closed_loop.run_closed_loop")
    print(f"verified: identical to run_closed_loop over {seconds} s ({len(ref.t)} samples)", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="simulated seconds (default 600)")
    ap.add_argument("--rate", type=float, default=2000.0, help="control rate, Hz (default 2000)")
    ap.add_argument("--progress", type=float, default=10.0, help="progress line every N simulated seconds")
    ap.add_argument("--verify", type=float, default=0.5, help="first check against run_closed_loop over N s (0: skip)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a ControllerParams field")
    a = ap.parse_args(argv)

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from disturbance_phase import parse_overrides
    from controller_service.aerial import ControllerParams

    params = ControllerParams(**{**dict(variant="fully_actuated", rate_hz=a.rate, leakage_sigma=0.0, leakage_e=0.0),
                                 **parse_overrides(ap, a.set)})  # as scenarios/fully_actuated.yaml
    if a.verify > 0:
        verify(params, a.verify)
    print(f"fully actuated, {a.rate:g} Hz, w = 0, {a.duration:g} s (window [{a.duration / 2:g}, {a.duration:g}] s), "
          f"adaptation {params.adaptation}", flush=True)
    r = run(params, a.duration, progress_every_s=a.progress)
    if r["failed"]:
        print(r["failed"])
    th = r["theta"]
    us = r["wall"] / max(r["samples"], 1) * 1e6
    print(f"wall {r['wall']:.1f} s ({us:.0f} us per sample, real-time factor {a.duration / r['wall']:.3f})")
    print(f"{'':10s} {'true':>11s} {'mean est':>11s} {'mean err':>11s} {'rel':>9s} {'mean |err|':>11s} {'rel':>9s}")
    for i, nm in enumerate(NAMES):
        me, ma = r["mean_err"][i], r["mean_abs_err"][i]
        print(f"{nm:10s} {th[i]:11.5g} {th[i] + me:11.5g} {me:11.4g} {me / th[i]:9.2%} {ma:11.4g} {ma / abs(th[i]):9.2%}")
    rel_M = abs(r["mean_err"][0]) / th[0]
    rel_m = abs(r["mass_err"]) / r["mass"]
    print(f"theta_M: mean error {r['mean_err'][0]:.4g} kg, relative {rel_M:.2%}")
    print(f"theta_m1 + theta_m2: true {r['mass']:.4g} kg, mean error {r['mass_err']:.4g} kg, relative {rel_m:.2%} "
          f"(mean |err| {r['mass_abs_err'] / r['mass']:.2%})")
    print(f"RMS position error {r['rms_pos']:.4g} m, joint error {r['rms_joint']:.4g} rad over the window")
    worst = max(rel_M, rel_m)
    ok = worst <= TOLERANCE and not r["failed"]
    print(f"each within {TOLERANCE:.0%}: {'yes' if ok else 'NO'}")
    print(f"fa_theta_mass_error_rel: {worst:.4f}", flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
