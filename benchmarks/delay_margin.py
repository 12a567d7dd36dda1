"""Delay and loss margins per law over HIL (issue 13, item 3; docs/controller.md).

    python benchmarks/delay_margin.py [--duration 60] [--laws rd2 adaptive_pid pd]
                                      [--delays 0 1 2 3 4] [--losses 0 5 10 15 20 25 30]
                                      [--compensation auto off] [--extras] [--short]
                                      [--scenario scenarios/paper_disturbed.yaml] [--out DIR]

Runs the scenario through the HIL path (``run_scenario``, as ``mrs run`` does: plant FMU in
lockstep, the controller service as a subprocess, MAVLink over UDP) once per law and
``link.delay_periods`` (one value each way, loss 0) and once per law and ``link.loss`` in percent
(both directions, delay 0), with ``controller.delay_compensation`` each of ``--compensation``
for the delays of the ``--off-laws`` (loss alone leaves the measured delay at 0, so both settings fly the
same; delay 0, loss 0 is one run per law).

A run is **bounded** when it exits 0 (no FMU failure, no lost controller), and over the scenario's
metrics window (t >= duration / 2) the joint-error RMS is below 0.5 rad and the position-error RMS
below 0.2 m. Per law it prints each run (exit code, joint and position RMS, peak joint torque) and
the largest delay and loss that are bounded with every smaller value bounded too (the margin; a
sweep stops at its first unbounded run unless ``--all``);
``--extras`` adds rd2 with ``link.jitter_s = 0.005`` and with delay 1 plus jitter or 10 % loss (the
later ``--compensation`` values: jitter only).

``--short`` (development): rd2 only, 10 s, delays 0 1, losses 0 10. The LAST line is
``rd2_delay_margin_periods: N periods`` (with the first ``--compensation``).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

JOINT_BOUND_RAD = 0.5
POSITION_BOUND_M = 0.2


BOUNDS = {"joint": JOINT_BOUND_RAD, "position": POSITION_BOUND_M}


def bounded(s: dict, exit_code: int) -> bool:
    """The definition above, on a run's summary (``BOUNDS``: the absolute bounds, or with
    ``--relative`` 1.5 times the law's own run without delay and loss)."""
    j, p = s.get("rms_paper_joint_error_rad"), s.get("rms_paper_position_error_m")
    return exit_code == 0 and j is not None and p is not None and j < BOUNDS["joint"] and p < BOUNDS["position"]


def law_overrides(law: str) -> dict:
    """adaptive_pid is RD2 with c_w = 0 (the schema asks for it explicitly)."""
    return {"controller.law": law, **({"controller.c_w": 0.0} if law == "adaptive_pid" else {})}


def run_one(scenario: Path, out: Path, duration: float, fmu: Path, over: dict):
    from cosim.runner import run_scenario

    o = {"output.plots": False, "timing.mode": "lockstep", "plant.fmu": str(fmu), **over}
    r = run_scenario(scenario, out, duration_s=duration, overrides=o)
    s = r.summary
    ok = bounded(s, r.exit_code)
    print(f"  {' '.join(f'{k.split(chr(46))[-1]}={v}' for k, v in over.items()):60s} exit {r.exit_code} "
          f"joint {s.get('rms_paper_joint_error_rad', float('nan')):.4f} rad pos {s.get('rms_paper_position_error_m', float('nan')):.4f} m "
          f"max|tau| {s.get('max_joint_torque_Nm', float('nan')):.2f} N m sim {s.get('sim_s', 0):.1f} s "
          f"rtf {s.get('rtf', float('nan')):.2f} cycle p50 {s.get('controller_cycle_time_us', {}).get('p50', float('nan')):.0f} us "
          f"-> {'bounded' if ok else 'NOT bounded'}", flush=True)
    return ok, s


def sweep(values, run, stop: bool) -> list:
    """run(v) for each value in order; with ``stop`` the sweep ends at the first unbounded run
    (the margin below needs no more)."""
    oks = []
    for v in values:
        oks.append(run(v))
        if stop and not oks[-1]:
            break
    return oks


