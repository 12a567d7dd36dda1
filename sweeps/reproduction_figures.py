"""The figures of docs/REPRODUCTION.md (sweeps/reproduction.py), one function a figure, drawn from the
down-sampled traces of the sweeps of :data:`sweeps.sweepdata.PAPER_SWEEPS` (Figs 4-8 of the paper's
Section 4, the Monte Carlo boxes by law, the attitude-reference derivative comparison).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import numpy as np

from sweeps.metrics import THETA_NAMES

from .format import _num, _plt
from .report import _plot_boxes
from .sweepdata import SweepData


def _series_of(d: Optional[SweepData], r: Optional[dict]) -> Optional[dict]:
    return d.series(r) if d is not None else None


def figures(sweeps: dict, fig_dir: Path) -> dict:
    """{figure key: PNG path} of every figure whose data are there, drawn into ``fig_dir``."""
    plt = _plt()
    fig_dir.mkdir(parents=True, exist_ok=True)
    out: dict[str, Path] = {}
    d4 = sweeps.get("sweep_fig4")
    nom = d4.select(**{"disturbance.harmonic.scale": 0}) if d4 else None
    dis = d4.select(**{"disturbance.harmonic.scale": 1}) if d4 else None
    sn, sd = _series_of(d4, nom), _series_of(d4, dis)
    if sn is not None or sd is not None:
        out["fig4"] = _fig4(plt, fig_dir, sn, sd)
    if sd is not None:
        out["fig5"] = _fig5(plt, fig_dir, sd)
    cw, cr = sweeps.get("sweep_cw"), sweeps.get("sweep_cr")
    if any(_series_of(d, r) is not None for d in (cw, cr) if d for r in d.rows):
        out["fig6"] = _fig6(plt, fig_dir, cw, cr)
    if sn is not None or sd is not None:
        out["fig7"] = _fig7(plt, fig_dir, ((sn, nom, "w = 0"), (sd, dis, "disturbed")))
    fa = sweeps.get("fully_actuated")
    if fa and fa.rows and (p := _fig8(plt, fig_dir, fa)) is not None:
        out["fig8"] = p
    for nm, key in (("montecarlo", "mc"), ("montecarlo_nominal", "mc_nominal")):
        mc = sweeps.get(nm)
        if mc and mc.rows:
            p = _plot_boxes(fig_dir, mc.rows, "controller.law")
            if p:
                out[key] = p.rename(fig_dir / f"{nm}_by_law.png")
    for nm, key in (("sweep_attref", "attref"), ("sweep_attref_nominal", "attref_nominal")):
        d = sweeps.get(nm)
        if d and any(_series_of(d, r) is not None for r in d.rows):
            out[key] = _attref(plt, fig_dir, d, key)
    return out


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _fig4(plt, fig_dir: Path, sn: Optional[dict], sd: Optional[dict]) -> Path:
    """Fig 4: the position errors against the paper's reference, nominal and disturbed."""
    fig, ax = plt.subplots(2, 3, figsize=(13, 6), sharex=True)
    for row, (s, lab) in enumerate(((sn, "w = 0"), (sd, "disturbed"))):
        for i, a in enumerate("xyz"):
            if s is not None:
                ax[row, i].plot(s["t"], s["pos"][:, i], lw=0.7)
            ax[row, i].set_title(f"{lab}: e_paper_rho1_{a} [m] (against the paper's r)", fontsize=9)
            ax[row, i].grid(True, alpha=0.3)
    for i in range(3):
        ax[1, i].set_xlabel("t [s]")
    fig.suptitle("Fig 4: position errors, nominal (upper) and disturbed (lower)")
    return _save(plt, fig, fig_dir / "fig4_position_errors.png")


def _fig5(plt, fig_dir: Path, sd: dict) -> Path:
    """Fig 5: rotor thrusts and joint torques of the disturbed run, with their limits."""
    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for i in range(4):
        ax[0].plot(sd["t"], sd["uf"][:, i], lw=0.6, label=f"u_f{i + 1}")
    ax[0].axhline(40, color="k", ls="--", lw=0.8)
    for i in range(3):
        ax[1].plot(sd["t"], sd["tau"][:, i], lw=0.6, label=f"u_tau{i + 1}")
    for v in (-2, 2):
        ax[1].axhline(v, color="k", ls="--", lw=0.8)
    ax[0].set_ylabel("rotor thrust [N]")
    ax[1].set_ylabel("joint torque [N m]")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7, loc="upper right")
    ax[1].set_xlabel("t [s]")
    fig.suptitle("Fig 5: control inputs, disturbed")
    return _save(plt, fig, fig_dir / "fig5_inputs.png")


