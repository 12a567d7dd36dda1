"""Reports from sweep outputs: ``DIR/report.md`` of one sweep, and ``docs/REPRODUCTION.md``.

    mrs report sweep DIR                    # rewrite DIR/results.csv and DIR/report.md (+ PNGs)
    mrs report reproduction --runs ROOT     # docs/REPRODUCTION.md from the sweeps under ROOT
           [--out docs/REPRODUCTION.md] [--figures DIR] [--run [--in-process] [--quick] [--workers N]]

``reproduction`` finds the sweep output folders under ROOT by the sweep name in their
``sweep.json`` (sweep_fig4, sweep_cw, sweep_cr, fully_actuated, montecarlo, sweep_attref,
sweep_attref_nominal), evaluates every claim of spec section 4 against the measured numbers with
the rules in :data:`RULES` and writes, per claim, the paper's statement, our number, agree /
partly / disagree / not measured, and the reason. The file is generated, never written by hand:
it records the command, the commit and the runs it was made from. ``--run`` first runs (or
resumes) every sweep it needs into ROOT (:data:`PAPER_SWEEPS`).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np

from sweeps.sweep import (
    MANIFEST_FILE, RESULTS_FILE, RUNS_SUBDIR, THETA_ERR_FLOOR, THETA_NAMES, read_results, read_timeseries,
)

__all__ = ["write_sweep_report", "write_reproduction", "evaluate_claims", "find_sweeps", "RULES", "PAPER_SWEEPS",
           "add_parser", "run"]

ROOT = Path(__file__).resolve().parents[1]

# ================================================================================================
# formatting helpers
# ================================================================================================


def _f(v: Any, nd: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not math.isfinite(v):
            return "-"
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
            return f"{v:.{nd}g}"
        return f"{v:.{nd}g}" if abs(v) < 1 else f"{v:.{max(nd, len(str(int(abs(v)))))}g}"
    return str(v)


def _num(v: Any) -> float:
    try:
        f = float(v)
        return f if math.isfinite(f) else math.nan
    except (TypeError, ValueError):
        return math.nan


def _md_table(header: list, rows: list) -> str:
    def esc(s: Any) -> str:
        return str(s).replace("|", "\\|").replace("\n", " ")
    out = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _read_json(p: Path) -> Optional[dict]:
    try:
        return json.loads(Path(p).read_text())
    except (OSError, ValueError):
        return None


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _value_label(v: Any) -> str:
    return json.dumps(v) if isinstance(v, (list, dict)) else str(v)


# ================================================================================================
# one sweep: DIR/report.md
# ================================================================================================
_RUN_COLUMNS = (
    ("status", "status", None),
    ("rms_position_error_m", "pos RMS [m]", 3),
    ("pos_osc", "pos osc [m]", 3),
    ("rms_joint_error_rad", "joint RMS [rad]", 3),
    ("joint_max_ss", "joint max [rad]", 3),
    ("rms_attitude_error_rad", "att RMS [rad]", 3),
    ("att_osc", "att osc [rad]", 3),
    ("max_rotor_thrust_N", "thrust max [N]", 3),
    ("torque_max_ss", "|tau| max ss [N m]", 3),
    ("max_joint_torque_Nm", "|tau| max run [N m]", 3),
    ("theta_err_rms_ss", "theta err", 3),
    ("sim_s", "sim [s]", 4),
    ("run_wall_s", "wall [s]", 3),
)
_METRIC_PLOTS = (("rms_position_error_m", "position RMS [m]"), ("pos_osc", "position osc [m]"),
                 ("rms_joint_error_rad", "joint RMS [rad]"), ("joint_max_ss", "joint max, steady state [rad]"),
                 ("rms_attitude_error_rad", "attitude RMS [rad]"), ("att_osc", "attitude osc [rad]"),
                 ("theta_err_rms_ss", "estimate error (normalised)"), ("torque_max_ss", "|tau| max, steady state [N m]"))
_MAX_OVERLAY = 10


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _error_norm_series(run_dir: Path) -> Optional[dict]:
    cols = ["t", "e_rho1_x", "e_rho1_y", "e_rho1_z", "e_delta_1", "e_delta_2", "e_delta_3", "e_att_x", "e_att_y",
            "e_att_z", *(f"{n}_hat" for n in THETA_NAMES), "u_f1", "u_f2", "u_f3", "u_f4", "u_tau1", "u_tau2", "u_tau3"]
    p = run_dir / "timeseries.csv"
    if not p.is_file():
        return None
    try:
        ts = read_timeseries(p, cols)
    except (KeyError, ValueError, OSError):
        return None
    stack = lambda names: np.column_stack([ts[c] for c in names])  # noqa: E731
    return {"t": ts["t"], "pos": stack(["e_rho1_x", "e_rho1_y", "e_rho1_z"]),
            "joint": stack(["e_delta_1", "e_delta_2", "e_delta_3"]), "att": stack(["e_att_x", "e_att_y", "e_att_z"]),
            "theta": stack([f"{n}_hat" for n in THETA_NAMES]), "uf": stack(["u_f1", "u_f2", "u_f3", "u_f4"]),
            "tau": stack(["u_tau1", "u_tau2", "u_tau3"])}


def _run_label(row: dict, keys: list) -> str:
    parts = [f"{k.split('.')[-1]}={_value_label(row.get(k))}" for k in keys if row.get(k) is not None]
    return ", ".join(parts) or str(row.get("run"))


def _plot_metrics_vs(out_dir: Path, rows: list, key: str, others: list) -> Optional[Path]:
    vals = [r.get(key) for r in rows]
    if not all(_is_num(v) for v in vals if v is not None) or len({v for v in vals if v is not None}) < 2:
        return None
    plt = _plt()
    groups: dict[str, list] = {}
    for r in rows:
        groups.setdefault(_run_label(r, others) if others else "", []).append(r)
    many = len({v for v in vals if v is not None}) > 8
    fig, axes = plt.subplots(2, 4, figsize=(15, 6.5))
    for ax, (m, lab) in zip(axes.flat, _METRIC_PLOTS):
        for g, rs in groups.items():
            pts = sorted((r[key], _num(r.get(m))) for r in rs if _is_num(r.get(key)))
            if not pts:
                continue
            xs, ys = zip(*pts)
            if many or len(groups) > 6:
                ax.plot(xs, ys, "o", ms=4, label=g or None, alpha=0.7)
            else:
                ax.plot(xs, ys, "o-", label=g or None)
            for r in rs:  # failed runs: a cross at the value they reached
                if r.get("status") != "ok" and _is_num(r.get(key)) and math.isfinite(_num(r.get(m))):
                    ax.plot(r[key], _num(r[m]), "rx", ms=9)
        ax.set_xlabel(key)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    if any(groups) and len(groups) <= 6:
        axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"metrics against {key} (red x: run did not finish)")
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.09, top=0.92, wspace=0.32, hspace=0.32)
    path = out_dir / f"metrics_vs_{key.replace('.', '_')}.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _plot_boxes(out_dir: Path, rows: list, key: str) -> Optional[Path]:
    cats = list(dict.fromkeys(_value_label(r.get(key)) for r in rows if r.get(key) is not None))
    if len(cats) < 2:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(15, 4))
    for ax, (m, lab) in zip(axes, (_METRIC_PLOTS[0], _METRIC_PLOTS[2], _METRIC_PLOTS[4], _METRIC_PLOTS[6])):
        def keep(r):  # no estimate without adaptation
            return not (m.startswith("theta") and (r.get("controller.adaptation") == "off" or r.get("controller.law") == "pd"))
        data = [[_num(r.get(m)) for r in rows if _value_label(r.get(key)) == c and r.get("status") == "ok"
                 and math.isfinite(_num(r.get(m))) and keep(r)] for c in cats]
        ax.boxplot([d if d else [math.nan] for d in data], showfliers=True)
        ax.set_xticks(range(1, len(cats) + 1), [f"{c}\n(n={len(d)})" for c, d in zip(cats, data)], fontsize=8)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"distributions by {key} (finished runs only)")
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.15, top=0.88, wspace=0.3)
    path = out_dir / f"distribution_by_{key.replace('.', '_')}.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _plot_overlays(out_dir: Path, rows: list, keys: list, start: Optional[float]) -> list:
    series = []
    for r in rows[:_MAX_OVERLAY]:
        s = _error_norm_series(out_dir / RUNS_SUBDIR / str(r["run"]))
        if s is not None and len(s["t"]):
            series.append((r, s))
    if not series:
        return []
    plt = _plt()
    files = []
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for r, s in series:
        lab = _run_label(r, keys) + ("" if r.get("status") == "ok" else f" ({r.get('status')})")
        for ax, k in zip(axes, ("pos", "joint", "att")):
            ax.plot(s["t"], np.linalg.norm(s[k], axis=1), lw=0.8, label=lab)
    for ax, lab in zip(axes, ("|position error| [m]", "|joint error| [rad]", "|attitude error| [rad]")):
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        if start is not None:
            ax.axvline(start, color="k", ls=":", lw=0.8)
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t [s] (dotted: start of the steady-state window)")
    fig.tight_layout()
    files.append(out_dir / "error_norms.png")
    fig.savefig(files[-1], dpi=80)
    plt.close(fig)
    fig, axes = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    for r, s in series:
        for i, ax in enumerate(axes):
            line, = ax.plot(s["t"], s["theta"][:, i], lw=0.8, label=_run_label(r, keys))
            truth = _num(r.get(f"{THETA_NAMES[i]}_true"))
            if math.isfinite(truth):
                ax.axhline(truth, color=line.get_color(), ls="--", lw=0.6)
    for i, ax in enumerate(axes):
        ax.set_ylabel(THETA_NAMES[i] + "_hat")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t [s] (dashed: true value)")
    fig.tight_layout()
    files.append(out_dir / "theta_hat.png")
    fig.savefig(files[-1], dpi=80)
    plt.close(fig)
    return files


def write_sweep_report(out_dir: Union[str, Path]) -> Path:
    """``DIR/report.md`` with tables and PNG plots from ``DIR/sweep.json`` and ``DIR/results.csv``."""
    out_dir = Path(out_dir)
    manifest = _read_json(out_dir / MANIFEST_FILE) or {}
    rows = read_results(out_dir / RESULTS_FILE)
    keys = list(manifest.get("varied_keys", []))
    counts: dict[str, int] = {}
    for r in rows:
        counts[r.get("status") or "?"] = counts.get(r.get("status") or "?", 0) + 1
    opts = manifest.get("options", {})
    git = manifest.get("git", {})
    L = [f"# Sweep `{manifest.get('sweep', out_dir.name)}`", ""]
    if manifest.get("description"):
        L += [manifest["description"], ""]
    L += [
        f"- sweep file: `{manifest.get('source')}`; base scenario: `{manifest.get('base')}`",
        f"- path: **{manifest.get('path')}**; workers: {opts.get('workers')}"
        + (f" at {opts['scheduler']}" if opts.get("scheduler") else " (LocalCluster)")
        + (f"; --duration {opts['duration_s']:g} s" if opts.get("duration_s") else "")
        + (f"; --set {opts['overrides']}" if opts.get("overrides") else ""),
        f"- started {manifest.get('started')}, finished {manifest.get('finished') or '(not finished)'}"
        + (f", {manifest['elapsed_s']:.1f} s" if manifest.get("elapsed_s") else "")
        + f"; host {manifest.get('host')} ({manifest.get('cpu_count')} cores, load average at start "
          f"{manifest.get('loadavg_start')}, at end {manifest.get('loadavg_end')})",
        f"- code: commit `{(git.get('commit') or '?')[:12]}`"
        + (f" with {len(git.get('dirty_files', []))} uncommitted file(s)" if git.get("dirty_files") else ""),
        f"- command: `{' '.join(manifest.get('command') or [])}`" if manifest.get("command") else "",
        f"- runs: {len(rows)}: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())),
        "",
    ]
    notes = sorted({n for r in manifest.get("runs", []) for n in r.get("notes", [])})
    if notes:
        L += ["Notes:", *[f"- {n}" for n in notes], ""]
    bad = [r for r in rows if r.get("status") != "ok"]
    if bad:
        L += ["## Runs that did not succeed", "",
              _md_table(["run", "overrides", "status", "reason"],
                        [[r["run"], _run_label(r, keys) if keys else "", r.get("status"), r.get("reason") or ""]
                         for r in bad]), ""]
    L += ["## Results", "",
          "Metrics over the steady-state window (`t >= steady_state_start_s`); `osc` is the RMS of the error "
          "about its window mean, `theta err` the estimate error normalised per parameter "
          "(see `docs/sweeps.md`). Thrust and the run maximum of |tau| are over the whole run.", ""]
    header = ["run", *keys, *[c[1] for c in _RUN_COLUMNS]]
    table = []
    for r in rows:
        cells = [f"[{r['run']}]({r['run_dir']}/)", *[_value_label(r.get(k)) if r.get(k) is not None else "-"
                                                    for k in keys]]
        for col, _, nd in _RUN_COLUMNS:
            cells.append(r.get(col) if nd is None else _f(r.get(col), nd))
        table.append(cells)
    L += [_md_table(header, table), ""]
    # plots
    figs: list[Path] = []
    start = None
    for r in rows:
        if _is_num(r.get("steady_state_start_s")):
            start = float(r["steady_state_start_s"])
            break
    num_keys = [k for k in keys if all(_is_num(r.get(k)) for r in rows if r.get(k) is not None)]
    cat_keys = [k for k in keys if k not in num_keys]
    ok_rows = [r for r in rows if r.get("status") in ("ok", "failed")]
    for k in num_keys:
        if k in ("seed",):
            continue
        p = _plot_metrics_vs(out_dir, ok_rows, k, cat_keys if len(rows) > _MAX_OVERLAY else
                             [o for o in keys if o != k])
        if p:
            figs.append(p)
    for k in cat_keys:
        if len(rows) > 3:
            p = _plot_boxes(out_dir, rows, k)
            if p:
                figs.append(p)
    overlays = _plot_overlays(out_dir, ok_rows, keys, start) if len(ok_rows) <= _MAX_OVERLAY else []
    figs += overlays
    if figs:
        L += ["## Plots", ""]
        for p in figs:
            L += [f"![{p.stem}]({p.name})", ""]
    if len(ok_rows) > _MAX_OVERLAY:
        L += [f"(Time-series overlays are drawn for sweeps of at most {_MAX_OVERLAY} runs; every run has its own "
              "plots in its folder.)", ""]
    L += ["Per-run plots: `runs/NAME/tracking_errors.png`, `inputs.png`, `theta_hat.png`; per-run data: "
          "`runs/NAME/timeseries.csv`, `summary.json`, `status.json`.", ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(x for x in L if x is not None) + "\n")
    return path


# ================================================================================================
# the reproduction report
# ================================================================================================
#: Sweeps the reproduction needs: (sweep name in sweep.json, folder under ROOT, file, needs runs of the paper's length)
PAPER_SWEEPS = (
    ("sweep_fig4", "fig4", "scenarios/sweep_fig4.yaml"),
    ("sweep_cw", "cw", "scenarios/sweep_cw.yaml"),
    ("sweep_cr", "cr", "scenarios/sweep_cr.yaml"),
    ("fully_actuated", "fig8", "scenarios/fully_actuated.yaml"),
    ("montecarlo", "montecarlo", None),  # generated: mrs sweep --write-montecarlo
    ("montecarlo_nominal", "montecarlo_nominal", None),  # generated, w = 0
    ("sweep_attref", "attref", "scenarios/sweep_attref.yaml"),
    ("sweep_attref_nominal", "attref_nominal", "scenarios/sweep_attref_nominal.yaml"),
)
#: --quick durations (s): the under-actuated sweeps, the fully actuated run, the Monte Carlo runs
QUICK_DURATIONS = {"default": 20.0, "fully_actuated": 60.0, "montecarlo": 10.0}

#: Thresholds of the verdicts (stated in the report).
RULES = {
    "bounded_growth": 1.5,         # max |e| over the last third of the window / first third
    "periodic_residual": 0.5,      # RMS(e(t) - e(t - T)) / RMS(e)
    "disturbed_larger": 1.5,       # disturbed / nominal position oscillation
    "thrust_max_N": 40.0,
    "torque_max_Nm": 2.0,
    "cw0_joint_peak_rad": 0.5,
    "cw_double_reduction": 0.8,    # joint RMS(c_w = 0.2) <= 0.8 x joint RMS(c_w = 0.1): "greatly reduces"
    "theta_near": 0.5,             # per parameter, abs(window mean - true) / scale: "near the true theta"
    "theta_converged": 0.1,        # ... below this and not decaying slower than theta_trend: converged
    "theta_trend": 0.7,            # RMS error, second half of the window / first half
    "fa_small": 0.1,               # Fig 8: per parameter, abs(window mean - true) / scale over [300, 600] s: "small"
}

CLAIMS = {
    "fig4": ("Fig 4", "position errors stay bounded and oscillate periodically in steady state; larger under "
                      "disturbance; the joint angles are the most disturbed outputs."),
    "fig5": ("Fig 5", "rotor inputs never exceed 40 N; joint torques oscillate below 2 N m."),
    "fig6": ("Fig 6", "c_w = 0 lets the joint-angle error norm peak above 0.5 rad; doubling c_w (0.2) greatly "
                      "reduces joint errors; raising C_R reduces position and quaternion error oscillation."),
    "fig7": ("Fig 7", "under-actuated, the estimate oscillates near the true theta without converging."),
    "fig8": ("Fig 8", "fully actuated, undisturbed, 2000 Hz: the estimate error becomes small over t in "
                      "[300, 600] s."),
}
PAPER_QUOTES = {
    "fig4": "\"both sets of error did not converge to zero, as the steady state tracking errors oscillated "
            "periodically in both simulations ... The disturbance had a significant effect on the control "
            "performance as the amplitudes of the error oscillations were significantly larger. The result also "
            "showed that the joint angles delta_2 were greatly affected by the disturbances ... under both "
            "conditions the controller managed to contain the system in the vicinity of the error equilibrium\"",
    "fig5": "\"it is apparent that the rotor input never exceeded 40 N. The joint motor input oscillates with "
            "magnitudes less than 2 N-m.\"",
    "fig6": "\"doubling c_w greatly alleviates these errors ... by decreasing c_w to 0 ... the norm of the joint "
            "angle error had peaked over 0.5 rad ... When C_R was increased, the error oscillation amplitudes "
            "recognisably decreased in position and quaternion tracking.\"",
    "fig7": "\"the uncertainty parameters in the two simulations did not converge to the true value ... have "
            "caused the uncertainty parameter to oscillate in the vicinity of the true value ... the disturbance "
            "can worsen the convergence of the parameters.\"",
    "fig8": "\"the errors between the true value and estimated uncertainty parameters of the fully actuated "
            "system at steady state ... t in [300, 600] ... had a much better convergence\"",
}


class SweepData:
    """One sweep output folder: manifest + results rows."""

    def __init__(self, path: Path):
        self.path = path
        self.manifest = _read_json(path / MANIFEST_FILE) or {}
        self.rows = read_results(path / RESULTS_FILE) if (path / RESULTS_FILE).is_file() else []
        self.name = self.manifest.get("sweep")

    def select(self, **match) -> Optional[dict]:
        for r in self.rows:
            if all(_same(r.get(k), v) for k, v in match.items()):
                return r
        return None

    @property
    def path_kind(self) -> str:
        return self.manifest.get("path", "?")

    def scenario(self, row: Optional[dict]):
        """The resolved scenario of a run (base + its overrides), or None."""
        if row is None:
            return None
        try:
            from scenarios.schema import load_scenario

            ov = next(r["overrides"] for r in self.manifest.get("runs", []) if r["name"] == row.get("run"))
            return load_scenario(self.manifest["base"], ov)
        except Exception:  # noqa: BLE001 - provenance only; the report must not fail on it
            return None


def _leakage_note(d: Optional[SweepData], r: Optional[dict]) -> Optional[str]:
    """Why an estimate cannot converge exactly, if the controller leaks it toward theta_hat0."""
    scn = d.scenario(r) if d is not None else None
    sigma = getattr(getattr(scn, "controller", None), "leakage_sigma", 0) or 0
    if sigma > 0:
        th0 = list(getattr(scn.controller, "theta_hat0", []))
        return (f"the update has sigma-modification (controller.leakage_sigma = {sigma:g} 1/s toward theta_hat0 = "
                f"{th0}; a controller choice, docs/controller.md): it keeps the estimate bounded under the "
                "disturbance at the price of a bias toward theta_hat0, so exact convergence is not expected")
    return None


def _same(a: Any, b: Any) -> bool:
    if _is_num(a) and _is_num(b):
        return abs(float(a) - float(b)) < 1e-12
    return a == b


def find_sweeps(root: Union[str, Path]) -> dict:
    """Sweep name -> SweepData for every ``sweep.json`` under ``root`` (two levels; the newest wins)."""
    root = Path(root)
    found: dict[str, SweepData] = {}
    for man in sorted(list(root.glob(MANIFEST_FILE)) + list(root.glob(f"*/{MANIFEST_FILE}"))
                      + list(root.glob(f"*/*/{MANIFEST_FILE}"))):
        d = SweepData(man.parent)
        if not d.name or not d.rows:
            continue
        prev = found.get(d.name)
        if prev is None or (d.manifest.get("started") or "") > (prev.manifest.get("started") or ""):
            found[d.name] = d
    return found


def _ok(r: Optional[dict]) -> bool:
    return bool(r) and r.get("status") == "ok"


def _complete(r: Optional[dict]) -> bool:
    return _ok(r) and (r.get("steps") is None or r.get("steps_planned") is None or r["steps"] >= r["steps_planned"])


def _run_state(r: Optional[dict], what: str) -> str:
    if r is None:
        return f"{what}: not run"
    if r.get("status") == "ok":
        return f"{what}: finished ({_f(r.get('sim_s'), 4)} s simulated)"
    return f"{what}: **{r.get('status')}** after {_f(r.get('sim_s'), 4)} s: {_short(r.get('reason'))}"


def _hl(r: Optional[dict], text: str) -> str:
    """Headline fragment: the text for a finished run, else how it ended."""
    if r is None:
        return "not run"
    if r.get("status") not in ("ok", "failed"):
        return str(r.get("status"))
    if not _complete(r):
        return f"{r.get('status')} at t = {_f(r.get('sim_s'), 4)} s"
    return text


def _verdict(parts: list) -> str:
    """Combine sub-verdicts (True agree, False disagree, None undetermined)."""
    det = [p for p in parts if p is not None]
    if not det:
        return "not measured"
    if all(det):
        return "agree" if len(det) == len(parts) else "partly (some parts not measured)"
    if not any(det):
        return "disagree"
    return "partly"


def _sw_note(r: Optional[dict]) -> str:
    s = _num((r or {}).get("s_W"))
    return f"s_W = {s:.3g}" if math.isfinite(s) else "s_W"


def _short(reason: Any, n: int = 150) -> str:
    """A run's reason without the CLI wrapping, at most ``n`` characters."""
    t = str(reason or "")
    for pre in ("mrs run: error: ", "mrs run: "):
        if t.startswith(pre):
            t = t[len(pre):]
    if " (outputs in " in t:
        t = t[:t.index(" (outputs in ")]
    return t if len(t) <= n else t[:n - 3].rstrip() + "..."