def margin(values, oks) -> float:
    """The largest value with it and every smaller one bounded (nan if the first is not)."""
    best = float("nan")
    for v, ok in zip(values, oks):
        if not ok:
            break
        best = v
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_disturbed.yaml")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--laws", nargs="+", default=["rd2", "adaptive_pid", "pd"])
    ap.add_argument("--delays", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--losses", type=float, nargs="+", default=[0, 5, 10, 15, 20, 25, 30], help="percent")
    ap.add_argument("--compensation", nargs="+", default=["auto", "off"], choices=["auto", "off"])
    ap.add_argument("--off-laws", nargs="*", default=["rd2"],
                    help="laws whose delays are also run with the later --compensation values (default rd2)")
    ap.add_argument("--extras", action="store_true", help="rd2 with jitter, delay + jitter, delay + loss")
    ap.add_argument("--relative", action="store_true",
                    help="bounded: exit 0 and errors below 1.5 x the law's own run without delay and loss")
    ap.add_argument("--extras-only", action="store_true", help="only the extras (no sweeps; to run them in parallel)")
    ap.add_argument("--short", action="store_true", help="rd2, 10 s, delays 0 1, losses 0 10")
    ap.add_argument("--out", type=Path, default=None, help="keep the runs here (default: a temporary folder)")
    ap.add_argument("--all", action="store_true", help="run every value (default: a sweep stops at its first unbounded run)")
    a = ap.parse_args(argv)
    if a.short:
        a.laws, a.duration, a.delays, a.losses = ["rd2"], 10.0, [0, 1], [0, 10]
    out = a.out or Path(tempfile.mkdtemp(prefix="mrs-delay-margin-"))
    fmu = ROOT / "build" / "AerialManipulator.fmu"
    if not fmu.is_file():
        from fmu_plant.build import build_fmu

        fmu = build_fmu(out / "AerialManipulator.fmu", smoke=False).path
    print(f"{a.scenario.name}, {a.duration:g} s, HIL lockstep; bounded: exit 0, joint RMS < {JOINT_BOUND_RAD} rad, "
          f"position RMS < {POSITION_BOUND_M} m over t >= {a.duration / 2:g} s", flush=True)
    result = {}
    if a.extras_only:
        a.laws, a.extras = [], True
    for law in a.laws:
        # delay 0, loss 0: one run for both sweeps and both compensation settings (no delay, no prediction)
        print(f"{law}: no delay, no loss", flush=True)
        BOUNDS.update(joint=JOINT_BOUND_RAD, position=POSITION_BOUND_M)
        base, bs = run_one(a.scenario, out / f"{law}_base", a.duration, fmu, law_overrides(law))
        if a.relative and bs.get("rms_paper_joint_error_rad") is not None:
            BOUNDS.update(joint=1.5 * bs["rms_paper_joint_error_rad"], position=1.5 * bs["rms_paper_position_error_m"])
            base = bool(bs.get("exit_code", 1) == 0)
            print(f"  relative bounds: joint < {BOUNDS['joint']:.4f} rad, position < {BOUNDS['position']:.4f} m", flush=True)
        for comp in a.compensation if law in a.off_laws else a.compensation[:1]:
            print(f"{law}, delay_compensation {comp}: link.delay_periods", flush=True)
            oks = [base] + sweep([d for d in a.delays if d > 0], lambda d: run_one(
                a.scenario, out / f"{law}_{comp}_d{d}", a.duration, fmu,
                {**law_overrides(law), "controller.delay_compensation": comp, "link.delay_periods": d})[0],
                not a.all) if base or a.all else [base]
            result[(law, comp, "delay")] = margin([0] + [d for d in a.delays if d > 0], oks)
        print(f"{law}: link.loss (both directions)", flush=True)
        oks = [base] + sweep([p for p in a.losses if p > 0], lambda p: run_one(
            a.scenario, out / f"{law}_loss{p:g}", a.duration, fmu, {**law_overrides(law), "link.loss": p / 100.0})[0],
            not a.all) if base or a.all else [base]
        result[(law, "loss")] = margin([0] + [p for p in a.losses if p > 0], oks)
    if a.extras:
        print("rd2 extras", flush=True)
        for comp in a.compensation:
            for over in ({"link.jitter_s": 0.005}, {"link.delay_periods": 1, "link.jitter_s": 0.005},
                         {"link.delay_periods": 1, "link.loss": 0.1})[: 3 if comp == a.compensation[0] else 1]:
                run_one(a.scenario, out / f"extra_{comp}_{len(over)}_{sorted(over)[-1]}", a.duration, fmu,
                        {"controller.delay_compensation": comp, **over})
    print("margins (largest value bounded with every smaller one; nan: not even the first):")
    for law in a.laws:
        parts = [f"delay {result[(law, c, 'delay')]:g} periods each way (compensation {c})" for c in a.compensation
                 if (law, c, "delay") in result]
        print(f"  {law}: " + ", ".join(parts) + f", loss {result[(law, 'loss')]:g} %")
    if not a.laws:
        return 0
    law0 = "rd2" if "rd2" in a.laws else a.laws[0]
    print(f"{law0}_delay_margin_periods: {result[(law0, a.compensation[0], 'delay')]:g} periods", flush=True)
    return 0


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    os._exit(code)   # pythonfmu's exit hook (toolchain notes)
