"""A run's record read back in blocks of rows: ``timeseries.csv``, ``timing.csv`` and the summary's
reductions, without ever holding the whole record in memory (cosim.record: a spooled record's
rows live in a file; each block is released after use, so memory stays flat in run length).

Every output is the same, byte for byte and bit for bit, as from the whole arrays at once: the
CSV rows are formatted one by one either way (the compiled ``host_native.format_rows``, which
writes each value as ``np.savetxt`` with the same format does; ``np.savetxt`` itself for a block it
leaves to Python), the per-row quantities of the
summary (error norms, squared norms) do not depend on the block, and the reductions over rows
(means, percentiles) run once, over the per-row values of all blocks in order. What is kept is
those per-row values of the steady-state window and the timing (6 doubles a row at most).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Iterator, Optional

import numpy as np

from interfaces import contract
from interfaces.codec import StatusFlag

from .host_native import format_rows

#: the command status bit of a command whose joint torques the law clamped (docs/controller.md)
_TORQUE_LIMITED = int(StatusFlag.JOINT_TORQUE_LIMITED)

#: rows per block (a multiple of the CSV decimation is used: every block starts on a kept row)
BLOCK_ROWS = 4096
#: rows formatted into CSV text at once: the formatter's buffer (32 bytes a value), its bytes and
#: the text are each ~1 MB for the ~110 columns of timeseries.csv, not ~14 MB as for a whole block
FORMAT_ROWS = 256
THETA_NAMES = ("theta_M", "theta_m1", "theta_m2", "theta_i")
THETA_UNITS = ("kg", "kg", "kg", "kg.m2")
#: timeseries.csv columns written as integers (unless one holds a non-finite value)
INT_COLUMNS = ("step", "cmd_step", "cmd_status", "cmd_lost", "cmd_late", "failsafe", "ctrl_flags",
               "rotor_saturated")


def blocks(rec, m: int, rows: int = BLOCK_ROWS) -> Iterator[tuple[int, int]]:
    """(a, b) of consecutive blocks of rows 0..m-1; rows a..b-1 are released after each one."""
    for a in range(0, m, rows):
        b = min(m, a + rows)
        yield a, b
        rec.release(a, b)


def columns(rec, errors: Optional[Callable[[np.ndarray, np.ndarray], tuple]] = None) -> list[tuple]:
    """(name, unit, values by step) of every timeseries.csv column; values None: the step itself, a
    callable ``f(a, b)``: computed for rows a..b-1. ``errors(t, x)`` -> (position, joint) errors
    against the paper's reference r (rows x 3 each; the ``e_paper_*`` columns, written when given)."""
    cols: list = [("step", "1", None), ("t", "s", rec.t)]
    cols += [(v.name, v.unit, rec.x[:, i]) for i, v in enumerate(contract.STATE)]
    cols += [(v.name, v.unit, rec.act[:, i]) for i, v in enumerate(contract.ACTUATOR_INPUTS)]
    cols += [(v.name, v.unit, rec.dist[:, i]) for i, v in enumerate(contract.DISTURBANCE_INPUTS)]
    if rec.n_u == 9:
        for i, (nm, un) in enumerate([("u_vf_x", "N"), ("u_vf_y", "N"), ("u_vf_z", "N"),
                                      ("u_vtau_x", "N.m"), ("u_vtau_y", "N.m"), ("u_vtau_z", "N.m")]):
            cols.append((nm, un, rec.u[:, i]))
    cols += [("cmd_step", "1", rec.cmd_step), ("cmd_status", "1", rec.cmd_status), ("cmd_lost", "1", rec.lost),
             ("cmd_late", "1", rec.late), ("failsafe", "1", rec.failsafe)]
    if errors is not None:
        # errors against the paper's reference r (double, from x), one evaluation per block
        cache: dict = {}

        def paper(k: int, i: int):
            def f(a: int, b: int) -> np.ndarray:
                if cache.get("ab") != (a, b):
                    cache["ab"], cache["e"] = (a, b), errors(rec.t[a:b], rec.x[a:b])
                return cache["e"][k][:, i]
            return f
        cols += [(f"e_paper_rho1_{c}", "m", paper(0, i)) for i, c in enumerate("xyz")]
        cols += [(f"e_paper_delta_{i + 1}", "rad", paper(1, i)) for i in range(3)]
    # errors against the reference the controller tracks (its smooth start; its telemetry, float32 on the wire)
    cols += [(f"e_track_rho1_{c}", "m", rec.tel_position[:, i]) for i, c in enumerate("xyz")]
    cols += [(f"e_track_delta_{i + 1}", "rad", rec.tel_joint[:, i]) for i in range(3)]
    cols += [(f"e_track_att_{c}", "rad", rec.tel_attitude[:, i]) for i, c in enumerate("xyz")]
    cols += [(f"{nm}_hat", un, rec.tel_theta[:, i]) for i, (nm, un) in enumerate(zip(THETA_NAMES, THETA_UNITS))]
    cols += [("s_W", "1", rec.tel_s_w), ("hg", "1", rec.tel_hg), ("ctrl_flags", "1", rec.tel_flags),
             ("constraint_residual_norm", "1", rec.residual), ("rotor_saturated", "1", rec.rotor_saturated),
             ("energy_J", "J", rec.energy)]
    return cols


