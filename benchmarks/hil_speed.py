"""HIL speed: paper_disturbed in lockstep with the controller as a separate process.

    python benchmarks/hil_speed.py [--duration 60] [--scenario scenarios/paper_disturbed.yaml]
                                   [--fmu FMU] [--spin-us US] [--controller-spin-us US]
                                   [--set KEY=VALUE ...] [--no-in-process]

Runs the scenario through the HIL path (plant FMU through fmpy in this process, the controller
service spawned as a subprocess, MAVLink 2 over UDP loopback, lockstep, tlog written) and then the
same scenario in-process (``run_closed_loop``: same plant model and controller, no FMU, no
socket). Prints

* the HIL real-time factor (simulated / wall time of the stepping loop, start-up excluded),
* the in-process real-time factor and the HIL/in-process wall-time ratio (the cost of the FMU,
  the link and the second process),
* the state-to-command latency p50/p99 seen by the orchestrator (state sent -> command of the
  same step received) and the controller's own compute time per step (``cycle_time_us``),
* the orchestrator's wall time per step by phase (``Orchestrator.result.phase_s``, us per step,
  means over the loop): encode the state, send it, write the tlog, wait for the command (the
  controller's turnaround: its compute, its message handling, the wake-ups), decode the
  replies, send the extras (pose, heartbeat), record the row and map the inputs, step the FMU,
  and the rest of the loop; then the round trip (send + wait) split into the controller's
  compute (p50 cycle time) and the remainder (link, service, scheduling),
* as the LAST line ``hil_rtf: N x``.

Exit status 1 if hil_rtf is below 5 (the requirement of issue 4; the goal is 20) or the run did
not complete. The FMU is built into a temporary folder when ``--fmu`` is not given and
build/AerialManipulator.fmu does not exist. The process ends with ``os._exit`` after flushing
(pythonfmu's exit hook, toolchain notes).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

REQUIRED_RTF = 5.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default 60)")
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_disturbed.yaml")
    ap.add_argument("--fmu", type=Path, default=None, help="plant FMU (default build/AerialManipulator.fmu)")
    ap.add_argument("--spin-us", type=float, default=None, help="orchestrator busy-poll while waiting (us)")
    ap.add_argument("--controller-spin-us", type=float, default=None,
                    help="the spawned controller's busy-poll after each reply (us; default 0, see docs/hil.md)")
    ap.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE")
    ap.add_argument("--no-in-process", action="store_true", help="skip the in-process reference run")
    args = ap.parse_args(argv)

    from cosim.orchestrator import OrchestratorOptions
    from cosim.runner import run_scenario
    from scenarios.schema import parse_override

    overrides = dict(parse_override(s) for s in args.overrides)
    overrides.setdefault("output.plots", False)
    overrides.setdefault("timing.mode", "lockstep")
    tmp = Path(tempfile.mkdtemp(prefix="mrs-hil-speed-"))
    fmu = args.fmu or ROOT / "build" / "AerialManipulator.fmu"
    if not fmu.is_file():
        from fmu_plant.build import build_fmu

        fmu = build_fmu(tmp / "AerialManipulator.fmu", smoke=False).path
    overrides["plant.fmu"] = str(fmu)
    captured = {}
    # on_step hands us the orchestrator at step 0: its phase accounting is read after the run
    opts = OrchestratorOptions(on_step=lambda k, orch: captured.setdefault("orch", orch))
    if args.spin_us is not None:
        opts.spin_s = args.spin_us * 1e-6
    if args.controller_spin_us is not None:
        opts.controller_spin_s = args.controller_spin_us * 1e-6

    t0 = time.monotonic()
    hil = run_scenario(args.scenario, tmp / "hil", duration_s=args.duration, overrides=overrides, options=opts)
    total = time.monotonic() - t0
    s = hil.summary
    print(f"scenario {s['scenario']}: {s['steps']} steps of {1e3 / s['rate_hz']:g} ms, lockstep, tlog on")
    print(f"HIL: {s['sim_s']:.3f} s simulated in {s['wall_s']:.3f} s (start-up {s['startup_s']:.2f} s, "
          f"total with outputs {total:.2f} s); exit {hil.exit_code} {hil.reason}")
    lat, cyc = s["latency_us"], s["controller_cycle_time_us"]
    print(f"state-to-command latency: p50 {lat.get('p50', float('nan')):.0f} us, p99 {lat.get('p99', float('nan')):.0f} us, "
          f"max {lat.get('max', float('nan')):.0f} us (n = {lat.get('n', 0)})")
    print(f"controller compute per step: p50 {cyc.get('p50', float('nan')):.0f} us, p99 {cyc.get('p99', float('nan')):.0f} us")
    per_step_ms = 1e3 * s["wall_s"] / max(1, s["steps"])
    print(f"HIL wall time per step: {per_step_ms:.3f} ms (of which controller compute {cyc.get('p50', 0) / 1e3:.3f} ms)")
    orch = captured.get("orch")
    phases = getattr(getattr(orch, "result", None), "phase_s", None) or {}
    if phases:
        n = max(1, s["steps"])
        per = {k: 1e6 * v / n for k, v in phases.items()}
        print("per-step phases (us): " + ", ".join(f"{k} {v:.0f}" for k, v in per.items()))
        law = cyc.get("p50", float("nan"))
        rt = per["send"] + per["wait"]
        # (a sleeping controller woken on this CPU runs inside our sendto: its turnaround is then in
        # "send", not "wait"; the sum is the round trip either way, docs/hil.md)
        print(f"  round trip (send + wait) {rt:.0f} us = controller compute (p50) {law:.0f} us + link, service "
              f"and scheduling {rt - law:.0f} us; orchestrator work (the other phases) {sum(per.values()) - rt:.0f} us")
    ok = hil.exit_code == 0
    if not args.no_in_process:
        ip = run_scenario(args.scenario, tmp / "in_process", duration_s=args.duration, overrides=overrides,
                          in_process=True).summary
        print(f"in-process: {ip['sim_s']:.3f} s simulated in {ip['wall_s']:.3f} s (rtf {ip['rtf']:.2f} x)")
        print(f"HIL/in-process time ratio: {s['wall_s'] / ip['wall_s']:.3f} "
              f"(HIL adds {1e3 * (s['wall_s'] - ip['wall_s']) / max(1, s['steps']):.3f} ms per step)")
    rtf = s["rtf"] or 0.0
    if rtf < REQUIRED_RTF:
        print(f"below the required {REQUIRED_RTF:g} x real time", file=sys.stderr)
        ok = False
    print(f"hil_rtf: {rtf:.2f} x")
    sys.stdout.flush()
    sys.stderr.flush()
    return 0 if ok else 1


if __name__ == "__main__":
    code = main()
    os._exit(code)