def _failure_reason(r: dict) -> str:
    why = _short(r.get("reason")) or r.get("status")
    at = _num(r.get("failed_at_s"))
    return (f"the run stopped early ({why})" + (f" at t = {at:.2f} s" if math.isfinite(at) and "t =" not in str(why)
                                               else "")
            + "; docs/controller.md (\"Measured\") records the state of the controller on this case")


def _claim_fig4(sw: dict) -> dict:
    d = sw.get("sweep_fig4")
    nom = d.select(**{"disturbance.harmonic.scale": 0}) if d else None
    dis = d.select(**{"disturbance.harmonic.scale": 1}) if d else None
    half = d.select(**{"disturbance.harmonic.scale": 0.5}) if d else None
    measured, reasons, parts = [], [], []
    measured += [_run_state(nom, "nominal (scale 0)"), _run_state(dis, "disturbed (scale 1)")]
    rows = []
    for lab, r in (("nominal", nom), ("half disturbance", half), ("disturbed", dis)):
        if r is not None:
            rows.append([lab, r.get("status"), _f(r.get("rms_position_error_m")), _f(r.get("pos_osc")),
                         _f(r.get("pos_max_ss")), _f(r.get("pos_growth")), _f(r.get("pos_periodicity")),
                         _f(r.get("rms_joint_error_rad")), _f(r.get("joint_rms_2")), _f(r.get("rms_attitude_error_rad")),
                         _f(r.get("period_s"), 4), _f(r.get("window_s"), 4)])
    table = _md_table(["run", "status", "pos RMS [m]", "pos osc [m]", "pos max [m]", "growth", "periodicity residual",
                       "joint RMS [rad]", "delta_2 RMS [rad]", "att RMS [rad]", "T [s]", "window [s]"], rows) if rows else ""
    # (a) bounded
    if nom is None or dis is None:
        parts.append(None)
    else:
        bounded = []
        for lab, r in (("nominal", nom), ("disturbed", dis)):
            if not _complete(r):
                bounded.append(False)
                reasons.append(f"{lab}: not bounded: {_failure_reason(r)}")
            else:
                g = max(_num(r.get("pos_growth")), _num(r.get("joint_growth")))
                b = math.isfinite(g) and g <= RULES["bounded_growth"]
                bounded.append(b)
                if not b:
                    reasons.append(f"{lab}: the error grows over the window (max over the last third / first third "
                                   f"= {_f(g)} > {RULES['bounded_growth']})")
        parts.append(all(bounded))
        measured.append(f"bounded: growth ratio (position, joints) nominal {_f(nom.get('pos_growth'))}, "
                        f"{_f(nom.get('joint_growth'))}; disturbed {_f(dis.get('pos_growth'))}, "
                        f"{_f(dis.get('joint_growth'))} (<= {RULES['bounded_growth']} counts as bounded)")
    # (b) periodic
    if nom is None or dis is None or not (_complete(nom) and _complete(dis)):
        parts.append(None if (nom is None or dis is None) else False)
    else:
        pr = [_num(nom.get("pos_periodicity")), _num(dis.get("pos_periodicity"))]
        if not all(math.isfinite(p) for p in pr):
            parts.append(None)
            reasons.append(f"periodicity not measurable: the steady-state window ({_f(nom.get('window_s'), 4)} s) is "
                           f"shorter than 1.2 common periods T = {_f(nom.get('period_s'), 4)} s (run the 60 s scenarios)")
        else:
            per = all(p <= RULES["periodic_residual"] for p in pr)
            parts.append(per)
            measured.append(f"periodic: RMS(e(t) - e(t - T)) / RMS(e) = {_f(pr[0])} nominal, {_f(pr[1])} disturbed "
                            f"(T = {_f(nom.get('period_s'), 4)} s; <= {RULES['periodic_residual']} counts as periodic)")
            if not per:
                reasons.append("the steady-state error is not periodic with the reference/disturbance period")
    # (c) larger under disturbance, (d) joints most disturbed
    if _ok(nom) and dis is not None and math.isfinite(_num(dis.get("pos_osc"))):
        ratio = _num(dis.get("pos_osc")) / _num(nom.get("pos_osc")) if _num(nom.get("pos_osc")) > 0 else math.nan
        larger = math.isfinite(ratio) and ratio >= RULES["disturbed_larger"]
        parts.append(larger if _complete(dis) else None)
        measured.append(f"larger under disturbance: position oscillation {_f(dis.get('pos_osc'))} m vs "
                        f"{_f(nom.get('pos_osc'))} m ({_f(ratio)}x; >= {RULES['disturbed_larger']}x counts)")
        if math.isfinite(ratio) and not larger:
            n_, d_ = _num(nom.get("pos_osc")), _num(dis.get("pos_osc"))
            added = math.sqrt(max(d_ * d_ - n_ * n_, 0.0))
            reasons.append(f"the disturbance adds {_f(added)} m RMS (in quadrature) to the {_f(n_)} m position "
                           "oscillation of the undisturbed run, which is the tracking error of the reference "
                           "itself; the inner loop's z row, raised by the joint-rate rule (docs/controller.md), "
                           "rejects the force disturbance")
        ratios = {g: _num(dis.get(k)) / _num(nom.get(k)) if _num(nom.get(k)) > 0 else math.nan
                  for g, k in (("position", "rms_position_error_m"), ("joints", "rms_joint_error_rad"),
                               ("attitude", "rms_attitude_error_rad"))}
        most = max((v, g) for g, v in ratios.items() if math.isfinite(v))[1] if any(
            math.isfinite(v) for v in ratios.values()) else None
        d2 = _num(dis.get("joint_rms_2")) / _num(nom.get("joint_rms_2")) if _num(nom.get("joint_rms_2")) > 0 else math.nan
        parts.append((most == "joints") if _complete(dis) and most else None)
        measured.append("disturbed / nominal RMS: " + ", ".join(f"{g} {_f(v)}x" for g, v in ratios.items())
                        + f"; delta_2 alone {_f(d2)}x: the most disturbed output group is **{most}**")
        if most and most != "joints":
            reasons.append(f"the {most} errors grow more than the joint errors under the disturbance; the paper's "
                           "joints are driven by its printed W in the robust term, ours by W with the torque blocks "
                           f"scaled by {_sw_note(dis)} (spec 3.0 rule 1), and the attitude loop carries the 1.5 N m "
                           "body-torque disturbance")
    else:
        parts += [None, None]
    head = (f"position osc nominal {_hl(nom, _f((nom or {}).get('pos_osc')) + ' m')}, disturbed "
            f"{_hl(dis, _f((dis or {}).get('pos_osc')) + ' m')}; periodicity residual "
            f"{_f((nom or {}).get('pos_periodicity'))} / {_f((dis or {}).get('pos_periodicity'))}")
    return {"parts": parts, "measured": measured, "table": table, "reasons": reasons, "headline": head}


