"""``mrs sweep SWEEP.yaml --out DIR``: scenario sweeps on Dask distributed.

A sweep (``scenarios/sweep_*.yaml``, :mod:`sweeps.schema`) is a base scenario and the
overrides of each run. A plain scenario file is accepted too (a sweep of one run). Each run is
one task on a Dask cluster:

* a ``LocalCluster`` of ``--workers N`` worker processes (one thread each) by default, or an
  existing cluster with ``--scheduler tcp://HOST:PORT`` (its workers must see the same
  filesystem and have this project installed);
* HIL (default): the task starts ``python -m mrs.cli run BASE --out RUN_DIR --set ...`` as
  a child process of the worker, so every run has its own process, its own plant FMU instance
  and its own controller service on its own loopback port (the orchestrator binds port 0);
* ``--in-process``: the task calls :func:`cosim.runner.run_scenario` with
  ``in_process=True`` inside the worker process (no FMU, no socket; faster).

Layout of ``DIR``::

    sweep.json            manifest: the sweep, every run's overrides and fingerprint, options, git
    SWEEP.yaml BASE.yaml  copies of the files the sweep was started from
    runs/NAME/            one run: summary.json, timeseries.csv, plots (cosim.runner) and
                          status.json (status, exit code, reason, metrics; written last)
    results.csv           one row per run: status, reason, the overrides, summary + derived metrics
    report.md, *.png      tables and plots (sweeps.report.write_sweep_report)

Failures never sink the sweep. A run is ``ok`` (exit 0), ``failed`` (the run finished early with
its outputs written: plant diverged, controller lost), ``error`` (no result: an exception, a
timeout, a dead worker, the FMU missing) or ``invalid`` (its scenario does not validate; nothing
is run). Every status carries its reason; ``results.csv`` is rewritten after every finished run and
``report.md`` at the end (also after an interrupt), so an interrupted sweep keeps what it has.

``--resume`` skips a run whose ``status.json`` says ``ok`` or ``failed`` (a result), whose
``summary.json`` exists and whose fingerprint (a hash of the fully resolved scenario and the
path, HIL or in-process) equals the planned one; ``--rerun-failed`` re-runs ``failed`` ones too.
``error`` and ``invalid`` runs are always retried.

Exit status: 0 every run ok, 1 some run did not succeed (the others are complete), 2 bad input
(the sweep or its base scenario is invalid: nothing is run), 130 interrupted.

Python API::

    outcome = run_sweep("scenarios/sweep_cw.yaml", "runs/cw", workers=2, in_process=True)
    outcome.exit_code, outcome.counts, outcome.results_csv
"""
from __future__ import annotations

import argparse
import csv
import datetime as _dt
import hashlib
import json
import math
import os
import platform
import shutil
import signal
import subprocess
import sys
import time
import traceback
import uuid
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, Callable, Optional, Union

import numpy as np

__all__ = [
    "PlannedRun", "SweepPlan", "SweepOutcome", "plan_sweep", "run_sweep", "execute_run", "aggregate",
    "run_metrics", "read_timeseries", "read_results", "montecarlo_sweep_text", "add_parser", "run",
    "STATUS_FILE", "METRIC_KEYS",
]

STATUS_FILE = "status.json"
MANIFEST_FILE = "sweep.json"
RESULTS_FILE = "results.csv"
RUNS_SUBDIR = "runs"
METRICS_VERSION = 1
RESULT_STATUSES = ("ok", "failed")  # statuses that carry a result (outputs written)

#: Normalisation floors for the estimate error (theta_hat - theta) / max(|theta|, floor): kg, kg, kg, kg m^2.
THETA_ERR_FLOOR = (0.1, 0.01, 0.01, 1e-4)
THETA_NAMES = ("theta_M", "theta_m1", "theta_m2", "theta_i")

#: Scalars of summary.json copied into results.csv (cosim.runner.SUMMARY_KEYS minus the lists).
SUMMARY_SCALARS = ("rms_position_error_m", "rms_joint_error_rad", "rms_attitude_error_rad", "max_joint_error_rad",
                   "max_rotor_thrust_N", "min_rotor_thrust_N", "max_joint_torque_Nm", "constraint_residual_max",
                   "deadline_misses", "lost_packets", "sim_s", "wall_s", "rtf", "s_W", "hg_max",
                   "steady_state_start_s", "rate_hz", "steps", "steps_planned")

#: Derived metrics (run_metrics), in results.csv order. Window: t >= steady_state_start_s.
METRIC_KEYS = (
    "pos_max_ss", "pos_osc", "pos_growth", "pos_periodicity",
    "joint_max_ss", "joint_max_run", "joint_osc", "joint_growth", "joint_rms_1", "joint_rms_2", "joint_rms_3",
    "att_max_ss", "att_osc", "att_growth",
    "thrust_max_ss", "thrust_min_ss", "thrust_bound_frac", "torque_max_ss", "torque_p99_ss",
    *(f"{n}_hat_final" for n in THETA_NAMES), *(f"{n}_true" for n in THETA_NAMES),
    *(f"{n}_mean_ss" for n in THETA_NAMES), *(f"{n}_std_ss" for n in THETA_NAMES),
    *(f"{n}_relerr_mean_ss" for n in THETA_NAMES), *(f"{n}_bound_frac_ss" for n in THETA_NAMES),
    "theta_err_rms_ss", "theta_err_final", "theta_err_trend", "period_s", "window_s", "failed_at_s",
)


# ================================================================================================
# planning
# ================================================================================================
@dataclass
class PlannedRun:
    """One run as planned by the client."""

    index: int
    name: str
    label: str
    overrides: dict                  # every override applied to the base (incl. name, duration_s)
    varied: dict                     # the grid keys of this run
    run_dir: Path
    fingerprint: Optional[str] = None
    problems: Optional[str] = None   # validation problems (status "invalid"), else None
    notes: list = field(default_factory=list)


@dataclass
class SweepPlan:
    name: str
    description: str
    source: Path                     # the sweep (or scenario) file
    base: Path                       # the base scenario file
    kind: str                        # "sweep" | "scenario"
    varied_keys: list
    runs: list
    out_dir: Path
    in_process: bool


