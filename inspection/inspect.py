"""``mrs inspect LOG.tlog [--csv DIR] [--plot OUT.png|DIR] [--link ID]``: what happened on the MAVLink link.

Reads a .tlog (``interfaces/tlog.py``) and reports

* per message type: count and rate ``(count - 1) / (last - first)``, per second of *simulated*
  time (each record at the latest ``time_s`` logged up to it: 200 Hz for the state of a 200 Hz
  loop, however fast the run went) and per second of log (wall-clock) time;
* sequence gaps per (system, component): frames lost (a jump of the 8-bit ``seq``), duplicates
  (same ``seq`` twice in a row) and reorders (a backwards jump of more than half the range);
* lockstep latency: for every step, the time from its plant state being complete (the later of
  the PLANT_STATE_A and PLANT_STATE_B records of that step) to the first ACTUATOR_COMMAND echoing
  that step; p50 / p99 (numpy's linear-interpolation percentiles) and max, in microseconds of log
  time (4 us resolution: the low two timestamp bits are the record's link id); the same
  definition as ``latency_us`` in a run's ``summary.json`` (``cosim/latency.py``);
* the lockstep timeline: steps with a state, answered, missing (no command), duplicated (more than
  one command), commands for steps never seen, and holes in the state step sequence.

``--csv DIR`` writes ``<TYPE>.csv`` per message type (columns ``log_time_us``, ``log_time_s``
(relative to the first record), ``link_id``, ``src_system``, ``src_component``, ``seq``, then the
fields, arrays one column per element named from the contract where possible, e.g. ``rho1_x``)
and ``lockstep.csv`` (one row per step). ``--plot`` draws UAV position and joint angles against the
paper's reference (joints wrapped), the errors against it, rotor thrusts and joint torques with
their bounds, against simulation time (``inspection/plots.py``; matplotlib, Agg backend): into one
PNG when the argument has an image suffix, else one PNG per signal group into that folder. ``--link ID``
(repeatable) keeps only records of those 2-bit link ids (e.g. one side of a log holding both).

Run as ``python -m inspection.inspect`` (or through ``mrs``), not by file path: by path,
``scenarios/`` would come first on ``sys.path`` and this file would shadow the standard library's
``inspect``.

The lead wires this into the ``mrs`` CLI with :func:`add_parser` and :func:`run`.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

class InspectError(ValueError):
    """The log cannot be inspected (not a tlog, truncated, unreadable, empty)."""


@dataclass
class TypeStats:
    """Count of one message type; its first and last log time (us) and simulation time (s)."""

    name: str
    count: int = 0
    first_us: int = 0
    last_us: int = 0
    first_sim_s: float = float("nan")
    last_sim_s: float = float("nan")

    @property
    def sim_rate_hz(self) -> float:
        """Messages per second of *simulated* time: ``(count - 1) / (last - first)`` of the simulation
        time at each record (the record's own ``time_s``, or the latest ``time_s`` logged before it)."""
        span = self.last_sim_s - self.first_sim_s
        return (self.count - 1) / span if self.count > 1 and span > 0 else float("nan")

    @property
    def log_rate_hz(self) -> float:
        """Messages per second of log (wall-clock) time: a lockstep run goes faster than real time."""
        span = (self.last_us - self.first_us) * 1e-6
        return (self.count - 1) / span if self.count > 1 and span > 0 else float("nan")


@dataclass
class SeqStats:
    system: int
    component: int
    frames: int = 0
    lost: int = 0
    duplicates: int = 0
    reordered: int = 0
    last_seq: Optional[int] = None
    link_ids: set = field(default_factory=set)

    def push(self, seq: int) -> None:
        self.frames += 1
        if self.last_seq is not None:
            d = (seq - self.last_seq) & 0xFF
            if d == 0:
                self.duplicates += 1
            elif d > 128:
                self.reordered += 1
            else:
                self.lost += d - 1
        self.last_seq = seq


@dataclass
class LatencyStats:
    n: int
    p50_us: float
    p99_us: float
    max_us: float
    mean_us: float

    @classmethod
    def of(cls, latencies_us: np.ndarray) -> "LatencyStats":
        if latencies_us.size == 0:
            nan = float("nan")
            return cls(0, nan, nan, nan, nan)
        p50, p99 = np.percentile(latencies_us, [50, 99])
        return cls(int(latencies_us.size), float(p50), float(p99), float(latencies_us.max()), float(latencies_us.mean()))


@dataclass
class StepRow:
    """One step of the lockstep timeline (times in log microseconds; -1 when absent)."""

    step: int
    sim_time_s: float
    state_us: int
    first_command_us: int
    n_commands: int

    @property
    def latency_us(self) -> float:
        return float(self.first_command_us - self.state_us) if self.state_us >= 0 and self.first_command_us >= 0 else float("nan")


@dataclass
class LockstepStats:
    states: int  # steps with a complete state (A and B)
    answered: int
    missing: int
    duplicated: int
    extra_commands: int  # commands beyond the first of a step
    orphan_commands: int  # commands for steps without a complete state in the log
    incomplete_states: int  # steps with only one of the two halves
    state_step_holes: int  # steps absent between the first and last state step
    first_step: Optional[int]
    last_step: Optional[int]
    missing_steps: list[int]
    duplicated_steps: list[int]


@dataclass
class InspectReport:
    path: str
    records: int
    bad_frames: int
    unknown_frames: int
    first_us: int
    last_us: int
    types: dict[str, TypeStats]
    sequences: list[SeqStats]
    latency: LatencyStats
    lockstep: LockstepStats
    timeline: list[StepRow]
    warnings: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return (self.last_us - self.first_us) * 1e-6


def _load(path: str, links: Optional[set[int]] = None) -> list[tuple[Any, Any]]:
    """``(record, message)`` of every record (of the link ids ``links`` only, if given), decoded by
    pymavlink: for ``--csv`` and ``--plot``, which need every field. A torn last record is left out
    (:func:`analyze` reports it)."""
    from interfaces import tlog
    from interfaces.mavlink_dialect import DialectError

    try:
        items = [(r, m) for r, m in tlog.read_messages(path, strict=False) if links is None or r.link_id in links]
    except tlog.TlogFormatError as exc:
        raise InspectError(str(exc)) from None
    except DialectError as exc:
        raise InspectError(f"MAVLink dialect unavailable: {exc}") from None
    if not items:
        raise InspectError(f"{path}: empty log (no records" + (f" with link id in {sorted(links)})" if links else ")"))
    return items


def analyze(path: str, items: Optional[list[tuple[Any, Any]]] = None, links: Optional[set[int]] = None) -> InspectReport:
    """Read the tlog at ``path`` and compute the report (see the module docstring).

    Without ``items`` the file is streamed once (inspection/scan.py: constant memory, no pymavlink
    objects); a torn last record is ignored and named in ``report.warnings``. With ``items``
    (decoded ``(record, message)`` pairs) those are used."""
    from interfaces import tlog
    from interfaces.mavlink_dialect import DialectError

    from .scan import light_from_messages, light_records

    scanner = None
    try:
        if items is None:
            scanner = tlog.RecordScanner(path)
            report = _accumulate(path, light_records(scanner, links))
        else:
            report = _accumulate(path, light_from_messages(items))
    except tlog.TlogFormatError as exc:
        raise InspectError(str(exc)) from None
    except DialectError as exc:
        raise InspectError(f"MAVLink dialect unavailable: {exc}") from None
    if report.records == 0:
        raise InspectError(f"{path}: empty log (no records" + (f" with link id in {sorted(links)})" if links else ")"))
    if scanner is not None and scanner.torn:
        report.warnings.append(scanner.torn)
    return report


def _accumulate(path: str, light) -> InspectReport:
    """The report from :data:`inspection.scan.Light` tuples, in one pass (plain lists in the loop,
    the report's dataclasses built at the end: ~0.5 M records of a 600 s log)."""
    per_type: dict[str, list] = {}      # type -> [count, first_us, last_us, first_sim_s, last_sim_s]
    per_seq: dict[tuple, list] = {}     # (system, component) -> [frames, lost, dup, reordered, last seq, link ids]
    n = bad = unknown = 0
    t_min = t_max = None
    # step -> [t_A, t_B, sim time]; step -> list of command times
    halves: dict[int, list] = {}
    commands: dict[int, list[int]] = defaultdict(list)
    nan = float("nan")
    sim = nan   # the simulation time of the latest record that carries one (for rates per simulated second)
    for t_us, link_id, mtype, sysid, comp, seq, step, time_s in light:
        n += 1
        if t_min is None or t_us < t_min:
            t_min = t_us
        if t_max is None or t_us > t_max:
            t_max = t_us
        if mtype == "BAD_DATA":
            bad += 1
            continue
        if time_s is not None and math.isfinite(time_s) and not time_s < sim:   # NaN sim: the first one
            sim = time_s
        ts = per_type.get(mtype)
        if ts is None:
            ts = per_type[mtype] = [0, t_us, t_us, nan, nan]
        ts[0] += 1
        if t_us < ts[1]:
            ts[1] = t_us
        elif t_us > ts[2]:
            ts[2] = t_us
        if sim == sim:                 # not NaN
            if ts[3] != ts[3]:
                ts[3] = sim
            ts[4] = sim
        if seq is None or mtype[0] == "U" and mtype.startswith("UNKNOWN"):
            unknown += 1  # its header is not decoded by pymavlink: no sequence stats
            continue
        sq = per_seq.get((sysid, comp))
        if sq is None:
            sq = per_seq[(sysid, comp)] = [0, 0, 0, 0, None, set()]
        sq[0] += 1
        if sq[4] is not None:          # SeqStats.push, inline
            d = (seq - sq[4]) & 0xFF
            if d == 1:
                pass
            elif d == 0:
                sq[2] += 1
            elif d > 128:
                sq[3] += 1
            else:
                sq[1] += d - 1
        sq[4] = seq
        if link_id not in sq[5]:
            sq[5].add(link_id)
        if step is None:
            continue
        if mtype == "ACTUATOR_COMMAND":
            commands[step].append(t_us)
        else:
            h = halves.setdefault(step, [-1, -1, time_s])
            slot = 0 if mtype == "PLANT_STATE_A" else 1
            if h[slot] < 0:
                h[slot] = t_us
    types = {k: TypeStats(k, *v) for k, v in per_type.items()}
    seqs = [SeqStats(k[0], k[1], v[0], v[1], v[2], v[3], v[4], v[5]) for k, v in per_seq.items()]
    timeline, lock, lat = _lockstep(halves, commands)
    return InspectReport(path, n, bad, unknown, t_min or 0, t_max or 0, types,
                         sorted(seqs, key=lambda s: (s.system, s.component)), LatencyStats.of(lat), lock, timeline)


def _lockstep(halves: dict, commands: dict) -> tuple[list, "LockstepStats", np.ndarray]:
    """Timeline rows, lockstep counts and state -> command latencies of the steps seen."""
    timeline: list[StepRow] = []
    complete = {s: h for s, h in halves.items() if h[0] >= 0 and h[1] >= 0}
    for s in sorted(set(complete) | set(commands)):
        h = complete.get(s)
        cmd = sorted(commands.get(s, []))
        timeline.append(StepRow(s, h[2] if h else float("nan"), max(h[0], h[1]) if h else -1,
                                cmd[0] if cmd else -1, len(cmd)))
    with_state = [r for r in timeline if r.state_us >= 0]
    lat = np.array([r.latency_us for r in with_state if r.n_commands > 0], dtype=float)
    steps = sorted(complete)
    holes = (steps[-1] - steps[0] + 1 - len(steps)) if steps else 0
    lock = LockstepStats(
        states=len(with_state),
        answered=sum(1 for r in with_state if r.n_commands > 0),
        missing=sum(1 for r in with_state if r.n_commands == 0),
        duplicated=sum(1 for r in with_state if r.n_commands > 1),
        extra_commands=sum(r.n_commands - 1 for r in with_state if r.n_commands > 1),
        orphan_commands=sum(r.n_commands for r in timeline if r.state_us < 0),
        incomplete_states=len(halves) - len(complete),
        state_step_holes=holes,
        first_step=steps[0] if steps else None,
        last_step=steps[-1] if steps else None,
        missing_steps=[r.step for r in with_state if r.n_commands == 0],
        duplicated_steps=[r.step for r in with_state if r.n_commands > 1],
    )
    return timeline, lock, lat


def _fmt(v: float, spec: str = ".1f") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _steps(lst: list[int], limit: int = 10) -> str:
    s = ", ".join(map(str, lst[:limit]))
    return s + (f", ... ({len(lst)} in all)" if len(lst) > limit else "")


def format_report(r: InspectReport) -> str:
    """The report as text (what ``mrs inspect`` prints)."""
    out = [f"{r.path}: {r.records} records over {r.duration_s:.3f} s"
           + (f", {r.bad_frames} bad frames" if r.bad_frames else "")
           + (f", {r.unknown_frames} of unknown types" if r.unknown_frames else "")]
    out.append("")
    out.append(f"{'message':<28}{'count':>8}{'Hz (sim)':>11}{'Hz (log)':>11}   "
               "(per second of simulated time; of log time)")
    for t in sorted(r.types.values(), key=lambda t: t.name):
        out.append(f"{t.name:<28}{t.count:>8}{_fmt(t.sim_rate_hz):>11}{_fmt(t.log_rate_hz):>11}")
    out.append("")
    out.append(f"{'sequence (sys, comp)':<28}{'frames':>8}{'lost':>8}{'dup':>6}{'reord':>7}  links")
    for s in r.sequences:
        out.append(f"{f'({s.system}, {s.component})':<28}{s.frames:>8}{s.lost:>8}{s.duplicates:>6}{s.reordered:>7}  "
                   + ",".join(map(str, sorted(s.link_ids))))
    out.append("")
    lk, la = r.lockstep, r.latency
    if lk.states or lk.orphan_commands:
        out.append(f"lockstep: steps {lk.first_step}..{lk.last_step}: {lk.states} states, {lk.answered} answered, "
                   f"{lk.missing} missing, {lk.duplicated} duplicated ({lk.extra_commands} extra commands), "
                   f"{lk.orphan_commands} orphan commands, {lk.incomplete_states} incomplete states, "
                   f"{lk.state_step_holes} step holes")
        if lk.missing_steps:
            out.append(f"  missing steps: {_steps(lk.missing_steps)}")
        if lk.duplicated_steps:
            out.append(f"  duplicated steps: {_steps(lk.duplicated_steps)}")
        out.append(f"latency state -> command (us): n={la.n} p50={_fmt(la.p50_us)} p99={_fmt(la.p99_us)} "
                   f"max={_fmt(la.max_us)} mean={_fmt(la.mean_us)}")
    else:
        out.append("lockstep: no PLANT_STATE / ACTUATOR_COMMAND messages")
    return "\n".join(out)


# --- CSV ----------------------------------------------------------------------------------------
def _columns(msg: Any) -> tuple[list[str], list[tuple[str, int]]]:
    """Header names and (field, length) for a message type (length 0: scalar)."""
    from interfaces.codec import element_names

    names: list[str] = []
    spec: list[tuple[str, int]] = []
    for f in msg.get_fieldnames():
        v = getattr(msg, f)
        if isinstance(v, (list, tuple)):
            names.extend(element_names(msg.get_type(), f, len(v)))
            spec.append((f, len(v)))
        else:
            names.append(f)
            spec.append((f, 0))
    return names, spec


def _cell(v: Any) -> Any:
    if isinstance(v, (bytes, bytearray)):
        return v.decode("ascii", "replace")
    if isinstance(v, float):
        return repr(v)  # shortest exact round trip of a double
    return v


def write_csv(items: list[tuple[Any, Any]], r: InspectReport, directory: Path) -> list[Path]:
    """One ``<TYPE>.csv`` per message type plus ``lockstep.csv``; returns the files written."""
    directory.mkdir(parents=True, exist_ok=True)
    t0 = r.first_us
    by_type: dict[str, list[tuple[Any, Any]]] = defaultdict(list)
    for rec, msg in items:
        t = msg.get_type()
        if t != "BAD_DATA" and not t.startswith("UNKNOWN"):
            by_type[t].append((rec, msg))
    written = []
    for t, rows in sorted(by_type.items()):
        names, spec = _columns(rows[0][1])
        path = directory / f"{t}.csv"
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["log_time_us", "log_time_s", "link_id", "src_system", "src_component", "seq", *names])
            for rec, msg in rows:
                h = msg.get_header()
                cells: list[Any] = [rec.t_usec, repr((rec.t_usec - t0) * 1e-6), rec.link_id, h.srcSystem, h.srcComponent, h.seq]
                for f, n in spec:
                    v = getattr(msg, f)
                    if n:
                        cells.extend(_cell(e) for e in v)
                    else:
                        cells.append(_cell(v))
                w.writerow(cells)
        written.append(path)
    path = directory / "lockstep.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["step", "sim_time_s", "state_log_time_us", "command_log_time_us", "n_commands", "latency_us"])
        for row in r.timeline:
            w.writerow([row.step, repr(row.sim_time_s), row.state_us, row.first_command_us, row.n_commands,
                        "" if math.isnan(row.latency_us) else repr(row.latency_us)])
    written.append(path)
    return written