def _block(v, a: int, b: int) -> np.ndarray:
    if v is None:
        return np.arange(a, b, dtype=np.float64)
    if callable(v):
        return np.asarray(v(a, b), dtype=np.float64)
    return np.asarray(v[a:b], dtype=np.float64)


def _write_blocks(path: Path, rec, header: str, cols: list, fmt: list, step: int = 1) -> Path:
    rows = step * max(1, BLOCK_ROWS // step)
    with open(path, "w") as f:
        f.write(header + "\n")
        for a, b in blocks(rec, rec.m, rows):
            data = np.column_stack([_block(v, a, b) for v in cols])[::step]
            for i in range(0, len(data), FORMAT_ROWS):
                _write_rows(f, data[i:i + FORMAT_ROWS], fmt)
    return path


def _write_rows(f, data: np.ndarray, fmt: list) -> None:
    """Rows ``data`` (rows x cols) as CSV text into ``f``: the compiled formatter (the same bytes
    as ``np.savetxt``), or ``np.savetxt`` for rows it leaves to Python (both format row by row, so
    the text does not depend on where the rows are cut)."""
    text = format_rows(data, fmt)
    if text is None:
        np.savetxt(f, data, fmt=fmt, delimiter=",")
    else:
        f.write(text)


def write_timeseries(path: Path, rec, errors=None, decimation: int = 1) -> Path:
    """timeseries.csv: header ``name [unit]``, one row per control period (every ``decimation``-th),
    doubles with 17 significant digits (exact), NaN where a value is missing (e.g. lost telemetry);
    ``errors(t, x)``: the paper-reference errors of the ``e_paper_*`` columns (see :func:`columns`)."""
    cols = columns(rec, errors)
    header = ",".join(f"{n} [{u}]" for n, u, _ in cols)
    if rec.m == 0:
        path.write_text(header + "\n")
        return path
    dec = max(1, decimation)
    ints = [i for i, (n, _, _) in enumerate(cols) if n in INT_COLUMNS]
    fmt = ["%d" if i in ints else "%.17g" for i in range(len(cols))]
    # integer columns may hold NaN (rotor_saturated of an external FMU): write those as floats
    rows = dec * max(1, BLOCK_ROWS // dec)
    for a, b in blocks(rec, rec.m, rows):
        for i in ints:
            if fmt[i] == "%d" and not np.all(np.isfinite(_block(cols[i][2], a, b)[::dec])):
                fmt[i] = "%.17g"
    return _write_blocks(path, rec, header, [v for _, _, v in cols], fmt, dec)


def write_timing(path: Path, rec) -> Path:
    """timing.csv: the wall-clock measurements of each period (not deterministic)."""
    header = "step [1],state_to_command_latency [us],controller_cycle_time [us],period_start_error [us]"
    return _write_blocks(path, rec, header, [None, rec.latency_us, rec.cycle_time_us, rec.period_start_err_us],
                         ["%d", "%.3f", "%.3f", "%.3f"])


def _nanmax(parts: list) -> float:
    return float(np.nanmax(parts)) if parts else math.nan


def reduce_record(rec, m: int, start_s: float,
                  errors: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]) -> dict:
    """The summary's reductions over rows 0..m-1 of ``rec``, block by block.

    ``errors(t, x)`` -> (position error, joint error), (rows, 3) each. The steady-state window is
    ``t >= start_s`` (all rows if none is). Returns the RMS of the position, joint and attitude
    errors over the window (root of the mean squared norm of the rows without NaN), the largest
    joint error norm in the window, rotor thrust and joint torque extremes, the share of the window's
    samples whose applied command had its joint torques clamped at the actuator limit (status bit
    JOINT_TORQUE_LIMITED), the last theta_hat
    without NaN, the largest residual and hg, the first s_W, and the finite latency, cycle time and
    |period start error| values (for percentiles).
    """
    window = any(bool(np.any(rec.t[a:b] >= start_s)) for a, b in blocks(rec, m))
    sq: dict = {"pe": [], "je": [], "att": []}
    out: dict = {"je_norm": [], "thrust_max": [], "thrust_min": [], "torque_max": [], "residual": [], "hg": [],
                 "latency": [], "cycle": [], "period_err": []}
    limited = [0, 0]     # window samples whose applied command had its joint torques clamped, window samples
    theta_final, s_w = None, math.nan
    finite = {"residual": False, "hg": False}   # as the whole-array form: a maximum only if a value is finite
    for a, b in blocks(rec, m):
        t = rec.t[a:b]
        pe, je = errors(t, rec.x[a:b])
        sel = t >= start_s if window else np.ones(b - a, dtype=bool)
        for key, e in (("pe", pe), ("je", je), ("att", rec.tel_attitude[a:b])):
            e = e[sel]
            ok = np.all(np.isfinite(e), axis=1)
            sq[key].append(np.sum(e[ok] ** 2, axis=1))
        if np.any(sel):
            out["je_norm"].append(np.max(np.linalg.norm(je[sel], axis=1)))
        act = rec.act[a:b]
        out["thrust_max"].append(act[:, 0:4].max())
        out["thrust_min"].append(act[:, 0:4].min())
        out["torque_max"].append(np.abs(act[:, 4:7]).max())
        limited[0] += int(np.count_nonzero(rec.cmd_status[a:b][sel] & _TORQUE_LIMITED))
        limited[1] += int(np.count_nonzero(sel))
        theta = rec.tel_theta[a:b]
        ok_theta = np.all(np.isfinite(theta), axis=1)
        if ok_theta.any():
            theta_final = theta[ok_theta][-1].tolist()
        sw = rec.tel_s_w[a:b]
        if math.isnan(s_w) and np.isfinite(sw).any():
            s_w = float(sw[np.isfinite(sw)][0])
        for key, v in (("residual", rec.residual[a:b]), ("hg", rec.tel_hg[a:b])):
            finite[key] = finite[key] or bool(np.isfinite(v).any())
            if not np.all(np.isnan(v)):
                out[key].append(np.nanmax(v))
        for key, v in (("latency", rec.latency_us[a:b]), ("cycle", rec.cycle_time_us[a:b]),
                       ("period_err", np.abs(rec.period_start_err_us[a:b]))):
            out[key].append(v[np.isfinite(v)])
    nan = math.nan
    res = {}
    for key, parts in sq.items():
        q = np.concatenate(parts) if parts else np.empty(0)
        res[f"rms_{key}"] = float(np.sqrt(np.mean(q))) if len(q) else nan
    res["max_je"] = float(np.max(out["je_norm"])) if out["je_norm"] else nan
    res["thrust_max"] = float(np.max(out["thrust_max"])) if m else nan
    res["thrust_min"] = float(np.min(out["thrust_min"])) if m else nan
    res["torque_max"] = float(np.max(out["torque_max"])) if m else nan
    res["torque_limited_share"] = limited[0] / limited[1] if limited[1] else nan
    res["theta_final"] = theta_final if theta_final is not None else [nan] * 4
    res["s_w"] = s_w
    res["residual_max"] = _nanmax(out["residual"]) if finite["residual"] else nan
    res["hg_max"] = _nanmax(out["hg"]) if finite["hg"] else nan
    for key in ("latency", "cycle", "period_err"):
        res[key] = np.concatenate(out[key]) if out[key] else np.empty(0)
    return res


#: plots of records up to this many rows get every row; longer ones an envelope (plot_rows)
PLOT_ALL_ROWS = 16384


def plot_rows(rec, m: int, signals: Callable[[int, int], np.ndarray], columns_px: int = 800) -> Optional[np.ndarray]:
    """The rows a plot of rows 0..m-1 needs (None: all of them, m <= PLOT_ALL_ROWS).

    M4 aggregation (Jugel et al., "M4: a visualization-oriented time series data aggregation",
    PVLDB 7(10), 2014): per pixel column (``columns_px`` equal spans of rows), the first and last
    row and the rows of each signal's minimum and maximum; a line chart of those rows is the chart
    of all rows at that width. ``signals(a, b)`` -> (b - a, n) the plotted signals of rows a..b-1;
    one set of rows serves all of them (the union), and a row where a signal turns NaN or finite
    is kept (the gaps stay). Sorted row indices.
    """
    if m <= PLOT_ALL_ROWS:
        return None
    edges = np.linspace(0, m, columns_px + 1).astype(np.int64)
    keep = np.zeros(m, dtype=bool)
    keep[edges[:-1]] = True
    keep[np.minimum(edges[1:], m) - 1] = True
    prev_finite = None
    for a, b in blocks(rec, m):
        v = np.asarray(signals(a, b), dtype=np.float64)
        fin = np.isfinite(v)
        turn = fin[1:] != fin[:-1]
        keep[a + 1:b] |= turn.any(axis=1)
        if prev_finite is not None:
            keep[a] |= bool((prev_finite != fin[0]).any())
        prev_finite = fin[-1]
        lo_v, hi_v = np.where(fin, v, np.inf), np.where(fin, v, -np.inf)
        bucket = np.searchsorted(edges, np.arange(a, b), side="right") - 1
        for j in np.unique(bucket):
            i = np.flatnonzero(bucket == j)
            keep[a + i[0] + np.argmin(lo_v[i[0]:i[-1] + 1], axis=0)] = True
            keep[a + i[0] + np.argmax(hi_v[i[0]:i[-1] + 1], axis=0)] = True
    return np.flatnonzero(keep)


class CompactRecord:
    """A record's fields as in-memory copies of rows 0..m-1 (or of the rows ``rows``), made block
    by block on first access (for the plots: only the fields they use are ever held in memory)."""

    def __init__(self, rec, rows: Optional[np.ndarray] = None):
        self._rec = rec
        self._sel = rows
        self.m = rec.m if rows is None else len(rows)
        self.n = self.m
        self.n_u = rec.n_u

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        rec, sel = self._rec, self._sel
        v = getattr(rec, name)
        if isinstance(v, np.ndarray) and v.shape[:1] == (rec.n,):
            copy = np.empty((self.m,) + v.shape[1:], dtype=v.dtype)
            for a, b in blocks(rec, rec.m):
                if sel is None:
                    copy[a:b] = v[a:b]
                else:
                    i, j = np.searchsorted(sel, (a, b))
                    copy[i:j] = v[sel[i:j]]
            v = copy
        setattr(self, name, v)
        return v

    def columns(self, name: str, cols) -> np.ndarray:
        """Columns ``cols`` of field ``name`` (rows as the attribute's), copied block by block without
        holding the field's other columns (the plots need 6 of x's 38)."""
        rec, sel = self._rec, self._sel
        v = getattr(rec, name)
        out = np.empty((self.m, len(cols)), dtype=v.dtype)
        for a, b in blocks(rec, rec.m):
            if sel is None:
                out[a:b] = v[a:b][:, cols]
            else:
                i, j = np.searchsorted(sel, (a, b))
                out[i:j] = v[sel[i:j]][:, cols]
        return out


__all__ = ["BLOCK_ROWS", "CompactRecord", "INT_COLUMNS", "PLOT_ALL_ROWS", "blocks", "columns", "plot_rows", "reduce_record",
           "write_timeseries",
           "write_timing"]