def _is_sweep_file(path: Path) -> bool:
    from scenarios.schema import read_yaml

    data, _ = read_yaml(Path(path).read_text(encoding="utf-8"), str(path))
    return isinstance(data, dict) and "base" in data and "grid" in data


def _fingerprint(scn, in_process: bool) -> str:
    blob = json.dumps({"scenario": scn.model_dump(mode="json"), "path": "in-process" if in_process else "hil"},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _problems_text(exc) -> str:
    return "invalid scenario: " + "; ".join(str(p) for p in getattr(exc, "problems", [])) if getattr(
        exc, "problems", None) else f"invalid scenario: {exc}"


def plan_sweep(path: Union[str, Path], out_dir: Union[str, Path], *, in_process: bool = False,
               duration_s: Optional[float] = None, overrides: Optional[dict] = None) -> SweepPlan:
    """Resolve every run of a sweep (or a single scenario) against its base scenario.

    Raises ScenarioError when the sweep file itself or its base scenario is invalid. A run whose
    overrides make its scenario invalid is planned with ``problems`` set (it is reported, not run).
    ``duration_s`` overrides every run's duration; a fixed ``metrics.steady_state_start_s`` that
    would then lie beyond the end is scaled by the same factor as the duration (noted in the run).
    """
    from scenarios.schema import ScenarioError, load_scenario
    from sweeps.schema import load_sweep

    path = Path(path)
    out_dir = Path(out_dir)
    extra = dict(overrides or {})
    if _is_sweep_file(path):
        sweep = load_sweep(path, check_runs=False)
        base = sweep.base_path()
        if not base.is_file():
            from scenarios.schema import Problem
            raise ScenarioError([Problem(str(path), None, "base", f"base scenario {str(base)!r} does not exist")])
        load_scenario(base)  # the base itself must be valid (raises, nothing is run)
        runs = sweep.runs()
        name, description, kind = sweep.name, sweep.description, "sweep"
        varied_keys = [k for k in (list(sweep.grid) if isinstance(sweep.grid, dict) else list(
            dict.fromkeys(k for r in sweep.grid for k in r))) if k != "name"]
        items = [(r.index, r.name, r.label, dict(r.overrides), {k: r.overrides[k] for k in varied_keys
                                                                  if k in r.overrides}) for r in runs]
    else:
        scn = load_scenario(path)  # raises for an invalid scenario
        base = path
        name, description, kind = scn.name, scn.description, "scenario"
        varied_keys = []
        items = [(0, scn.name, "", {}, {})]
    planned: list[PlannedRun] = []
    for index, rname, label, ov, varied in items:
        ov = dict(ov)
        ov.update(extra)
        notes: list[str] = []
        if duration_s is not None:
            try:
                before = load_scenario(base, ov)
                start = before.metrics.steady_state_start_s
                if start is not None and start >= duration_s:
                    scaled = start * float(duration_s) / before.duration_s
                    ov["metrics.steady_state_start_s"] = scaled
                    notes.append(f"--duration {duration_s:g}: metrics.steady_state_start_s {start:g} -> {scaled:g} s "
                                 f"(scaled with the duration {before.duration_s:g} -> {duration_s:g} s)")
            except ScenarioError:
                pass
            ov["duration_s"] = float(duration_s)
        run_name = str(ov.get("name", rname))
        pr = PlannedRun(index, run_name, label, ov, varied, out_dir / RUNS_SUBDIR / run_name, notes=notes)
        try:
            scn = load_scenario(base, ov)
            pr.fingerprint = _fingerprint(scn, in_process)
        except ScenarioError as exc:
            pr.problems = _problems_text(exc)
        planned.append(pr)
    return SweepPlan(name, description, path, base, kind, varied_keys, planned, out_dir, in_process)


# ================================================================================================
# one run (executed on a worker)
# ================================================================================================
class RunTimeout(RuntimeError):
    pass


class ClusterError(RuntimeError):
    """The Dask cluster could not be started or reached (nothing was run)."""


def _json_default(v: Any) -> Any:
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, Path):
        return str(v)
    return str(v)


def _clean(v: Any) -> Any:
    """JSON-safe copy: non-finite floats -> None."""
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def _write_json_atomic(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:6]}.tmp")
    tmp.write_text(json.dumps(_clean(data), indent=1, default=_json_default) + "\n")
    os.replace(tmp, path)


def _summary_scalars(summary: dict) -> dict:
    out = {k: summary.get(k) for k in SUMMARY_SCALARS}
    out["path"] = summary.get("path")
    out["variant"] = summary.get("variant")
    out["warnings"] = summary.get("warnings", [])
    return out


def _tail(text: str, n: int = 3) -> str:
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    return " | ".join(lines[-n:])


def _run_hil_subprocess(task: dict, run_dir: Path) -> tuple[int, str]:
    """``mrs run`` in a child process (own FMU, own controller service); (exit code, reason)."""
    cmd = [sys.executable, "-m", "mrs.cli", "run", task["base"], "--out", str(run_dir), "--quiet"]
    for k, v in task["overrides"].items():
        cmd += ["--set", f"{k}={json.dumps(v)}"]
    log_path = run_dir / "run.log"
    timeout = task.get("timeout_s")
    with open(log_path, "w") as log:
        log.write("$ " + " ".join(cmd) + "\n")
        log.flush()
        proc = subprocess.Popen(cmd, cwd=task.get("cwd") or None, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True,
                                preexec_fn=_set_pdeathsig if sys.platform.startswith("linux") else None)
        try:
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            raise RunTimeout(f"timeout: the run exceeded --timeout {timeout:g} s of wall time and was killed")
        except BaseException:
            _kill_group(proc)
            raise
    text = log_path.read_text(errors="replace")
    reason = ""
    if code != 0:
        mrs_lines = [ln for ln in text.splitlines() if ln.startswith("mrs run") or ln.startswith("mrs:")]
        reason = _tail("\n".join(mrs_lines), 4) if mrs_lines else _tail(text, 3) or f"exit status {code}"
        if code < 0:
            reason = f"killed by signal {-code}" + (f": {reason}" if reason else "")
    return code, reason