def _claim_fig5(sw: dict) -> dict:
    d = sw.get("sweep_fig4")
    dis = d.select(**{"disturbance.harmonic.scale": 1}) if d else None
    src = "sweep_fig4, scale 1"
    if dis is None and sw.get("sweep_cw"):
        dis, src = sw["sweep_cw"].select(**{"controller.c_w": 0.1}), "sweep_cw, c_w = 0.1"
    measured, reasons, parts = [_run_state(dis, f"disturbed run ({src})")], [], []
    if dis is None or dis.get("status") not in ("ok", "failed"):
        return {"parts": [None, None], "measured": measured, "table": "", "reasons": reasons,
                "headline": _hl(dis, "")}
    tmax = _num(dis.get("max_rotor_thrust_N"))
    a = tmax <= RULES["thrust_max_N"] + 1e-9
    parts.append(a if _complete(dis) else (False if not a else None))
    measured.append(f"rotor thrust: max {_f(tmax)} N, min {_f(dis.get('min_rotor_thrust_N'))} N over the run; a rotor "
                    f"is at a bound (0 or 40 N) {_f(100 * _num(dis.get('thrust_bound_frac')))} % of the time "
                    "(the controller desaturates and the plant saturates at [0, 40] N, so 40 N cannot be exceeded "
                    "by construction; the time at the bound is the informative number)")
    ss, run_max = _num(dis.get("torque_max_ss")), _num(dis.get("max_joint_torque_Nm"))
    b_ss = ss < RULES["torque_max_Nm"]
    parts.append(b_ss if _complete(dis) else (False if not b_ss else None))
    measured.append(f"joint torques: max |tau| {_f(ss)} N m in the steady-state window (99th percentile "
                    f"{_f(dis.get('torque_p99_ss'))}), {_f(run_max)} N m over the whole run")
    if not _complete(dis):
        reasons.append(_failure_reason(dis))
    if b_ss and run_max >= RULES["torque_max_Nm"]:
        reasons.append(f"the whole-run maximum {_f(run_max)} N m is a transient before the steady-state window "
                       "(x(0) = 0 while r(0) = (2, 0, 0) m, spec 3.1); the paper's statement is read as the "
                       "steady-state oscillation")
    elif not b_ss:
        reasons.append(f"joint torques exceed {RULES['torque_max_Nm']} N m in steady state")
    if a and _num(dis.get("thrust_bound_frac")) > 0.05:
        reasons.append("the rotors sit on a bound for a noticeable fraction of the run: the 40 N statement holds "
                       "only because the input is saturated")
    head = (f"max thrust {_f(tmax)} N (a rotor at a bound {_f(100 * _num(dis.get('thrust_bound_frac')))} % of the "
            f"time); max abs(tau) {_f(ss)} N m in steady state, {_f(run_max)} N m over the run"
            + ("" if _complete(dis) else f" ({dis.get('status')} at t = {_f(dis.get('sim_s'), 4)} s)"))
    return {"parts": parts, "measured": measured, "table": "", "reasons": reasons, "headline": head}


