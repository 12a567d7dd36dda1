"""What one run records (RunRecord: the per-step arrays) and returns (RunResult)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from interfaces import contract

#: Phases of a lockstep period whose wall time the orchestrator accounts (RunResult.phase_s):
#: encode the state, send it (pack, sendto, tlog hook), write the tlog records (and the per-period
#: housekeeping), wait for the command (the controller's turnaround and the wake-up), decode
#: (parse the datagrams, handle the messages), send the extras (pose, heartbeat), record the row
#: and map the inputs, step the FMU.
PHASES = ("encode", "send", "tlog", "wait", "decode", "extras", "record", "fmu")


@dataclass
class RunRecord:
    """Per-step arrays of one run (``m`` rows filled). Rows are control periods k = 0..m-1; x is
    the state at the start of the period, the inputs those applied over it, the residual and
    rotor count after it; telemetry is the controller's report for the state of step k."""

    n: int
    n_u: int
    m: int = 0

    def __post_init__(self):
        n, nan = self.n, np.nan
        self.t = np.zeros(n)
        self.x = np.zeros((n, contract.N_X))
        self.u = np.full((n, self.n_u), nan)
        self.cmd_step = np.full(n, -1, dtype=np.int64)
        self.cmd_status = np.zeros(n, dtype=np.int64)
        self.act = np.zeros((n, len(contract.ACTUATOR_NAMES)))
        self.dist = np.zeros((n, len(contract.DISTURBANCE_NAMES)))
        self.w = np.zeros((n, len(contract.DISTURBANCE_NAMES)))
        self.tel_position = np.full((n, 3), nan)
        self.tel_joint = np.full((n, 3), nan)
        self.tel_attitude = np.full((n, 3), nan)
        self.tel_theta = np.full((n, 4), nan)
        self.tel_s_w = np.full(n, nan)
        self.tel_hg = np.full(n, nan)
        self.tel_flags = np.full(n, -1, dtype=np.int64)
        self.residual = np.full(n, nan)
        self.energy = np.full(n, nan)
        self.rotor_saturated = np.full(n, nan)
        self.lost = np.zeros(n, dtype=bool)
        self.late = np.zeros(n, dtype=bool)
        self.failsafe = np.zeros(n, dtype=bool)
        # wall-clock timing (not deterministic; kept out of timeseries.csv)
        self.period_start_err_us = np.full(n, nan)
        self.latency_us = np.full(n, nan)
        self.cycle_time_us = np.full(n, nan)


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