def _set_pdeathsig() -> None:  # pragma: no cover - runs in the child
    """Linux: the run gets SIGTERM when its worker dies (no orphaned ``mrs run`` after a cancelled sweep)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001
        pass


def _kill_group(proc: subprocess.Popen) -> None:
    """Stop the run's process group (the ``mrs run`` child and the controller service it spawned)."""
    for sig, wait in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            return
        try:
            proc.wait(timeout=wait)
            return
        except subprocess.TimeoutExpired:
            continue


def _run_in_worker(task: dict, run_dir: Path) -> tuple[int, str]:
    from cosim.runner import run_scenario

    timeout = task.get("timeout_s")
    t0 = time.monotonic()
    last = [t0]

    def progress(k: int, n: int) -> None:
        now = time.monotonic()
        if timeout is not None and now - t0 > timeout:
            raise RunTimeout(f"timeout: the run exceeded --timeout {timeout:g} s of wall time at step {k} of {n}")
        if now - last[0] > 10.0:  # a long run shows how far it is (runs/NAME/progress.json)
            last[0] = now
            try:
                _write_json_atomic(run_dir / "progress.json", {"step": k, "steps": n, "wall_s": now - t0})
            except OSError:
                pass

    try:
        outcome = run_scenario(task["base"], run_dir, in_process=True, overrides=task["overrides"], progress=progress)
    finally:
        (run_dir / "progress.json").unlink(missing_ok=True)
    return outcome.exit_code, outcome.reason


def execute_run(task: dict) -> dict:
    """Run one planned run (on a Dask worker); write ``status.json`` last; return the status.

    ``task``: name, index, label, base (absolute path), overrides, run_dir (absolute), in_process,
    fingerprint, timeout_s, cwd. Never raises for a failing run: the reason is in the status.
    """
    run_dir = Path(task["run_dir"])
    if run_dir.exists():  # a re-run starts clean: no stale summary can be mistaken for this run's
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    status = _status_skeleton(task)
    status.update(started=_now(), host=platform.node(), pid=os.getpid())
    t0 = time.monotonic()
    try:
        if task["in_process"]:
            code, reason = _run_in_worker(task, run_dir)
        else:
            code, reason = _run_hil_subprocess(task, run_dir)
        status["exit_code"] = code
        status["reason"] = reason
        summary = _read_json(run_dir / "summary.json")
        if summary is not None:
            status["summary"] = _summary_scalars(summary)
            if code != 0 and summary.get("reason"):
                status["reason"] = summary["reason"]  # the run's own one-line reason
        ran = summary is not None and (summary.get("steps") or 0) > 0
        # "failed" is a result (the run stopped early, outputs written); a run that never took a
        # step (e.g. the controller service refused its parameters) is an "error" like an exception
        status["status"] = "ok" if code == 0 and summary is not None else ("failed" if ran else "error")
        if status["status"] != "ok" and not status["reason"]:
            status["reason"] = f"exit status {code}" + ("" if summary is not None else ", no summary.json written")
        if summary is not None:
            try:
                status["metrics"] = run_metrics(run_dir, task["base"], task["overrides"], summary)
                status["metrics_version"] = METRICS_VERSION
            except Exception as exc:  # noqa: BLE001 - a metric must never lose the run
                status["metrics_error"] = f"{type(exc).__name__}: {exc}"
    except RunTimeout as exc:
        status.update(status="error", exit_code=None, reason=str(exc))
    except Exception as exc:  # noqa: BLE001 - the reason goes into the status, the sweep goes on
        status.update(status="error", exit_code=None, reason=f"{type(exc).__name__}: {exc}")
        (run_dir / "error.txt").write_text(traceback.format_exc())
    status["wall_s"] = time.monotonic() - t0
    status["finished"] = _now()
    _write_json_atomic(run_dir / STATUS_FILE, status)
    return status


def _status_skeleton(task: dict) -> dict:
    return {"name": task["name"], "index": task["index"], "label": task.get("label", ""),
            "status": None, "exit_code": None, "reason": "", "overrides": task["overrides"],
            "varied": task.get("varied", {}), "fingerprint": task.get("fingerprint"),
            "path": "in-process" if task["in_process"] else "hil", "notes": task.get("notes", []),
            "code": task.get("code")}


def _now() -> str:
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


def _read_json(path: Path) -> Optional[dict]:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


# ================================================================================================
# metrics of one run (from its timeseries.csv)
# ================================================================================================
def read_timeseries(path: Union[str, Path], columns: Optional[list] = None) -> dict:
    """Columns of a run's ``timeseries.csv`` by name (header ``name [unit]``) as float arrays."""
    path = Path(path)
    with open(path) as f:
        header = f.readline().strip().split(",")
    names = [h.rsplit(" [", 1)[0] for h in header]
    want = list(columns) if columns is not None else names
    missing = [c for c in want if c not in names]
    if missing:
        raise KeyError(f"{path}: no column(s) {', '.join(missing)}")
    idx = [names.index(c) for c in want]
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "input contained no data": a run that never stepped
        data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=idx, ndmin=2)
    if data.size == 0:
        data = np.zeros((0, len(idx)))
    return {c: data[:, j] for j, c in enumerate(want)}


def _common_period(freqs: list) -> float:
    """2 pi / gcd(freqs) (rad/s; rational approximations), NaN if there is none below 1000 s."""
    fr = [Fraction(float(f)).limit_denominator(100) for f in freqs if f and f > 0]
    if not fr:
        return math.nan
    num = 0
    den = 1
    for f in fr:
        num = math.gcd(num * f.denominator, f.numerator * den)
        den = den * f.denominator
        g = math.gcd(num, den)
        num, den = num // g, den // g
    w = num / den
    t = 2 * math.pi / w if w > 0 else math.nan
    return t if t < 1000 else math.nan


def _norms(a: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a, axis=1)


