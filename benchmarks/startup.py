"""Start-up of ``mrs run``: the wall time a run spends outside its stepping loop.

    python benchmarks/startup.py [--repeat 5] [--duration 0.5] [--plots]
                                 [--scenario scenarios/paper_disturbed.yaml] [--fmu FMU]

Each repetition runs ``mrs run SCENARIO --duration D --quiet`` as a fresh process (HIL lockstep:
FMU, controller service spawned, tlog) and splits its wall time, from ``summary.json``, into the
loop (``wall_s``), the run's start-up inside the orchestrator (``startup_s``: FMU instance,
controller process up and answering, reset/arm handshake) and the rest (interpreter, imports,
scenario, FMU description, outputs). The reference, measured in the same run, is the floor of
any such process: ``python -c "import numpy"``. Plots are off unless ``--plots`` (a sweep's runs
do not draw them). Prints medians, the ratio outside-the-loop / numpy floor, and as the LAST
line ``mrs_run_startup: N s`` (median wall time outside the loop).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _timed(cmd: list) -> float:
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    dt = time.monotonic() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed ({proc.returncode}): {proc.stderr.strip()[-300:]}")
    return dt


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--duration", type=float, default=0.5, help="simulated seconds per run (0.5)")
    ap.add_argument("--plots", action="store_true", help="draw the plots (default: off, as in a sweep)")
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_disturbed.yaml")
    ap.add_argument("--fmu", type=Path, default=ROOT / "build" / "AerialManipulator.fmu")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="mrs-startup-"))
    rows = []
    floor = []
    for i in range(args.repeat):
        floor.append(_timed([sys.executable, "-c", "import numpy"]))
        out = tmp / f"run{i}"
        cmd = [sys.executable, "-m", "mrs.cli", "run", str(args.scenario), "--out", str(out), "--quiet",
               "--duration", f"{args.duration:g}", "--set", f"plant.fmu={args.fmu}", "--set", "timing.mode=lockstep",
               "--set", f"output.plots={'true' if args.plots else 'false'}"]
        total = _timed(cmd)
        s = json.loads((out / "summary.json").read_text())
        rows.append((total, s["wall_s"], s["startup_s"]))
        print(f"run {i}: total {total:.3f} s = loop {s['wall_s']:.3f} s + orchestrator start-up {s['startup_s']:.3f} s "
              f"+ rest {total - s['wall_s'] - s['startup_s']:.3f} s; numpy floor {floor[-1]:.3f} s")
    med = statistics.median
    outside = med([t - w for t, w, _ in rows])
    print(f"medians of {args.repeat}: outside the loop {outside:.3f} s (orchestrator start-up "
          f"{med([s for _, _, s in rows]):.3f} s, rest {med([t - w - s for t, w, s in rows]):.3f} s); "
          f"python -c 'import numpy' {med(floor):.3f} s; ratio {outside / med(floor):.2f}")
    print(f"mrs_run_startup: {outside:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
