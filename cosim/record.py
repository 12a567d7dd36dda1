"""What one run records (RunRecord: the per-step arrays) and returns (RunResult)."""
from __future__ import annotations

import math
import mmap
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from interfaces import contract

#: Phases of a lockstep period whose wall time the orchestrator accounts (RunResult.phase_s), in
#: loop order: encode the state, send it (pack, sendto, tlog hook); then, while the controller
#: computes, the command-free part of the row (``record``: t, x, disturbance; also the FMU's
#: outputs after its step), the extras (pose, heartbeat), the tlog records and the per-period
#: housekeeping (``tlog``); wait for the command (the controller's turnaround and the wake-up);
#: decode (parse the datagrams, handle the messages: the telemetry waiting before the wait and the
#: command); map the command onto the inputs and record it (``inputs``); step the FMU.
PHASES = ("encode", "send", "record", "extras", "tlog", "wait", "decode", "inputs", "fmu")


#: The per-step fields of a RunRecord: (name, dtype, columns (None: one), fill value). ``n_u`` stands
#: for the command's length (7 or 9). 8-byte fields first, then the flags (one byte each).
_FIELDS = (
    ("t", "f8", None, 0.0), ("x", "f8", contract.N_X, 0.0), ("u", "f8", "n_u", math.nan),
    ("cmd_step", "i8", None, -1), ("cmd_status", "i8", None, 0),
    ("act", "f8", len(contract.ACTUATOR_NAMES), 0.0), ("dist", "f8", len(contract.DISTURBANCE_NAMES), 0.0),
    ("w", "f8", len(contract.DISTURBANCE_NAMES), 0.0),
    ("tel_position", "f8", 3, math.nan), ("tel_joint", "f8", 3, math.nan), ("tel_attitude", "f8", 3, math.nan),
    ("tel_theta", "f8", 4, math.nan), ("tel_s_w", "f8", None, math.nan), ("tel_hg", "f8", None, math.nan),
    ("tel_flags", "i8", None, -1), ("residual", "f8", None, math.nan), ("energy", "f8", None, math.nan),
    ("rotor_saturated", "f8", None, math.nan),
    # wall-clock timing (not deterministic; kept out of timeseries.csv)
    ("period_start_err_us", "f8", None, math.nan), ("latency_us", "f8", None, math.nan),
    ("cycle_time_us", "f8", None, math.nan),
    ("lost", "?", None, False), ("late", "?", None, False), ("failsafe", "?", None, False),
)


@dataclass
class RunRecord:
    """Per-step arrays of one run (``m`` rows filled). Rows are control periods k = 0..m-1; x is
    the state at the start of the period, the inputs those applied over it, the residual and
    rotor count after it; telemetry is the controller's report for the state of step k.

    ``spool``: a folder; the rows then live in an unlinked scratch file there, mapped into memory
    (one row of all fields after the other), and :meth:`release` hands rows already written back
    to the page cache, so the process's resident memory stays flat in run length (the record
    streams to disk). Without it the fields are plain arrays. Either way every field is an array
    of ``n`` rows indexed by step."""

    n: int
    n_u: int
    m: int = 0
    spool: Optional[Path] = None

    def __post_init__(self):
        self._map = None
        if self.spool is None:
            for name, dt, cols, fill in _FIELDS:
                setattr(self, name, np.full(self._shape(cols), fill, dtype=dt))
            return
        self._rows = rows = _fill_spool(self._dtype(), self.n, self.spool)
        for name, *_ in _FIELDS:
            setattr(self, name, rows[name])

    def _shape(self, cols) -> tuple:
        cols = self.n_u if cols == "n_u" else cols
        return (self.n,) if cols is None else (self.n, cols)

    def _dtype(self) -> np.dtype:
        return np.dtype([(name, dt, self._shape(cols)[1:]) for name, dt, cols, _ in _FIELDS], align=True)

    def release(self, a: int, b: int) -> None:
        """Rows a..b-1 are written: drop them from this process's memory (spooled records; they stay
        in the file and come back on the next access). No-op for in-memory records."""
        rows = getattr(self, "_rows", None)
        if rows is None or b <= a:
            return
        size = rows.dtype.itemsize
        lo = -(-max(a, 0) * size // mmap.PAGESIZE) * mmap.PAGESIZE
        hi = min(b, self.n) * size // mmap.PAGESIZE * mmap.PAGESIZE
        if hi > lo:
            rows.base.madvise(mmap.MADV_DONTNEED, lo, hi - lo)


def _fill_spool(dtype: np.dtype, n: int, folder: Path) -> np.ndarray:
    """An unlinked file in ``folder`` holding ``n`` rows of ``dtype`` at their fill values (written
    through the file, not the mapping: nothing becomes resident), mapped as a structured array."""
    block = np.zeros(min(max(n, 1), 4096), dtype=dtype)
    for name, _, _, fill in _FIELDS:
        block[name] = fill
    Path(folder).mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryFile(dir=folder, prefix=".record-") as f:
        for a in range(0, n, len(block)):
            f.write(block[:min(len(block), n - a)].tobytes())
        f.flush()
        mm = mmap.mmap(f.fileno(), max(n, 1) * dtype.itemsize)   # the mapping keeps the file alive
    return np.ndarray((n,), dtype=dtype, buffer=mm)


@dataclass
class RunResult:
    """What a run produced: the record, counters, timing and how it ended."""

    record: RunRecord
    mode: str
    variant: str
    exit_code: int = 0
    reason: str = ""
    error_detail: str = ""
    counters: dict = field(default_factory=dict)
    link_counters: dict = field(default_factory=dict)
    controller_status: Optional[dict] = None
    statustexts: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    failsafe: Optional[dict] = None
    startup_s: float = 0.0
    wall_s: float = 0.0
    s_W: float = math.nan
    in_process: bool = False
    timesync_rtt_us: Optional[float] = None
    fmu_path: str = ""
    controller_address: str = ""
    #: lockstep: wall seconds per phase (PHASES, plus "other": the rest of the loop), summed over
    #: the stepping loop; not written to the outputs (benchmarks/hil_speed.py prints it per step)
    phase_s: dict = field(default_factory=dict)