def _nanmax(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else math.nan


def _osc(a: np.ndarray) -> float:
    """Oscillation amplitude: RMS of the vector norm about the window mean."""
    a = a[np.all(np.isfinite(a), axis=1)]
    if not len(a):
        return math.nan
    d = a - a.mean(axis=0)
    return float(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))


def _growth(t: np.ndarray, n: np.ndarray) -> float:
    """max |e| over the last third of the window / max over its first third (> 1: growing)."""
    if len(t) < 6:
        return math.nan
    a, b = t[0], t[-1]
    first = n[t <= a + (b - a) / 3]
    last = n[t >= b - (b - a) / 3]
    m0, m1 = _nanmax(first), _nanmax(last)
    return m1 / m0 if m0 and math.isfinite(m0) and m0 > 0 else math.nan


def _periodicity(t: np.ndarray, e: np.ndarray, period: float) -> float:
    """RMS of e(t) - e(t - T) over RMS of e(t), for t - T inside the window (0: exactly periodic)."""
    if not math.isfinite(period) or len(t) < 4 or t[-1] - t[0] < period * 1.2:
        return math.nan
    sel = t >= t[0] + period
    if np.count_nonzero(sel) < 4:
        return math.nan
    lag = np.column_stack([np.interp(t[sel] - period, t, e[:, i]) for i in range(e.shape[1])])
    cur = e[sel]
    den = math.sqrt(float(np.mean(np.sum(cur ** 2, axis=1))))
    return math.sqrt(float(np.mean(np.sum((cur - lag) ** 2, axis=1)))) / den if den > 0 else math.nan


def run_metrics(run_dir: Union[str, Path], base: Union[str, Path], overrides: dict, summary: dict) -> dict:
    """Derived metrics of a finished run (METRIC_KEYS) from its ``timeseries.csv``.

    Window: ``t >= steady_state_start_s``. Position and joint errors are recomputed in double from
    the state and the reference (as summary.json does); the attitude error is the controller's.
    ``*_osc``: RMS of the error norm about its window mean; ``*_growth``: max norm over the last
    third of the window / max over the first third; ``pos_periodicity``: RMS(e(t) - e(t - T)) /
    RMS(e) with T the common period of the reference and disturbance frequencies (4 pi s for the
    paper); ``theta_err_*``: the estimate error (theta_hat - theta) / max(|theta|, floor)
    (THETA_ERR_FLOOR), as an RMS over the four parameters and the window (``_rms_ss``), at the end
    (``_final``), and the RMS over the second half of the window over that of the first half
    (``_trend``; < 1: converging).
    """
    from controller_service.service import params_from_scenario
    from interfaces import contract
    from cosim.runner import reference_errors
    from scenarios.schema import load_scenario

    scn = load_scenario(base, overrides)
    params = params_from_scenario(scn.controller)
    state = list(contract.STATE_NAMES)
    uf = [f"u_f{i}" for i in range(1, 5)]
    tau = [f"u_tau{i}" for i in range(1, 4)]
    att = ["e_att_x", "e_att_y", "e_att_z"]
    th_cols = [f"{n}_hat" for n in THETA_NAMES]
    ts = read_timeseries(Path(run_dir) / "timeseries.csv", ["t"] + state + uf + tau + att + th_cols)
    t = ts["t"]
    out: dict[str, Any] = {k: math.nan for k in METRIC_KEYS}
    if len(t) == 0:
        return out
    x = np.column_stack([ts[c] for c in state])
    pe, je = reference_errors(params, t, x)
    ae = np.column_stack([ts[c] for c in att])
    U = np.column_stack([ts[c] for c in uf])
    T = np.column_stack([ts[c] for c in tau])
    TH = np.column_stack([ts[c] for c in th_cols])
    start = float(summary.get("steady_state_start_s") or scn.steady_state_start_s)
    sel = t >= start
    if not np.any(sel):
        sel = np.ones(len(t), bool)
    tw = t[sel]
    dist = scn.disturbance.harmonic
    freqs = list(params.omega_c)
    if dist.enabled and dist.scale > 0:
        freqs += list(dist.frequencies_rad_s)
    period = _common_period(freqs)
    out["period_s"] = period
    out["window_s"] = float(tw[-1] - tw[0]) if len(tw) else 0.0
    pn, jn, an = _norms(pe), _norms(je), _norms(ae)
    out["pos_max_ss"] = _nanmax(pn[sel])
    out["pos_osc"] = _osc(pe[sel])
    out["pos_growth"] = _growth(tw, pn[sel])
    out["pos_periodicity"] = _periodicity(tw, pe[sel], period)
    out["joint_max_ss"] = _nanmax(jn[sel])
    out["joint_max_run"] = _nanmax(jn)
    out["joint_osc"] = _osc(je[sel])
    out["joint_growth"] = _growth(tw, jn[sel])
    for i in range(3):
        out[f"joint_rms_{i + 1}"] = float(np.sqrt(np.nanmean(je[sel, i] ** 2)))
    out["att_max_ss"] = _nanmax(an[sel])
    out["att_osc"] = _osc(ae[sel])
    out["att_growth"] = _growth(tw, an[sel])
    plant = scn.plant.parameter_values()
    lo, hi = plant["thrust_min"], plant["thrust_max"]
    out["thrust_max_ss"] = _nanmax(U[sel])
    out["thrust_min_ss"] = -_nanmax(-U[sel])
    at_bound = np.any((U <= lo + 1e-6) | (U >= hi - 1e-6), axis=1)
    out["thrust_bound_frac"] = float(np.mean(at_bound))
    tmax = np.max(np.abs(T), axis=1)
    out["torque_max_ss"] = _nanmax(tmax[sel])
    fin = tmax[sel][np.isfinite(tmax[sel])]
    out["torque_p99_ss"] = float(np.percentile(fin, 99)) if fin.size else math.nan
    truth = np.array(summary.get("theta_true") or [math.nan] * 4, float)
    scale = np.maximum(np.abs(truth), THETA_ERR_FLOOR)
    ok = np.all(np.isfinite(TH), axis=1)
    thw = TH[sel & ok]
    bounds = scn.controller.theta_bounds if scn.controller.adaptation == "projection" else None
    for i, n in enumerate(THETA_NAMES):
        out[f"{n}_true"] = float(truth[i])
        out[f"{n}_hat_final"] = float(TH[ok][-1, i]) if ok.any() else math.nan
        if len(thw):
            mean = float(thw[:, i].mean())
            out[f"{n}_mean_ss"] = mean
            out[f"{n}_std_ss"] = float(thw[:, i].std())
            out[f"{n}_relerr_mean_ss"] = abs(mean - truth[i]) / scale[i]
            if bounds is not None:
                b0, b1 = bounds[i]
                tol = 1e-9 * max(1.0, abs(b1 - b0))
                out[f"{n}_bound_frac_ss"] = float(np.mean((thw[:, i] <= b0 + tol) | (thw[:, i] >= b1 - tol)))
    if len(thw):
        err = (thw - truth) / scale
        e2 = np.mean(err ** 2, axis=1)
        out["theta_err_rms_ss"] = float(np.sqrt(np.mean(e2)))
        out["theta_err_final"] = float(np.sqrt(e2[-1]))
        half = len(e2) // 2
        if half >= 2:
            a, b = float(np.sqrt(np.mean(e2[:half]))), float(np.sqrt(np.mean(e2[half:])))
            out["theta_err_trend"] = b / a if a > 0 else math.nan
    steps, planned = summary.get("steps"), summary.get("steps_planned")
    if steps is not None and planned is not None and steps < planned:
        out["failed_at_s"] = float(steps) / float(summary.get("rate_hz") or scn.controller.rate_hz)
    return _clean(out)


