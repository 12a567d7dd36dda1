"""Which model the delay predictor needs (docs/controller.md): in-process loops with a round trip.

    python benchmarks/delay_predictor_model.py [--duration 10] [--periods 2] [--no-disturbance]

The paper scenario in-process (true plant, spec 2.5 disturbance) with the command of state k
applied from period k + d (d = ``--periods``, the round trip: 2 for one period each way) and the
plant's command age reported as the HIL link does (controller_service/predictor.py). Runs:

* ``undelayed``: d = 0 (the reference);
* ``no prediction``: the law on the delayed state;
* ``predictor on theta_hat``: the prediction model at the law's estimate (the paper's update);
* ``predictor, own estimate``: the default, the prediction model identified by least squares;
* ``exact model``: adaptation off at the true theta, the predictor on it (the method's ideal);
* ``exact law, model at ...``: the exact law with the prediction model held at a wrong theta
  (nominal, the arm elements doubled, the upper corner of the projection box): how good the
  prediction model must be.

Prints per run the joint and position RMS over the second half, the peak joint torque, the final
theta_hat and the prediction model's theta. The LAST line is ``delay_joint_rms_ratio: r x``,
the default's joint RMS over the undelayed run's.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def delayed_loop(params, d: int, duration: float, mode: str, disturbed: bool = True):
    """(joint RMS, position RMS, peak |u_tau|, theta_hat, theta_p or None, failed) of one run."""
    from controller_service.aerial import AerialManipulatorLaw
    from cosim.closed_loop import harmonic_disturbance
    from controller_service.predictor import DelayCompensatedLaw
    from controller_service.reference import PaperReference
    from dynamics import aerial_manipulator as am
    from dynamics.modules import PlantParams

    plant = PlantParams()
    law = AerialManipulatorLaw(params, plant)
    pred = DelayCompensatedLaw(law, own_estimate=(mode == "own" or isinstance(mode, tuple)))
    if isinstance(mode, tuple):   # ("fixed", theta): the prediction model held at theta
        pred.identify = lambda st, x, step, age, th=np.asarray(mode[1], float): (th, st.P)
    asm = am.true_assembly(plant)
    loads = asm.loads()
    h = params.h
    x, st = asm.initial_state(), (law.initial_state() if mode == "none" else pred.initial_state())
    applied, cmd_step, sent = np.r_[np.full(4, am.hover_thrust(plant)), np.zeros(3)], -1, {}
    ref = PaperReference(tuple(params.a_A), tuple(params.omega_c))
    n = int(round(duration / h))
    je, pe, tau, failed = [], [], 0.0, None
    for k in range(n):
        t = k * h
        age = k - cmd_step if cmd_step >= 0 else 0
        if mode == "none":
            u, st, _ = law.step(t, x, st)
        else:
            u, st, _ = pred.step(t, x, st, k, age)
        sent[k] = u
        if k - d in sent:
            cmd_step, applied = k - d, sent.pop(k - d)
        tau = max(tau, float(np.max(np.abs(applied[4:7]))))
        if k >= n // 2:
            je.append(x[12:15] - ref.joints(t, 0)[0])
            pe.append(x[0:3] - ref.position(t, 0)[0])
        w = harmonic_disturbance(t) if disturbed else np.zeros(9)
        am.set_plant_loads(loads, asm, plant, applied, w)
        if asm.step(x, loads, 0.5e-3, int(round(h / 0.5e-3))) is None or np.max(np.abs(x)) > 1e6:
            failed = f"plant diverged at t = {t:.2f} s"
            break
    rms = lambda a: float(np.sqrt(np.mean(np.sum(np.square(a), axis=1)))) if a else float("nan")
    theta_p = getattr(st, "theta_p", None)
    return rms(je), rms(pe), tau, np.asarray(st.theta_hat), theta_p, failed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--periods", type=int, default=2, help="round trip in periods (default 2)")
    ap.add_argument("--no-disturbance", action="store_true")
    a = ap.parse_args(argv)
    from controller_service.aerial import ControllerParams
    from dynamics.modules import PlantParams

    base = ControllerParams()
    exact = dataclasses.replace(base, adaptation="off", theta_hat0=tuple(PlantParams().theta_true()))
    runs = [("undelayed", base, 0, "own"), ("no prediction", base, a.periods, "none"),
            ("predictor on theta_hat", base, a.periods, "theta_hat"), ("predictor, own estimate", base, a.periods, "own"),
            ("exact model, undelayed", exact, 0, "theta_hat"), ("exact model, predictor", exact, a.periods, "theta_hat")]
    true = PlantParams().theta_true()
    hi = np.asarray(base.theta_bounds, float)[:, 1]
    for label, th in (("nominal (theta = 0)", np.zeros(4)), ("arm elements 2x the plant's", np.r_[true[0], 2 * true[1:]]),
                      ("the box's upper corner", hi)):
        runs.append((f"exact law, model at {label}", exact, a.periods, ("fixed", th)))
    print(f"paper scenario in-process, {a.duration:g} s, round trip {a.periods} periods, "
          f"{'undisturbed' if a.no_disturbance else 'disturbed'}; errors over t >= {a.duration / 2:g} s", flush=True)
    out = {}
    for name, p, d, mode in runs:
        j, pos, tau, th, thp, failed = delayed_loop(p, d, a.duration, mode, not a.no_disturbance)
        out[name] = j
        extra = f", prediction model theta {np.round(thp, 4).tolist()}" if thp is not None else ""
        print(f"  {name:48s} d={d}: joint RMS {j:.4f} rad, position RMS {pos:.4f} m, peak |u_tau| {tau:.2f} N m, "
              f"theta_hat {np.round(th, 3).tolist()}{extra}{'; ' + failed if failed else ''}", flush=True)
    print(f"delay_joint_rms_ratio: {out['predictor, own estimate'] / out['undelayed']:.3f} x", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
