"""``mrs demo --out DIR``: the paper's disturbed scenario end to end through the HIL path.

Builds the plant FMU if ``build/AerialManipulator.fmu`` is missing (``mrs fmu build``), runs
``scenarios/paper_disturbed.yaml`` with the controller service as a separate process over
MAVLink 2 (lockstep), prints where the outputs are and the summary. ``--duration`` shortens the
run (the scenario's 60 s take a few minutes at the controller's current speed).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper_disturbed.yaml"
_SHOWN = ("rms_paper_position_error_m", "rms_paper_joint_error_rad", "rms_track_attitude_error_rad", "max_paper_joint_error_rad",
          "max_rotor_thrust_N", "min_rotor_thrust_N", "max_joint_torque_Nm", "theta_hat_final", "theta_true",
          "constraint_residual_max", "deadline_misses", "lost_packets", "sim_s", "wall_s", "rtf")


_NOTES = {"rms_paper_position_error_m": "  (against the paper's reference; metrics window)",
          "rms_track_attitude_error_rad": "  (the controller's attitude error)",
          "theta_hat_final": "  (the controller's estimate at the end)",
          "theta_true": "  (the plant's true value)"}


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("demo", help="run paper_disturbed.yaml through the HIL path",
                              description="Build the FMU if needed, then run scenarios/paper_disturbed.yaml with the "
                                          "plant FMU and the controller service as a separate process.")
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder (default runs/demo)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds (default: the scenario's)")
    p.add_argument("--scenario", type=Path, default=SCENARIO, help=argparse.SUPPRESS)
    return p


def _format(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_format(x) for x in v) + "]"
    return str(v)


def execute(args) -> tuple[int, bool]:
    from cosim.runner import run_scenario
    from cosim.run_cli import _progress_bar
    from scenarios.schema import load_scenario

    scn = load_scenario(args.scenario)
    fmu = scn.fmu_path()                     # the project's build/, whatever the working directory
    if not fmu.is_file():
        from fmu_plant.build import build_fmu

        print(f"mrs demo: building the plant FMU {fmu} (mrs fmu build; a few seconds) ...", flush=True)
        build_fmu(fmu)
    duration = scn.duration_s if args.duration is None else args.duration
    print(f"mrs demo: running {scn.name} for {duration:g} s of simulated time: the plant FMU here, the controller "
          f"service as a separate process over MAVLink 2 (lockstep) ...", flush=True)
    bar, update = _progress_bar(sys.stderr.isatty())
    try:
        outcome = run_scenario(args.scenario, args.out, duration_s=args.duration, progress=update)
    finally:
        if bar is not None:
            bar.close()
    s = outcome.summary
    print(f"mrs demo: {s.get('scenario')} through the HIL path ({s.get('mode')}, controller as a separate process "
          f"at {s.get('controller_address')})")
    print(f"outputs in {outcome.out_dir}/: " + ", ".join(sorted(p.name for p in outcome.files)))
    for key in _SHOWN:
        print(f"  {key:30s} {_format(s.get(key))}{_NOTES.get(key, '')}")
    for w in s.get("warnings") or []:
        print(f"mrs demo: warning: {w}", file=sys.stderr)
    if outcome.exit_code:
        print(f"mrs demo: run ended with status {outcome.exit_code}: {outcome.reason}", file=sys.stderr)
    return outcome.exit_code, outcome.fmu_loaded


def run(args) -> int:
    try:
        code, fmu_loaded = execute(args)
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:  # noqa: BLE001 - one line, then the exit below
        print(f"mrs demo: {type(exc).__name__}: {exc}", file=sys.stderr)
        code, fmu_loaded = (2 if isinstance(exc, (ValueError, FileNotFoundError)) else 1), not getattr(args, "in_process", False)
    if fmu_loaded:   # pythonfmu's exit hook: everything is written; do not let it decide the status
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code