# ================================================================================================
# aggregation
# ================================================================================================
def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return format(v, ".10g") if math.isfinite(v) else ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def _results_rows(manifest: dict, out_dir: Path, queued: frozenset = frozenset()) -> tuple[list, list]:
    """(columns, rows as dicts) of results.csv from the manifest and each run's status.json."""
    runs = manifest.get("runs", [])
    override_keys: list[str] = []
    varied = list(manifest.get("varied_keys", []))
    for k in varied:
        if k not in override_keys:
            override_keys.append(k)
    for r in runs:
        for k in r.get("overrides", {}):
            if k not in override_keys and k != "name":
                override_keys.append(k)
    rows = []
    for r in runs:
        st = _read_json(out_dir / RUNS_SUBDIR / r["name"] / STATUS_FILE) or {}
        if r.get("problems") and st.get("fingerprint") != r.get("fingerprint"):
            st = {}
        row: dict[str, Any] = {"run": r["name"], "index": r["index"], "label": r.get("label", "")}
        if r.get("problems"):
            row.update(status="invalid", exit_code="", reason=r["problems"])
        elif r["name"] in queued:
            st = {}
            row.update(status="queued", exit_code="", reason="queued or running in this sweep")
        elif not st:
            row.update(status="pending", exit_code="", reason="not run (yet)")
        elif st.get("fingerprint") != r.get("fingerprint"):
            row.update(status="stale", exit_code=st.get("exit_code"),
                       reason="outputs are of a different configuration (run the sweep again)")
        else:
            row.update(status=st.get("status"), exit_code=st.get("exit_code"), reason=st.get("reason", ""))
        for k in override_keys:
            row[k] = r.get("overrides", {}).get(k)
        summ = st.get("summary") or {}
        for k in SUMMARY_SCALARS:
            row[k] = summ.get(k)
        mets = st.get("metrics") or {}
        for k in METRIC_KEYS:
            row[k] = mets.get(k)
        code = st.get("code") or {}
        row["code"] = (f"{code.get('commit')}" + (f"+{code.get('diff_sha1')}" if code.get("diff_sha1") else "")
                       if code.get("commit") else None)
        row["path"] = st.get("path", manifest.get("path"))
        row["run_wall_s"] = st.get("wall_s")
        row["resumed"] = bool(r.get("resumed"))
        row["fingerprint"] = r.get("fingerprint")
        row["run_dir"] = f"{RUNS_SUBDIR}/{r['name']}"
        rows.append(row)
    cols = ["run", "index", "label", "status", "exit_code", "reason", *override_keys, *SUMMARY_SCALARS,
            *METRIC_KEYS, "path", "code", "run_wall_s", "resumed", "fingerprint", "run_dir"]
    return cols, rows


def read_results(path: Union[str, Path]) -> list[dict]:
    """results.csv as a list of dicts (numbers parsed; empty cells None)."""
    out = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            out.append({k: _parse_cell(v) for k, v in row.items()})
    return out


def _parse_cell(v: Optional[str]) -> Any:
    if v is None or v == "":
        return None
    if v in ("true", "false"):
        return v == "true"
    try:
        if v.lstrip("-").isdigit():
            return int(v)
        return float(v)
    except ValueError:
        pass
    if v[:1] in "[{":
        try:
            return json.loads(v)
        except ValueError:
            return v
    return v


def aggregate(out_dir: Union[str, Path], *, report: bool = True, queued=()) -> Path:
    """Write ``DIR/results.csv`` (and ``DIR/report.md`` with plots) from the manifest and run statuses.

    ``queued``: names of runs submitted but not finished (shown as ``queued``)."""
    out_dir = Path(out_dir)
    manifest = _read_json(out_dir / MANIFEST_FILE)
    if manifest is None:
        raise FileNotFoundError(f"{out_dir / MANIFEST_FILE}: no sweep manifest (not a sweep output folder?)")
    cols, rows = _results_rows(manifest, out_dir, frozenset(queued))
    tmp = out_dir / f".{RESULTS_FILE}.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in cols])
    os.replace(tmp, out_dir / RESULTS_FILE)
    if report:
        from sweeps.report import write_sweep_report

        try:
            write_sweep_report(out_dir)
        except Exception as exc:  # noqa: BLE001 - the CSV is the result; a report bug must not lose it
            (out_dir / "report_error.txt").write_text(traceback.format_exc())
            print(f"mrs sweep: warning: report.md failed: {type(exc).__name__}: {exc}", file=sys.stderr)
    return out_dir / RESULTS_FILE


