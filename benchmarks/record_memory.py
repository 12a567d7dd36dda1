"""Orchestrator memory against run length: peak RSS of a long HIL run and of a short one.

    python benchmarks/record_memory.py [--duration 600] [--reference 60]
                                       [--scenario scenarios/paper_disturbed.yaml] [--fmu FMU]

Each run is ``cosim.runner.run_scenario`` (what ``mrs run`` does: HIL lockstep, tlog, timeseries,
timing, summary and plots as the scenario asks) in a fresh child process, which reports its own
peak resident set size (``getrusage(RUSAGE_SELF).ru_maxrss``: the orchestrator alone, not the
controller service it spawns) after every output is written. The record streams to disk
(cosim.record: a spooled RunRecord), so the peak should not grow with the run's length: prints
both peaks, the growth per simulated second and the ratio long/short, and as the LAST line
``orchestrator_peak_rss: N MB`` (the long run). Each run also reports its RSS at the first and the
last step of the loop (and the loop's peak), and its RSS and peak just before the plots (the
plots are drawn last; matplotlib is imported there). Exit status 1 if it is 150 MB or more
(issue 17) or a run failed.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIMIT_MB = 150.0

CHILD = """
import json, os, resource, sys, time
sys.path.insert(0, {root!r})
import cosim.runner as runner
from cosim.orchestrator import OrchestratorOptions
marks = {{}}

def rss_mb():
    with open("/proc/self/status") as f:
        return next(int(ln.split()[1]) for ln in f if ln.startswith("VmRSS")) / 1024.0

def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

def on_step(k, orch):
    if k == 0:
        marks["loop_start"] = rss_mb()
    elif k == orch.n - 1:
        marks["loop_end"] = rss_mb()
        marks["loop_peak"] = peak_mb()

plots = runner.write_plots

def write_plots(*a, **kw):
    marks["before_plots"], marks["peak_before_plots"] = rss_mb(), peak_mb()
    return plots(*a, **kw)

runner.write_plots = write_plots
over = {{"timing.mode": "lockstep", "plant.fmu": {fmu!r}}}
t0 = time.monotonic()
out = runner.run_scenario({scenario!r}, {out!r}, duration_s={duration!r}, overrides=over,
                          options=OrchestratorOptions(on_step=on_step))
print(json.dumps({{"exit": out.exit_code, "reason": out.reason, "rss_mb": peak_mb(), "steps": out.summary.get("steps"),
                   "wall_s": out.summary.get("wall_s"), "total_s": time.monotonic() - t0, "marks": marks}}))
sys.stdout.flush()
os._exit(0)
"""


def peak_rss(scenario: Path, fmu: Path, duration: float, out: Path) -> dict:
    """One run in a child process: its exit code, peak RSS (MB), steps, loop and total wall time."""
    code = CHILD.format(root=str(ROOT), fmu=str(fmu), scenario=str(scenario), out=str(out), duration=duration)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise SystemExit(f"the {duration:g} s run failed: {proc.stderr.strip().splitlines()[-1:]}")
    return json.loads(lines[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="simulated seconds of the long run (600)")
    ap.add_argument("--reference", type=float, default=60.0, help="simulated seconds of the short run (60)")
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_disturbed.yaml")
    ap.add_argument("--fmu", type=Path, default=None, help="plant FMU (default build/AerialManipulator.fmu)")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="mrs-record-memory-"))
    fmu = args.fmu or ROOT / "build" / "AerialManipulator.fmu"
    if not fmu.is_file():
        sys.path.insert(0, str(ROOT))
        from fmu_plant.build import build_fmu

        fmu = build_fmu(tmp / "AerialManipulator.fmu", smoke=False).path
    runs = {}
    for d in (args.reference, args.duration):
        r = runs[d] = peak_rss(args.scenario, fmu, d, tmp / f"run_{d:g}")
        print(f"{d:g} s run: exit {r['exit']} {r['reason']}; {r['steps']} steps, loop {r['wall_s']:.1f} s, "
              f"total {r['total_s']:.1f} s; orchestrator peak RSS {r['rss_mb']:.1f} MB")
        m = r.get("marks", {})
        if m:
            print("  RSS (MB): " + ", ".join(f"{k} {v:.1f}" for k, v in m.items())
                  + (f"; the plots add {r['rss_mb'] - m['peak_before_plots']:.1f} to the peak" if "peak_before_plots" in m else ""))
    short, long_ = runs[args.reference], runs[args.duration]
    slope = (long_["rss_mb"] - short["rss_mb"]) * 1024.0 / (args.duration - args.reference)
    steps = (long_["steps"] or 0) - (short["steps"] or 0)
    per_step = (long_["rss_mb"] - short["rss_mb"]) * 1024.0 * 1024.0 / steps if steps else float("nan")
    print(f"growth: {slope:.1f} kB per simulated second ({per_step:.1f} B per step); "
          f"peak ratio {args.duration:g} s / {args.reference:g} s: {long_['rss_mb'] / short['rss_mb']:.3f}")
    ok = long_["exit"] == 0 and short["exit"] == 0 and long_["rss_mb"] < LIMIT_MB
    if long_["rss_mb"] >= LIMIT_MB:
        print(f"the {args.duration:g} s run is at or above {LIMIT_MB:g} MB", file=sys.stderr)
    print(f"orchestrator_peak_rss: {long_['rss_mb']:.1f} MB")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
