"""``mrs sweep``: the command line of the sweeps (argument parsing, errors as one line and an exit code)."""
from __future__ import annotations
import argparse
import os
import sys
from pathlib import Path
from typing import Optional

from .execute import ClusterError
from .sweep import run_sweep
from .montecarlo import montecarlo_sweep_text


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "sweep", help="run a scenario sweep on Dask (LocalCluster or --scheduler) and aggregate it",
        description="Run every run of SWEEP.yaml (a base scenario plus a grid or list of overrides; a plain "
                    "scenario file is a sweep of one run) on Dask distributed, each run in its own worker "
                    "process, and write DIR/runs/NAME/ per run, DIR/results.csv and DIR/report.md. A failed "
                    "run is reported with its reason and does not stop the others.")
    p.add_argument("sweep", type=Path, nargs="?", help="sweep YAML (scenarios/sweep_*.yaml) or a scenario YAML")
    p.add_argument("--out", type=Path, help="output folder (created; finished runs in it are kept)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="LocalCluster worker processes (default: the cores for --in-process, half of them for HIL)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="use an existing Dask cluster (its workers need this project and the same filesystem)")
    p.add_argument("--dashboard", default=None, metavar="HOST:PORT",
                   help="where the LocalCluster's Dask dashboard listens (default 127.0.0.1:0: loopback, a free "
                        "port); e.g. 0.0.0.0:8787 to open it to the network")
    p.add_argument("--in-process", action="store_true",
                   help="in-process closed loop in the worker instead of the HIL path (FMU + controller service)")
    p.add_argument("--warm", action="store_true",
                   help="HIL runs inside the worker processes (start-up paid once per worker, not once per run)")
    p.add_argument("--resume", action="store_true",
                   help="skip runs whose outputs exist with the same configuration (status ok or failed)")
    p.add_argument("--rerun-failed", action="store_true", help="with --resume: re-run 'failed' runs too")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds of every run")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override a key in every run, e.g. --set controller.c1=2.5 (repeatable; YAML value)")
    p.add_argument("--only", action="append", default=None, metavar="RUN", help="run only this run (repeatable)")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="wall-clock limit per run (s)")
    p.add_argument("--no-report", action="store_true", help="write results.csv only, no report.md")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--write-montecarlo", type=Path, default=None, metavar="PATH",
                   help="write the payload Monte Carlo sweep file to PATH and exit (with --seeds, --duration, "
                        "--set for every run)")
    p.add_argument("--seeds", type=int, default=20, help="payloads of --write-montecarlo (default 20)")
    return p


def run(args) -> int:
    from scenarios.schema import ScenarioError, parse_override

    if args.write_montecarlo is not None:
        base = "paper_disturbed.yaml"
        target = Path(args.write_montecarlo)
        scen_dir = Path(__file__).resolve().parents[1] / "scenarios"
        if target.resolve().parent != scen_dir:
            base = os.path.relpath(scen_dir / "paper_disturbed.yaml", target.resolve().parent)
        try:
            mc_over = dict(parse_override(x) for x in args.overrides)
        except ValueError as exc:
            print(f"mrs sweep: error: {exc}", file=sys.stderr)
            return 2
        text = montecarlo_sweep_text(args.seeds, base=base, duration_s=args.duration or 20.0,
                                     name=target.stem if target.stem else "montecarlo", overrides=mc_over)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(text)
        print(f"mrs sweep: wrote {target} ({3 * args.seeds} runs)")
        return 0
    if args.sweep is None or args.out is None:
        print("mrs sweep: error: SWEEP and --out are required", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print("mrs sweep: error: --workers must be >= 1", file=sys.stderr)
        return 2
    try:
        overrides = dict(parse_override(s) for s in args.overrides)
    except ValueError as exc:
        print(f"mrs sweep: error: {exc}", file=sys.stderr)
        return 2
    if not Path(args.sweep).is_file():
        print(f"mrs sweep: error: {args.sweep}: no such file", file=sys.stderr)
        return 2
    log = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    try:
        outcome = run_sweep(args.sweep, args.out, workers=args.workers, scheduler=args.scheduler,
                            in_process=args.in_process, resume=args.resume, rerun_failed=args.rerun_failed,
                            duration_s=args.duration, overrides=overrides, timeout_s=args.timeout, only=args.only,
                            report=not args.no_report, log=log, command=list(sys.argv), dashboard=args.dashboard,
                            warm=args.warm)
    except ScenarioError as exc:
        print(f"mrs sweep: invalid sweep ({len(exc.problems)} problem(s)), nothing was run:\n{exc}", file=sys.stderr)
        return 2
    except ClusterError as exc:
        print(f"mrs sweep: error: {exc} (finished runs in {args.out} are kept)", file=sys.stderr)
        return 2
    c = dict(outcome.counts)
    resumed = c.pop("resumed", 0)
    counts = ", ".join(f"{v} {k}" for k, v in sorted(c.items())) + (
        f" ({resumed} kept from before, --resume)" if resumed else "")
    print(f"mrs sweep: {counts} in {outcome.elapsed_s:.1f} s; {outcome.results_csv}"
          + (f", {outcome.report_md}" if outcome.report_md else ""))
    if outcome.exit_code == 1:
        for name, st in outcome.statuses.items():
            if st.get("status") not in ("ok",):
                print(f"mrs sweep: {name}: {st.get('status')}: {st.get('reason')}", file=sys.stderr)
    return outcome.exit_code


def _main(argv: Optional[list] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sweeps.cli")
    sub = ap.add_subparsers(dest="command")
    add_parser(sub)
    args = ap.parse_args(["sweep", *(argv if argv is not None else sys.argv[1:])])
    return run(args)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(_main())
