"""Run one scenario and write its outputs: ``telemetry.tlog``, ``timeseries.csv``, ``summary.json``, plots.

    outcome = run_scenario("scenarios/paper_disturbed.yaml", "runs/demo", duration_s=2.0)
    outcome.exit_code, outcome.summary["rms_paper_position_error_m"]

Two paths, one set of outputs:

* HIL (default): :class:`cosim.orchestrator.Orchestrator` -- the plant FMU through fmpy and
  the controller service as a separate process over MAVLink (writes the tlog, ``controller.log``,
  ``fmu.log``, ``timing.csv``).
* in-process (``in_process=True``): ``cosim.closed_loop.run_closed_loop`` -- the
  same plant model and controller in one process, no FMU, no socket, no tlog.

Outputs are written in a ``finally``: a run that stops early (controller lost, NaN input, plant
diverged) still leaves every file complete and readable, with the reason in ``summary.json``.
``timeseries.csv`` holds only deterministic values (two lockstep runs give identical files);
wall-clock measurements go to ``timing.csv`` and the summary.

Two error definitions, each under its own name (``timeseries.csv`` columns and ``summary.json`` keys):

* ``paper``: against the paper's reference r (Sec. 4.1; at t = 0 r_rho = (2, 0, 0) m), recomputed
  in double from the state: ``e_paper_rho1_*``, ``e_paper_delta_*``, ``rms_paper_position_error_m``,
  ``rms_paper_joint_error_rad``, ``max_paper_joint_error_rad``;
* ``track``: against the reference the controller tracks (the smooth start blends from x(t0) into r
  over ``controller.reference.blend_s``, then equals r), the controller's own telemetry
  (CONTROLLER_TELEMETRY, float32 on the wire): ``e_track_rho1_*``, ``e_track_delta_*``,
  ``e_track_att_*`` and ``rms_track_attitude_error_rad`` (the attitude reference is the
  controller's; there is no paper attitude error).

Metrics (``summary.json``): errors over the steady-state window (``metrics.steady_state_start_s``,
default the second half), RMS of the vector norm (:func:`rms_norm`). Thrust and torque extremes
are over the whole run. ``theta_hat_final`` is the controller's estimate at the end,
``theta_true`` the plant's value (``PlantParams.theta_true()``), in the units ``theta_units``.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Optional, Union

import numpy as np

from interfaces import contract

from .record_io import (THETA_NAMES, THETA_UNITS, CompactRecord, plot_rows, reduce_record, write_timeseries,
                        write_timing)

SUMMARY_KEYS = ("rms_paper_position_error_m", "rms_paper_joint_error_rad", "rms_track_attitude_error_rad", "max_paper_joint_error_rad",
                "max_rotor_thrust_N", "min_rotor_thrust_N", "max_joint_torque_Nm", "theta_hat_final", "theta_true",
                "constraint_residual_max", "deadline_misses", "lost_packets", "sim_s", "wall_s", "rtf", "s_W", "hg_max")
#: What the ambiguous-looking summary keys mean (written into summary.json as ``key_notes``).
KEY_NOTES = {
    "paper": "errors against the paper's reference r (Sec. 4.1), recomputed in double from the state",
    "track": "errors against the reference the controller tracks (smooth start from x(t0) into r over "
             "controller.reference.blend_s), the controller's telemetry",
    "theta_hat_final": "the controller's estimate at the end of the run (CONTROLLER_TELEMETRY)",
    "theta_true": "the plant's true value, PlantParams.theta_true() (not known to the controller)",
    "window": ("rms_*, max_paper_joint_error_rad and joint_torque_limited_share: t >= steady_state_start_s; "
               "thrust, torque: the whole run"),
}


@dataclass
class RunOutcome:
    """What :func:`run_scenario` did: exit code (0 ok, 1 failure, 2 bad input, 3 controller lost)."""

    exit_code: int
    reason: str
    out_dir: Path
    summary: dict = field(default_factory=dict)
    files: list = field(default_factory=list)
    fmu_loaded: bool = False


# ------------------------------------------------------------------------------------------------
# in-process path
# ------------------------------------------------------------------------------------------------
def run_in_process(scn, progress: Optional[Callable[[int, int], None]] = None):
    """The scenario through ``run_closed_loop`` (no FMU, no socket), as a RunResult."""
    from cosim.closed_loop import plant_inputs, run_closed_loop
    from controller_service.service import status_bits
    from interfaces.controller_params import params_from_scenario
    from dynamics.modules import PlantParams
    from interfaces.codec import StatusFlag
    from scenarios.disturbances import Disturbance
    from cosim.record import RunRecord, RunResult

    params = params_from_scenario(scn.controller)
    plant = PlantParams.from_dict(scn.plant.parameter_values())
    dist = Disturbance.from_scenario(scn)
    x0 = np.array(scn.plant.initial_state_vector())
    n = scn.n_steps
    h = scn.controller.period_s
    cb = (lambda t: progress(int(round(t / h)), n)) if progress else None
    t0 = time.monotonic()
    tr = run_closed_loop(params, n * h, plant, disturbance=lambda t: dist.at(t), plant_step=0.5e-3, x0=x0, progress=cb)
    wall = time.monotonic() - t0
    nu = tr.u.shape[1]
    rec = RunRecord(n, nu)
    m = len(tr.t)
    rec.m = m
    rec.t[:m], rec.x[:m], rec.u[:m] = tr.t, tr.x, tr.u
    rec.cmd_step[:m] = np.arange(m)
    for k in range(m):
        w = dist.at(tr.t[k], k)
        act, d = plant_inputs(params.variant, tr.u[k], w)
        rec.act[k], rec.dist[k], rec.w[k] = act, d, w
        rec.cmd_status[k] = int(status_bits(int(tr.flags[k]), tr.u[k], plant) | StatusFlag.ARMED)
    rec.tel_flags[:m] = rec.cmd_status[:m]
    rec.tel_position[:m], rec.tel_joint[:m], rec.tel_attitude[:m] = tr.position_error, tr.joint_error, tr.attitude_error
    rec.tel_theta[:m], rec.tel_hg[:m], rec.tel_s_w[:m] = tr.theta_hat, tr.hg, tr.s_W
    rec.residual[:m] = tr.residual
    uf = rec.act[:m, 0:4]
    rec.rotor_saturated[:m] = np.count_nonzero((uf < plant.thrust_min) | (uf > plant.thrust_max), axis=1)
    res = RunResult(rec, "in-process", params.variant, in_process=True, wall_s=wall, s_W=tr.s_W)
    res.counters = {"deadline_misses": 0, "dropped_outgoing": 0, "dropped_incoming": 0}
    if tr.failed:
        res.exit_code, res.reason = 1, f"{tr.failed}; run stopped"
    return res


# ------------------------------------------------------------------------------------------------
# metrics
# ------------------------------------------------------------------------------------------------
def paper_reference(params, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """r_rho (n, 3) and r_delta (n, 3): the paper's reference (Sec. 4.1) at the times ``t`` (n,)."""
    from controller_service.reference import PaperReference

    ref = PaperReference(tuple(params.a_A), tuple(params.omega_c))
    r_rho = np.array([ref.position(float(tk), 0)[0] for tk in t]).reshape(len(t), 3)
    r_delta = np.array([ref.joints(float(tk), 0)[0] for tk in t]).reshape(len(t), 3)
    return r_rho, r_delta