# ================================================================================================
# the sweep
# ================================================================================================
@dataclass
class SweepOutcome:
    exit_code: int
    out_dir: Path
    counts: dict
    statuses: dict          # run name -> status dict
    results_csv: Optional[Path] = None
    report_md: Optional[Path] = None
    elapsed_s: float = 0.0
    runs_elapsed_s: float = 0.0   # first submission to last result (no cluster start-up, no aggregation)
    startup_s: float = 0.0        # cluster start-up


def _git_info(cwd: Path) -> dict:
    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=cwd, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""
    head = git("rev-parse", "HEAD")
    dirty = [ln[3:] for ln in git("status", "--porcelain").splitlines() if ln.strip()]
    diff = git("diff", "HEAD")
    return {"commit": head, "dirty_files": dirty,
            "diff_sha1": hashlib.sha1(diff.encode()).hexdigest()[:12] if diff else None}


def _resumable(pr: PlannedRun, rerun_failed: bool) -> Optional[dict]:
    st = _read_json(pr.run_dir / STATUS_FILE)
    if not st or st.get("fingerprint") != pr.fingerprint:
        return None
    ok = ("ok",) if rerun_failed else RESULT_STATUSES
    if st.get("status") not in ok or not (pr.run_dir / "summary.json").is_file():
        return None
    return st


def default_workers(in_process: bool) -> int:
    """Cores for in-process runs; half the cores for HIL (plant and controller are two processes)."""
    n = os.cpu_count() or 1
    return max(1, n if in_process else n // 2)


def _open_client(workers: int, scheduler: Optional[str]):
    import logging

    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="30s"), None
    # a run that kills its worker (a crash in compiled code) fails at once instead of killing 3 more
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.ERROR, memory_limit=0)
        return Client(cluster), cluster


def run_sweep(path: Union[str, Path], out_dir: Union[str, Path], *, workers: Optional[int] = None,
              scheduler: Optional[str] = None, in_process: bool = False, resume: bool = False,
              rerun_failed: bool = False, duration_s: Optional[float] = None, overrides: Optional[dict] = None,
              timeout_s: Optional[float] = None, only: Optional[list] = None, report: bool = True,
              log: Optional[Callable[[str], None]] = None, command: Optional[list] = None) -> SweepOutcome:
    """Plan, run (Dask) and aggregate a sweep; see the module docstring.

    Raises ScenarioError for an invalid sweep or base scenario (nothing is run).
    ``only``: run names to (re-)run; the other runs are left as they are.
    """
    log = log or (lambda s: None)
    t_start = time.monotonic()
    out_dir = Path(out_dir).resolve()
    plan = plan_sweep(path, out_dir, in_process=in_process, duration_s=duration_s, overrides=overrides)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / RUNS_SUBDIR).mkdir(exist_ok=True)
    for src in {plan.source, plan.base}:
        try:
            shutil.copyfile(src, out_dir / Path(src).name)
        except OSError:
            pass
    workers = workers or default_workers(in_process)
    git_info = _git_info(Path.cwd())
    code_version = {"commit": git_info["commit"][:12], "dirty_files": len(git_info["dirty_files"]),
                    "diff_sha1": git_info["diff_sha1"]}
    manifest = {
        "sweep": plan.name, "description": plan.description, "kind": plan.kind,
        "source": str(Path(plan.source).resolve()), "base": str(Path(plan.base).resolve()),
        "varied_keys": plan.varied_keys, "path": "in-process" if in_process else "hil",
        "options": {"workers": workers, "scheduler": scheduler, "in_process": in_process, "resume": resume,
                    "rerun_failed": rerun_failed, "duration_s": duration_s, "overrides": overrides or {},
                    "timeout_s": timeout_s, "only": only},
        "command": command, "cwd": os.getcwd(), "git": git_info, "host": platform.node(),
        "cpu_count": os.cpu_count(), "loadavg_start": _loadavg(), "started": _now(), "finished": None,
        "runs": [{"index": r.index, "name": r.name, "label": r.label, "overrides": r.overrides, "varied": r.varied,
                  "fingerprint": r.fingerprint, "problems": r.problems, "notes": r.notes} for r in plan.runs],
    }
    statuses: dict[str, dict] = {}
    todo: list[PlannedRun] = []
    n = len(plan.runs)
    for pr in plan.runs:
        if pr.problems:
            statuses[pr.name] = {"name": pr.name, "status": "invalid", "reason": pr.problems}
            log(f"[{pr.name}] invalid, not run: {pr.problems}")
            continue
        if only is not None and pr.name not in only:
            st = _read_json(pr.run_dir / STATUS_FILE)
            if st:
                statuses[pr.name] = st
            continue
        st = _resumable(pr, rerun_failed) if resume else None
        if st is not None:
            st["_resumed"] = True
            next(m for m in manifest["runs"] if m["name"] == pr.name)["resumed"] = True
            statuses[pr.name] = st
            log(f"[{pr.name}] skipped (--resume): {st['status']} before"
                + (f": {st.get('reason')}" if st.get("reason") else ""))
            continue
        todo.append(pr)
    for note in sorted({nt for pr in plan.runs for nt in pr.notes}):
        log(f"note: {note}")
    _write_json_atomic(out_dir / MANIFEST_FILE, manifest)
    interrupted = False
    startup_s = runs_elapsed_s = 0.0
    done = n - len(todo)
    pending = {pr.name for pr in todo}
    aggregate(out_dir, report=False, queued=pending)
    if todo:
        log(f"{plan.name}: {len(todo)} run(s) to do of {n} on "
            + (f"the cluster at {scheduler}" if scheduler else f"a LocalCluster of {workers} worker process(es)")
            + f" ({'in-process' if in_process else 'HIL'})")
        t_up = time.monotonic()
        try:
            client, cluster = _open_client(workers, scheduler)
        except (OSError, TimeoutError) as exc:
            where = f"the Dask scheduler at {scheduler}" if scheduler else f"a LocalCluster of {workers} workers"
            raise ClusterError(f"cannot use {where}: {type(exc).__name__}: {exc}") from exc
        startup_s = time.monotonic() - t_up
        t_submit = time.monotonic()
        futures = {}
        try:
            from distributed import as_completed

            for pr in todo:
                task = {"name": pr.name, "index": pr.index, "label": pr.label, "base": str(Path(plan.base).resolve()),
                        "overrides": pr.overrides, "varied": pr.varied, "run_dir": str(pr.run_dir),
                        "in_process": in_process, "fingerprint": pr.fingerprint, "timeout_s": timeout_s,
                        "cwd": os.getcwd(), "notes": pr.notes, "code": code_version}
                fut = client.submit(execute_run, task, key=f"mrs-run-{pr.name}-{uuid.uuid4().hex[:8]}", pure=False)
                futures[fut] = pr
            for fut in as_completed(list(futures)):
                pr = futures[fut]
                try:
                    st = fut.result()
                except Exception as exc:  # noqa: BLE001 - KilledWorker, CancelledError, ...
                    why = f"{type(exc).__name__}: {exc}"
                    if type(exc).__name__ == "KilledWorker":
                        why = f"the worker process died while running this run ({why})"
                    st = _status_skeleton({"name": pr.name, "index": pr.index, "label": pr.label,
                                           "overrides": pr.overrides, "varied": pr.varied,
                                           "fingerprint": pr.fingerprint, "in_process": in_process})
                    st.update(status="error", reason=why, finished=_now())
                    _write_json_atomic(pr.run_dir / STATUS_FILE, st)
                statuses[pr.name] = st
                done += 1
                pending.discard(pr.name)
                runs_elapsed_s = time.monotonic() - t_submit
                log(_progress_line(done, n, st))
                aggregate(out_dir, report=False, queued=pending)
        except KeyboardInterrupt:
            interrupted = True
            log("interrupted: cancelling the remaining runs; finished runs are kept")
            for fut in futures:
                fut.cancel()
        finally:
            try:
                client.close(timeout=10)
            except Exception:  # noqa: BLE001
                pass
            if cluster is not None:
                try:
                    cluster.close(timeout=10)
                except Exception:  # noqa: BLE001
                    pass
    manifest["finished"] = _now()
    manifest["elapsed_s"] = time.monotonic() - t_start
    manifest["loadavg_end"] = _loadavg()
    manifest["startup_s"], manifest["runs_elapsed_s"] = startup_s, runs_elapsed_s
    _write_json_atomic(out_dir / MANIFEST_FILE, manifest)
    results = aggregate(out_dir, report=report)
    counts: dict[str, int] = {}
    for pr in plan.runs:
        s = statuses.get(pr.name, {}).get("status") or ("interrupted" if interrupted else "pending")
        counts[s] = counts.get(s, 0) + 1
    resumed = sum(1 for s in statuses.values() if s.get("_resumed"))
    bad = sum(v for k, v in counts.items() if k != "ok")
    if resumed:
        counts["resumed"] = resumed  # of the above, kept from an earlier sweep (--resume)
    code = 130 if interrupted else (1 if bad else 0)
    rep = out_dir / "report.md"
    return SweepOutcome(code, out_dir, counts, statuses, results, rep if rep.exists() else None,
                        time.monotonic() - t_start, runs_elapsed_s, startup_s)


