"""What signing the HIL link costs: lockstep real-time factor with ``link.signing`` on and off.

    python benchmarks/signing_cost.py [--duration 10] [--repeat 3] [--fmu FMU]
                                      [--scenario scenarios/paper_nominal.yaml]

Alternates HIL runs of the scenario (lockstep, tlog written, spawned controller) with the default
``link.signing: on`` (a per-run key, every frame signed and verified on both sides) and with
``link.signing: off``, ``--repeat`` times each, and reports the median real-time factor
(simulated / wall time of the stepping loop, start-up excluded) of each and their ratio. The runs
alternate so that a change in machine load affects both. Also checks that the two give the same
timeseries.csv (signing changes no number). First, the per-datagram cost alone, which machine
load disturbs less: one PLANT_STATE A+B datagram framed, sent over loopback, received and decoded
(and signed / verified), min over 5 batches of 2000, signed and unsigned links in one process.
Last line: ``signing_rtf_ratio: N x`` (on / off).
The process ends with ``os._exit`` after flushing (pythonfmu's exit hook, toolchain notes).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def datagram_cost_us(signed: bool, n: int = 2000, batches: int = 5) -> float:
    """Min over ``batches`` of the mean wall time (us) to frame, send, receive and decode one
    PLANT_STATE A+B datagram on loopback."""
    import time

    import numpy as np

    from interfaces import codec, contract, link

    key = bytes(range(32)) if signed else None
    rx = link.MavlinkLink(link.LinkOptions(signing_key=key))
    tx = link.MavlinkLink(link.LinkOptions(peer=rx.address, signing_key=key))
    x = np.array(contract.X0_DEFAULT)
    best = float("inf")
    try:
        for _ in range(batches):
            t0 = time.perf_counter()
            for k in range(n):
                tx.send_many(codec.encode_state(k * 0.005, k, x))
                a, b = rx.recv(1.0), rx.recv(1.0)
                assert a is not None and b is not None
            best = min(best, (time.perf_counter() - t0) / n * 1e6)
    finally:
        tx.close()
        rx.close()
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_nominal.yaml")
    ap.add_argument("--fmu", type=Path, default=ROOT / "build" / "AerialManipulator.fmu")
    a = ap.parse_args()
    from cosim.runner import run_scenario

    if not a.fmu.exists():
        print(f"signing_cost: {a.fmu} not found (make fmu, or --fmu FILE)", file=sys.stderr)
        return 2
    plain, signed = datagram_cost_us(False), datagram_cost_us(True)
    print(f"one state datagram (A+B) framed, sent, received, decoded: unsigned {plain:.1f} us, signed {signed:.1f} us "
          f"(+{signed - plain:.1f} us; min of 5 batches of 2000)", flush=True)
    rtf: dict = {"on": [], "off": []}
    csv: dict = {}
    with tempfile.TemporaryDirectory(prefix="mrs-signing-bench-") as tmp:
        for i in range(max(1, a.repeat)):
            for mode in ("on", "off"):
                out = Path(tmp) / f"{mode}{i}"
                o = run_scenario(a.scenario, out, duration_s=a.duration, overrides={
                    "plant.fmu": str(a.fmu), "output.plots": False, "link.signing": mode, "timing.timeout_s": 5.0})
                if o.exit_code != 0:
                    print(f"run {mode} {i}: exit {o.exit_code}: {o.reason}", file=sys.stderr)
                    return 1
                rtf[mode].append(o.summary["rtf"])
                csv.setdefault(mode, (out / "timeseries.csv").read_bytes())
                print(f"signing {mode:3s} run {i}: rtf {o.summary['rtf']:.2f} x, "
                      f"unsigned frames rejected {o.summary['link_counters'].get('unsigned', 0)}", flush=True)
    same = csv["on"] == csv["off"]
    on, off = statistics.median(rtf["on"]), statistics.median(rtf["off"])
    print(f"{a.scenario.name}, {a.duration:g} s lockstep: median rtf signing on {on:.2f} x, off {off:.2f} x "
          f"({a.repeat} runs each, alternating); timeseries identical: {same}")
    print(f"signing_rtf_ratio: {on / off:.3f} x")
    sys.stdout.flush()
    return 0 if same else 1


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