def reference_errors(params, t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Errors against the paper's reference (double), rows of ``t`` (n,) / ``x`` (n, 38):
    position rho1 - r_rho (n, 3) and joints delta - r_delta (n, 3)."""
    r_rho, r_delta = paper_reference(params, t)
    i_delta = [contract.STATE_INDEX[f"delta_{i}"] for i in (1, 2, 3)]
    return x[:, contract.state_slice("rho1")] - r_rho, x[:, i_delta] - r_delta


class BlockErrors:
    """``reference_errors(params, t, x)`` that remembers its last block of rows: the timeseries'
    ``e_paper_*`` columns and the summary ask for the same blocks in turn (``record_io.BLOCK_ROWS``
    rows; a run of up to that many rows is one block), so such a run evaluates the reference once.
    A block is the same when its ``t`` (n,) and ``x`` (n, 38) are the same bits; the answer is then
    the one a new call gives (the arrays returned are shared: read, do not modify)."""

    def __init__(self, params):
        self._params, self._key, self._value = params, None, None

    def __call__(self, t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = (np.ascontiguousarray(t, dtype=np.float64).tobytes(), np.ascontiguousarray(x, dtype=np.float64).tobytes())
        if key != self._key:
            self._key, self._value = key, reference_errors(self._params, t, x)
        return self._value


def _finite(v: Any) -> Any:
    """JSON-safe: NaN/inf -> None, numpy -> Python."""
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    if isinstance(v, np.ndarray):
        return _finite(v.tolist())
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    return v


def rms_norm(a: np.ndarray) -> float:
    """Root of the mean squared vector norm of the finite rows of ``a`` (n, k); NaN when none is."""
    ok = np.all(np.isfinite(a), axis=1)
    return float(np.sqrt(np.mean(np.sum(a[ok] ** 2, axis=1)))) if ok.any() else math.nan


def _pct(a: np.ndarray) -> dict:
    a = a[np.isfinite(a)]
    if not len(a):
        return {"n": 0}
    return {"n": int(len(a)), "p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "mean": float(a.mean())}


def _foreign_warning(link_counters: Optional[dict]) -> list[str]:
    n = int((link_counters or {}).get("foreign", 0))
    return [f"{n} frames from other senders than the controller of this run reached the orchestrator and were "
            f"dropped (link_counters.foreign); none was applied"] if n else []


def summarize(scn, res, errors: Optional[Callable] = None) -> dict:
    """The summary.json of a run (keys of SUMMARY_KEYS first, then details). ``errors(t, x)``: the
    paper-reference errors (default ``reference_errors`` with the scenario's controller)."""
    from interfaces.controller_params import params_from_scenario
    from dynamics.modules import PlantParams

    rec = res.record
    m = rec.m
    params = params_from_scenario(scn.controller)
    plant = PlantParams.from_dict(scn.plant.parameter_values())
    h = scn.controller.period_s
    r = reduce_record(rec, m, scn.steady_state_start_s, errors or BlockErrors(params))
    nan = math.nan
    s_w = res.s_W if math.isfinite(res.s_W) else r["s_w"]
    c = res.counters
    sim_s = m * h
    summary = {
        "rms_paper_position_error_m": r["rms_pe"],
        "rms_paper_joint_error_rad": r["rms_je"],
        "rms_track_attitude_error_rad": r["rms_att"],
        "max_paper_joint_error_rad": r["max_je"],
        "max_rotor_thrust_N": r["thrust_max"],
        "min_rotor_thrust_N": r["thrust_min"],
        "max_joint_torque_Nm": r["torque_max"],
        "theta_hat_final": r["theta_final"],
        "theta_true": plant.theta_true().tolist(),
        "constraint_residual_max": r["residual_max"],
        "deadline_misses": int(c.get("deadline_misses", 0)),
        "lost_packets": int(c.get("dropped_outgoing", 0) + c.get("dropped_incoming", 0)),
        "sim_s": sim_s,
        "wall_s": res.wall_s,
        "rtf": sim_s / res.wall_s if res.wall_s > 0 else nan,
        "s_W": s_w,
        "hg_max": r["hg_max"],
        # details
        "joint_torque_limited_share": r["torque_limited_share"],
        "scenario": scn.name,
        "exit_code": res.exit_code,
        "reason": res.reason,
        "path": "in-process" if res.in_process else "hil",
        "mode": res.mode,
        "variant": res.variant,
        "steps": m,
        "steps_planned": scn.n_steps,
        "rate_hz": scn.controller.rate_hz,
        "steady_state_start_s": scn.steady_state_start_s,
        "theta_names": list(THETA_NAMES),
        "theta_units": list(THETA_UNITS),
        "key_notes": dict(KEY_NOTES),
        "failsafe": res.failsafe,
        "startup_s": res.startup_s,
        "latency_us": _pct(r["latency"]),
        "controller_cycle_time_us": _pct(r["cycle"]),
        "counters": dict(c),
        "link_counters": res.link_counters,
        "controller_status": res.controller_status,
        "timesync_rtt_us": res.timesync_rtt_us,
        "fmu": res.fmu_path,
        "controller_address": res.controller_address,
        "foreign_frames": int((res.link_counters or {}).get("foreign", 0)),
        "warnings": list(res.warnings) + list(scn.warnings()) + _foreign_warning(res.link_counters),
        "statustexts": res.statustexts[-20:],
    }
    if res.mode == "realtime":
        summary["period_jitter_us"] = _pct(r["period_err"])
        summary["overruns"] = int(c.get("overruns", 0))
    return _finite(summary)


# ------------------------------------------------------------------------------------------------
# files
# ------------------------------------------------------------------------------------------------
def write_plots(out: Path, scn, res) -> list[Path]:
    """The run's PNGs (``cosim.plots``: tracking, errors, inputs, theta_hat, trajectory, disturbance)."""
    from cosim.plots import write_plots as _write

    return _write(out, scn, res)


# ------------------------------------------------------------------------------------------------
# the entry point
# ------------------------------------------------------------------------------------------------
def run_scenario(scenario: Union[str, Path], out_dir: Union[str, Path], *, duration_s: Optional[float] = None,
                 in_process: bool = False, overrides: Optional[dict] = None,
                 progress: Optional[Callable[[int, int], None]] = None, options=None,
                 force: bool = True) -> RunOutcome:
    """Load, validate and run one scenario; write every output into ``out_dir``.

    Raises ScenarioError (invalid file: nothing is written), FileNotFoundError / FmuMappingError
    (the FMU is missing or does not provide the contract: nothing is run), OutputDirError
    (``out_dir`` is not empty and ``force`` is False; ``mrs run`` passes ``--force``). The folder
    is prepared by :func:`cosim.outputs.prepare_out_dir` (earlier outputs removed, in-progress
    marker); summary.json is written last, atomically, then the marker is removed. Run-time failures are
    reported in the outcome (``exit_code``, ``reason``) with all outputs written.
    """
    from cosim.orchestrator import Orchestrator, OrchestratorOptions
    from cosim.outputs import prepare_out_dir
    from scenarios.schema import load_scenario

    over = dict(overrides or {})
    notes = []
    if duration_s is not None:
        # a shortened run whose metrics window would start after its end: use the second half
        full = load_scenario(scenario, over)
        start = full.metrics.steady_state_start_s
        if start is not None and start >= duration_s and "metrics.steady_state_start_s" not in over:
            over["metrics.steady_state_start_s"] = None
            notes.append(f"--duration {duration_s:g}: metrics.steady_state_start_s ({start:g} s) is after the end; "
                         f"the metrics window is the second half instead")
        elif start is None and duration_s != full.duration_s:
            notes.append(f"--duration {duration_s:g}: the metrics window is the second half of this run "
                         f"(t >= {0.5 * duration_s:g} s), not of the scenario's {full.duration_s:g} s "
                         f"(t >= {0.5 * full.duration_s:g} s)")
        over["duration_s"] = float(duration_s)
    scn = load_scenario(scenario, over)
    notes += _window_notes(scn)
    out = Path(out_dir)
    orch = None
    if not in_process:
        opts = options or OrchestratorOptions()
        if progress is not None and opts.progress is None:
            opts.progress = progress
        orch = Orchestrator(scn, out, opts)
        orch.prepare()                     # FMU missing / unmappable: raise before anything runs
    prepare_out_dir(out, force, scn.name)
    outcome = RunOutcome(1, "", out, fmu_loaded=orch is not None)
    res = None
    try:
        res = run_in_process(scn, progress) if in_process else orch.run()
        res.warnings[:0] = notes
        outcome.exit_code, outcome.reason = res.exit_code, res.reason
    finally:
        if res is not None:
            _write_outputs(out, scn, res, outcome)
    return outcome


def _window_notes(scn) -> list[str]:
    """A warning when the metrics window starts inside the smooth start (the reference blend):
    its errors are then the start-up transient, not the steady state the metrics' names promise."""
    blend = scn.controller.reference.blend_s
    start = scn.steady_state_start_s
    if blend and start < blend:
        return [f"the metrics window starts at t = {start:g} s, inside the {blend:g} s smooth start "
                f"(controller.reference.blend_s): its errors include the start-up transient"]
    return []


def _plot_record(scn, rec) -> CompactRecord:
    """The rows the plots draw, held in memory: all of them, or for a long run their M4 envelope
    (record_io.plot_rows) over the plotted signals (errors, inputs, theta_hat)."""
    from interfaces.controller_params import params_from_scenario

    params = params_from_scenario(scn.controller)

    def signals(a: int, b: int) -> np.ndarray:
        pe, je = reference_errors(params, rec.t[a:b], rec.x[a:b])
        return np.column_stack((pe, je, rec.tel_attitude[a:b], rec.act[a:b], rec.tel_theta[a:b]))
    return CompactRecord(rec, plot_rows(rec, rec.m, signals))


def trim_heap() -> None:
    """Give the memory freed since the loop (its transients, the CSV blocks; a closed figure) back
    to the OS: a garbage collection, then glibc's ``malloc_trim`` (Linux; skipped where there is none)."""
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _write_outputs(out: Path, scn, res, outcome: RunOutcome) -> None:
    """Every output; summary.json last and atomically, then the in-progress marker goes."""
    from cosim.outputs import finish_out_dir, write_atomic
    from interfaces.controller_params import params_from_scenario

    errors = BlockErrors(params_from_scenario(scn.controller))   # the timeseries' and the summary's
    files = [write_timeseries(out / "timeseries.csv", res.record, errors, scn.output.csv_decimation)]
    if not res.in_process:
        files.append(write_timing(out / "timing.csv", res.record))
    summary = summarize(scn, res, errors)
    if res.error_detail:
        (out / "error.txt").write_text(res.error_detail)
        files.append(out / "error.txt")
    if scn.output.plots:
        try:
            rec = _plot_record(scn, res.record)
            trim_heap()   # the plots are the run's memory peak: start them from what is in use
            files += write_plots(out, scn, replace(res, record=rec))
        except Exception as exc:  # noqa: BLE001 - a plot must never lose the run
            summary.setdefault("warnings", []).append(f"plots failed: {type(exc).__name__}: {exc}")
    for extra in ("telemetry.tlog", "controller.log", "fmu.log", "controller_params.json"):
        if (out / extra).exists():
            files.append(out / extra)
    write_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    files.append(out / "summary.json")
    finish_out_dir(out)
    outcome.summary = summary
    outcome.files = files


__all__ = ["BlockErrors", "RunOutcome", "SUMMARY_KEYS", "reference_errors", "run_in_process", "run_scenario", "summarize",
           "trim_heap", "write_plots", "write_timeseries"]
