"""Per-call cost of the stabilizable model set, compiled (controller_service/rd2_model_set.c) against
the Python reference (controller_service/model_set.py), on the states of a 0 kg flight.

    python benchmarks/model_set_cost.py [--states 2000] [--repeats 3] [--margin 2] [--path information]
                                        [--set KEY=VALUE ...]

Records ``--states`` samples (t, x, controller state) of the in-process closed loop of
benchmarks/controller_cycle.py at a payload of 0 kg under the spec 2.5 disturbance, with composite
adaptation, the matched observer and the uav_model attitude acceleration (the setting of
scenarios/paper_disturbed_composite.yaml) and the set on (gain margin ``--margin``, path ``--path``;
the compiled law). Then, at every sample and each of ``--repeats`` passes, three calls timed alone
with ``perf_counter_ns``: the compiled law's step without the set (the reference measured in the same
run, at the same state), then on that step's output, at the model terms it evaluated, the compiled
set (``project_at``, the law's own call) and the Python set (``project``). Both sets see the same
inputs; the moved flags are counted (and must agree) and the largest difference of their estimates printed.

Prints median, p90 and p99 (us) of each, and the compiled set's median split by moved / not moved.
The LAST line is ``model_set_speedup: r x``, the Python set's median call over the compiled one's
(a ratio measured in the same run, so the machine's load cancels to first order).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

COMPOSITE_OBSERVER = dict(adaptation="composite", attitude_reference_acceleration="uav_model", disturbance_observer="matched")


def timed(law_off, ms_c, ms_py, samples, repeats: int):
    """(law step, compiled set, Python set) times in us, the compiled set's moved flags and the largest
    difference of the two sets' estimates."""
    ws = law_off.workspace()
    tl, tc, tp, moved, worst = [], [], [], [], 0.0
    clock = time.perf_counter_ns
    for _ in range(repeats):
        for t, x, st in samples:
            t0 = clock()
            _, new, _ = law_off.step(t, x, st, ws)
            t1 = clock()
            info = law_off.model_set_information(new)
            tm = ws.terms
            t2 = clock()
            thc, mc = ms_c.project_at(new.theta_hat, ws.native, info)
            t3 = clock()
            thp, mp = ms_py.project(new.theta_hat, tm.M, tm.Mk, tm.J[:law_off.asm.nlam], info)
            t4 = clock()
            if mc != mp:
                raise SystemExit(f"model_set_cost: the compiled and the Python set disagree on moving the estimate at t = {t:.3f} s")
            tl.append(t1 - t0); tc.append(t3 - t2); tp.append(t4 - t3); moved.append(mc)
            worst = max(worst, float(np.max(np.abs(thc - thp))))
    return np.array(tl) / 1e3, np.array(tc) / 1e3, np.array(tp) / 1e3, np.array(moved), worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--states", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--margin", type=float, default=2.0, help="stabilizable_gain_margin (>= 1)")
    ap.add_argument("--path", choices=("segment", "information"), default="information", help="stabilizable_path")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a ControllerParams override")
    a = ap.parse_args(argv)
    if not (a.states >= 1 and a.repeats >= 1):
        ap.error("need --states >= 1 and --repeats >= 1")
    from controller_cycle import record_states
    from controller_service.aerial import AerialManipulatorLaw
    from controller_service.model_set_native import NativeModelSet
    from disturbance_phase import parse_overrides
    from dynamics.modules import PlantParams
    from interfaces.controller_params import ControllerParams

    opts = dict(COMPOSITE_OBSERVER, stabilizable_models=True, stabilizable_gain_margin=a.margin, stabilizable_path=a.path)
    params = ControllerParams(**dict(opts, **parse_overrides(ap, a.set)))
    law_on, samples = record_states(params, a.states, 0.0, True)
    if not isinstance(law_on.model_set, NativeModelSet):
        raise SystemExit("model_set_cost: the compiled law (and set) is not available for these options "
                         "(MRS_COSIM_PYTHON_LAW=1 or an option the compiled law does not implement)")
    plant = dataclasses.replace(PlantParams(), payload_mass=0.0)
    law_off = AerialManipulatorLaw(dataclasses.replace(params, stabilizable_models=False), plant)
    tl, tc, tp, moved, worst = timed(law_off, law_on.model_set, law_on.model_set.reference, samples, a.repeats)
    print(f"{len(samples)} states of the 0 kg flight ({len(samples) * params.h:.1f} s), {a.repeats} passes; path {a.path}, "
          f"margin {a.margin}; the estimate moved at {100 * moved.mean():.1f} % of the calls; the same flag at every call, "
          f"the estimates within {worst:.2g}")
    for name, v in (("law step (no set)", tl), ("compiled set", tc), ("Python set", tp),
                    ("compiled, kept", tc[~moved]), ("compiled, moved", tc[moved]), ("Python, kept", tp[~moved]),
                    ("Python, moved", tp[moved])):
        if v.size:
            q = np.percentile(v, [50, 90, 99])
            print(f"{name:18s} median {q[0]:8.1f} us   p90 {q[1]:8.1f} us   p99 {q[2]:8.1f} us   (n = {len(v)})")
    print(f"model_set_speedup: {np.median(tp) / np.median(tc):.1f} x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
