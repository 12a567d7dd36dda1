"""Where a warm sweep run's time goes outside its loop: sequential HIL runs in this process, as a
warm Dask worker runs them (``sweeps.execute.execute_run`` with ``warm``), timed by phase.

    python benchmarks/warm_run_phases.py [--runs 4] [--duration 20]

Builds the FMU from the working tree, then runs ``--runs`` runs of the paper scenario (plots off)
one after the other in this process; the first pays the imports and starts the server of
controller services (``cosim.controller_process.WarmControllers``), so it is reported but left out
of the medians. For each run: the task's wall time, its loop (summary ``wall_s``), the start-up
before the loop (summary ``startup_s``), and the wall time of these phases, measured by wrapping
the functions for the duration of the benchmark: ``PlantFmu.__init__`` (FMU extraction and
instantiation), ``ControllerProcess.stop``, ``cosim.runner._write_outputs`` (timeseries, timing,
summary), ``sweeps.execute.run_metrics``. Prints the medians of runs 2.., the machine's load
average, and as the LAST line ``warm_run_outside_loop: R x`` = the median over runs 2.. of (task
time outside the loop) / (loop time).
"""
from __future__ import annotations

import argparse
import collections
import functools
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PHASES = (("cosim.fmu_host", "PlantFmu", "__init__"), ("cosim.controller_process", "ControllerProcess", "stop"),
          ("cosim.runner", None, "_write_outputs"), ("sweeps.execute", None, "run_metrics"))


def _timed(spent: dict) -> None:
    """Wrap each function of PHASES so that its wall time adds to ``spent[name]``."""
    import importlib

    for module, cls, name in PHASES:
        owner = importlib.import_module(module)
        owner = getattr(owner, cls) if cls else owner
        fn = getattr(owner, name)
        label = f"{cls}.{name}" if cls else name

        @functools.wraps(fn)
        def wrapper(*a, _fn=fn, _label=label, **k):
            t0 = time.perf_counter()
            try:
                return _fn(*a, **k)
            finally:
                spent[_label] += time.perf_counter() - t0
        setattr(owner, name, wrapper)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=4, help="sequential runs (the first is left out of the medians)")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run (default 20)")
    args = ap.parse_args()
    from cosim.controller_process import stop_warm_controllers
    from fmu_plant.build import build_fmu
    from sweeps.execute import execute_run

    tmp = Path(tempfile.mkdtemp(prefix="mrs-warm-phases-"))
    fmu = build_fmu(tmp / "AerialManipulator.fmu", smoke=False).path
    spent: dict = collections.defaultdict(float)
    _timed(spent)
    print("load average before: %.2f %.2f %.2f" % os.getloadavg())
    rows = []
    try:
        for i in range(max(2, args.runs)):
            spent.clear()
            task = {"name": f"run{i}", "index": i, "label": "", "base": str(ROOT / "scenarios" / "paper_disturbed.yaml"),
                    "overrides": {"output.plots": False, "duration_s": args.duration, "plant.fmu": str(fmu)},
                    "varied": {}, "run_dir": str(tmp / f"run{i}"), "in_process": False, "warm": True,
                    "fingerprint": None, "timeout_s": 600.0, "cwd": None}
            t0 = time.perf_counter()
            st = execute_run(task)
            task_s = time.perf_counter() - t0
            summary = json.loads((tmp / f"run{i}" / "summary.json").read_text())
            row = dict(spent, task=task_s, loop=summary["wall_s"], startup=summary["startup_s"])
            row["outside"] = task_s - row["loop"]
            rows.append(row)
            print(f"run {i + 1}: {st['status']}; " + ", ".join(f"{k} {v:.3f} s" for k, v in row.items()))
    finally:
        stop_warm_controllers()
    later = rows[1:]
    med = {k: statistics.median(r.get(k, 0.0) for r in later) for k in rows[-1]}
    print("medians of runs 2..: " + ", ".join(f"{k} {v:.3f} s" for k, v in med.items()))
    print("load average after: %.2f %.2f %.2f" % os.getloadavg())
    print(f"warm_run_outside_loop: {statistics.median(r['outside'] / r['loop'] for r in later):.3f} x")
    sys.stdout.flush()
    os._exit(0)   # pythonfmu's exit hook (toolchain notes)


if __name__ == "__main__":
    main()
