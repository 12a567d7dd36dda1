"""Sweep scaling: six 20 s in-process runs on a LocalCluster of 1 worker, then of 2 workers.

    python benchmarks/sweep_scaling.py [--runs 6] [--duration 20] [--repeats 1] [--keep DIR]

The six runs are the same configuration (``paper_nominal.yaml``, 20 s, plots on: a full run as
``mrs sweep --in-process`` makes it) differing only in ``seed``, which this scenario does not use
(no noise, no link faults): every run does the same work, so the ratio measures the sweep layer
and the machine, not the controller. Timed: from the first submission to the last result
(``SweepOutcome.runs_elapsed_s``: no cluster start-up, no final report), reported with the
cluster start-up and the total. With ``--repeats R`` the two configurations alternate R times
(1, 2, 1, 2, ...) and the medians are compared.

The machine may be shared: the load average is printed before and after each sweep and sampled
during it (mean of the 1-minute figure, and the share of CPU time spent outside this benchmark's
process tree, from /proc). A speed-up below 2x on 2 cores is expected when other work holds a core.

For each repeat the script also prints the speed-up attainable with the cores the other processes
left (min(2, cores - other) / min(1, cores - other)) and the share of it the sweep achieved.

Last line: ``sweep_speedup_2w: N x`` (the plain ratio of the medians). Exit status 1 if it is below
1.7 (the requirement).
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

REQUIRED = 1.7


def _cpu_times() -> tuple[float, float]:
    """(busy, total) jiffies of the whole machine from /proc/stat."""
    with open("/proc/stat") as f:
        vals = [float(x) for x in f.readline().split()[1:]]
    idle = vals[3] + (vals[4] if len(vals) > 4 else 0.0)
    return sum(vals) - idle, sum(vals)


def _tree_jiffies(root_pid: int) -> float:
    """utime + stime (+ children's) of root_pid and its descendants."""
    kids: dict[int, list[int]] = {}
    stats: dict[int, list[str]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                s = f.read()
        except OSError:
            continue
        fields = s[s.rfind(")") + 2:].split()
        pid = int(d)
        stats[pid] = fields
        kids.setdefault(int(fields[1]), []).append(pid)
    total = 0.0
    stack = [root_pid]
    while stack:
        p = stack.pop()
        f = stats.get(p)
        if f:
            total += sum(float(x) for x in f[11:15])  # utime stime cutime cstime
        stack += kids.get(p, [])
    return total


class LoadSampler:
    def __init__(self, every_s: float = 1.0):
        self.every = every_s
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, daemon=True)

    def _loop(self):
        while not self._stop.wait(self.every):
            self.samples.append(os.getloadavg()[0])

    def __enter__(self):
        self.busy0, self.total0 = _cpu_times()
        self.mine0 = _tree_jiffies(os.getpid())
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()
        busy1, total1 = _cpu_times()
        mine1 = _tree_jiffies(os.getpid())
        ncpu = os.cpu_count() or 1
        span = max(total1 - self.total0, 1.0)
        self.busy_frac = (busy1 - self.busy0) / span           # of all cores
        self.mine_frac = max(0.0, (mine1 - self.mine0)) / span  # our process tree (exited workers included)
        self.other_cores = max(0.0, self.busy_frac - self.mine_frac) * ncpu
        self.mean_load = statistics.mean(self.samples) if self.samples else os.getloadavg()[0]


SWEEP = """\
name: bench_scaling
base: {base}
duration_s: {duration}
grid:
  seed: {seeds}
"""


def one(sweep_path: Path, out: Path, workers: int) -> dict:
    from sweeps.sweep import run_sweep

    if out.exists():
        shutil.rmtree(out)
    la0 = os.getloadavg()
    with LoadSampler() as ls:
        res = run_sweep(sweep_path, out, workers=workers, in_process=True, report=False)
    la1 = os.getloadavg()
    bad = {k: v for k, v in res.counts.items() if k != "ok"}
    if bad:
        raise SystemExit(f"sweep_scaling: runs did not succeed with {workers} worker(s): {bad}: "
                         + "; ".join(f"{n}: {s.get('reason')}" for n, s in res.statuses.items() if s.get("status") != "ok"))
    per_run = [s["wall_s"] for s in res.statuses.values()]
    sim = [s["summary"]["wall_s"] for s in res.statuses.values()]
    print(f"  {workers} worker(s): runs {res.runs_elapsed_s:6.1f} s (start-up {res.startup_s:4.1f} s, total "
          f"{res.elapsed_s:6.1f} s); per run {statistics.mean(per_run):.1f} s wall, of which the closed loop "
          f"{statistics.mean(sim):.1f} s; load average {la0[0]:.2f} before, {ls.mean_load:.2f} during, {la1[0]:.2f} "
          f"after; CPU busy {100 * ls.busy_frac:.0f} % of {os.cpu_count()} cores, {ls.other_cores:.2f} core(s) "
          f"used by other processes", flush=True)
    return {"runs_s": res.runs_elapsed_s, "total_s": res.elapsed_s, "other_cores": ls.other_cores,
            "load": ls.mean_load}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--keep", type=Path, default=None, help="keep the sweep outputs in this folder")
    args = ap.parse_args()
    tmp = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="mrs-sweep-scaling-"))
    tmp.mkdir(parents=True, exist_ok=True)
    sweep = tmp / "bench_scaling.yaml"
    sweep.write_text(SWEEP.format(base=ROOT / "scenarios" / "paper_nominal.yaml", duration=args.duration,
                                  seeds=list(range(1, args.runs + 1))))
    print(f"sweep_scaling: {args.runs} runs x {args.duration:g} s in-process (paper_nominal.yaml), "
          f"{os.cpu_count()} cores, load average {os.getloadavg()}", flush=True)
    res: dict[int, list[dict]] = {1: [], 2: []}
    try:
        for rep in range(args.repeats):
            for w in (1, 2):
                res[w].append(one(sweep, tmp / f"w{w}_r{rep}", w))
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    t1 = statistics.median(r["runs_s"] for r in res[1])
    t2 = statistics.median(r["runs_s"] for r in res[2])
    tot1 = statistics.median(r["total_s"] for r in res[1])
    tot2 = statistics.median(r["total_s"] for r in res[2])
    other = statistics.mean(r["other_cores"] for rr in res.values() for r in rr)
    speedup = t1 / t2
    ncpu = os.cpu_count() or 1
    for i, (a, b) in enumerate(zip(res[1], res[2])):
        # what the machine left us: 1 worker can use at most 1 core, 2 workers at most the cores others left
        attainable = min(2.0, ncpu - b["other_cores"]) / min(1.0, ncpu - a["other_cores"])
        got = a["runs_s"] / b["runs_s"]
        print(f"  repeat {i + 1}: speed-up {got:.2f} x; attainable with the cores other processes left "
              f"{attainable:.2f} x; {100 * got / attainable:.0f} % of it")
    print(f"sweep_speedup_2w_total (including cluster start-up and aggregation): {tot1 / tot2:.2f} x")
    print(f"other processes used {other:.2f} core(s) on average during the measurement "
          f"(of {os.cpu_count()}); load average now {os.getloadavg()}")
    print(f"sweep_speedup_2w: {speedup:.2f} x")
    sys.stdout.flush()
    return 0 if speedup >= REQUIRED else 1


if __name__ == "__main__":
    raise SystemExit(main())