# --- plots --------------------------------------------------------------------------------------
def plot(items: list[tuple[Any, Any]], out: Path, log: Optional[Path] = None) -> list[Path]:
    """Draw the log's signals into ``out`` (``inspection/plots.py``: one image, or one PNG per group
    in folder ``out``); ``log`` locates the run's ``controller_params.json`` (the reference)."""
    from inspection.plots import plot as _plot

    try:
        return _plot(items, Path(out), Path(log) if log is not None else Path(out))
    except ValueError as exc:
        raise InspectError(str(exc)) from None


# --- CLI ----------------------------------------------------------------------------------------
def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``inspect`` on an ``argparse`` subparsers object; the parser's ``func`` is :func:`run`."""
    p = subparsers.add_parser("inspect", help="summarise a MAVLink .tlog (rates, gaps, lockstep latency)",
                              description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_arguments(p)
    p.set_defaults(func=run)
    return p


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG.tlog", help="telemetry log written by interfaces.tlog.TlogWriter")
    p.add_argument("--csv", metavar="DIR", default=None, help="write one CSV per message type (and lockstep.csv) into DIR")
    p.add_argument("--plot", metavar="OUT.png|DIR", default=None,
                   help="plot positions, joint angles and commands into one image, or one PNG per group into DIR")
    p.add_argument("--link", metavar="ID", type=int, action="append", choices=range(4), default=None,
                   help="only records with this 2-bit link id (0..3; repeatable), e.g. one side of a log holding both")


def run(args: argparse.Namespace) -> int:
    """Run ``mrs inspect``; prints the report, returns 0, or prints one error line and returns 2."""
    try:
        links = set(args.link) if getattr(args, "link", None) else None
        report = analyze(args.log, links=links)
        for w in report.warnings:
            print(f"mrs inspect: warning: {w}", file=sys.stderr)
        print(format_report(report))
        items = _load(args.log, links) if (args.csv or args.plot) else None
        if args.csv:
            files = write_csv(items, report, Path(args.csv))
            print(f"wrote {len(files)} CSV files to {args.csv}")
        if args.plot:
            files = plot(items, Path(args.plot), Path(args.log))
            print("wrote " + ", ".join(map(str, files)))
    except InspectError as exc:
        print(f"mrs inspect: error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(f"mrs inspect: error: {exc} (matplotlib is needed for --plot)", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"mrs inspect: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # backstop: a CLI prints one line, never a traceback
        print(f"mrs inspect: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return 0


def main(argv: Optional[list[str]] = None) -> int:
    """``python -m inspection.inspect LOG.tlog ...`` (the same as ``mrs inspect``)."""
    p = argparse.ArgumentParser(prog="mrs inspect", description=__doc__.split("\n\n")[0])
    _add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
