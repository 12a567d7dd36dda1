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
import datetime as _dt
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Optional, Union
import numpy as np
from sweeps.files import RUNS_SUBDIR
from sweeps.metrics import THETA_ERR_FLOOR, THETA_NAMES

from .format import ROOT, _f, _md_table, _num, _plt
from .report import _error_norm_series, _plot_boxes
from .sweepdata import PAPER_SWEEPS, QUICK_DURATIONS, RULES, SweepData, _complete, _short, find_sweeps
from .claims import evaluate_claims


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
                ax[row, i].set_title(f"{lab}: e_paper_rho1_{a} [m] (against the paper's r)", fontsize=9)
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
            for j, t in enumerate(("|rho1 - r| (paper's reference) [m]", "|delta - r| (paper's reference) [rad]",
                                   "|attitude error| (controller's) [rad]")):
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
            rows.append([law, f"{len(ok)}/{len(rs)}", _pct([_num(r.get("rms_paper_position_error_m")) for r in ok]),
                         _pct([_num(r.get("rms_paper_joint_error_rad")) for r in ok]),
                         _pct([_num(r.get("joint_max_ss")) for r in ok]),
                         _pct([_num(r.get("rms_track_attitude_error_rad")) for r in ok]),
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
        rows = [[r.get("controller.attitude_reference_derivative"), r.get("status"), _f(r.get("rms_paper_position_error_m")),
                 _f(r.get("pos_osc")), _f(r.get("att_osc")), _f(r.get("rms_paper_joint_error_rad")),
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
         "sweeps/sweepdata.py and sweeps/claims.py. -->", "",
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
          "Position and joint errors, in the numbers and the figures, are against the paper's reference r "
          "(`e_paper_*`, `rms_paper_*`: at t = 0 the hover start is 2 m from r in x), not the smooth-start "
          "reference the controller tracks for its first seconds; the attitude error is the controller's. "
          "A claim with several parts is *agree* when every part agrees, *partly* when some do, *disagree* when "
          "none does, *not measured* when its runs are missing. A run that stopped early counts against "
          "\"bounded\" claims. The thresholds (sweeps/sweepdata.py, `RULES`) turn the paper's words into numbers:", "",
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
    from sweeps.montecarlo import montecarlo_sweep_text
    from sweeps.sweep import run_sweep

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
