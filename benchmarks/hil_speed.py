"""HIL speed: paper_disturbed in lockstep with the controller as a separate process.

    python benchmarks/hil_speed.py [--duration 60] [--repeat 1] [--scenario scenarios/paper_disturbed.yaml]
                                   [--fmu FMU] [--spin-us US] [--controller-spin-us US]
                                   [--set KEY=VALUE ...] [--no-in-process] [--profile DIR]

Runs the scenario through the HIL path (plant FMU through fmpy in this process, the controller
service spawned as a subprocess, MAVLink 2 over UDP loopback, lockstep, tlog written) and then the
same scenario in-process (``run_closed_loop``: same plant model and controller, no FMU, no
socket), ``--repeat`` times, interleaved (HIL, in-process, HIL, ...: on a shared machine both see
the same load). Prints for each HIL run

* the HIL real-time factor (simulated / wall time of the stepping loop, start-up excluded),
* the state-to-command latency p50/p99 seen by the orchestrator (state sent -> command of the
  same step received) and the controller's own compute time per step (``cycle_time_us``),
* the CPU time per step of each process over the loop (the orchestrator's ``os.times`` and the
  controller's ``/proc/PID/stat``, read at the first and last step): their sum against the wall
  time per step shows how much of the two processes' work overlapped (sum > wall) or was
  serialised (sum = wall),
* the orchestrator's wall time per step by phase (``Orchestrator.result.phase_s``, us per step,
  means over the loop): encode the state, send it, the work done while the controller computes
  (``tlog``: the tlog records, the previous period's row of the record, the extras: pose,
  heartbeat), wait for the command (the controller's turnaround: its compute, its message
  handling, the wake-ups), decode the replies, send the extras (when not sent before the wait),
  record the rest of the row and map the inputs, step the FMU, and the rest of the loop; then the
  round trip (send + wait) split into the controller's compute (p50 cycle time) and the remainder
  (link, service, scheduling),
* the in-process real-time factor of the same repetition and the HIL/in-process wall-time ratio
  (the cost of the FMU, the link and the second process);

then the medians over the repetitions, and as the LAST line ``hil_rtf: N x`` (the median).

Exit status 1 if the median hil_rtf is below 5 (the requirement of issue 4; issue 17's target is
15) or a run did not complete. The FMU is built into a temporary folder when ``--fmu`` is not
given and build/AerialManipulator.fmu does not exist. The process ends with ``os._exit`` after
flushing (pythonfmu's exit hook, toolchain notes).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

REQUIRED_RTF = 5.0


def _proc_cpu_s(pid: int) -> float:
    """utime + stime of process ``pid`` (seconds, /proc/PID/stat); NaN when it cannot be read."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


class CpuProbe:
    """``on_step`` hook: the orchestrator and its controller's CPU time at the first and last step."""

    def __init__(self) -> None:
        self.orch = None
        self.marks: list = []   # (own CPU s, controller CPU s) at step 0 and at the last step

    def __call__(self, k: int, orch) -> None:
        if k == 0 or k == orch.n - 1:
            self.orch = orch
            t = os.times()
            ctrl = getattr(getattr(orch, "controller", None), "proc", None)
            self.marks.append((t.user + t.system, _proc_cpu_s(ctrl.pid) if ctrl is not None else float("nan")))

    def per_step_us(self, steps: int) -> tuple:
        if len(self.marks) < 2 or steps < 2:
            return float("nan"), float("nan")
        (o0, c0), (o1, c1) = self.marks[0], self.marks[-1]
        return 1e6 * (o1 - o0) / (steps - 1), 1e6 * (c1 - c0) / (steps - 1)