def _claim_fig6(sw: dict) -> dict:
    cw, cr = sw.get("sweep_cw"), sw.get("sweep_cr")
    measured, reasons, parts = [], [], []
    tables = []
    r0 = cw.select(**{"controller.c_w": 0}) if cw else None
    r1 = cw.select(**{"controller.c_w": 0.1}) if cw else None
    r2 = cw.select(**{"controller.c_w": 0.2}) if cw else None
    c_rows = [cr.select(**{"controller.C_R_scale": s}) if cr else None for s in (0.5, 1, 2)]

    def row(lab, r):
        return [lab, (r or {}).get("status", "not run"), _f((r or {}).get("rms_position_error_m")),
                _f((r or {}).get("pos_osc")), _f((r or {}).get("rms_joint_error_rad")), _f((r or {}).get("joint_max_ss")),
                _f((r or {}).get("rms_attitude_error_rad")), _f((r or {}).get("att_osc")),
                _f((r or {}).get("torque_max_ss")), _short((r or {}).get("reason"), 90)]
    hdr = ["run", "status", "pos RMS [m]", "pos osc [m]", "joint RMS [rad]", "joint max [rad]", "att RMS [rad]",
           "att osc [rad]", "|tau| max ss", "reason"]
    if cw:
        tables.append(_md_table(hdr, [row(f"c_w = {v}", r) for v, r in ((0, r0), (0.1, r1), (0.2, r2))]))
    if cr:
        tables.append(_md_table(hdr, [row(f"C_R x {s}", r) for s, r in zip((0.5, 1, 2), c_rows)]))
    # (a) c_w = 0 peak
    if r0 is None:
        parts.append(None)
        measured.append(_run_state(r0, "c_w = 0"))
    else:
        pk = _num(r0.get("joint_max_ss"))
        a = pk > RULES["cw0_joint_peak_rad"]
        parts.append(a if _complete(r0) else False)  # a diverging run "peaks" trivially: no agreement
        if _complete(r0) and not a:
            reasons.append(f"c_w = 0: the joint-error norm stays below {RULES['cw0_joint_peak_rad']} rad in steady state")
        elif not _complete(r0):
            reasons.append(f"c_w = 0: {_failure_reason(r0)}")
        measured.append(f"c_w = 0: joint-error norm peaks at {_f(pk)} rad in steady state "
                        f"({_f(r0.get('joint_max_run'))} rad over the run)" + ("" if _complete(r0) else
                                                                                " (the run stopped early)"))
    # (b) doubling c_w
    if r1 is None or r2 is None:
        parts.append(None)
    else:
        j1, j2 = _num(r1.get("rms_joint_error_rad")), _num(r2.get("rms_joint_error_rad"))
        red = j2 / j1 if j1 > 0 else math.nan
        ok = _complete(r1) and _complete(r2)
        b = ok and math.isfinite(red) and red <= RULES["cw_double_reduction"]
        parts.append(b if ok else False)
        measured.append(f"doubling c_w 0.1 -> 0.2: joint RMS {_f(j1)} -> {_f(j2)} rad ({_f(red)}x; <= "
                        f"{RULES['cw_double_reduction']} counts as a great reduction)")
        if not ok:
            for lab, r in (("c_w = 0.1", r1), ("c_w = 0.2", r2)):
                if not _complete(r):
                    reasons.append(f"{lab}: {_failure_reason(r)}")
        elif not b:
            from controller_service.aerial import ControllerParams
            b_default = ControllerParams().sampling_bound
            sw_ = _num(r2.get("s_W"))
            eq = f"{0.2 * sw_:.3g}" if math.isfinite(sw_) else "0.2 s_W"
            reasons.append("modelling choice of the spec: W's torque blocks are scaled by "
                           f"{_sw_note(r2)} (spec 3.0 rule 1: h c1 lambda_max(R_eps^-1 K^T K) <= b at 200 Hz for "
                           f"c_w = 0.2, b = controller.sampling_bound, {b_default:g} by default), so c_w = 0.2 acts on the joint "
                           f"rows like c_w ~ {eq} with the paper's printed W; "
                           "the spec predicts the direction of Fig 6, not its magnitude (with the printed W, c_w = 0.1 "
                           "diverged within 1.2 s in the spec's prototype)")
            reasons.append("one run per c_w says little: over 13 time shifts of the disturbance the joint RMS of one "
                           "c_w spans about -20% to +30% of its median (benchmarks/cw_ensemble.py, docs/controller.md); "
                           "with the default controller the ensemble orders c_w as Fig 6 at every shift, but by a few "
                           "percent per doubling with adaptation (-6% for 0.1 -> 0.2) and by -20% with the exact model "
                           "and no adaptation, far from a great reduction")
            hg1, hg2 = _num(r1.get("hg_max")), _num(r2.get("hg_max"))
            if math.isfinite(hg2) and hg2 >= 0.95 * b_default:
                reasons.append(
                    f"at c_w = 0.2 the loop gain h c1 lambda_max(R_eps^-1 K^T K) reaches {_f(hg2)} (c_w = 0.1: "
                    f"{_f(hg1)}), the limit s_W is designed for (spec 3.0 rule 1): G G^T grows with c_w^2, so doubling "
                    "c_w brings the loop to its 200 Hz sampling bound; position / attitude RMS go from "
                    f"{_f(r1.get('rms_position_error_m'))} / {_f(r1.get('rms_attitude_error_rad'))} to "
                    f"{_f(r2.get('rms_position_error_m'))} / {_f(r2.get('rms_attitude_error_rad'))} (m / rad)")
    # (c) C_R
    if not cr or any(r is None for r in c_rows):
        parts += [None, None]
    else:
        ok = all(_complete(r) for r in c_rows)
        po = [_num(r.get("pos_osc")) for r in c_rows]
        ao = [_num(r.get("att_osc")) for r in c_rows]
        dec = lambda v: all(math.isfinite(x) for x in v) and v[0] > v[1] > v[2]  # noqa: E731
        c = ok and dec(po) and dec(ao)
        parts += [ok and dec(po), ok and dec(ao)]  # position and quaternion oscillation, separately
        measured.append(f"C_R x 0.5 / 1 / 2: position oscillation {' / '.join(_f(x) for x in po)} m, attitude "
                        f"(quaternion) oscillation {' / '.join(_f(x) for x in ao)} rad (must decrease)")
        if not ok:
            for s, r in zip((0.5, 1, 2), c_rows):
                if not _complete(r):
                    reasons.append(f"C_R x {s}: {_failure_reason(r)}")
        elif not c:
            reasons.append("the oscillation does not decrease monotonically with C_R: "
                           + " and ".join(([f"position ({' / '.join(_f(x) for x in po)} m)"] if not dec(po) else [])
                                          + ([f"attitude ({' / '.join(_f(x) for x in ao)} rad)"] if not dec(ao) else []))
                           + "; these runs do not establish why")
        if r1 is not None and r2 is not None and all(_ok(r) for r in c_rows) and _ok(r1) and _ok(r2):
            jc = _num(c_rows[2].get("rms_joint_error_rad")) / _num(c_rows[1].get("rms_joint_error_rad"))
            jw = _num(r2.get("rms_joint_error_rad")) / _num(r1.get("rms_joint_error_rad"))
            measured.append(f"(paper, informative) joint RMS ratio for doubling C_R: {_f(jc)}x, for doubling c_w: "
                            f"{_f(jw)}x (the paper: c_w targets the joints more than C_R)")
    head = ("joint RMS for c_w 0 / 0.1 / 0.2: " + " / ".join(_hl(r, _f((r or {}).get("rms_joint_error_rad")) + " rad")
                                                            for r in (r0, r1, r2))
            + "; position osc for C_R x 0.5 / 1 / 2: " + " / ".join(_hl(r, _f((r or {}).get("pos_osc")) + " m")
                                                                 for r in c_rows))
    return {"parts": parts, "measured": measured, "table": "\n\n".join(tables), "reasons": reasons,
            "headline": head}


