"""Per-cycle compute time of the multi-loop RD2 law (issue 3, acceptance 6).

    python benchmarks/controller_cycle.py [--states 2000] [--calls 10000] [--repeats 1] [--no-gc] [--profile]
                                          [--variant underactuated] [--python]
                                          [--set KEY=VALUE ...] [--payload-mass KG] [--disturbed]

Records ``--states`` (t, x, controller state) samples of a short in-process closed loop (true plant
of spec 2, paper reference, adaptation on, undisturbed, 200 Hz; the same plant calls as
``cosim.closed_loop.run_closed_loop``), then times ``--calls`` calls of
``AerialManipulatorLaw(ControllerParams()).step(t, x, state)`` (the compiled law; ``--python``
for the Python reference law) cycling through them (each call
timed alone with ``perf_counter_ns``; one untimed warm-up pass). Prints median, p90, p99, max and
mean in microseconds; with ``--profile`` also the top cProfile entries of the timed calls (run
separately, so the profiler's overhead does not enter the timings). ``--repeats R`` times R passes
of ``--calls`` and reports the median of their p99 (on a shared machine other processes' time
slices land in the tail; one pass is the default). ``--no-gc`` disables the garbage collector
during the timed calls (what a real-time loop would do); by default it stays on. ``--set KEY=VALUE``:
ControllerParams overrides; ``--payload-mass KG``: the plant's payload (default the paper's 0.25
kg); ``--disturbed``: the closed loop under the spec 2.5 disturbance.

The LAST line is ``controller_cycle_p99: N us``. Exit status 1 if p99 >= 1000 us (the requirement;
the goal is 200 us).
"""
from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

REQUIRED_P99_US = 1000.0
GOAL_P99_US = 200.0


def record_states(params, n: int, payload_mass=None, disturbed: bool = False):
    """(t, x, state) at each of the first n samples of the in-process closed loop."""
    import dataclasses
    from controller_service.aerial import AerialManipulatorLaw
    from cosim.closed_loop import harmonic_disturbance, plant_inputs
    from dynamics import aerial_manipulator as am
    from dynamics.modules import PlantParams

    plant = PlantParams() if payload_mass is None else dataclasses.replace(PlantParams(), payload_mass=payload_mass)
    law = AerialManipulatorLaw(params, plant)
    asm = am.true_assembly(plant)
    loads = asm.loads()
    h, plant_step = params.h, 0.5e-3
    nsub = int(round(h / plant_step))
    x = asm.initial_state()
    st = law.initial_state()
    ws = law.workspace()
    out = []
    for k in range(n):
        t = k * h
        out.append((t, x.copy(), st))
        u, st, _ = law.step(t, x, st, ws)
        act, dist = plant_inputs(params.variant, u, harmonic_disturbance(t) if disturbed else np.zeros(9))
        am.set_plant_loads(loads, asm, plant, act, dist)
        if asm.step(x, loads, plant_step, nsub) is None:
            raise RuntimeError(f"plant failed at t = {t:.3f} s")
    return law, out


def time_calls(law, samples, calls: int, no_gc: bool = False) -> np.ndarray:
    import gc
    step = law.step
    ws = law.workspace()                         # the caller's scratch, as the service holds it
    for t, x, st in samples:                     # warm-up
        step(t, x, st, ws)
    dt = np.zeros(calls)
    m = len(samples)
    clock = time.perf_counter_ns
    if no_gc:
        gc.collect()
        gc.disable()
    try:
        for i in range(calls):
            t, x, st = samples[i % m]
            t0 = clock()
            step(t, x, st, ws)
            dt[i] = clock() - t0
    finally:
        if no_gc:
            gc.enable()
    return dt * 1e-3


def profile_calls(law, samples, calls: int, top: int) -> str:
    pr = cProfile.Profile()
    m = len(samples)
    ws = law.workspace()
    pr.enable()
    for i in range(calls):
        t, x, st = samples[i % m]
        law.step(t, x, st, ws)
    pr.disable()
    s = io.StringIO()
    ps = pstats.Stats(pr, stream=s)
    ps.sort_stats("tottime").print_stats(top)
    ps.sort_stats("cumulative").print_stats(top)
    return s.getvalue()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=2000)
    ap.add_argument("--calls", type=int, default=10000)
    ap.add_argument("--variant", default="underactuated", choices=["underactuated", "fully_actuated"])
    ap.add_argument("--repeats", type=int, default=1, help="timed passes; the median of their p99 is reported")
    ap.add_argument("--no-gc", action="store_true", help="garbage collector off during the timed calls")
    ap.add_argument("--profile", action="store_true", help="print the top cProfile entries")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a ControllerParams override")
    ap.add_argument("--payload-mass", type=float, default=None, metavar="KG", help="the plant's payload (kg)")
    ap.add_argument("--disturbed", action="store_true", help="the closed loop under the spec 2.5 disturbance")
    ap.add_argument("--python", action="store_true",
                    help="time the Python reference law instead of the compiled one (controller_service/rd2_kernel.c)")
    a = ap.parse_args(argv)
    if a.python:
        import os
        os.environ["MRS_COSIM_PYTHON_LAW"] = "1"

    from controller_service.aerial import ControllerParams

    if a.payload_mass is not None and not a.payload_mass >= 0:
        ap.error(f"--payload-mass = {a.payload_mass}: expected >= 0 (kg)")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from disturbance_phase import parse_overrides
    params = ControllerParams(variant=a.variant, **parse_overrides(ap, a.set))
    t0 = time.perf_counter()
    law, samples = record_states(params, a.states, a.payload_mass, a.disturbed)
    print(f"recorded {len(samples)} states of the {a.variant} closed loop ({len(samples) * params.h:.1f} s simulated) "
          f"in {time.perf_counter() - t0:.1f} s", flush=True)
    print(f"law: {law.backend}")
    print(f"calls: {a.calls} per pass, cycling through {len(samples)} states, gc {'off' if a.no_gc else 'on'}")
    p99s = []
    for r in range(max(1, a.repeats)):
        dt = time_calls(law, samples, a.calls, a.no_gc)
        q = np.percentile(dt, [50, 90, 99])
        p99s.append(q[2])
        print(f"pass {r + 1}: median: {q[0]:.1f} us, p90: {q[1]:.1f} us, p99: {q[2]:.1f} us, max: {dt.max():.1f} us, "
              f"mean: {dt.mean():.1f} us", flush=True)
    p99 = float(np.median(p99s))
    print(f"p99 (median over {len(p99s)} pass(es)): {p99:.1f} us; requirement < {REQUIRED_P99_US:.0f} us: "
          f"{'met' if p99 < REQUIRED_P99_US else 'NOT met'}; goal {GOAL_P99_US:.0f} us: {'met' if p99 < GOAL_P99_US else 'not met'}")
    if a.profile:
        print(profile_calls(law, samples, min(a.calls, 3000), a.top))
    print(f"controller_cycle_p99: {p99:.0f} us", flush=True)
    return 0 if p99 < REQUIRED_P99_US else 1


if __name__ == "__main__":
    sys.exit(main())
