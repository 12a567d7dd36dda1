"""Two HIL runs of one scenario, compared: timeseries.csv byte for byte and telemetry.tlog frame for frame.

    python benchmarks/hil_determinism.py [--reference CHECKOUT] [--duration 20] [--fmu FMU]
                                         [--scenario scenarios/paper_disturbed.yaml]
    python benchmarks/hil_determinism.py --runs RUN_A RUN_B

Runs the scenario in lockstep (no plots) with this tree and with the code of ``--reference`` (a
checkout of the code before a change, its native libraries built: ``python setup.py build_ext
--inplace`` there), same FMU, each as ``python -m mrs.cli run`` from its own folder; without
``--reference`` this tree twice (repeatability). ``--runs`` compares two existing output folders
instead. The tlog is read with
pymavlink, one direction's stream at a time (link ids 0: the plant's frames, 1: the controller's;
how the two directions interleave in the file depends on the scheduler), each record compared as
(link id, type, source system and component, sequence number, every field) but for what the wall
clock sets: the TIMESYNC fields, ``cycle_time_us`` (the controller's measured compute time) and
the signature. The controller's HEARTBEAT goes out on its wall clock, so in its stream the
HEARTBEATs are left out and the sequence numbers are not compared (they shift after each one).

Prints the result per file and stream, then as the LAST line ``hil_determinism_differences: N
records`` (0: identical). Exit status 1 when anything differs.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def records(path: Path) -> list:
    """(link id, type, system, component, seq, fields) of every record of a tlog (see the docstring)."""
    from interfaces import mavlink_dialect, tlog

    mod = mavlink_dialect.load()
    out = []
    for rec in tlog.iter_records(path):
        mav = mod.MAVLink(None)
        mav.robust_parsing = True
        m = mav.parse_char(bytes(rec.frame))
        d = m.to_dict()
        kind = d.get("mavpackettype")
        if kind == "TIMESYNC":
            d = {"mavpackettype": kind}
        d.pop("cycle_time_us", None)
        out.append((rec.link_id, kind, m.get_srcSystem(), m.get_srcComponent(), m.get_seq(), repr(sorted(d.items()))))
    return out


def stream(recs: list, link_id: int) -> list:
    s = [r for r in recs if r[0] == link_id]
    if link_id % 2 == 1:   # the controller's stream: its wall-clock HEARTBEATs out, no sequence numbers
        s = [r[:4] + r[5:] for r in s if r[1] != "HEARTBEAT"]
    return s


def _run(tree: Path, scenario: Path, out: Path, duration: float, fmu: Path) -> None:
    import os
    import subprocess

    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, "-m", "mrs.cli", "run", str(scenario), "--out", str(out), "--duration", f"{duration:g}",
           "--quiet", "--set", "timing.mode=lockstep", "--set", "output.plots=false", "--set", f"plant.fmu={fmu}"]
    r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"hil_determinism: error: the run in {tree} failed (exit {r.returncode}): "
                         f"{(r.stderr or r.stdout).strip().splitlines()[-1:]}")


def main(argv=None) -> int:
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reference", type=Path, default=None, help="checkout of the reference code (default: this tree)")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_disturbed.yaml")
    ap.add_argument("--fmu", type=Path, default=None, help="plant FMU (default build/AerialManipulator.fmu, else built)")
    ap.add_argument("--runs", type=Path, nargs=2, default=None, metavar="RUN", help="compare two output folders")
    args = ap.parse_args(argv)
    if args.runs is None:
        tmp = Path(tempfile.mkdtemp(prefix="mrs-hil-determinism-"))
        fmu = args.fmu or ROOT / "build" / "AerialManipulator.fmu"
        if not fmu.is_file():
            from fmu_plant.build import build_fmu

            fmu = build_fmu(tmp / "AerialManipulator.fmu", smoke=False).path
        ref = (args.reference or ROOT).resolve()
        _run(ref, args.scenario.resolve(), tmp / "reference", args.duration, fmu)
        _run(ROOT, args.scenario.resolve(), tmp / "this", args.duration, fmu)
        args.run_a, args.run_b = tmp / "reference", tmp / "this"
        print(f"{args.scenario.name}, {args.duration:g} s lockstep: reference {ref}, this tree {ROOT}")
    else:
        args.run_a, args.run_b = args.runs
    differences = 0
    for run in (args.run_a, args.run_b):
        for name in ("timeseries.csv", "telemetry.tlog"):
            if not (run / name).is_file():
                print(f"hil_determinism: error: {run / name} does not exist", file=sys.stderr)
                return 2
    same = (args.run_a / "timeseries.csv").read_bytes() == (args.run_b / "timeseries.csv").read_bytes()
    print(f"timeseries.csv: {'byte-identical' if same else 'DIFFERENT'}")
    differences += 0 if same else 1
    ra, rb = records(args.run_a / "telemetry.tlog"), records(args.run_b / "telemetry.tlog")
    print(f"telemetry.tlog: {len(ra)} / {len(rb)} records")
    for lid in sorted({r[0] for r in ra + rb}):
        a, b = stream(ra, lid), stream(rb, lid)
        diff = [i for i, (x, y) in enumerate(zip(a, b)) if x != y]
        n = len(diff) + abs(len(a) - len(b))
        differences += n
        print(f"  link id {lid}: {len(a)} / {len(b)} records compared, {n} differ"
              + (f" (first at record {diff[0]} of the stream)" if diff else ""))
    print(f"hil_determinism_differences: {differences} records")
    return 0 if differences == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
