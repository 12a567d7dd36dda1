"""``mrs fmu build | describe`` (registered by mrs/cli.py).

    mrs fmu build [--out build/AerialManipulator.fmu] [--no-smoke]
    mrs fmu describe [FMU] [--json]

Library errors propagate to mrs/cli.py, which prints one line and sets the exit code.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .build import DEFAULT_OUT


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("fmu", help="build or describe the plant FMU",
                              description="Build the plant FMU (pythonfmu) or compare an FMU with the variable contract.")
    sub = p.add_subparsers(dest="fmu_command", metavar="ACTION")
    b = sub.add_parser("build", help="build the plant FMU and check it")
    b.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"FMU file to write (default {DEFAULT_OUT})")
    b.add_argument("--no-smoke", action="store_true",
                   help="skip the isolated smoke run (source tree off sys.path) of the built FMU")
    d = sub.add_parser("describe", help="list an FMU's variables against interfaces/contract.py")
    d.add_argument("fmu", nargs="?", type=Path, default=DEFAULT_OUT, help=f"the FMU (default {DEFAULT_OUT})")
    d.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(_fmu_parser=p)
    return p


def run(args) -> int:
    if args.fmu_command == "build":
        from .build import build_fmu

        r = build_fmu(args.out, smoke=not args.no_smoke)
        smoke = " smoke run ok (isolated from the source tree)" if r.smoke else ""
        print(f"built {r.path}: {r.n_variables} variables, kernel {r.kernel}, fmpy validate: no problems;{smoke}")
        return 0
    if args.fmu_command == "describe":
        from .describe import describe, format_text

        d = describe(args.fmu)
        print(d.to_json() if args.json else format_text(d))
        return 0 if d.ok else 1
    args._fmu_parser.print_help(sys.stderr)
    return 2
