"""One sweep's report: ``DIR/report.md`` (run table, metrics) and its plots, from results.csv and the runs' outputs."""
from __future__ import annotations
import math
from pathlib import Path
from typing import Any, Optional, Union
import numpy as np
from sweeps.files import MANIFEST_FILE, RESULTS_FILE, RUNS_SUBDIR
from sweeps.metrics import THETA_NAMES, read_timeseries
from sweeps.results import read_results

from .format import _f, _md_table, _num, _plt, _read_json, _value_label


_RUN_COLUMNS = (
    ("status", "status", None),
    ("rms_paper_position_error_m", "pos RMS [m]", 3),
    ("pos_osc", "pos osc [m]", 3),
    ("rms_paper_joint_error_rad", "joint RMS [rad]", 3),
    ("joint_max_ss", "joint max [rad]", 3),
    ("rms_track_attitude_error_rad", "att RMS [rad]", 3),
    ("att_osc", "att osc [rad]", 3),
    ("max_rotor_thrust_N", "thrust max [N]", 3),
    ("torque_max_ss", "|tau| max ss [N m]", 3),
    ("max_joint_torque_Nm", "|tau| max run [N m]", 3),
    ("theta_err_rms_ss", "theta err", 3),
    ("sim_s", "sim [s]", 4),
    ("run_wall_s", "wall [s]", 3),
)
_METRIC_PLOTS = (("rms_paper_position_error_m", "position RMS [m]"), ("pos_osc", "position osc [m]"),
                 ("rms_paper_joint_error_rad", "joint RMS [rad]"), ("joint_max_ss", "joint max, steady state [rad]"),
                 ("rms_track_attitude_error_rad", "attitude RMS [rad]"), ("att_osc", "attitude osc [rad]"),
                 ("theta_err_rms_ss", "estimate error (normalised)"), ("torque_max_ss", "|tau| max, steady state [N m]"))
_MAX_OVERLAY = 10


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


#: The error columns the sweep plots draw: position and joints against the paper's reference
#: (``e_paper_*``), attitude the controller's (``e_track_att_*``, the only attitude error).
_POS = ["e_paper_rho1_x", "e_paper_rho1_y", "e_paper_rho1_z"]
_JOINT = ["e_paper_delta_1", "e_paper_delta_2", "e_paper_delta_3"]
_ATT = ["e_track_att_x", "e_track_att_y", "e_track_att_z"]
#: units of theta_M, theta_m1, theta_m2, theta_i
THETA_UNITS = ("kg", "kg", "kg", "kg m^2")


def _error_norm_series(run_dir: Path) -> Optional[dict]:
    cols = ["t", *_POS, *_JOINT, *_ATT, *(f"{n}_hat" for n in THETA_NAMES),
            "u_f1", "u_f2", "u_f3", "u_f4", "u_tau1", "u_tau2", "u_tau3"]
    p = run_dir / "timeseries.csv"
    if not p.is_file():
        return None
    try:
        ts = read_timeseries(p, cols)
    except (KeyError, ValueError, OSError):
        return None
    stack = lambda names: np.column_stack([ts[c] for c in names])  # noqa: E731
    return {"t": ts["t"], "pos": stack(_POS), "joint": stack(_JOINT), "att": stack(_ATT),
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
        _from_zero(ax)
        ax.grid(True, alpha=0.3)
    if any(groups) and len(groups) <= 6:
        fig.legend(*axes.flat[0].get_legend_handles_labels(), loc="upper center", ncol=min(len(groups), 6),
                   bbox_to_anchor=(0.5, 0.955), fontsize=8, frameon=False)
    fig.suptitle(f"metrics against {key} (y axes from 0; red x: run did not finish)")
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.09, top=0.88, wspace=0.38, hspace=0.32)
    path = out_dir / f"metrics_vs_{key.replace('.', '_')}.png"
    fig.savefig(path, dpi=80, bbox_inches="tight")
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
        _from_zero(ax)
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"distributions by {key} (finished runs only; y axes from 0)")
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.15, top=0.88, wspace=0.35)
    path = out_dir / f"distribution_by_{key.replace('.', '_')}.png"
    fig.savefig(path, dpi=80, bbox_inches="tight")
    plt.close(fig)
    return path


