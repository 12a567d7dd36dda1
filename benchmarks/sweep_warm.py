"""Warm workers: a HIL Monte Carlo sweep with each run as a cold ``mrs run`` child and in the warm worker.

    python benchmarks/sweep_warm.py [--runs 60] [--duration 20] [--workers 2] [--only warm|cold]

The sweep is the payload Monte Carlo (sweeps/montecarlo.py: runs/3 payloads x rd2, adaptive PID,
PD; base paper_disturbed.yaml, plots off), run twice on a LocalCluster of ``--workers``: cold
(``mrs run`` per run: interpreter, imports, FMU, controller) and warm (``--warm``: sweeps.warm,
the run inside the worker process: imports once per worker; FMU instance and controller process
still fresh per run). For each: the time from the first submission to the last result
(``runs_elapsed_s``) against the ideal, the sum of the runs' loop times (``wall_s``: stepping
only) divided by the workers, and the median time of a run's task outside its loop (start-up,
outputs, metrics: what warm workers cut; the ratio alone improves when a loaded machine slows the
loops). The reference, measured in the same invocation, is the cold sweep.
Prints both overheads, the machine's load average, and as the LAST line
``sweep_warm_overhead: N x`` (warm: elapsed / (sum of loop times / workers); the goal is <= 1.3).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _sweep(path: Path, out: Path, workers: int, warm: bool) -> tuple[float, float, int, int, float]:
    """(elapsed s, sum of loop s, runs ok, runs, median s per run outside its loop) of one sweep."""
    import statistics

    from sweeps.sweep import run_sweep

    res = run_sweep(path, out, workers=workers, warm=warm, report=False)
    sts = [st for st in res.statuses.values() if isinstance(st, dict)]
    loops = sum((st.get("summary") or {}).get("wall_s") or 0.0 for st in sts)
    ok = sum(st.get("status") == "ok" for st in sts)
    # a run's task time (execute_run: start-up, loop, outputs, metrics) minus its loop
    outside = [st["wall_s"] - st["summary"]["wall_s"] for st in sts if st.get("wall_s") and (st.get("summary") or {}).get("wall_s")]
    return res.runs_elapsed_s, loops, ok, len(sts), statistics.median(outside) if outside else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=60, help="runs (a multiple of 3: payloads x 3 laws; default 60)")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run (default 20)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", choices=("warm", "cold"), default=None, help="run one of the two sweeps")
    args = ap.parse_args(argv)
    from sweeps.montecarlo import montecarlo_sweep_text

    tmp = Path(tempfile.mkdtemp(prefix="mrs-sweep-warm-"))
    fmu = ROOT / "build" / "AerialManipulator.fmu"
    if not fmu.is_file():
        from fmu_plant.build import build_fmu

        fmu = build_fmu(tmp / "AerialManipulator.fmu", smoke=False).path
    sweep = tmp / "montecarlo.yaml"
    sweep.write_text(montecarlo_sweep_text(max(1, args.runs // 3), base=str(ROOT / "scenarios" / "paper_disturbed.yaml"),
                                           duration_s=args.duration,
                                           overrides={"output.plots": False, "plant.fmu": str(fmu)}))
    print(f"load average before: {os.getloadavg()[0]:.1f} (cores {os.cpu_count()})")
    result, elapsed_of = {}, {}
    for mode in ("cold", "warm"):
        if args.only and mode != args.only:
            continue
        elapsed, loops, ok, n, outside = _sweep(sweep, tmp / mode, args.workers, mode == "warm")
        ideal = loops / args.workers
        result[mode] = elapsed / ideal if ideal > 0 else float("nan")
        elapsed_of[mode] = elapsed
        print(f"{mode}: {ok}/{n} runs ok of {args.duration:g} s; elapsed {elapsed:.1f} s, sum of loop times "
              f"{loops:.1f} s / {args.workers} workers = {ideal:.1f} s; overhead {result[mode]:.2f} x; "
              f"a run's task outside its loop {outside:.2f} s (median); load average {os.getloadavg()[0]:.1f}")
    if len(result) == 2:
        print(f"warm/cold elapsed-overhead ratio: {result['warm'] / result['cold']:.2f}; elapsed warm/cold "
              f"{elapsed_of['warm'] / elapsed_of['cold']:.2f} (the loops of both are slowed by the machine's load alike)")
    key = "warm" if "warm" in result else "cold"
    print(f"sweep_{key}_overhead: {result[key]:.2f} x")
    sys.stdout.flush()
    os._exit(0)   # pythonfmu's exit hook (the warm path hosted FMUs in this process tree)


if __name__ == "__main__":
    main()
