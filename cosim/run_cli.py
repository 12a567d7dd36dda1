"""``mrs run SCENARIO.yaml --out DIR [--duration S] [--in-process] [--set KEY=VALUE ...]``.

Exit status: 0 done, 1 the run failed (plant diverged, NaN input, ...), 2 bad input (invalid
scenario: every problem listed, nothing run; FMU missing or not providing the contract), 3 the
controller was lost during the run (failsafe applied, logs complete), 130 interrupted (Ctrl-C or
SIGTERM during a HIL run: the controller is stopped and every output written first). Errors are one line on
stderr (a scenario or FMU mapping error: one line per problem). A progress bar on a terminal;
quiet otherwise.

pythonfmu's exit hook can abort a process that hosted an FMU at interpreter exit (toolchain
notes); after a HIL run everything is written and flushed and the process ends with
``os._exit(status)``, so that crash can neither lose results nor change the exit status.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("run", help="run one scenario (HIL: plant FMU + controller service over MAVLink)",
                              description="Run a scenario YAML through the HIL path (or in-process) and write "
                                          "telemetry.tlog, timeseries.csv, summary.json and plots into --out.")
    p.add_argument("scenario", type=Path, help="scenario YAML (scenarios/*.yaml)")
    p.add_argument("--out", type=Path, required=True,
                   help="output folder (created; refused when it is not empty, unless --force)")
    p.add_argument("--force", action="store_true",
                   help="reuse a non-empty --out: a previous run's outputs there are removed first (other files are kept)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds (overrides duration_s)")
    p.add_argument("--in-process", action="store_true",
                   help="the in-process closed loop instead of the FMU and the socket (faster, no tlog)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override a scenario key, e.g. --set controller.c_w=0.2 (repeatable; value parsed as YAML)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no result line")
    p.add_argument("--spin-us", type=float, default=None,
                   help="lockstep: busy-poll at most this long while waiting for the other side (the orchestrator "
                        "and the controller it spawns), and only while no other task wants a CPU (default 1000; "
                        "0: never spin)")
    return p


def _progress_bar(enabled: bool):
    if not enabled:
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=1, unit="step", dynamic_ncols=True, leave=False, file=sys.stderr)

    def update(k: int, n: int) -> None:
        if bar.total != n:
            bar.total = n
        bar.n = k
        bar.refresh()
    return bar, update


def execute(args) -> tuple[int, bool]:
    """Run ``mrs run``; (exit status, whether an FMU was loaded in this process)."""
    early = False
    if not args.in_process:   # the controller's start-up overlaps ours (imports, scenario, FMU)
        from cosim.controller_process import start_controller_early

        early = start_controller_early()
    try:
        return _execute(args)
    finally:
        if early:   # (unused when the scenario attaches to a running controller or fails to load)
            from cosim.controller_process import release_early_controller

            release_early_controller()


def _execute(args) -> tuple[int, bool]:
    from cosim.errors import FmuMappingError
    from cosim.orchestrator import OrchestratorOptions
    from cosim.runner import run_scenario
    from scenarios.schema import ScenarioError, parse_override

    try:
        overrides = dict(parse_override(s) for s in args.overrides)
    except ValueError as exc:
        print(f"mrs run: error: {exc}", file=sys.stderr)
        return 2, False
    fmu = overrides.get("plant.fmu")
    if isinstance(fmu, str) and not Path(fmu).expanduser().is_absolute():
        overrides["plant.fmu"] = str(Path.cwd() / fmu)   # typed on this command line: relative to here
    bar, update = _progress_bar(not args.quiet and sys.stderr.isatty())
    opts = OrchestratorOptions()
    if args.spin_us is not None:
        opts.spin_s = opts.controller_spin_s = max(0.0, args.spin_us) * 1e-6
    try:
        outcome = run_scenario(args.scenario, args.out, duration_s=args.duration, in_process=args.in_process,
                               overrides=overrides, progress=update, options=opts, force=args.force)
    except ScenarioError as exc:
        print(f"mrs run: invalid scenario ({len(exc.problems)} problem(s)), nothing was run:\n{exc}", file=sys.stderr)
        return 2, False
    except (FmuMappingError, ValueError) as exc:   # the FMU does not fit, the HIL path cannot run it
        print(f"mrs run: error: {exc}", file=sys.stderr)
        return 2, False
    except FileNotFoundError as exc:
        print(f"mrs run: error: {exc}", file=sys.stderr)
        return 2, False
    finally:
        if bar is not None:
            bar.close()
    s = outcome.summary
    if not args.quiet:
        for w in s.get("warnings") or []:
            print(f"mrs run: warning: {w}", file=sys.stderr)
    if outcome.exit_code == 0:
        if not args.quiet:
            print(f"mrs run: {s.get('scenario')}: {s.get('sim_s', 0):.3f} s simulated in {s.get('wall_s') or 0:.2f} s "
                  f"({s.get('rtf') or 0:.1f}x real time, {s.get('path')}); rms position error "
                  f"{_g(s.get('rms_paper_position_error_m'))} m; outputs in {outcome.out_dir}")
    elif outcome.exit_code == 130:
        print(f"mrs run: {outcome.reason} (outputs in {outcome.out_dir})", file=sys.stderr)
    elif outcome.exit_code == 3:
        print(f"mrs run: controller lost: {outcome.reason} (outputs in {outcome.out_dir})", file=sys.stderr)
    else:
        print(f"mrs run: error: {outcome.reason} (outputs in {outcome.out_dir})", file=sys.stderr)
    return outcome.exit_code, outcome.fmu_loaded


def _g(v) -> str:
    """A metric for a result line: 4 significant digits (the files keep them all)."""
    return f"{v:.4g}" if isinstance(v, (int, float)) else str(v)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def run(args) -> int:
    # SIGTERM (a sweep cancelling its runs, a supervisor) stops the run like Ctrl-C: the controller is
    # stopped, the FMU freed and every output written, then exit status 130
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        code, fmu_loaded = execute(args)
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:  # noqa: BLE001 - one line, then the exit below
        print(f"mrs run: {type(exc).__name__}: {exc}", file=sys.stderr)
        code, fmu_loaded = (2 if isinstance(exc, (ValueError, FileNotFoundError)) else 1), not getattr(args, "in_process", False)
    finally:
        signal.signal(signal.SIGTERM, previous)
    if fmu_loaded:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code