def _hil_run(args, overrides: dict, out: Path) -> dict:
    from cosim.orchestrator import OrchestratorOptions
    from cosim.runner import run_scenario

    probe = CpuProbe()
    opts = OrchestratorOptions(on_step=probe)
    if args.spin_us is not None:
        opts.spin_s = args.spin_us * 1e-6
    if args.controller_spin_us is not None:
        opts.controller_spin_s = args.controller_spin_us * 1e-6
    t0 = time.monotonic()
    if args.profile is None:
        hil = run_scenario(args.scenario, out, duration_s=args.duration, overrides=overrides, options=opts)
    else:   # the orchestrator under cProfile here, the controller through its environment (cli.PROFILE_ENV)
        import cProfile

        prof = cProfile.Profile()
        hil = prof.runcall(run_scenario, args.scenario, out, duration_s=args.duration, overrides=overrides,
                           options=opts)
        prof.dump_stats(str(args.profile / f"orchestrator-{os.getpid()}.prof"))
    total = time.monotonic() - t0
    s = hil.summary
    n = max(1, s["steps"])
    print(f"scenario {s['scenario']}: {s['steps']} steps of {1e3 / s['rate_hz']:g} ms, lockstep, tlog on; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"HIL: {s['sim_s']:.3f} s simulated in {s['wall_s']:.3f} s (start-up {s['startup_s']:.2f} s, "
          f"total with outputs {total:.2f} s); exit {hil.exit_code} {hil.reason}")
    lat, cyc = s["latency_us"], s["controller_cycle_time_us"]
    print(f"state-to-command latency: p50 {lat.get('p50', float('nan')):.0f} us, p99 {lat.get('p99', float('nan')):.0f} us, "
          f"max {lat.get('max', float('nan')):.0f} us (n = {lat.get('n', 0)})")
    print(f"controller compute per step: p50 {cyc.get('p50', float('nan')):.0f} us, p99 {cyc.get('p99', float('nan')):.0f} us")
    wall_us = 1e6 * s["wall_s"] / n
    cpu_o, cpu_c = probe.per_step_us(n)
    print(f"HIL wall time per step: {wall_us:.0f} us; CPU per step: orchestrator {cpu_o:.0f} us + controller "
          f"{cpu_c:.0f} us = {cpu_o + cpu_c:.0f} us ({(cpu_o + cpu_c) / wall_us:.2f} x the wall time)")
    phases = getattr(getattr(probe.orch, "result", None), "phase_s", None) or {}
    per = {k: 1e6 * v / n for k, v in phases.items()}
    if per:
        print("per-step phases (us): " + ", ".join(f"{k} {v:.0f}" for k, v in per.items()))
        law = cyc.get("p50", float("nan"))
        rt = per["send"] + per["wait"]
        # (a sleeping controller woken on this CPU runs inside our sendto: its turnaround is then in
        # "send", not "wait"; the sum is the round trip either way, docs/hil.md)
        print(f"  round trip (send + wait) {rt:.0f} us = controller compute (p50) {law:.0f} us + link, service "
              f"and scheduling {rt - law:.0f} us; orchestrator work (the other phases) {sum(per.values()) - rt:.0f} us")
    # the receive spins (interfaces/spin.py): the orchestrator's link and the controller's (its status)
    ctrl = s.get("controller_status") or {}
    for who, c in (("orchestrator", s.get("link_counters") or {}),
                   ("controller", {k[len("link_"):]: v for k, v in ctrl.items() if k.startswith("link_")})):
        if "spin_episodes" in c:
            print(f"{who} spin: {c['spin_episodes']} episodes, {c['spin_contended']} contended, "
                  f"{c['spin_blocked_receives']} receives blocked at once (backed off)")
    return {"ok": hil.exit_code == 0, "rtf": s["rtf"] or 0.0, "wall_s": s["wall_s"], "steps": n, "wall_us": wall_us,
            "cpu_o": cpu_o, "cpu_c": cpu_c, "phases": per, "lat_p50": lat.get("p50", float("nan")),
            "startup_s": s["startup_s"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default 60)")
    ap.add_argument("--repeat", type=int, default=1, help="HIL / in-process pairs, interleaved (default 1)")
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_disturbed.yaml")
    ap.add_argument("--fmu", type=Path, default=None, help="plant FMU (default build/AerialManipulator.fmu)")
    ap.add_argument("--spin-us", type=float, default=None, help="orchestrator busy-poll while waiting (us)")
    ap.add_argument("--controller-spin-us", type=float, default=None,
                    help="the spawned controller's busy-poll after each reply (us; default 0, see docs/hil.md)")
    ap.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE")
    ap.add_argument("--no-in-process", action="store_true", help="skip the in-process reference runs")
    ap.add_argument("--profile", type=Path, default=None, metavar="DIR",
                    help="write cProfile statistics of the orchestrator and of the controller into DIR "
                         "(their timings are then not the benchmark's)")
    args = ap.parse_args(argv)
    if args.profile is not None:
        from controller_service.cli import PROFILE_ENV

        args.profile.mkdir(parents=True, exist_ok=True)
        os.environ[PROFILE_ENV] = str(args.profile.resolve())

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
    runs, ratios, ip_rtfs = [], [], []
    for i in range(max(1, args.repeat)):
        if args.repeat > 1:
            print(f"-- repetition {i + 1} of {args.repeat}")
        r = _hil_run(args, overrides, tmp / f"hil{i}")
        runs.append(r)
        if not args.no_in_process:
            ip = run_scenario(args.scenario, tmp / f"in_process{i}", duration_s=args.duration, overrides=overrides,
                              in_process=True).summary
            ip_rtfs.append(ip["rtf"])
            ratios.append(r["wall_s"] / ip["wall_s"])
            print(f"in-process: {ip['sim_s']:.3f} s simulated in {ip['wall_s']:.3f} s (rtf {ip['rtf']:.2f} x)")
            print(f"HIL/in-process time ratio: {ratios[-1]:.3f} "
                  f"(HIL adds {1e3 * (r['wall_s'] - ip['wall_s']) / r['steps']:.3f} ms per step)")
    med = statistics.median
    rtf = med([r["rtf"] for r in runs])
    if len(runs) > 1:
        print(f"== medians of {len(runs)}: hil_rtf {rtf:.2f} x (range {min(r['rtf'] for r in runs):.2f}-"
              f"{max(r['rtf'] for r in runs):.2f}), wall per step {med([r['wall_us'] for r in runs]):.0f} us, "
              f"CPU per step orchestrator {med([r['cpu_o'] for r in runs]):.0f} us + controller "
              f"{med([r['cpu_c'] for r in runs]):.0f} us, latency p50 {med([r['lat_p50'] for r in runs]):.0f} us")
        print("   phases (us, medians): " + ", ".join(f"{k} {med([r['phases'].get(k, 0.0) for r in runs]):.0f}"
                                                 for k in runs[0]["phases"]))
        if ratios:
            print(f"   in-process rtf {med(ip_rtfs):.2f} x; HIL/in-process time ratio {med(ratios):.3f} "
                  f"(range {min(ratios):.3f}-{max(ratios):.3f})")
    ok = all(r["ok"] for r in runs)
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
