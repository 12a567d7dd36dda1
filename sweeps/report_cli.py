"""``mrs report sweep DIR`` and ``mrs report reproduction``: the command line of the reports."""
from __future__ import annotations
import argparse
import sys
from pathlib import Path

from .sweepdata import find_sweeps
from .claims import evaluate_claims
from .reproduction import run_paper_sweeps, write_reproduction


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("report", help="reports from sweep outputs (a sweep's report.md; docs/REPRODUCTION.md)",
                              description="Generate reports from sweep output folders.")
    sub = p.add_subparsers(dest="report_command", metavar="WHAT")
    s = sub.add_parser("sweep", help="rewrite DIR/results.csv and DIR/report.md of a sweep output folder")
    s.add_argument("dir", type=Path, help="a folder written by mrs sweep")
    r = sub.add_parser("reproduction", help="docs/REPRODUCTION.md: every claim of spec section 4 against our runs")
    r.add_argument("--runs", type=Path, default=None,
                   help="folder holding the sweep outputs (required, except with --run: default runs/paper)")
    r.add_argument("--out", type=Path, default=Path("docs/REPRODUCTION.md"), help="the markdown file to write")
    r.add_argument("--figures", type=Path, default=None, help="folder for the figures (default RUNS/reproduction_figures)")
    r.add_argument("--run", action="store_true", help="first run (or resume) every sweep the report needs into --runs")
    r.add_argument("--in-process", action="store_true", help="with --run: the in-process path instead of HIL")
    r.add_argument("--quick", action="store_true",
                   help="with --run: short runs (20 s under-actuated, 60 s fully actuated, 10 s Monte Carlo); "
                        "the report says so")
    r.add_argument("--workers", type=int, default=None, help="with --run: LocalCluster workers")
    r.add_argument("--seeds", type=int, default=20, help="with --run: Monte Carlo payloads (default 20)")
    r.set_defaults(_reproduction_parser=r)
    return p


def run(args) -> int:
    cmd = getattr(args, "report_command", None)
    if cmd == "sweep":
        from sweeps.results import aggregate

        path = aggregate(args.dir)
        print(f"mrs report: wrote {path} and {Path(args.dir) / 'report.md'}")
        return 0
    if cmd == "reproduction":
        if args.runs is None and not getattr(args, "from_data", None):
            if not args.run:   # nothing to report from: never write an all-"not measured" report
                args._reproduction_parser.print_usage(sys.stderr)
                print("mrs report reproduction: error: say where the sweep outputs are (--runs DIR), or run them "
                      "first (--run); nothing was written", file=sys.stderr)
                return 2
            args.runs = Path("runs/paper")
        if not args.run and not find_sweeps(args.runs):
            print(f"mrs report reproduction: error: no sweep outputs (sweep.json with results) under {args.runs}; "
                  f"{args.out} was not written", file=sys.stderr)
            return 2
        if args.run:
            run_paper_sweeps(args.runs, in_process=args.in_process, workers=args.workers, quick=args.quick,
                             seeds=args.seeds)
        command = "mrs report reproduction --runs " + str(args.runs) + " --out " + str(args.out) + (
            f" --figures {args.figures}" if args.figures else "")
        out = write_reproduction(args.runs, args.out, figures=args.figures, command=command)
        claims = evaluate_claims(find_sweeps(args.runs))
        print(f"mrs report: wrote {out}: " + "; ".join(f"{c['figure']} {c['verdict']}" for c in claims.values()))
        return 0
    print("mrs report: say what to report: `mrs report sweep DIR` or `mrs report reproduction`", file=sys.stderr)
    return 2
