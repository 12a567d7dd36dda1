"""Robustness of the default controller to the phase of the disturbance (docs/controller.md).

    python benchmarks/disturbance_phase.py [--duration 60] [--shifts 13] [--step 0.25] [--workers 2]
                                           [--set KEY=VALUE ...]

The paper scenario (in-process closed loop, true plant, spec 2.5 harmonic disturbance, paper
reference, defaults of ``ControllerParams``) flown with the disturbance shifted in time,
``w(t + phi)`` for phi = 0, step, ..., (shifts - 1) step. Prints per shift whether the run finished,
the RMS joint and position errors over the second half and the peak joint torque; then the median
and range of those over the finished runs (single-run differences below the spread between shifts
say nothing: docs/controller.md), and the number of diverged runs. ``--set leakage_e=0`` (any
ControllerParams field; numbers or JSON) compares a variant. The LAST line is ``phase_diverged: N of M``. Exit status 1 if any run diverged or a joint
torque reached 2 N m.
"""
from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _one(args):
    over, phi, duration = args
    import dataclasses
    from controller_service.aerial import ControllerParams
    from cosim.closed_loop import harmonic_disturbance, run_closed_loop, steady_state_metrics
    p = dataclasses.replace(ControllerParams(), **over)
    tr = run_closed_loop(p, duration, disturbance=lambda t: harmonic_disturbance(t + phi))
    m = steady_state_metrics(tr, duration / 2) if tr.failed is None else {}
    tau = float(np.abs(tr.u[:, 4:7]).max()) if len(tr.u) else float("nan")
    return phi, tr.failed, m, tau


def _value(text: str):
    try:
        v = json.loads(text)
    except json.JSONDecodeError:
        return text
    return tuple(tuple(e) if isinstance(e, list) else e for e in v) if isinstance(v, list) else v


def parse_overrides(ap: argparse.ArgumentParser, items: list) -> dict:
    """``--set KEY=VALUE`` items as ControllerParams overrides; a bad item or field ends in ap.error."""
    over = {}
    for item in items:
        if "=" not in item:
            ap.error(f"--set {item!r}: expected KEY=VALUE")
        k, v = item.split("=", 1)
        over[k.strip()] = _value(v.strip())
    from controller_service.aerial import ControllerParams
    try:
        ControllerParams.from_dict(over)
    except (TypeError, ValueError) as exc:
        ap.error(str(exc))
    return over


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run (default 60)")
    ap.add_argument("--shifts", type=int, default=13, help="number of time shifts (default 13)")
    ap.add_argument("--step", type=float, default=0.25, help="spacing of the shifts in s (default 0.25)")
    ap.add_argument("--workers", type=int, default=2, help="parallel processes (default 2)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a ControllerParams field")
    a = ap.parse_args(argv)
    over = parse_overrides(ap, a.set)
    phis = [round(i * a.step, 10) for i in range(a.shifts)]
    print(f"{len(phis)} shifts x {a.duration:g} s, overrides {over or 'none'}", flush=True)
    diverged, tau_max, rows = 0, 0.0, []
    with ProcessPoolExecutor(max(1, a.workers)) as ex:
        for phi, failed, m, tau in ex.map(_one, [(over, phi, a.duration) for phi in phis]):
            if failed:
                diverged += 1
                print(f"  phi {phi:5.2f} s: {failed}", flush=True)
            else:
                tau_max = max(tau_max, tau)
                rows.append((m["rms_track_joint_error_rad"], m["rms_track_position_error_m"], m["rms_track_attitude_error_rad"]))
                print(f"  phi {phi:5.2f} s: joint RMS {m['rms_track_joint_error_rad']:.4f} rad, position RMS "
                      f"{m['rms_track_position_error_m']:.4f} m, peak |u_tau| {tau:.2f} N m", flush=True)
    if rows:
        r = np.array(rows)
        for i, (name, unit) in enumerate((("joint", "rad"), ("position", "m"), ("attitude", "rad"))):
            print(f"{name} RMS over {len(r)} shifts: median {np.median(r[:, i]):.4f} {unit}, "
                  f"range {r[:, i].min():.4f} - {r[:, i].max():.4f}")
    print(f"peak joint torque over the finished runs: {tau_max:.2f} N m")
    print(f"phase_diverged: {diverged} of {len(phis)}", flush=True)
    return 0 if diverged == 0 and tau_max < 2.0 else 1


if __name__ == "__main__":
    sys.exit(main())