def _fig6(plt, fig_dir: Path, cw: Optional[SweepData], cr: Optional[SweepData]) -> Path:
    """Fig 6: error norms over c_w (upper row) and C_R (lower row), with the metrics' window start."""
    fig, ax = plt.subplots(2, 3, figsize=(14, 7), sharex=True)
    start = math.nan
    for row, (d, key, vals, lab) in enumerate(((cw, "controller.c_w", (0, 0.1, 0.2), "c_w"),
                                               (cr, "controller.C_R_scale", (0.5, 1, 2), "C_R x"))):
        for v in vals:
            r = d.select(**{key: v}) if d else None
            s = _series_of(d, r)
            if s is None:
                continue
            for j, k in enumerate(("pos", "joint", "att")):
                ax[row, j].plot(s["t"], np.linalg.norm(s[k], axis=1), lw=0.7, label=f"{lab} {v}")
            start = _num(r.get("steady_state_start_s"))
        if d and math.isfinite(start):  # the metrics' window: the initial error lies before it
            for j in range(3):
                ax[row, j].axvline(start, color="k", ls=":", lw=0.8)
        for j, t in enumerate(("|rho1 - r| (paper's reference) [m]", "|delta - r| (paper's reference) [rad]",
                               "|attitude error| (controller's) [rad]")):
            ax[row, j].set_title(t, fontsize=9)
            ax[row, j].grid(True, alpha=0.3)
            if ax[row, j].get_legend_handles_labels()[0]:
                ax[row, j].legend(fontsize=7)
    for j in range(3):
        ax[1, j].set_xlabel("t [s]")
    fig.suptitle("Fig 6: error norms, upper row c_w, lower row C_R (disturbed; dotted: start of the "
                 "steady-state window)")
    return _save(plt, fig, fig_dir / "fig6_error_norms.png")


def _fig7(plt, fig_dir: Path, rows: tuple) -> Path:
    """Fig 7: theta_hat against the true theta; ``rows``: (series, run row, label) nominal and disturbed."""
    fig, ax = plt.subplots(2, 4, figsize=(15, 6), sharex=True)
    for row, (s, r, lab) in enumerate(rows):
        for i, n in enumerate(THETA_NAMES):
            if s is not None:
                ax[row, i].plot(s["t"], s["theta"][:, i], lw=0.7)
                ax[row, i].axhline(_num(r.get(f"{n}_true")), color="k", ls="--", lw=0.8)
            ax[row, i].set_title(f"{lab}: {n}", fontsize=9)
            ax[row, i].grid(True, alpha=0.3)
    fig.suptitle("Fig 7: theta_hat (solid) against the true theta (dashed)")
    return _save(plt, fig, fig_dir / "fig7_theta_hat.png")


def _fig8(plt, fig_dir: Path, fa: SweepData) -> Optional[Path]:
    """Fig 8: the estimate error of the fully actuated run over its steady-state window (None: no trace)."""
    r = fa.rows[0]
    s = _series_of(fa, r)
    if s is None or not len(s["t"]):
        return None
    start = _num(r.get("steady_state_start_s"))
    sel = s["t"] >= (start if math.isfinite(start) else 0)
    fig, ax = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    for i, n in enumerate(THETA_NAMES):
        ax[i].plot(s["t"][sel], s["theta"][sel, i] - _num(r.get(f"{n}_true")), lw=0.7)
        ax[i].axhline(0, color="k", lw=0.6)
        ax[i].set_ylabel(f"{n} error")
        ax[i].grid(True, alpha=0.3)
    ax[-1].set_xlabel("t [s]")
    fig.suptitle("Fig 8: estimate error theta_hat - theta, fully actuated, steady-state window")
    return _save(plt, fig, fig_dir / "fig8_estimate_error.png")


def _attref(plt, fig_dir: Path, d: SweepData, key: str) -> Path:
    """Error norms of each attitude-reference derivative mode (``key``: attref or attref_nominal)."""
    fig, ax = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    for r in d.rows:
        s = _series_of(d, r)
        if s is None:
            continue
        lab = f"{r.get('controller.attitude_reference_derivative')} ({r.get('status')})"
        for j, k in enumerate(("pos", "att", "joint")):
            ax[j].plot(s["t"], np.linalg.norm(s[k], axis=1), lw=0.7, label=lab)
    for j, t in enumerate(("|position error| [m]", "|attitude error| [rad]", "|joint error| [rad]")):
        ax[j].set_ylabel(t)
        ax[j].grid(True, alpha=0.3)
        if ax[j].get_legend_handles_labels()[0]:
            ax[j].legend(fontsize=7)
    ax[-1].set_xlabel("t [s]")
    fig.suptitle(f"attitude-reference derivative ({'w = 0' if key.endswith('nominal') else 'disturbed'})")
    return _save(plt, fig, fig_dir / f"{key}.png")
