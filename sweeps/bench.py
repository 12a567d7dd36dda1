"""``mrs bench stress`` and ``mrs bench report``: the controller benchmark (docs/BENCHMARK.md).

    mrs bench stress [--laws rd2 geometric] [--add] [--duration 30] [--window 10] [--workers 2]
                     [--data docs/benchmark/data] [--out FILE]
    mrs bench report [--data docs/benchmark/data] [--out docs/BENCHMARK.md]

``stress`` runs every chain of sweeps.stress on Dask and then writes the report (docs/BENCHMARK.md
for the committed data folder, else BENCHMARK.md in ``--data``, or ``--out``); ``report`` rebuilds
the report (markdown and figure) from the committed data alone.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .stress import DATA_DIR, LAWS, ROOT, StressOptions


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("bench", help="controller benchmark: stress to failure per law, and its report",
                              description="Rank the control laws under growing stress (docs/BENCHMARK.md).")
    sub = p.add_subparsers(dest="bench_command", metavar="ACTION")
    s = sub.add_parser("stress", help="run every stress chain per law on Dask, then write the report")
    s.add_argument("--laws", nargs="+", default=list(LAWS), metavar="LAW", help=f"laws (default: {' '.join(LAWS)})")
    s.add_argument("--duration", type=float, default=StressOptions.duration_s, metavar="S",
                   help="simulated seconds per run (default %(default)s)")
    s.add_argument("--window", type=float, default=StressOptions.window_s, metavar="S",
                   help="metrics over t >= S (default %(default)s)")
    s.add_argument("--workers", type=int, default=2, help="Dask LocalCluster workers, at most 2 (default 2)")
    s.add_argument("--data", type=Path, default=DATA_DIR, help="result data folder (default docs/benchmark/data)")
    s.add_argument("--runs", type=Path, default=ROOT / "runs" / "stress", help="scratch folder of the runs")
    s.add_argument("--add", action="store_true",
                   help="keep the other laws' results in --data (a new law: mrs bench stress --add --laws NEW)")
    s.add_argument("--out", type=Path, default=None,
                   help="markdown report to write (default docs/BENCHMARK.md with the default --data, "
                        "else BENCHMARK.md in --data: a scratch benchmark leaves the committed report alone)")
    r = sub.add_parser("report", help="docs/BENCHMARK.md and its figure from the result data alone")
    r.add_argument("--data", type=Path, default=DATA_DIR, help="result data folder (default docs/benchmark/data)")
    r.add_argument("--out", type=Path, default=ROOT / "docs" / "BENCHMARK.md", help="markdown file to write")
    p.set_defaults(_bench_parser=p)
    return p


def _stress_report_path(data: Path, out) -> Path:
    """Where ``mrs bench stress`` writes its report: ``out`` if given; docs/BENCHMARK.md for the
    committed data folder; else BENCHMARK.md inside ``data``."""
    if out is not None:
        return Path(out)
    if Path(data).resolve() == Path(DATA_DIR).resolve():
        return ROOT / "docs" / "BENCHMARK.md"
    return Path(data) / "BENCHMARK.md"


def run(args) -> int:
    from .benchmark_report import write_report
    from .stress import run_stress

    cmd = getattr(args, "bench_command", None)
    if cmd == "stress":
        if args.duration <= args.window:
            raise ValueError(f"--window {args.window:g} must be below --duration {args.duration:g}")
        opts = StressOptions(duration_s=args.duration, window_s=args.window, runs_dir=str(args.runs))
        run_stress(args.data, args.laws, opts, args.workers, log=lambda s: print(s, flush=True), add=args.add)
        md = write_report(args.data, _stress_report_path(args.data, args.out))
        print(f"mrs bench: wrote {args.data / 'runs.csv'} and {md}")
        return 0
    if cmd == "report":
        if not (args.data / "runs.csv").is_file():
            raise FileNotFoundError(f"{args.data / 'runs.csv'}: no result data (run `mrs bench stress` first)")
        md = write_report(args.data, args.out)
        print(f"mrs bench: wrote {md}")
        return 0
    args._bench_parser.print_help(sys.stderr)
    return 2
