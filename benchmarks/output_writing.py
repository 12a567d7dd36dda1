"""What a run pays to write timeseries.csv: the compiled formatter against np.savetxt, measured on
the same record in the same run.

    python benchmarks/output_writing.py [--duration 20] [--repeats 5]

Runs the paper scenario in-process (``cosim.runner.run_in_process``, ``--duration`` simulated
seconds), then writes its ``timeseries.csv`` ``--repeats`` times each way, alternating:
``cosim.record_io.write_timeseries`` as a run calls it (compiled ``host_native.format_rows``) and
the same writer with every block formatted by ``np.savetxt`` (the reference: what the writer did
before). Both write the paper-reference error columns, as a run does. Checks that the two files
are byte-identical (exit status 1 if not). Prints the median wall time of each and the machine's
load average, and as the LAST line ``timeseries_write_speedup: R x`` = median(np.savetxt) /
median(compiled).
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds (default 20)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    from cosim import record_io
    from cosim.runner import reference_errors, run_in_process
    from interfaces.controller_params import params_from_scenario
    from scenarios.schema import load_scenario

    scn = load_scenario(ROOT / "scenarios" / "paper_disturbed.yaml", {"duration_s": args.duration, "output.plots": False})
    res = run_in_process(scn)
    params = params_from_scenario(scn.controller)

    def errors(t, x):
        return reference_errors(params, t, x)

    compiled = record_io.format_rows
    tmp = Path(tempfile.mkdtemp(prefix="mrs-output-writing-"))
    times: dict = {"compiled": [], "np.savetxt": []}
    print("load average before: %.2f %.2f %.2f" % os.getloadavg())
    for _ in range(args.repeats):
        for name, fmt in (("compiled", compiled), ("np.savetxt", lambda data, fmt: None)):
            record_io.format_rows = fmt
            t0 = time.perf_counter()
            record_io.write_timeseries(tmp / f"{name}.csv", res.record, errors, scn.output.csv_decimation)
            times[name].append(time.perf_counter() - t0)
    record_io.format_rows = compiled
    same = (tmp / "compiled.csv").read_bytes() == (tmp / "np.savetxt.csv").read_bytes()
    size = (tmp / "compiled.csv").stat().st_size
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"timeseries.csv: {res.record.m} rows, {size / 1e6:.1f} MB; byte-identical: {same}")
    for k, v in times.items():
        print(f"{k}: median {med[k]:.3f} s (" + ", ".join(f"{x:.3f}" for x in v) + ")")
    print("load average after: %.2f %.2f %.2f" % os.getloadavg())
    print(f"timeseries_write_speedup: {med['np.savetxt'] / med['compiled']:.2f} x")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
