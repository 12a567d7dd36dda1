"""Per-cycle cost of the delay predictor (controller_service/predictor.py) against the plain law.

    python benchmarks/predictor_cost.py [--samples 1200] [--skip 200] [--periods 2] [--repeats 3]

An in-process loop of the paper scenario (true plant of spec 2, spec 2.5 disturbance, 200 Hz) with
the command of state k applied from period k + d (d = ``--periods``, the round trip: 2 for one
period each way) and the command age reported as the HIL link does (as
benchmarks/delay_predictor_model.py). At every sample after ``--skip`` (the delay estimate and the
identification settled) two calls are timed alone with ``perf_counter_ns``: the predictor's step
(identification, model error, prediction over d periods, the law on the prediction), and, as the
reference measured in the same run on the same state, the plain law's step (what runs without a
delay). Both with their own workspace. ``--repeats`` loops; medians over all timed samples.
Also timed alone, on the same sample: the prediction over the d periods (``pred.predict`` with the
last d commands, the predictor's estimate and model error), the part of the predictor that
integrates the model (2 x 10 RK4 steps at d = 2): a floor of the overhead.

Prints the medians and p90 of both and of the predictor's overhead (its step minus the law's). The
LAST line is ``predictor_cycle_ratio: r x``, the predictor's median step over the plain law's median
(a ratio, so the machine's load cancels to first order). Works on commits before the predictor had a
workspace (then the law and the predictor allocate theirs per call, as they did).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def timed_loop(samples: int, skip: int, d: int):
    """(predictor step times, plain law step times, prediction times) in ns over one delayed loop."""
    from controller_service.aerial import AerialManipulatorLaw
    from controller_service.predictor import DelayCompensatedLaw
    from cosim.closed_loop import harmonic_disturbance
    from dynamics import aerial_manipulator as am
    from dynamics.modules import PlantParams
    from interfaces.controller_params import ControllerParams

    # the law as at commits before the stabilizable model set, so that both commits time the same law
    opts = {"stabilizable_models": False} if "stabilizable_models" in ControllerParams.__dataclass_fields__ else {}
    params, plant = ControllerParams(**opts), PlantParams()
    law = AerialManipulatorLaw(params, plant)
    pred = DelayCompensatedLaw(law)
    pws = pred.workspace() if hasattr(pred, "workspace") else None
    lws = law.workspace()
    asm = am.true_assembly(plant)
    loads = asm.loads()
    h = params.h
    x, st = asm.initial_state(), pred.initial_state()
    applied, cmd_step, sent = np.r_[np.full(4, am.hover_thrust(plant)), np.zeros(3)], -1, {}
    tp, tl, tx, recent = [], [], [], []
    for k in range(samples):
        t = k * h
        age = k - cmd_step if cmd_step >= 0 else 0
        if k >= skip:
            t0 = time.perf_counter_ns()
            law.step(t, x, st.law, lws)
            tl.append(time.perf_counter_ns() - t0)
        t0 = time.perf_counter_ns()
        u, st, _ = pred.step(t, x, st, k, age, pws) if pws is not None else pred.step(t, x, st, k, age)
        if k >= skip:
            tp.append(time.perf_counter_ns() - t0)
            if pws is not None:
                th = st.theta_p if st.theta_p is not None else st.law.theta_hat
                t0 = time.perf_counter_ns()
                pred.predict(x, recent[-d:], th, st.q_model_error, pws)
                tx.append(time.perf_counter_ns() - t0)
        recent = (recent + [u])[-d:]
        sent[k] = u
        if k - d in sent:
            cmd_step, applied = k - d, sent.pop(k - d)
        am.set_plant_loads(loads, asm, plant, applied, harmonic_disturbance(t))
        if asm.step(x, loads, 0.5e-3, int(round(h / 0.5e-3))) is None:
            raise SystemExit(f"predictor_cost: the plant's integration failed at t = {t:.3f} s")
    if st.delay_periods != d:
        raise SystemExit(f"predictor_cost: the predictor measured a round trip of {st.delay_periods} periods, not {d}")
    return np.array(tp), np.array(tl), np.array(tx)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=1200)
    ap.add_argument("--skip", type=int, default=200)
    ap.add_argument("--periods", type=int, default=2, help="round trip d (periods)")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    if not (a.samples > a.skip >= 0 and a.periods >= 1 and a.repeats >= 1):
        ap.error("need --samples > --skip >= 0, --periods >= 1, --repeats >= 1")
    tp, tl, tx = [], [], []
    for _ in range(a.repeats):
        p, q, r = timed_loop(a.samples, a.skip, a.periods)
        tp.append(p); tl.append(q); tx.append(r)
    tp, tl, tx = (np.concatenate(v) / 1e3 for v in (tp, tl, tx))
    over = tp - tl
    rows = [("predictor step", tp), ("plain law step", tl), ("predictor overhead", over)]
    if tx.size:
        rows.append(("prediction alone", tx))
    for name, v in rows:
        print(f"{name:20s} median {np.median(v):8.1f} us   p90 {np.percentile(v, 90):8.1f} us   (n = {len(v)})")
    print(f"round trip {a.periods} periods")
    print(f"predictor_cycle_ratio: {np.median(tp) / np.median(tl):.2f} x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
