"""`mrs inspect` on a long tlog: wall time and peak memory of the streamed report.

    python benchmarks/inspect_speed.py [--duration 600] [--repeat 3] [--no-reference] [--keep FILE]

Writes a synthetic lockstep tlog of ``--duration`` simulated seconds at 200 Hz, as a HIL run logs
it (per step: PLANT_STATE_A + PLANT_STATE_B sent, ACTUATOR_COMMAND + CONTROLLER_TELEMETRY
received, 4 us to 340 us apart; ATTITUDE_QUATERNION + LOCAL_POSITION_NED sent every 4th step;
HEARTBEAT at 1 Hz each way; real payloads from the codec), then
runs ``python -m inspection.inspect LOG`` in a fresh process ``--repeat`` times and reports the
median wall time, the median CPU time (user + system of the child: on a machine shared with other
work the wall time measures the load, the CPU time what the report costs) and the peak resident
memory (``ru_maxrss`` of the child). The reference,
measured in the same run once (unless ``--no-reference``): the same report from every record
decoded by pymavlink and kept in memory (``analyze(path, list(read_messages(path)))``, what
`mrs inspect` did before it streamed). Issue 12 asks for <= 5 s and <= 300 MB on a 600 s log.

Last line: ``inspect_600s_cpu: N s``.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_REFERENCE = """
import resource, sys, time
from interfaces import tlog
from inspection import inspect as mi
t0 = time.perf_counter()
r = mi.analyze(sys.argv[1], list(tlog.read_messages(sys.argv[1])))
print(time.perf_counter() - t0, r.records)
"""


def write_log(path: Path, duration_s: float, rate_hz: float = 200.0) -> int:
    """The synthetic lockstep log; returns the number of records."""
    import numpy as np

    from interfaces import codec, contract, link, tlog

    n = int(round(duration_s * rate_hz))
    plant = link.MavlinkLink(link.LinkOptions(system_id=1, component_id=1))
    ctrl = link.MavlinkLink(link.LinkOptions(system_id=1, component_id=191))
    x = np.array(contract.X0_DEFAULT)
    u = np.array([2.0, 2.1, 2.2, 2.3, 0.01, -0.02, 0.03])
    th = np.zeros(4)
    e3 = np.full(3, 1e-3)
    t_us = 1_700_000_000_000_000
    period_us = int(round(1e6 / rate_hz))
    rx, tx = tlog.link_direction_id(0, "rx"), tlog.link_direction_id(0, "tx")
    records = []
    count = 0
    with tlog.TlogWriter(path) as w:
        for k in range(n):
            t = k / rate_hz
            x[0] = 0.01 * np.sin(t)
            base = t_us + k * period_us
            for i, m in enumerate(codec.encode_state(t, k, x)):
                records.append((plant.pack(m), tx, base + 4 * i))
            records.append((ctrl.pack(codec.encode_command(t, k, u, cycle_time_us=80.0)), rx, base + 300))
            records.append((ctrl.pack(codec.encode_telemetry_values(t, k, e3, e3, e3, th, 1.0, 0.1, 0)), rx, base + 340))
            if k % 4 == 0:    # the orchestrator's pose for ground stations (OrchestratorOptions.pose_every)
                for i, m in enumerate(codec.encode_pose(t, x)):
                    records.append((plant.pack(m), tx, base + 380 + 4 * i))
            if k % int(rate_hz) == 0:
                records.append((plant.pack(codec.encode_heartbeat(2, armed=True)), tx, base + 400))
                records.append((ctrl.pack(codec.encode_heartbeat(18, armed=True)), rx, base + 420))
            if len(records) > 20000:
                count += len(records)
                w.write_records(records)
                records.clear()
        count += len(records)
        w.write_records(records)
    plant.close()
    ctrl.close()
    return count


def timed(argv: list[str]) -> tuple[float, float, float, str]:
    """(wall s, CPU s (user + system), peak RSS MB of the child, stdout) of one child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(argv)}: exit {p.returncode}: {p.stderr.strip()[-500:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, after.ru_maxrss / 1024.0, p.stdout


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-reference", action="store_true")
    ap.add_argument("--keep", type=Path, default=None, help="write the log here and keep it")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="mrs-inspect-bench-") as tmp:
        path = a.keep or Path(tmp) / "long.tlog"
        t0 = time.perf_counter()
        n = write_log(path, a.duration)
        print(f"log: {a.duration:g} s at 200 Hz, {n} records, {path.stat().st_size / 1e6:.1f} MB "
              f"(written in {time.perf_counter() - t0:.1f} s)")
        walls, cpus = [], []
        peak = 0.0
        for _ in range(max(1, a.repeat)):
            wall, cpu, rss, out = timed([sys.executable, "-m", "inspection.inspect", str(path)])
            walls.append(wall)
            cpus.append(cpu)
            peak = max(peak, rss)   # RUSAGE_CHILDREN: the largest child so far
        print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        print(f"mrs inspect (streamed): wall median {statistics.median(walls):.2f} s of {len(walls)} "
              f"({', '.join(f'{w:.2f}' for w in walls)}); CPU median {statistics.median(cpus):.2f} s "
              f"({', '.join(f'{c:.2f}' for c in cpus)}); peak RSS {peak:.0f} MB")
        if not a.no_reference:
            wall, cpu, rss, out = timed([sys.executable, "-c", _REFERENCE, str(path)])
            print(f"reference (every record decoded by pymavlink, kept): wall {wall:.2f} s, CPU {cpu:.2f} s, peak RSS "
                  f"{rss:.0f} MB; streamed / reference CPU: {statistics.median(cpus) / cpu:.3f}")
    print(f"inspect_{a.duration:g}s_cpu: {statistics.median(cpus):.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
