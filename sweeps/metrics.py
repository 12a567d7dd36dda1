"""Metrics of one run, derived from its timeseries.csv and summary.json (results.csv columns after the summary's)."""
from __future__ import annotations
import math
from fractions import Fraction
from pathlib import Path
from typing import Any, Optional, Union
import numpy as np

from .files import _clean


#: Normalisation floors for the estimate error (theta_hat - theta) / max(|theta|, floor): kg, kg, kg, kg m^2.
THETA_ERR_FLOOR = (0.1, 0.01, 0.01, 1e-4)
THETA_NAMES = ("theta_M", "theta_m1", "theta_m2", "theta_i")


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
    from interfaces.controller_params import params_from_scenario
    from interfaces import contract
    from cosim.runner import reference_errors
    from scenarios.schema import load_scenario

    scn = load_scenario(base, overrides)
    params = params_from_scenario(scn.controller)
    state = list(contract.STATE_NAMES)
    uf = [f"u_f{i}" for i in range(1, 5)]
    tau = [f"u_tau{i}" for i in range(1, 4)]
    att = ["e_track_att_x", "e_track_att_y", "e_track_att_z"]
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
    _error_metrics(out, tw, sel, pe, je, ae, period)
    _input_metrics(out, sel, U, T, scn.plant.parameter_values())
    bounds = scn.controller.theta_bounds if scn.controller.adaptation == "projection" else None
    _theta_metrics(out, sel, TH, np.array(summary.get("theta_true") or [math.nan] * 4, float), bounds)
    steps, planned = summary.get("steps"), summary.get("steps_planned")
    if steps is not None and planned is not None and steps < planned:
        out["failed_at_s"] = float(steps) / float(summary.get("rate_hz") or scn.controller.rate_hz)
    return _clean(out)


def _error_metrics(out: dict, tw: np.ndarray, sel: np.ndarray, pe: np.ndarray, je: np.ndarray, ae: np.ndarray,
                   period: float) -> None:
    """Peaks, oscillation, growth (and the position error's periodicity) of the position (pe, n x 3),
    joint (je) and attitude (ae) errors over the window ``sel`` (times ``tw``)."""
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


def _input_metrics(out: dict, sel: np.ndarray, U: np.ndarray, T: np.ndarray, plant: dict) -> None:
    """Rotor thrusts U (n x 4) against the plant's limits and joint torques T (n x 3) over the window."""
    lo, hi = plant["thrust_min"], plant["thrust_max"]
    out["thrust_max_ss"] = _nanmax(U[sel])
    out["thrust_min_ss"] = -_nanmax(-U[sel])
    at_bound = np.any((U <= lo + 1e-6) | (U >= hi - 1e-6), axis=1)
    out["thrust_bound_frac"] = float(np.mean(at_bound))
    tmax = np.max(np.abs(T), axis=1)
    out["torque_max_ss"] = _nanmax(tmax[sel])
    fin = tmax[sel][np.isfinite(tmax[sel])]
    out["torque_p99_ss"] = float(np.percentile(fin, 99)) if fin.size else math.nan


def _theta_metrics(out: dict, sel: np.ndarray, TH: np.ndarray, truth: np.ndarray, bounds) -> None:
    """theta_hat (TH, n x 4) against the true theta: per parameter over the window (and the time on
    the projection box ``bounds``, when projecting), and the normalised estimate error (THETA_ERR_FLOOR)."""
    scale = np.maximum(np.abs(truth), THETA_ERR_FLOOR)
    ok = np.all(np.isfinite(TH), axis=1)
    thw = TH[sel & ok]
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