def _loadavg() -> Optional[list]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def _fmt(v: Any, nd: int = 3) -> str:
    if isinstance(v, float) and math.isfinite(v):
        return f"{v:.{nd}g}"
    return "-" if v is None else str(v)


def _progress_line(done: int, n: int, st: dict) -> str:
    s = st.get("summary") or {}
    head = f"[{done}/{n}] {st.get('name')}: {st.get('status')}"
    if st.get("status") == "ok":
        return (f"{head} in {_fmt(st.get('wall_s'))} s; position RMS {_fmt(s.get('rms_position_error_m'))} m, "
                f"joint RMS {_fmt(s.get('rms_joint_error_rad'))} rad")
    return f"{head}: {st.get('reason')}"


# ================================================================================================
# Monte Carlo sweep file
# ================================================================================================
MC_LAWS = (
    ("rd2", {"controller.law": "rd2", "controller.c_w": 0.1}),
    ("adaptive_pid", {"controller.law": "adaptive_pid", "controller.c_w": 0}),
    ("pd", {"controller.law": "pd", "controller.c_w": 0, "controller.adaptation": "off"}),
)


def montecarlo_sweep_text(seeds: int = 20, *, mass_range=(0.1, 0.4), offset_range=(0.005, 0.045),
                          base: str = "paper_disturbed.yaml", duration_s: float = 20.0, master_seed: int = 2027,
                          name: str = "montecarlo", overrides: Optional[dict] = None) -> str:
    """A sweep file: ``seeds`` payloads (mass, offset) drawn uniformly with numpy's PCG64 from
    ``master_seed``, each flown by RD2 (c_w = 0.1), adaptive PID (c_w = 0) and PD.

    The ranges keep the true theta inside the projection box of spec 3.0 (theta_m1 = -m d / l4
    >= -0.2 kg). Each run's ``seed`` is its payload index (it also seeds any noise or link fault
    the base enables). ``overrides`` go to the sweep's ``overrides`` (every run), e.g.
    ``{"disturbance.harmonic.enabled": False}`` for the undisturbed variant."""
    rng = np.random.default_rng(master_seed)
    masses = rng.uniform(*mass_range, size=seeds)
    offsets = rng.uniform(*offset_range, size=seeds)
    sets = "".join(f" --set {k}={json.dumps(v)}" for k, v in (overrides or {}).items())
    lines = [
        f"# {name}.yaml: Monte Carlo over the payload (beyond the paper). GENERATED by",
        f"#   mrs sweep --write-montecarlo {name}.yaml --seeds {seeds} --duration {duration_s:g}{sets}",
        f"# (sweeps/sweep.py, montecarlo_sweep_text; numpy PCG64 seed {master_seed}); do not edit by hand.",
        f"# {seeds} payloads: mass ~ U{tuple(mass_range)} kg, offset beyond the tip ~ U{tuple(offset_range)} m;",
        "# each flown by RD2 (c_w = 0.1), adaptive PID (c_w = 0) and the PD baseline, same disturbance.",
        f"name: {name}",
        f"description: Payload Monte Carlo, {seeds} seeds x (rd2, adaptive_pid, pd), base {base}"
        + (f", {', '.join(f'{k}={v}' for k, v in overrides.items())}." if overrides else "."),
        f"base: {base}",
        f"duration_s: {duration_s:g}",
    ]
    if overrides:
        lines.append("overrides:")
        lines += [f"  {k}: {json.dumps(v)}" for k, v in overrides.items()]
    lines.append("grid:")
    for i in range(seeds):
        for law, ov in MC_LAWS:
            entry = {"name": f"{name}_{law}_s{i:02d}", "seed": i,
                     "plant.parameters.payload_mass": round(float(masses[i]), 6),
                     "plant.parameters.payload_offset": round(float(offsets[i]), 6), **ov}
            lines.append("  - {" + ", ".join(f"{k}: {json.dumps(v)}" for k, v in entry.items()) + "}")
    return "\n".join(lines) + "\n"


