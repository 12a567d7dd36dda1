"""``mrs report sweep DIR`` and ``mrs report reproduction``: the command line of the reports."""
from __future__ import annotations
import argparse
import sys
from pathlib import Path

from .sweepdata import find_sweeps
from .claims import evaluate_claims
from .evidence import DATA_DIR
from .format import ROOT
from .reproduce import DirtyTree, UnknownSweep, reproduce
from .reproduction import write_reproduction


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("report", help="reports from sweep outputs (a sweep's report.md; docs/REPRODUCTION.md)",
                              description="Generate reports from sweep output folders.")
    sub = p.add_subparsers(dest="report_command", metavar="WHAT")
    s = sub.add_parser("sweep", help="rewrite DIR/results.csv and DIR/report.md of a sweep output folder")
    s.add_argument("dir", type=Path, help="a folder written by mrs sweep")
    r = sub.add_parser("reproduction", help="docs/REPRODUCTION.md: every claim of model §4 against our runs")
    r.add_argument("--from-data", type=Path, nargs="?", const=DATA_DIR, default=None, metavar="DIR",
                   help="rebuild the report and its figures from the committed data alone (default "
                        "docs/reproduction/data)")
    r.add_argument("--runs", type=Path, default=None,
                   help="folder holding the sweep outputs (with --run: where they go; default runs/reproduce/CODE)")
    r.add_argument("--out", type=Path, default=ROOT / "docs" / "REPRODUCTION.md", help="the markdown file to write")
    r.add_argument("--figures", type=Path, default=None,
                   help="folder for the figures (default docs/reproduction with --from-data and --run, else "
                        "RUNS/reproduction_figures)")
    r.add_argument("--run", action="store_true",
                   help="make reproduce: run (or resume) every sweep the report needs, export its data to "
                        "docs/reproduction/data, and write the report from that data")
    r.add_argument("--allow-dirty", action="store_true",
                   help="with --run: run from a tree with uncommitted changes; the runs and the report say DIRTY")
    r.add_argument("--in-process", action="store_true", help="with --run: the in-process path instead of HIL")
    r.add_argument("--quick", action="store_true",
                   help="with --run: short runs (40 s under-actuated, 60 s fully actuated, 10 s Monte Carlo); "
                        "the report says so")
    r.add_argument("--workers", type=int, default=None, help="with --run: LocalCluster workers")
    r.add_argument("--seeds", type=int, default=20, help="with --run: Monte Carlo payloads (default 20)")
    r.add_argument("--sweeps", nargs="+", default=None, metavar="NAME",
                   help="with --run: run and export only these sweeps of PAPER_SWEEPS (the others keep their "
                        "committed data; reproduce.json records the addition and the report names both codes)")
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
        return _reproduction(args)
    print("mrs report: say what to report: `mrs report sweep DIR` or `mrs report reproduction`", file=sys.stderr)
    return 2


def _reproduction(args) -> int:
    """``mrs report reproduction``: --run (make reproduce), --from-data, or --runs ROOT."""
    figures = args.figures or (ROOT / "docs" / "reproduction" if (args.run or args.from_data) else None)
    if args.run:
        try:
            reproduce(runs_root=args.runs, out=args.out, figures=figures, in_process=args.in_process,
                      workers=args.workers, quick=args.quick, seeds=args.seeds, allow_dirty=args.allow_dirty,
                      log=lambda m: print(m, flush=True), only=args.sweeps)
        except (DirtyTree, UnknownSweep) as exc:
            print(f"make reproduce: error: {exc}", file=sys.stderr)
            return 2
        src = DATA_DIR
    elif args.from_data is not None or args.runs is not None:
        src = args.from_data if args.from_data is not None else args.runs
        if not Path(src).is_dir() or not find_sweeps(src):
            print(f"mrs report: error: {src}: no sweep outputs or data there; nothing written", file=sys.stderr)
            return 2
        write_reproduction(src, args.out, figures=figures)
    else:
        print("usage: mrs report reproduction (--from-data [DIR] | --runs ROOT | --run [--quick] [--in-process] "
              "[--allow-dirty]) [--out FILE] [--figures DIR]", file=sys.stderr)
        return 2
    claims = evaluate_claims(find_sweeps(src))
    print(f"mrs report: wrote {args.out}: " + "; ".join(f"{c['figure']} {c['verdict']}" for c in claims.values()))
    return 0