def _theta_line(r: dict) -> str:
    comps = []
    for n in THETA_NAMES:
        comps.append(f"{n} {_f(r.get(f'{n}_mean_ss'))} +- {_f(r.get(f'{n}_std_ss'))} (true {_f(r.get(f'{n}_true'))}"
                     + (f", on its bound {_f(100 * _num(r.get(f'{n}_bound_frac_ss')))} %" if
                        _num(r.get(f"{n}_bound_frac_ss")) > 0.01 else "") + ")")
    return "; ".join(comps)


def _claim_fig7(sw: dict) -> dict:
    d = sw.get("sweep_fig4")
    nom = d.select(**{"disturbance.harmonic.scale": 0}) if d else None
    dis = d.select(**{"disturbance.harmonic.scale": 1}) if d else None
    measured, reasons, parts = [], [], []
    for lab, r in (("nominal", nom), ("disturbed", dis)):
        measured.append(_run_state(r, lab))
        if r is None or r.get("status") not in ("ok", "failed"):
            parts.append(None)
            continue
        e, tr = _num(r.get("theta_err_rms_ss")), _num(r.get("theta_err_trend"))
        rel = {n: _num(r.get(f"{n}_relerr_mean_ss")) for n in THETA_NAMES}
        far = [n for n, v in rel.items() if not (math.isfinite(v) and v <= RULES["theta_near"])]
        near = not far
        converged = math.isfinite(e) and e <= RULES["theta_converged"] and (not math.isfinite(tr) or tr <= RULES["theta_trend"])
        if _complete(r):
            parts += [near, not converged]
        else:
            parts += [False, None]
        measured.append(f"{lab}: window mean of theta_hat within {RULES['theta_near']} of its scale for "
                        f"{4 - len(far)} of 4 parameters; normalised estimate error RMS {_f(e)}, trend (2nd half / 1st "
                        f"half) {_f(tr)}; {_theta_line(r)}")
        if not _complete(r):
            reasons.append(f"{lab}: {_failure_reason(r)}")
        else:
            if far:
                reasons.append(f"{lab}: not near the true value: " + ", ".join(
                    f"{n} (mean error {_f(rel[n])} of its scale"
                    + (f", on its projection bound {_f(100 * _num(r.get(f'{n}_bound_frac_ss')))} % of the window"
                       if _num(r.get(f"{n}_bound_frac_ss")) > 0.01 else "") + ")" for n in far)
                    + "; the estimate is driven by the outer loop only and projected onto the spec 3.0 box "
                      "(docs/controller.md)")
            if converged:
                reasons.append(f"{lab}: the estimate converges (error {_f(e)} <= {RULES['theta_converged']}), better "
                               "than the paper reports")
            note = _leakage_note(d, r) if far else None
            if note and note not in reasons:
                reasons.append(note)
    if _ok(nom) and dis is not None and dis.get("status") in ("ok", "failed"):
        worse = _num(dis.get("theta_err_rms_ss")) > _num(nom.get("theta_err_rms_ss"))
        measured.append(f"disturbance worsens the estimate: {_f(dis.get('theta_err_rms_ss'))} vs "
                        f"{_f(nom.get('theta_err_rms_ss'))} -> {'yes' if worse else 'no'}")
    head = ("nominal theta_hat mean " + _hl(nom, "[" + ", ".join(_f((nom or {}).get(f"{n}_mean_ss")) for n in THETA_NAMES)
                                            + "]") + f" vs true [{', '.join(_f(x) for x in _truth(nom or dis))}]; "
            f"normalised error RMS nominal {_hl(nom, _f((nom or {}).get('theta_err_rms_ss')))}, disturbed "
            f"{_hl(dis, _f((dis or {}).get('theta_err_rms_ss')))}")
    return {"parts": parts, "measured": measured, "table": "", "reasons": reasons, "headline": head}