# ================================================================================================
# command line
# ================================================================================================
def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "sweep", help="run a scenario sweep on Dask (LocalCluster or --scheduler) and aggregate it",
        description="Run every run of SWEEP.yaml (a base scenario plus a grid or list of overrides; a plain "
                    "scenario file is a sweep of one run) on Dask distributed, each run in its own worker "
                    "process, and write DIR/runs/NAME/ per run, DIR/results.csv and DIR/report.md. A failed "
                    "run is reported with its reason and does not stop the others.")
    p.add_argument("sweep", type=Path, nargs="?", help="sweep YAML (scenarios/sweep_*.yaml) or a scenario YAML")
    p.add_argument("--out", type=Path, help="output folder (created; finished runs in it are kept)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="LocalCluster worker processes (default: the cores for --in-process, half of them for HIL)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="use an existing Dask cluster (its workers need this project and the same filesystem)")
    p.add_argument("--in-process", action="store_true",
                   help="in-process closed loop in the worker instead of the HIL path (FMU + controller service)")
    p.add_argument("--resume", action="store_true",
                   help="skip runs whose outputs exist with the same configuration (status ok or failed)")
    p.add_argument("--rerun-failed", action="store_true", help="with --resume: re-run 'failed' runs too")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="simulated seconds of every run")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override a key in every run, e.g. --set controller.c1=2.5 (repeatable; YAML value)")
    p.add_argument("--only", action="append", default=None, metavar="RUN", help="run only this run (repeatable)")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="wall-clock limit per run (s)")
    p.add_argument("--no-report", action="store_true", help="write results.csv only, no report.md")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--write-montecarlo", type=Path, default=None, metavar="PATH",
                   help="write the payload Monte Carlo sweep file to PATH and exit (with --seeds, --duration, "
                        "--set for every run)")
    p.add_argument("--seeds", type=int, default=20, help="payloads of --write-montecarlo (default 20)")
    return p


def run(args) -> int:
    from scenarios.schema import ScenarioError, parse_override

    if args.write_montecarlo is not None:
        base = "paper_disturbed.yaml"
        target = Path(args.write_montecarlo)
        scen_dir = Path(__file__).resolve().parents[1] / "scenarios"
        if target.resolve().parent != scen_dir:
            base = os.path.relpath(scen_dir / "paper_disturbed.yaml", target.resolve().parent)
        try:
            mc_over = dict(parse_override(x) for x in args.overrides)
        except ValueError as exc:
            print(f"mrs sweep: error: {exc}", file=sys.stderr)
            return 2
        text = montecarlo_sweep_text(args.seeds, base=base, duration_s=args.duration or 20.0,
                                     name=target.stem if target.stem else "montecarlo", overrides=mc_over)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(text)
        print(f"mrs sweep: wrote {target} ({3 * args.seeds} runs)")
        return 0
    if args.sweep is None or args.out is None:
        print("mrs sweep: error: SWEEP and --out are required", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print("mrs sweep: error: --workers must be >= 1", file=sys.stderr)
        return 2
    try:
        overrides = dict(parse_override(s) for s in args.overrides)
    except ValueError as exc:
        print(f"mrs sweep: error: {exc}", file=sys.stderr)
        return 2
    log = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    try:
        outcome = run_sweep(args.sweep, args.out, workers=args.workers, scheduler=args.scheduler,
                            in_process=args.in_process, resume=args.resume, rerun_failed=args.rerun_failed,
                            duration_s=args.duration, overrides=overrides, timeout_s=args.timeout, only=args.only,
                            report=not args.no_report, log=log, command=list(sys.argv))
    except ScenarioError as exc:
        print(f"mrs sweep: invalid sweep ({len(exc.problems)} problem(s)), nothing was run:\n{exc}", file=sys.stderr)
        return 2
    except ClusterError as exc:
        print(f"mrs sweep: error: {exc} (finished runs in {args.out} are kept)", file=sys.stderr)
        return 2
    c = dict(outcome.counts)
    resumed = c.pop("resumed", 0)
    counts = ", ".join(f"{v} {k}" for k, v in sorted(c.items())) + (
        f" ({resumed} kept from before, --resume)" if resumed else "")
    print(f"mrs sweep: {counts} in {outcome.elapsed_s:.1f} s; {outcome.results_csv}"
          + (f", {outcome.report_md}" if outcome.report_md else ""))
    if outcome.exit_code == 1:
        for name, st in outcome.statuses.items():
            if st.get("status") not in ("ok",):
                print(f"mrs sweep: {name}: {st.get('status')}: {st.get('reason')}", file=sys.stderr)
    return outcome.exit_code


def _main(argv: Optional[list] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sweeps.sweep")
    sub = ap.add_subparsers(dest="command")
    add_parser(sub)
    args = ap.parse_args(["sweep", *(argv if argv is not None else sys.argv[1:])])
    return run(args)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(_main())