def _from_zero(ax) -> None:
    """Start a y axis of non-negative values at 0, so a small relative effect looks small."""
    ys = [np.asarray(ln.get_ydata(), float) for ln in ax.get_lines()]
    ys = [y[np.isfinite(y)] for y in ys if len(y)]
    if ys and all(len(y) == 0 or y.min() >= 0 for y in ys):
        hi = max((float(y.max()) for y in ys if len(y)), default=0.0)
        ax.set_ylim(0.0, 1.12 * hi if hi > 0 else 1.0)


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
    for ax, lab in zip(axes, ("|rho1 - r| (paper) [m]", "|delta - r| (paper) [rad]", "|attitude error|\n(controller's) [rad]")):
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        _shade_from(ax, start, max(float(s["t"][-1]) for _, s in series))
    for ax, k in zip(axes, ("pos", "joint", "att")):   # the window sets the scale: the start-up is clipped
        peak = [np.nanmax(np.linalg.norm(s[k][s["t"] >= start], axis=1)) for _, s in series
                if start is not None and np.any(s["t"] >= start)]
        if peak and np.isfinite(max(peak)) and max(peak) > 0:
            ax.set_ylim(0.0, 1.15 * max(peak))
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    axes[0].set_title("error norms: position and joints against the paper's reference (e_paper_*), attitude the "
                      "controller's (e_track_att_*)", fontsize=9)
    axes[-1].set_xlabel("t [s] (shaded: the steady-state metrics window; y axes fitted to it, the start-up is clipped)")
    fig.tight_layout()
    files.append(out_dir / "error_norms.png")
    fig.savefig(files[-1], dpi=80, bbox_inches="tight")
    plt.close(fig)
    fig, axes = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    for r, s in series:
        for i, ax in enumerate(axes):
            line, = ax.plot(s["t"], s["theta"][:, i], lw=0.8, label=_run_label(r, keys))
            truth = _num(r.get(f"{THETA_NAMES[i]}_true"))
            if math.isfinite(truth):
                ax.axhline(truth, color=line.get_color(), ls="--", lw=0.6)
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"{THETA_NAMES[i]}_hat [{THETA_UNITS[i]}]")
        ax.grid(True, alpha=0.3)
        _shade_from(ax, start, max(float(s["t"][-1]) for _, s in series))
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    axes[0].set_title("theta_hat: the controller's estimate (solid) against theta_true, the plant's value (dashed)",
                      fontsize=9)
    axes[-1].set_xlabel("t [s] (shaded: the steady-state metrics window)")
    fig.tight_layout()
    files.append(out_dir / "theta_hat.png")
    fig.savefig(files[-1], dpi=80, bbox_inches="tight")
    plt.close(fig)
    return files


def _shade_from(ax, start: Optional[float], end: float) -> None:
    if start is not None and start < end:
        ax.axvspan(start, end, color="tab:green", alpha=0.08, lw=0)


def write_sweep_report(out_dir: Union[str, Path]) -> Path:
    """``DIR/report.md`` with tables and PNG plots from ``DIR/sweep.json`` and ``DIR/results.csv``."""
    out_dir = Path(out_dir)
    manifest = _read_json(out_dir / MANIFEST_FILE) or {}
    rows = read_results(out_dir / RESULTS_FILE)
    keys = list(manifest.get("varied_keys", []))
    L = _report_head(manifest, rows, out_dir)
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
    L += [_results_table(rows, keys), ""]
    L += _plots_section(out_dir, rows, keys)
    L += ["Per-run plots: `runs/NAME/tracking.png`, `tracking_errors.png`, `inputs.png`, `theta_hat.png`, "
          "`trajectory.png`, `disturbance.png`; per-run data: "
          "`runs/NAME/timeseries.csv`, `summary.json`, `status.json`.", ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(x for x in L if x is not None) + "\n")
    return path


def _report_head(manifest: dict, rows: list, out_dir: Path) -> list:
    """The report's title and what was run: files, path, workers, times, host, code, command, counts, notes."""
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
    return L


def _results_table(rows: list, keys: list) -> str:
    """One row per run: its link, the varied keys, the columns of _RUN_COLUMNS."""
    header = ["run", *keys, *[c[1] for c in _RUN_COLUMNS]]
    table = []
    for r in rows:
        cells = [f"[{r['run']}]({r['run_dir']}/)", *[_value_label(r.get(k)) if r.get(k) is not None else "-"
                                                    for k in keys]]
        for col, _, nd in _RUN_COLUMNS:
            cells.append(r.get(col) if nd is None else _f(r.get(col), nd))
        table.append(cells)
    return _md_table(header, table)


def _plots_section(out_dir: Path, rows: list, keys: list) -> list:
    """The sweep's plots (metrics against numeric keys, boxes by categorical keys, time-series overlays
    of small sweeps), drawn into ``out_dir``, as report lines."""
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
    L = []
    if figs:
        L += ["## Plots", ""]
        for p in figs:
            L += [f"![{p.stem}]({p.name})", ""]
    if len(ok_rows) > _MAX_OVERLAY:
        L += [f"(Time-series overlays are drawn for sweeps of at most {_MAX_OVERLAY} runs; every run has its own "
              "plots in its folder.)", ""]
    return L
