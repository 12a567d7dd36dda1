"""The plots of one run (``mrs run`` / ``mrs demo``): what a control engineer checks first.

    files = write_plots(out_dir, scenario, run_result)

Six PNGs (matplotlib, Agg backend), each drawn from the run record (``cosim.orchestrator.RunRecord``):

* ``tracking.png``: reference against actual for rho1 (x, y, z) and the joints: the paper's
  reference r (Sec. 4.1, dashed), the reference the controller tracks (the smooth start blended
  into r over ``reference_blend_s``; actual minus the controller's error telemetry, dotted) and the
  plant's value. ``delta_1`` (a ramp w3 t) is drawn wrapped to (-pi, pi].
* ``tracking_errors.png``: errors against the paper's reference (``e_paper_*``: position and
  joints, recomputed in double) and the controller's attitude error (``e_track_att_*``, the only
  attitude error there is), over the whole run (left, the start-up sets that scale) and over the
  metrics window alone (right, its own scale; the title gives the RMS the summary reports).
* ``inputs.png``: rotor thrusts with the plant's thrust bounds (``thrust_min``, ``thrust_max``,
  40 N by default) and joint torques with the paper's Fig 5 bound (|u_tau| < 2 N m), over the
  whole run and the last ``ZOOM_S`` seconds (where the four thrust traces are told apart).
* ``theta_hat.png``: the controller's estimate theta_hat against the plant's true value
  theta_true, with the projection box (``controller.theta_bounds``) when adaptation projects.
* ``trajectory.png``: the x-y path of rho1 against the paper's reference.
* ``disturbance.png``: the disturbance input applied to the plant (w_1f, w_1tau, w_2tau).

The metrics window (``metrics.steady_state_start_s`` to the end) is shaded on every time axis.
Legends sit outside the axes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.runner import THETA_NAMES, THETA_UNITS, paper_reference, rms_norm, trim_heap
from interfaces import contract
from interfaces.signals import PAPER_TORQUE_BOUND_NM, wrap_angle

#: Length of the zoomed time axis (the end of the run), seconds.
ZOOM_S = 2.0
_WINDOW = dict(color="tab:green", alpha=0.08, lw=0)
_DPI = 90
#: pixel columns of the per-line M4 envelope (_m4_rows): more than any time axis is wide (the widest
#: figure is 12 in at _DPI: 1080 px for two axes side by side, 900 px for 10 in and one axis)
_COLUMNS = 1000


@dataclass
class RunSignals:
    """The signals the plots draw, rows of the record (n = steps run).

    t (n,); rho (n, 3), delta (n, 3): plant state; r_rho, r_delta (n, 3): the paper's reference;
    e_track_rho, e_track_delta, e_track_att (n, 3): the controller's telemetry errors (NaN where
    lost); thrust (n, 4), torque (n, 3), w (n, 9): inputs applied to the plant; theta_hat (n, 4);
    theta_true (4,); theta_box (4, 2) or None; thrust_bounds (lo, hi); window_s: metrics start.
    """

    t: np.ndarray
    rho: np.ndarray
    delta: np.ndarray
    r_rho: np.ndarray
    r_delta: np.ndarray
    e_track_rho: np.ndarray
    e_track_delta: np.ndarray
    e_track_att: np.ndarray
    thrust: np.ndarray
    torque: np.ndarray
    w: np.ndarray
    theta_hat: np.ndarray
    theta_true: np.ndarray
    theta_box: object
    thrust_bounds: tuple
    window_s: float
    title: str

    @property
    def e_paper_rho(self) -> np.ndarray:
        return self.rho - self.r_rho

    @property
    def e_paper_delta(self) -> np.ndarray:
        return self.delta - self.r_delta


def signals(scn, res) -> RunSignals:
    """Collect the plotted signals of run result ``res`` of scenario ``scn``."""
    from interfaces.controller_params import params_from_scenario
    from dynamics.modules import PlantParams

    rec = res.record
    m = rec.m
    params = params_from_scenario(scn.controller)
    plant = PlantParams.from_dict(scn.plant.parameter_values())
    t = rec.t[:m]
    rho_cols = list(range(contract.N_X))[contract.state_slice("rho1")]
    delta_cols = [contract.STATE_INDEX[f"delta_{i}"] for i in (1, 2, 3)]
    # the 6 state columns drawn, not all 38 (a CompactRecord copies just those)
    drawn = rec.columns("x", rho_cols + delta_cols) if hasattr(rec, "columns") else rec.x[:m][:, rho_cols + delta_cols]
    rho, delta = np.hsplit(drawn, [len(rho_cols)])
    r_rho, r_delta = paper_reference(params, t)
    box = np.asarray(params.theta_bounds, float) if getattr(params, "adaptation", "") == "projection" else None
    return RunSignals(
        t=t, rho=rho, delta=delta,
        r_rho=r_rho, r_delta=r_delta,
        e_track_rho=rec.tel_position[:m], e_track_delta=rec.tel_joint[:m], e_track_att=rec.tel_attitude[:m],
        thrust=rec.act[:m, [contract.ACTUATOR_NAMES.index(f"u_f{i}") for i in (1, 2, 3, 4)]],
        torque=rec.act[:m, [contract.ACTUATOR_NAMES.index(f"u_tau{i}") for i in (1, 2, 3)]],
        w=rec.dist[:m],
        theta_hat=rec.tel_theta[:m], theta_true=np.asarray(plant.theta_true(), float),
        theta_box=box, thrust_bounds=(plant.thrust_min, plant.thrust_max),
        window_s=float(scn.steady_state_start_s),
        title=f"{scn.name} ({'in-process' if res.in_process else res.mode}, {params.variant})")


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _m4_rows(t: np.ndarray, y: np.ndarray, columns: int = _COLUMNS):
    """The rows of one line (t ascending (n,), y (n,)) its chart at ``columns`` pixel columns needs:
    all of them (a slice) for a short line, else M4 (Jugel et al., "M4: a visualization-oriented
    time series data aggregation", PVLDB 7(10), 2014) on this line alone: per column of equal time
    span its first and last row and the rows of its minimum and maximum (the first of ties), and
    the rows on either side of a change between NaN and finite (the gaps stay). The chart of those
    rows is the chart of all rows at that width, drawn from at most 4 ``columns`` points instead of
    n, so the memory a figure takes no longer grows with the run (record_io.plot_rows already made
    the rows of all the plotted signals one union, which is what the rows here are taken from)."""
    n = len(t)
    if n <= 4 * columns or not t[-1] > t[0]:
        return slice(None)
    col = np.minimum(((t - t[0]) * (columns / (t[-1] - t[0]))).astype(np.int64), columns - 1)
    starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
    bucket = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, n]))
    keep = np.zeros(n, bool)
    keep[starts] = True
    keep[np.r_[starts[1:], n] - 1] = True
    fin = np.isfinite(y)
    turn = fin[1:] != fin[:-1]
    keep[1:] |= turn
    keep[:-1] |= turn
    for v, reduce in ((np.where(fin, y, np.inf), np.minimum), (np.where(fin, y, -np.inf), np.maximum)):
        at = np.flatnonzero(v == reduce.reduceat(v, starts)[bucket])
        keep[at[np.unique(bucket[at], return_index=True)[1]]] = True
    return np.flatnonzero(keep)


def _line(ax, t: np.ndarray, y: np.ndarray, *fmt, **kw):
    """``ax.plot(t, y, *fmt, **kw)`` of the rows the chart needs (:func:`_m4_rows`)."""
    sel = _m4_rows(t, y)
    return ax.plot(t[sel], y[sel], *fmt, **kw)


def _shade_window(ax, s: RunSignals) -> None:
    if len(s.t) and s.window_s < s.t[-1]:
        ax.axvspan(s.window_s, s.t[-1], **_WINDOW)


def _zoom_mask(s: RunSignals) -> np.ndarray:
    return s.t >= (s.t[-1] - ZOOM_S) if len(s.t) else np.zeros(0, bool)


def _zoom_xlim(ax, s: RunSignals) -> None:
    if len(s.t):
        ax.set_xlim(max(s.t[0], s.t[-1] - ZOOM_S), s.t[-1])


def _window_mask(s: RunSignals) -> np.ndarray:
    sel = s.t >= s.window_s
    return sel if sel.any() else np.ones(len(s.t), bool)


def _legend_right(ax, **kw) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False, borderaxespad=0.0, **kw)


def _fit_ylim(ax, arrays, pad: float = 0.08) -> None:
    """Y limits from the finite values of ``arrays`` (the drawn data, not the reference lines)."""
    vals = np.concatenate([np.ravel(a)[np.isfinite(np.ravel(a))] for a in arrays] or [np.zeros(0)])
    if not len(vals):
        return
    lo, hi = float(vals.min()), float(vals.max())
    span = hi - lo if hi > lo else max(abs(hi), 1e-9)
    ax.set_ylim(lo - pad * span, hi + pad * span)


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=_DPI, bbox_inches="tight")
    _plt().close(fig)
    return path


def _window_patch():
    from matplotlib.patches import Patch

    return Patch(label="metrics window", **_WINDOW)


# ------------------------------------------------------------------------------------------------
# the figures
# ------------------------------------------------------------------------------------------------
def plot_tracking(s: RunSignals, path: Path) -> Path:
    """tracking.png: reference against actual, rho1 x/y/z (left) and delta_1..3 (right)."""
    plt = _plt()
    fig, ax = plt.subplots(3, 2, figsize=(12, 7.5), sharex=True)
    r_track_rho = s.rho - s.e_track_rho
    r_track_delta = s.delta - s.e_track_delta
    for i, a in enumerate("xyz"):
        _reference_axis(ax[i, 0], s, s.rho[:, i], s.r_rho[:, i], r_track_rho[:, i], f"rho1_{a} [m]")
    for i in range(3):
        act, ref, trk = s.delta[:, i], s.r_delta[:, i], r_track_delta[:, i]
        label = f"delta_{i + 1} [rad]"
        if i == 0:   # the paper's joint-1 reference is a ramp w3 t: wrap so the error scale shows
            act, ref, trk = wrap_angle(act), wrap_angle(ref), wrap_angle(trk)
            label = "delta_1 [rad], wrapped to (-pi, pi]"
        _reference_axis(ax[i, 1], s, act, ref, trk, label)
    for a in ax[-1]:
        a.set_xlabel("t [s]")
    handles, labels = ax[0, 0].get_legend_handles_labels()
    fig.legend(handles + [_window_patch()], labels + ["metrics window"], loc="upper center", ncol=4,
               bbox_to_anchor=(0.5, 1.0), frameon=False, fontsize=9)
    fig.suptitle(f"reference against actual: {s.title}", y=1.04)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _save(fig, path)


def _reference_axis(ax, s: RunSignals, actual, paper, tracked, ylabel: str) -> None:
    _line(ax, s.t, paper, "k--", lw=1.0, label="paper reference r")
    _line(ax, s.t, tracked, color="tab:orange", ls=":", lw=1.4, label="tracked reference (smooth start)")
    _line(ax, s.t, actual, color="tab:blue", lw=1.0, label="actual")
    _shade_window(ax, s)
    ax.set_ylabel(ylabel, fontsize=9)
    ax.grid(True, alpha=0.3)


def plot_errors(s: RunSignals, path: Path) -> Path:
    """tracking_errors.png: e_paper position/joint and e_track attitude; whole run | metrics window."""
    plt = _plt()
    rows = [(s.e_paper_rho, [f"e_paper_rho1_{a}" for a in "xyz"], "position error\nrho1 - r (paper) [m]", "m"),
            (s.e_paper_delta, [f"e_paper_delta_{i}" for i in (1, 2, 3)], "joint error\ndelta - r (paper) [rad]", "rad"),
            (s.e_track_att, [f"e_track_att_{a}" for a in "xyz"], "attitude error\n(controller's) [rad]", "rad")]
    fig, ax = plt.subplots(3, 2, figsize=(12, 7.5), sharex="col")
    win = _window_mask(s)
    for r, (e, names, ylabel, unit) in enumerate(rows):
        for i, nm in enumerate(names):
            _line(ax[r, 0], s.t, e[:, i], lw=0.9, label=nm)
            _line(ax[r, 1], s.t[win], e[win, i], lw=0.9, label=nm)
        _shade_window(ax[r, 0], s)
        ax[r, 0].set_ylabel(ylabel, fontsize=9)
        _fit_ylim(ax[r, 1], [e[win]])
        ax[r, 1].set_title(f"RMS over the window {rms_norm(e[win]):.4g} {unit}", fontsize=9)
        for a in ax[r]:
            a.axhline(0.0, color="k", lw=0.6)
            a.grid(True, alpha=0.3)
        _legend_right(ax[r, 1])
    ax[0, 0].set_title("whole run (metrics window shaded)", fontsize=9)
    ax[-1, 0].set_xlabel("t [s]")
    ax[-1, 1].set_xlabel(f"t [s] (metrics window, t >= {s.window_s:g} s)")
    fig.suptitle(f"tracking errors: {s.title}")
    fig.tight_layout()
    return _save(fig, path)


def plot_inputs(s: RunSignals, path: Path) -> Path:
    """inputs.png: rotor thrusts and joint torques with their bounds; whole run | last ZOOM_S s."""
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(12, 6.5), sharex="col")
    zoom = _zoom_mask(s)
    lo, hi = s.thrust_bounds
    for c, sel in enumerate((np.ones(len(s.t), bool), zoom)):
        for i in range(4):
            _line(ax[0, c], s.t[sel], s.thrust[sel, i], lw=0.9, label=f"u_f{i + 1}")
        ax[0, c].axhline(hi, color="tab:red", ls="--", lw=1.0, label=f"thrust_max {hi:g} N")
        ax[0, c].axhline(lo, color="tab:red", ls="-.", lw=1.0, label=f"thrust_min {lo:g} N")
        for i in range(3):
            _line(ax[1, c], s.t[sel], s.torque[sel, i], lw=0.9, label=f"u_tau{i + 1}")
        for sign in (1, -1):
            ax[1, c].axhline(sign * PAPER_TORQUE_BOUND_NM, color="tab:red", ls="--", lw=1.0,
                             label=f"paper Fig 5 bound +/-{PAPER_TORQUE_BOUND_NM:g} N m" if sign > 0 else None)
        for a in ax[:, c]:
            _shade_window(a, s)
            a.grid(True, alpha=0.3)
    _zoom_xlim(ax[0, 1], s)
    ax[0, 0].set_ylabel("rotor thrust [N]")
    ax[1, 0].set_ylabel("joint torque [N m]")
    ax[0, 0].set_title("whole run (metrics window shaded)", fontsize=9)
    ax[0, 1].set_title(f"last {ZOOM_S:g} s", fontsize=9)
    ax[1, 0].set_xlabel("t [s]")
    ax[1, 1].set_xlabel("t [s]")
    _legend_right(ax[0, 1])
    _legend_right(ax[1, 1])
    fig.suptitle(f"plant inputs as applied: {s.title}")
    fig.tight_layout()
    return _save(fig, path)


def plot_theta(s: RunSignals, path: Path) -> Path:
    """theta_hat.png: the controller's estimate against the true value, with the projection box."""
    plt = _plt()
    fig, ax = plt.subplots(4, 1, figsize=(10, 8.5), sharex=True)
    for i, (nm, un) in enumerate(zip(THETA_NAMES, THETA_UNITS)):
        a = ax[i]
        _line(a, s.t, s.theta_hat[:, i], color="tab:blue", lw=1.0, label="theta_hat (controller's estimate)")
        a.axhline(s.theta_true[i], color="k", ls="--", lw=1.0, label="theta_true (plant)")
        if s.theta_box is not None:
            lo, hi = s.theta_box[i]
            a.axhline(lo, color="tab:red", ls="-.", lw=1.0, label="projection box (theta_bounds)")
            a.axhline(hi, color="tab:red", ls="-.", lw=1.0)
        _shade_window(a, s)
        a.set_ylabel(f"{nm} [{un}]", fontsize=9)
        a.grid(True, alpha=0.3)
    handles, labels = ax[0].get_legend_handles_labels()
    fig.legend(handles + [_window_patch()], labels + ["metrics window"], loc="upper center", ncol=4,
               bbox_to_anchor=(0.5, 1.0), frameon=False, fontsize=9)
    ax[-1].set_xlabel("t [s]")
    box = "" if s.theta_box is not None else " (no projection: adaptation is not 'projection')"
    fig.suptitle(f"parameter estimate: {s.title}{box}", y=1.03)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _save(fig, path)


def plot_trajectory(s: RunSignals, path: Path) -> Path:
    """trajectory.png: rho1 in the x-y plane against the paper's reference."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 7))
    win = _window_mask(s)
    ax.plot(s.r_rho[:, 0], s.r_rho[:, 1], "k--", lw=1.0, label="paper reference r (x, y)")
    ax.plot(s.rho[~win, 0], s.rho[~win, 1], color="tab:blue", lw=0.8, alpha=0.45, label="actual, before the window")
    ax.plot(s.rho[win, 0], s.rho[win, 1], color="tab:blue", lw=1.1, label="actual, metrics window")
    ax.plot(s.rho[0, 0], s.rho[0, 1], "o", color="tab:blue", label=f"start (t = {s.t[0]:g} s)")
    ax.plot(s.r_rho[0, 0], s.r_rho[0, 1], "ks", mfc="none", label="r(0)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("rho1_x [m] (world)")
    ax.set_ylabel("rho1_y [m] (world)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=8, frameon=False)
    ax.set_title(f"UAV position, x-y: {s.title}", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_disturbance(s: RunSignals, path: Path) -> Path:
    """disturbance.png: w_1f [N], w_1tau [N m], w_2tau [N m] applied; whole run | last ZOOM_S s."""
    plt = _plt()
    names = contract.DISTURBANCE_NAMES
    groups = [("w_1f", "UAV force w_1f [N]"), ("w_1tau", "UAV torque w_1tau [N m]"), ("w_2tau", "joint torque w_2tau [N m]")]
    fig, ax = plt.subplots(3, 2, figsize=(12, 7), sharex="col")
    zoom = _zoom_mask(s)
    for r, (prefix, ylabel) in enumerate(groups):
        idx = [i for i, n in enumerate(names) if n.startswith(prefix + "_")]
        for c, sel in enumerate((np.ones(len(s.t), bool), zoom)):
            for label, cols in _distinct_columns(s.w, idx, names):
                _line(ax[r, c], s.t[sel], s.w[sel][:, cols[0]], lw=0.9, label=label)
            _shade_window(ax[r, c], s)
            ax[r, c].grid(True, alpha=0.3)
        ax[r, 0].set_ylabel(ylabel, fontsize=9)
        _legend_right(ax[r, 1])
    _zoom_xlim(ax[0, 1], s)
    ax[0, 0].set_title("whole run (metrics window shaded)", fontsize=9)
    ax[0, 1].set_title(f"last {ZOOM_S:g} s", fontsize=9)
    ax[-1, 0].set_xlabel("t [s]")
    ax[-1, 1].set_xlabel("t [s]")
    fig.suptitle(f"disturbance input: {s.title}")
    fig.tight_layout()
    return _save(fig, path)


def _distinct_columns(w: np.ndarray, idx: list, names) -> list:
    """[(label, [columns])]: columns of ``w`` with identical values drawn once, labelled 'a = b = c'."""
    groups: list = []
    for i in idx:
        for g in groups:
            if np.array_equal(w[:, g[0]], w[:, i], equal_nan=True):
                g.append(i)
                break
        else:
            groups.append([i])
    return [(" = ".join(names[i] for i in g), g) for g in groups]


def write_plots(out: Path, scn, res) -> list[Path]:
    """Every plot of the run into folder ``out``; returns the files (none for an empty record)."""
    if res.record.m == 0:
        return []
    s = signals(scn, res)
    out = Path(out)
    files = []
    for plot, name in ((plot_tracking, "tracking.png"), (plot_errors, "tracking_errors.png"),
                       (plot_inputs, "inputs.png"), (plot_theta, "theta_hat.png"),
                       (plot_trajectory, "trajectory.png"), (plot_disturbance, "disturbance.png")):
        files.append(plot(s, out / name))
        # a closed figure is a reference cycle (figure, canvas, renderer, artists): collect it and
        # return its buffers, or each figure's memory stacks on the last one's (~6-20 MB each)
        trim_heap()
    return files