def _truth(r: Optional[dict]) -> list:
    return [_num((r or {}).get(f"{n}_true")) for n in THETA_NAMES]


def _claim_fig8(sw: dict) -> dict:
    d = sw.get("fully_actuated")
    r = d.rows[0] if d and d.rows else None
    measured, reasons = [_run_state(r, "fully actuated")], []
    if r is None or r.get("status") not in ("ok", "failed"):
        return {"parts": [None], "measured": measured, "table": "", "reasons": reasons, "headline": _hl(r, "")}
    e = _num(r.get("theta_err_rms_ss"))
    start = _num(r.get("steady_state_start_s"))
    sim = _num(r.get("sim_s"))
    bias = {n: _num(r.get(f"{n}_relerr_mean_ss")) for n in THETA_NAMES}
    small = {n: math.isfinite(v) and v <= RULES["fa_small"] for n, v in bias.items()}
    ua = sw.get("sweep_fig4").select(**{"disturbance.harmonic.scale": 0}) if sw.get("sweep_fig4") else None
    measured.append(f"window [{_f(start, 4)}, {_f(sim, 4)}] s at {_f(r.get('rate_hz'), 4)} Hz: {_theta_line(r)}")
    rows = []
    for i, n in enumerate(THETA_NAMES):
        sc = max(abs(_num(r.get(f"{n}_true"))), THETA_ERR_FLOOR[i])
        rows.append([n, _f(r.get(f"{n}_true")), _f(r.get(f"{n}_mean_ss")), _f(bias[n]),
                     _f(_num(r.get(f"{n}_std_ss")) / sc), "yes" if small[n] else "no",
                     _f(ua.get(f"{n}_relerr_mean_ss")) if _ok(ua) else "-"])
    table = _md_table(["parameter", "true", "window mean", "mean error / scale", "std / scale",
                       f"small (<= {RULES['fa_small']})", "under-actuated nominal (Fig 7): mean error / scale"], rows)
    measured.append(f"normalised estimate error RMS over the window (all four, bias and oscillation) {_f(e)}; "
                    f"trend (2nd half / 1st half) {_f(r.get('theta_err_trend'))}")
    if not _complete(r):
        reasons.append(_failure_reason(r))
    if sim < 600 - 1e-6:
        reasons.append(f"the run was {_f(sim, 4)} s, not the paper's 600 s (window scaled to [{_f(start, 4)}, "
                       f"{_f(sim, 4)}] s): the verdict is provisional")
    if _complete(r):
        for n in THETA_NAMES:
            if small[n]:
                continue
            why = f"{n} does not converge: window mean {_f(r.get(f'{n}_mean_ss'))} against {_f(r.get(f'{n}_true'))}"
            if _num(r.get(f"{n}_bound_frac_ss")) > 0.1:
                why += f", on its projection bound {_f(100 * _num(r.get(f'{n}_bound_frac_ss')))} % of the window"
            if _ok(ua) and math.isfinite(_num(ua.get(f"{n}_relerr_mean_ss"))):
                b_ua = _num(ua.get(f"{n}_relerr_mean_ss"))
                if b_ua <= 2 * bias[n]:
                    why += (f"; it is as biased under-actuated ({_f(b_ua)} of its scale), so here the cause is not the "
                            "under-actuation the paper blames for Fig 7")
            reasons.append(why)
        note = _leakage_note(d, r) if not all(small.values()) else None
        if note:
            reasons.append(note)
    head = _hl(r, f"mean error / scale over [{_f(start, 4)}, {_f(sim, 4)}] s: "
               + ", ".join(f"{n} {_f(bias[n])}" for n in THETA_NAMES))
    parts = [small[n] if _complete(r) else False for n in THETA_NAMES]
    return {"parts": parts, "measured": measured, "table": table, "reasons": reasons, "headline": head}


def evaluate_claims(sweeps: dict) -> dict:
    """claim id -> {figure, statement, quote, measured, table, verdict, reasons}."""
    out = {}
    for cid, fn in (("fig4", _claim_fig4), ("fig5", _claim_fig5), ("fig6", _claim_fig6), ("fig7", _claim_fig7),
                    ("fig8", _claim_fig8)):
        res = fn(sweeps)
        res["verdict"] = _verdict(res["parts"])
        res["figure"], res["statement"] = CLAIMS[cid]
        res["quote"] = PAPER_QUOTES[cid]
        out[cid] = res
    return out


# ------------------------------------------------------------------------------------------------
# figures of the reproduction
# ------------------------------------------------------------------------------------------------
def _series_of(d: Optional[SweepData], r: Optional[dict]) -> Optional[dict]:
    if d is None or r is None:
        return None
    return _error_norm_series(d.path / RUNS_SUBDIR / str(r["run"]))


def _figures(sweeps: dict, fig_dir: Path) -> dict:
    plt = _plt()
    fig_dir.mkdir(parents=True, exist_ok=True)
    out: dict[str, Path] = {}
    d4 = sweeps.get("sweep_fig4")
    nom = d4.select(**{"disturbance.harmonic.scale": 0}) if d4 else None
    dis = d4.select(**{"disturbance.harmonic.scale": 1}) if d4 else None
    sn, sd = _series_of(d4, nom), _series_of(d4, dis)
    if sn is not None or sd is not None:
        fig, ax = plt.subplots(2, 3, figsize=(13, 6), sharex=True)
        for row, (s, lab) in enumerate(((sn, "w = 0"), (sd, "disturbed"))):
            for i, a in enumerate("xyz"):
                if s is not None:
                    ax[row, i].plot(s["t"], s["pos"][:, i], lw=0.7)
                ax[row, i].set_title(f"{lab}: e_rho_{a} [m]", fontsize=9)
                ax[row, i].grid(True, alpha=0.3)
        for i in range(3):
            ax[1, i].set_xlabel("t [s]")
        fig.suptitle("Fig 4: position errors, nominal (upper) and disturbed (lower)")
        fig.tight_layout()
        out["fig4"] = fig_dir / "fig4_position_errors.png"
        fig.savefig(out["fig4"], dpi=80)
        plt.close(fig)
    if sd is not None:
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
        fig.tight_layout()
        out["fig5"] = fig_dir / "fig5_inputs.png"
        fig.savefig(out["fig5"], dpi=80)
        plt.close(fig)
    cw, cr = sweeps.get("sweep_cw"), sweeps.get("sweep_cr")
    if cw or cr:
        fig, ax = plt.subplots(2, 3, figsize=(14, 7), sharex=True)
        for row, (d, key, vals, lab) in enumerate(((cw, "controller.c_w", (0, 0.1, 0.2), "c_w"),
                                                   (cr, "controller.C_R_scale", (0.5, 1, 2), "C_R x"))):
            for v in vals:
                r = d.select(**{key: v}) if d else None
                s = _series_of(d, r)
                if s is None:
                    continue
                for j, k in enumerate(("pos", "joint", "att")):
                    ax[row, j].plot(s["t"], np.linalg.norm(s[k], axis=1), lw=0.7, label=f"{lab} {v}")
            for j, t in enumerate(("|position error| [m]", "|joint error| [rad]", "|quaternion error| [rad]")):
                ax[row, j].set_title(t, fontsize=9)
                ax[row, j].grid(True, alpha=0.3)
                if ax[row, j].get_legend_handles_labels()[0]:
                    ax[row, j].legend(fontsize=7)
        for j in range(3):
            ax[1, j].set_xlabel("t [s]")
        fig.suptitle("Fig 6: error norms, upper row c_w, lower row C_R (disturbed)")
        fig.tight_layout()
        out["fig6"] = fig_dir / "fig6_error_norms.png"
        fig.savefig(out["fig6"], dpi=80)
        plt.close(fig)
    if sn is not None or sd is not None:
        fig, ax = plt.subplots(2, 4, figsize=(15, 6), sharex=True)
        for row, (s, r, lab) in enumerate(((sn, nom, "w = 0"), (sd, dis, "disturbed"))):
            for i, n in enumerate(THETA_NAMES):
                if s is not None:
                    ax[row, i].plot(s["t"], s["theta"][:, i], lw=0.7)
                    ax[row, i].axhline(_num(r.get(f"{n}_true")), color="k", ls="--", lw=0.8)
                ax[row, i].set_title(f"{lab}: {n}", fontsize=9)
                ax[row, i].grid(True, alpha=0.3)
        fig.suptitle("Fig 7: theta_hat (solid) against the true theta (dashed)")
        fig.tight_layout()
        out["fig7"] = fig_dir / "fig7_theta_hat.png"
        fig.savefig(out["fig7"], dpi=80)
        plt.close(fig)
    fa = sweeps.get("fully_actuated")
    if fa and fa.rows:
        r = fa.rows[0]
        s = _series_of(fa, r)
        if s is not None and len(s["t"]):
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
            fig.tight_layout()
            out["fig8"] = fig_dir / "fig8_estimate_error.png"
            fig.savefig(out["fig8"], dpi=80)
            plt.close(fig)
    for nm, key in (("montecarlo", "mc"), ("montecarlo_nominal", "mc_nominal")):
        mc = sweeps.get(nm)
        if mc and mc.rows:
            p = _plot_boxes(fig_dir, mc.rows, "controller.law")
            if p:
                out[key] = p.rename(fig_dir / f"{nm}_by_law.png")
    for nm, key in (("sweep_attref", "attref"), ("sweep_attref_nominal", "attref_nominal")):
        d = sweeps.get(nm)
        if not d:
            continue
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
        fig.tight_layout()
        out[key] = fig_dir / f"{key}.png"
        fig.savefig(out[key], dpi=80)
        plt.close(fig)
    return out


