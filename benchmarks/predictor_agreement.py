"""Agreement of the compiled delay predictor (controller_service/rd2_predictor.c) with the Python one.

    python benchmarks/predictor_agreement.py [--seconds 10] [--periods 2]

The long version of tests/test_predictor_native.py::test_every_sample_of_a_delayed_closed_loop_agrees:
the paper scenario in-process (true plant of spec 2, spec 2.5 disturbance, 200 Hz), the command of
state k applied from period k + d (d = ``--periods``) with the command age the HIL link reports,
driven by the compiled predictor; at every sample the Python predictor (backend="python") is
stepped from the same state and predictor state. Prints the worst absolute differences of the
command, the prediction (q_dot of the predicted state), theta_p, P and Q_hat; the LAST line is
``predictor_agreement_u: e N`` (the worst command difference).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def worst_differences(seconds: float, d: int) -> dict:
    from controller_service.aerial import AerialManipulatorLaw
    from controller_service.predictor import DelayCompensatedLaw
    from cosim.closed_loop import harmonic_disturbance
    from dynamics import aerial_manipulator as am
    from dynamics.modules import PlantParams
    from interfaces.controller_params import ControllerParams

    params, plant = ControllerParams(), PlantParams()
    law = AerialManipulatorLaw(params, plant)
    native, python = DelayCompensatedLaw(law), DelayCompensatedLaw(law, backend="python")
    if native.numerics != "native":
        raise SystemExit("predictor_agreement: the compiled predictor is not available (the law runs in Python)")
    wn, wp = native.workspace(), python.workspace()
    asm = am.true_assembly(plant)
    loads, h = asm.loads(), params.h
    samples = int(round(seconds / h))
    x, st = asm.initial_state(), native.initial_state()
    applied, cmd_step, sent = np.r_[np.full(4, am.hover_thrust(plant)), np.zeros(3)], -1, {}
    worst = dict.fromkeys(("u", "q_dot_hat", "theta_p", "P", "Q_hat"), 0.0)

    def note(key, a, b):
        if a is not None:
            worst[key] = max(worst[key], float(np.max(np.abs(np.asarray(a) - np.asarray(b)))))

    for k in range(samples):
        age = k - cmd_step if cmd_step >= 0 else 0
        up, sp, _ = python.step(k * h, x, st, k, age, wp)
        u, st, _ = native.step(k * h, x, st, k, age, wn)
        note("u", u, up)
        note("theta_p", st.theta_p, sp.theta_p)
        note("P", st.P, sp.P)
        note("Q_hat", st.q_model_error, sp.q_model_error)
        if st.pending:
            note("q_dot_hat", st.pending[-1][1], sp.pending[-1][1])
        sent[k] = u
        if k - d in sent:
            cmd_step, applied = k - d, sent.pop(k - d)
        am.set_plant_loads(loads, asm, plant, applied, harmonic_disturbance(k * h))
        if asm.step(x, loads, 0.5e-3, int(round(h / 0.5e-3))) is None:
            raise SystemExit(f"predictor_agreement: the plant's integration failed at t = {k * h:.3f} s")
    if st.delay_periods != d:
        raise SystemExit(f"predictor_agreement: the predictor measured {st.delay_periods} periods, not {d}")
    return worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--periods", type=int, default=2, help="round trip d (periods)")
    a = ap.parse_args(argv)
    if not (a.seconds > 0 and a.periods >= 1):
        ap.error("need --seconds > 0 and --periods >= 1")
    worst = worst_differences(a.seconds, a.periods)
    for key, v in worst.items():
        print(f"max abs difference {key:10s} {v:.2e}")
    print(f"{a.seconds:g} s, round trip {a.periods} periods")
    print(f"predictor_agreement_u: {worst['u']:.2e} N")
    return 0


if __name__ == "__main__":
    sys.exit(main())
