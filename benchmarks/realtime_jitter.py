"""Realtime pacing: paper_disturbed in ``realtime`` mode, the orchestrator paced to the wall clock.

    python benchmarks/realtime_jitter.py [--duration 60] [--scenario ...] [--fmu FMU] [--set KEY=VALUE ...]

Each control period k is scheduled at ``t0 + k h`` (h = 5 ms); the orchestrator sleeps until about
1 ms before, then spins. Prints

* the period jitter: |actual start - scheduled start| of every period, p50 / p99 / max in us
  (the orchestrator's pacing), and the overruns (a period starting more than h late);
* the missed deadlines: periods whose ACTUATOR_COMMAND did not arrive 1 ms before the next period
  (the previous command stayed in force), count and fraction;
* the state-to-command latency p50 / p99 and the controller's compute time;
* as the LAST line ``realtime_jitter_p99: N us``.

Exit status 1 if the p99 jitter is 1 ms or more, or more than 0.1 % of the deadlines were missed
(the targets of issue 4 on an idle 2-core machine), or the run did not complete. Ends with
``os._exit`` after flushing (pythonfmu's exit hook).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

P99_LIMIT_US = 1000.0
MISS_LIMIT = 0.001


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated (= wall) seconds (default 60)")
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_disturbed.yaml")
    ap.add_argument("--fmu", type=Path, default=None, help="plant FMU (default build/AerialManipulator.fmu)")
    ap.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE")
    args = ap.parse_args(argv)

    from cosim.runner import run_scenario
    from scenarios.schema import parse_override

    overrides = dict(parse_override(s) for s in args.overrides)
    overrides["timing.mode"] = "realtime"
    overrides.setdefault("output.plots", False)
    tmp = Path(tempfile.mkdtemp(prefix="mrs-rt-jitter-"))
    fmu = args.fmu or ROOT / "build" / "AerialManipulator.fmu"
    if not fmu.is_file():
        from fmu_plant.build import build_fmu

        fmu = build_fmu(tmp / "AerialManipulator.fmu", smoke=False).path
    overrides["plant.fmu"] = str(fmu)
    out = run_scenario(args.scenario, tmp / "rt", duration_s=args.duration, overrides=overrides)
    s = out.summary
    j = s.get("period_jitter_us") or {}
    lat, cyc = s["latency_us"], s["controller_cycle_time_us"]
    steps = max(1, s["steps"])
    misses = s["deadline_misses"]
    print(f"scenario {s['scenario']}: {s['steps']} periods of {1e3 / s['rate_hz']:g} ms in realtime mode, "
          f"{s['wall_s']:.3f} s wall for {s['sim_s']:.3f} s simulated; exit {out.exit_code} {out.reason}")
    print(f"period jitter: p50 {j.get('p50', float('nan')):.1f} us, p99 {j.get('p99', float('nan')):.1f} us, "
          f"max {j.get('max', float('nan')):.1f} us; overruns {s.get('overruns', 0)}")
    print(f"missed deadlines: {misses} of {steps} ({100.0 * misses / steps:.3f} %)")
    print(f"state-to-command latency: p50 {lat.get('p50', float('nan')):.0f} us, p99 {lat.get('p99', float('nan')):.0f} us; "
          f"controller compute p50 {cyc.get('p50', float('nan')):.0f} us, p99 {cyc.get('p99', float('nan')):.0f} us")
    p99 = j.get("p99", float("inf"))
    ok = out.exit_code == 0 and p99 < P99_LIMIT_US and misses <= MISS_LIMIT * steps
    if not ok:
        print("targets: p99 jitter < 1000 us, <= 0.1 % missed deadlines, run complete: NOT met", file=sys.stderr)
    print(f"realtime_jitter_p99: {p99:.1f} us")
    sys.stdout.flush()
    sys.stderr.flush()
    return 0 if ok else 1


if __name__ == "__main__":
    code = main()
    os._exit(code)