# ------------------------------------------------------------------------------------------------
# beyond the paper
# ------------------------------------------------------------------------------------------------
def _pct(vals: list) -> str:
    v = [x for x in vals if math.isfinite(x)]
    if not v:
        return "-"
    p10, p50, p90 = np.percentile(v, [10, 50, 90])
    return f"{_f(p50)} [{_f(p10)}, {_f(p90)}]"


def _montecarlo_section(sweeps: dict, figs: dict, rel) -> list:
    L = ["### Monte Carlo over the payload: RD2 vs adaptive PID vs PD", ""]
    found = False
    for nm, lab in (("montecarlo_nominal", "w = 0"), ("montecarlo", "disturbed (spec 2.5)")):
        mc = sweeps.get(nm)
        if not mc or not mc.rows:
            continue
        found = True
        laws = list(dict.fromkeys(r.get("controller.law") for r in mc.rows))
        seeds = len({r.get("seed") for r in mc.rows})
        masses = [_num(r.get("plant.parameters.payload_mass")) for r in mc.rows]
        offs = [_num(r.get("plant.parameters.payload_offset")) for r in mc.rows]
        L += [f"**{lab}** (`{nm}`): {seeds} payloads (mass {_f(min(masses))}-{_f(max(masses))} kg, offset "
              f"{_f(min(offs))}-{_f(max(offs))} m beyond the tip), each flown by every law; "
              f"{_f(mc.rows[0].get('steps_planned') and _num(mc.rows[0].get('steps_planned')) / _num(mc.rows[0].get('rate_hz')), 4)}"
              f" s runs, {mc.path_kind}. Median [10th, 90th percentile] over the runs that finished; `theta err` is "
              "the normalised estimate error RMS over the window (dominated by the small theta_m1 and theta_i of "
              "short offsets), `bias` the window mean of theta_hat minus the true value.", ""]
        rows = []
        for law in laws:
            rs = [r for r in mc.rows if r.get("controller.law") == law]
            ok = [r for r in rs if _complete(r)]
            stops = sorted(_num(r.get("sim_s")) for r in rs if not _complete(r) and r.get("status") == "failed")
            rows.append([law, f"{len(ok)}/{len(rs)}", _pct([_num(r.get("rms_position_error_m")) for r in ok]),
                         _pct([_num(r.get("rms_joint_error_rad")) for r in ok]),
                         _pct([_num(r.get("joint_max_ss")) for r in ok]),
                         _pct([_num(r.get("rms_attitude_error_rad")) for r in ok]),
                         _pct([_num(r.get("theta_err_rms_ss")) for r in ok]) if law != "pd" else "(no adaptation)",
                         _pct([_num(r.get("theta_M_mean_ss")) - _num(r.get("theta_M_true")) for r in ok])
                         if law != "pd" else "-",
                         _pct([_num(r.get("theta_m2_mean_ss")) - _num(r.get("theta_m2_true")) for r in ok])
                         if law != "pd" else "-",
                         _pct([_num(r.get("torque_max_ss")) for r in ok]),
                         _pct(stops) if stops else "-"])
        L += [_md_table(["law", "finished", "pos RMS [m]", "joint RMS [rad]", "joint max [rad]", "att RMS [rad]",
                         "theta err", "theta_M bias [kg]", "theta_m2 bias [kg]", "|tau| max ss [N m]",
                         "stopped at t [s] (failed runs)"], rows), ""]
        others = [r for r in mc.rows if r.get("status") not in ("ok", "failed")]
        if others:
            L += [f"{len(others)} run(s) without a result (reasons in `{mc.path}/report.md`).", ""]
        key = "mc_nominal" if nm.endswith("_nominal") else "mc"
        if key in figs:
            L += [f"![Monte Carlo {lab}]({rel(figs[key])})", ""]
    if not found:
        L += ["Not run (`mrs sweep --write-montecarlo runs/paper/montecarlo.yaml` then `mrs sweep "
              "runs/paper/montecarlo.yaml --out runs/paper/montecarlo`, or `mrs report reproduction --run`).", ""]
    return L


def _attref_section(sweeps: dict, figs: dict, rel) -> list:
    L = ["### Attitude-reference derivative: analytic vs the paper's numerical differentiation", "",
         "The paper names the non-smooth attitude reference from numerical differentiation as a possible cause "
         "of the Fig 4 oscillation. `analytic` is this project's default (differentiating the force law), "
         "`raw` the paper's double differencing, `filtered` the spec's 20 ms filter on the differences.", ""]
    any_ = False
    for nm, key, lab in (("sweep_attref_nominal", "attref_nominal", "w = 0"), ("sweep_attref", "attref", "disturbed")):
        d = sweeps.get(nm)
        if not d:
            continue
        any_ = True
        rows = [[r.get("controller.attitude_reference_derivative"), r.get("status"), _f(r.get("rms_position_error_m")),
                 _f(r.get("pos_osc")), _f(r.get("att_osc")), _f(r.get("rms_joint_error_rad")),
                 _f(100 * _num(r.get("thrust_bound_frac"))), _f(r.get("sim_s"), 4), _short(r.get("reason"), 90)]
                for r in d.rows]
        L += [f"{lab} ({d.path_kind}):", "",
              _md_table(["derivative", "status", "pos RMS [m]", "pos osc [m]", "att osc [rad]", "joint RMS [rad]",
                         "rotor at bound [%]", "sim [s]", "reason"], rows), ""]
        if key in figs:
            L += [f"![{key}]({rel(figs[key])})", ""]
    if not any_:
        L += ["Not run (`mrs sweep scenarios/sweep_attref.yaml --out runs/paper/attref`).", ""]
    return L


# ------------------------------------------------------------------------------------------------
# the document
# ------------------------------------------------------------------------------------------------
def _git(*a) -> str:
    try:
        return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def write_reproduction(runs_root: Union[str, Path], out: Union[str, Path], *, figures: Optional[Union[str, Path]] = None,
                       command: Optional[str] = None) -> Path:
    """Evaluate every claim from the sweeps under ``runs_root`` and write ``out`` (markdown)."""
    runs_root = Path(runs_root)
    out = Path(out)
    sweeps = find_sweeps(runs_root)
    fig_dir = Path(figures) if figures else runs_root / "reproduction_figures"
    try:
        figs = _figures(sweeps, fig_dir)
    except Exception as exc:  # noqa: BLE001 - the verdicts are the product; a plot bug must not hide them
        figs = {}
        print(f"mrs report: warning: figures failed: {type(exc).__name__}: {exc}", file=sys.stderr)

    def rel(p: Path) -> str:
        return os.path.relpath(Path(p).resolve(), out.resolve().parent)

    claims = evaluate_claims(sweeps)
    head = _git("rev-parse", "HEAD")[:12]
    dirty = [ln[3:] for ln in _git("status", "--porcelain").splitlines() if ln.strip()]
    L = ["# Reproduction of the paper's Section 4", "",
         "<!-- GENERATED FILE: do not edit by hand. Regenerate with the command below; change the rules in "
         "sweeps/report.py. -->", "",
         f"Generated by `{command or 'mrs report reproduction'}` on "
         f"{_dt.datetime.now().astimezone().isoformat(timespec='seconds')} from the sweep outputs under "
         f"`{runs_root}`; code at commit `{head or '?'}`"
         + (f" with {len(dirty)} uncommitted file(s) in the tree" if dirty else "") + ". "
         "For each claim of the spec's section 4 (the paper's Section 4.2): the paper's statement, our measured "
         "number, and whether we agree. Where we do not, the reason is given as far as the measurements show it.",
         ""]
    if not sweeps:
        L += [f"**No sweep outputs were found under `{runs_root}`**: every claim is *not measured*. Run "
              f"`mrs report reproduction --runs {runs_root} --run` (or the sweeps of the table at the end).", ""]
    L += ["## Summary", "",
          _md_table(["claim", "the paper (spec section 4)", "measured (headline)", "verdict"],
                    [[c["figure"], c["statement"], c.get("headline") or "-", f"**{c['verdict']}**"]
                     for c in claims.values()]), ""]
    L += ["## How the verdicts are decided", "",
          "Metrics are computed from each run's `timeseries.csv` over its steady-state window "
          "(`metrics.steady_state_start_s`, default the second half of the run); definitions in `docs/sweeps.md`. "
          "A claim with several parts is *agree* when every part agrees, *partly* when some do, *disagree* when "
          "none does, *not measured* when its runs are missing. A run that stopped early counts against "
          "\"bounded\" claims. The thresholds (sweeps/report.py, `RULES`) turn the paper's words into numbers:", "",
          _md_table(["rule", "value", "meaning"], [
              ["bounded_growth", RULES["bounded_growth"], "max error norm over the last third of the window / first third"],
              ["periodic_residual", RULES["periodic_residual"], "RMS(e(t) - e(t - T)) / RMS(e), T the common period (4 pi s)"],
              ["disturbed_larger", RULES["disturbed_larger"], "disturbed / nominal position oscillation: \"significantly larger\""],
              ["torque_max_Nm", RULES["torque_max_Nm"], "max |tau| in the steady-state window"],
              ["cw0_joint_peak_rad", RULES["cw0_joint_peak_rad"], "joint-error norm peak with c_w = 0 (steady state)"],
              ["cw_double_reduction", RULES["cw_double_reduction"], "joint RMS ratio c_w 0.2 / 0.1: \"greatly reduces\""],
              ["theta_near", RULES["theta_near"], "per parameter, abs(window mean - true) / scale: \"in the vicinity of the true value\""],
              ["theta_converged / theta_trend", f"{RULES['theta_converged']} / {RULES['theta_trend']}",
               "below / decaying at least this fast: converged"],
              ["fa_small", RULES["fa_small"], "Fig 8: per parameter, abs(window mean - true) / scale over [300, 600] s: \"small\""],
          ]), "",
          "The normalised estimate error divides each component of theta_hat - theta by max(|theta_k|, floor) "
          f"with floors {list(THETA_ERR_FLOOR)} (kg, kg, kg, kg m^2) and takes the RMS over the four.", ""]
    fig_for = {"fig4": "fig4", "fig5": "fig5", "fig6": "fig6", "fig7": "fig7", "fig8": "fig8"}
    for cid, c in claims.items():
        L += [f"## {c['figure']}: {c['verdict']}", "", f"**The paper (spec section 4):** {c['statement']}", "",
              f"Paper, Sec. 4.2: {c['quote']}", "", "**Measured:**", ""]
        L += [f"- {m}" for m in c["measured"]] + [""]
        if c["table"]:
            L += [c["table"], ""]
        L += [f"**Verdict: {c['verdict']}.**" + ("" if c["reasons"] else
                                                  (" Every part agrees." if c["verdict"] == "agree" else "")), ""]
        if c["reasons"]:
            L += ["Why:", ""] + [f"- {r}" for r in c["reasons"]] + [""]
        if fig_for[cid] in figs:
            L += [f"![{c['figure']}]({rel(figs[fig_for[cid]])})", ""]
    L += ["## Beyond the paper", ""]
    L += _montecarlo_section(sweeps, figs, rel)
    L += _attref_section(sweeps, figs, rel)
    used = {nm for nm, _, _ in PAPER_SWEEPS} & set(sweeps)
    L += ["## Runs used", "",
          _md_table(["sweep", "folder", "path", "runs", "statuses", "sim [s]", "started",
                     "code (commit+sha1 of the uncommitted diff)"],
                    [[nm, f"`{d.path}`", d.path_kind, len(d.rows),
                      ", ".join(f"{v} {k}" for k, v in sorted(_count(d.rows).items())),
                      "/".join(sorted({_f(r.get('sim_s'), 4) for r in d.rows if r.get('sim_s') is not None})) or "-",
                      d.manifest.get("started"), _code_versions(d)]
                     for nm, d in sorted(sweeps.items()) if nm in used]) if used else "(none)", "",
          *([f"Other sweep outputs under `{runs_root}` (not used here): "
             + ", ".join(f"`{nm}`" for nm in sorted(set(sweeps) - used)), ""] if set(sweeps) - used else []),
          "Missing sweeps are produced by `mrs report reproduction --runs ROOT --run` "
          "(which runs, or resumes, each of: " + ", ".join(f"`{f or nm + ' (generated)'}`" for nm, _, f in PAPER_SWEEPS)
          + ").", ""]
    if figs:
        inside = Path(fig_dir).resolve().is_relative_to(runs_root.resolve())
        L += [f"Figures: `{fig_dir}`, written by this command"
              + (" next to the runs (not in the repository; `--figures` puts them elsewhere)." if inside else "."), ""]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(L) + "\n")
    return out


def _code_versions(d: SweepData) -> str:
    """The code versions the runs were made with: commit[+sha1 of the uncommitted tracked diff]."""
    vs = sorted({str(r.get("code")) for r in d.rows if r.get("code")})
    if not vs:
        g = d.manifest.get("git", {})
        return ((g.get("commit") or "?")[:12] + ("+" + g["diff_sha1"] if g.get("diff_sha1") else "")) if g else "?"
    return ", ".join(f"`{v}`" for v in vs)


def _count(rows: list) -> dict:
    c: dict[str, int] = {}
    for r in rows:
        c[r.get("status") or "?"] = c.get(r.get("status") or "?", 0) + 1
    return c


def run_paper_sweeps(runs_root: Path, *, in_process: bool, workers: Optional[int], quick: bool,
                     seeds: int = 20, log=print) -> dict:
    """Run (or resume) every sweep of PAPER_SWEEPS into ``runs_root/FOLDER``; name -> exit code."""
    from sweeps.sweep import montecarlo_sweep_text, run_sweep

    codes = {}
    runs_root.mkdir(parents=True, exist_ok=True)
    for name, folder, f in PAPER_SWEEPS:
        if f is None:
            dur = QUICK_DURATIONS["montecarlo"] if quick else 20.0
            path = runs_root / f"{name}.yaml"
            over = {"disturbance.harmonic.enabled": False} if name.endswith("_nominal") else None
            path.write_text(montecarlo_sweep_text(seeds, base=os.path.relpath(ROOT / "scenarios" / "paper_disturbed.yaml",
                                                                              runs_root.resolve()), duration_s=dur,
                                                  name=name, overrides=over))
            duration = None
        else:
            path = ROOT / f
            duration = (QUICK_DURATIONS.get(name, QUICK_DURATIONS["default"]) if quick else None)
        log(f"== {name}: {path} -> {runs_root / folder}")
        out = run_sweep(path, runs_root / folder, workers=workers, in_process=in_process, resume=True,
                        duration_s=duration, log=log, command=["mrs", "report", "reproduction", "--run"])
        codes[name] = out.exit_code
        log(f"== {name}: " + ", ".join(f"{v} {k}" for k, v in sorted(out.counts.items())))
    return codes


# ================================================================================================
# command line
# ================================================================================================
def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("report", help="reports from sweep outputs (a sweep's report.md; docs/REPRODUCTION.md)",
                              description="Generate reports from sweep output folders.")
    sub = p.add_subparsers(dest="report_command", metavar="WHAT")
    s = sub.add_parser("sweep", help="rewrite DIR/results.csv and DIR/report.md of a sweep output folder")
    s.add_argument("dir", type=Path, help="a folder written by mrs sweep")
    r = sub.add_parser("reproduction", help="docs/REPRODUCTION.md: every claim of spec section 4 against our runs")
    r.add_argument("--runs", type=Path, default=Path("runs/paper"), help="folder holding the sweep outputs (default runs/paper)")
    r.add_argument("--out", type=Path, default=Path("docs/REPRODUCTION.md"), help="the markdown file to write")
    r.add_argument("--figures", type=Path, default=None, help="folder for the figures (default RUNS/reproduction_figures)")
    r.add_argument("--run", action="store_true", help="first run (or resume) every sweep the report needs into --runs")
    r.add_argument("--in-process", action="store_true", help="with --run: the in-process path instead of HIL")
    r.add_argument("--quick", action="store_true",
                   help="with --run: short runs (20 s under-actuated, 60 s fully actuated, 10 s Monte Carlo); "
                        "the report says so")
    r.add_argument("--workers", type=int, default=None, help="with --run: LocalCluster workers")
    r.add_argument("--seeds", type=int, default=20, help="with --run: Monte Carlo payloads (default 20)")
    return p


def run(args) -> int:
    cmd = getattr(args, "report_command", None)
    if cmd == "sweep":
        from sweeps.sweep import aggregate

        path = aggregate(args.dir)
        print(f"mrs report: wrote {path} and {Path(args.dir) / 'report.md'}")
        return 0
    if cmd == "reproduction":
        if args.run:
            run_paper_sweeps(args.runs, in_process=args.in_process, workers=args.workers, quick=args.quick,
                             seeds=args.seeds)
        command = "mrs report reproduction --runs " + str(args.runs) + " --out " + str(args.out) + (
            f" --figures {args.figures}" if args.figures else "")
        out = write_reproduction(args.runs, args.out, figures=args.figures, command=command)
        claims = evaluate_claims(find_sweeps(args.runs))
        print(f"mrs report: wrote {out}: " + "; ".join(f"{c['figure']} {c['verdict']}" for c in claims.values()))
        return 0
    print("mrs report: say what to report: `mrs report sweep DIR` or `mrs report reproduction`", file=sys.stderr)
    return 2
