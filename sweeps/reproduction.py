"""docs/REPRODUCTION.md and its figures from the sweeps of :data:`PAPER_SWEEPS`.

    mrs report reproduction --from-data [docs/reproduction/data]   # from the committed data (sweeps.evidence)
    mrs report reproduction --runs ROOT                            # from sweep output folders
    make reproduce                                                 # run them, export the data, then --from-data

Every claim of model §4 is evaluated part by part against the measured numbers with the rules in
:data:`RULES` (sweeps/claims.py); the file states, per claim, the paper's statement, our numbers, a
verdict per part and for the claim, and the reasons, each formatted from the data or cited (a section
of docs/controller.md and the command that measures it). The output depends on the data only (no time
stamp), so the committed file can be checked against its generator.
"""
from __future__ import annotations
import math
import os
import sys
from pathlib import Path
from typing import Optional, Union
import numpy as np
from sweeps.metrics import THETA_ERR_FLOOR, THETA_NAMES

from .evidence import REPRODUCE_FILE
from .format import ROOT, _f, _md_table, _num, _pct, _plt, _read_json
from .provenance import code_label
from .report import _plot_boxes
from .sweepdata import PAPER_SWEEPS, RULES, SweepData, _complete, _short, find_sweeps
from .claims import evaluate_claims
from . import adaptation_compare


# ------------------------------------------------------------------------------------------------
# figures of the reproduction
# ------------------------------------------------------------------------------------------------
def _series_of(d: Optional[SweepData], r: Optional[dict]) -> Optional[dict]:
    return d.series(r) if d is not None else None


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
    if any(_series_of(d, r) is not None for d in (cw, cr) if d for r in d.rows):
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
        if not d or all(_series_of(d, r) is None for r in d.rows):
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


def _montecarlo_section(sweeps: dict, figs: dict, rel) -> list:
    L = ["### Monte Carlo over the payload: RD2 vs adaptive PID vs PD", ""]
    found = False
    for nm, lab in (("montecarlo_nominal", "w = 0"), ("montecarlo", "disturbed")):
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
              "the normalised estimate error RMS over the window, `bias` the window mean of theta_hat minus the true "
              "value.", ""]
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
        L += ["Not run (`make reproduce`).", ""]
    return L


def _attref_section(sweeps: dict, figs: dict, rel) -> list:
    tau = next((d.controller(r).get("filter_tau_s") for nm in ("sweep_attref_nominal", "sweep_attref")
                if (d := sweeps.get(nm)) for r in d.rows
                if r.get("controller.attitude_reference_derivative") == "filtered"), None)
    L = ["### Attitude-reference derivative: analytic vs the paper's numerical differentiation", "",
         "The paper names the non-smooth attitude reference from numerical differentiation as a possible cause "
         "of the Fig 4 oscillation. `analytic` is this project's default (differentiating the force law), "
         "`raw` the paper's double differencing, `filtered` the differences through a first-order filter"
         + (f" of {_f(1000 * tau)} ms (`controller.filter_tau_s` of the run)" if tau else "") + ".", ""]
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
        L += ["Not run (`make reproduce`).", ""]
    return L


# ------------------------------------------------------------------------------------------------
# the document
# ------------------------------------------------------------------------------------------------
def _shown(p: Path) -> str:
    """A path as the report shows it: relative to the repository when inside it."""
    rp = Path(p).resolve()
    return os.path.relpath(rp, ROOT) if rp.is_relative_to(ROOT) else str(p)


def _provenance(sweeps: dict, root: Path, from_data: bool) -> list:
    """The header paragraphs: what the report was made from, the code of the runs, quick / DIRTY stamps."""
    meta = _read_json(root / REPRODUCE_FILE) or {}
    used = [sweeps[ps.name] for ps in PAPER_SWEEPS if ps.name in sweeps]
    codes = sorted({str(r.get("code")) for d in used for r in d.rows if r.get("code")})
    src = (f"the committed data in `{_shown(root)}` (per sweep: `manifest.json`, `results.csv` with every run's "
           "metrics, `traces/` for the figures)" if from_data else f"the sweep outputs under `{_shown(root)}`")
    L = [f"Generated by `mrs report reproduction {'--from-data' if from_data else '--runs ' + _shown(root)}` from "
         f"{src}; `make reproduce` runs the sweeps, exports that data and regenerates this file and its figures. "
         "For each claim of model §4 (docs/model.md; the paper's Section 4.2): the paper's statement, our measured "
         "numbers, and whether we agree, part by part. Where we do not, the reason is given as far as the "
         "measurements show it; a statement these runs do not measure is marked *Cited* with the section of "
         "docs/controller.md and the command that measures it.", ""]
    first = [meta["code"]] if meta.get("additions") and meta.get("code") else codes  # the additions: below
    runs_line = "Runs made with code " + (", ".join(f"`{c}`" for c in first) or "`?`")
    if meta:
        runs_line += (f" by `{meta.get('command')}` on the {'in-process' if meta.get('in_process') else 'HIL'} path, "
                      f"started {meta.get('started')} on {meta.get('cpu_count')} cores; the sweeps took "
                      f"{_f(meta.get('sweeps_wall_s'), 4)} s wall"
                      + (f" ({meta['runs_resumed']} run(s) resumed from an earlier invocation)"
                         if meta.get("runs_resumed") else ""))
    L += [runs_line + ".", ""]
    for add in meta.get("additions") or []:
        names = sorted((add.get("exit_codes") or {}).keys())
        L += [f"**Mixed code.** The sweeps {', '.join(f'`{n}`' for n in names)} were (re)run later, with code "
              f"`{add.get('code')}`, by `{add.get('command')}` ({'in-process' if add.get('in_process') else 'HIL'}, "
              f"started {add.get('started')}, {_f(add.get('sweeps_wall_s'), 4)} s wall); the other sweeps are "
              f"those of code `{meta.get('code')}`. The column `code` of \"Runs used\" gives each sweep's code; "
              "numbers compared across the two come from different code versions.", ""]
    if meta.get("quick"):
        durs = meta.get("durations_s") or {}
        L += ["**Quick runs.** These runs are shorter than the paper's (`--quick`): "
              + ", ".join(f"`{nm}` {_f(v.get('run'), 4)} s instead of {_f(v.get('full'), 4)} s" for nm, v in durs.items())
              + ". Every verdict below is about these quick runs.", ""]
    elif any((d.manifest.get("options") or {}).get("duration_s") for d in used):
        L += ["**Shortened runs.** Some sweeps ran with `--duration` (the `sim [s]` column of \"Runs used\").", ""]
    if any("+DIRTY-" in c for c in codes):
        L += ["**DIRTY.** Some runs were made from a work tree with uncommitted changes (`make reproduce "
              "--allow-dirty`); `+DIRTY-` is followed by the hash of that diff. These numbers cannot be regenerated "
              "from a commit.", ""]
    return L


def _parts_table(claims: dict) -> str:
    rows = [[c["figure"], p["part"], p["measured"], _part_verdict(p["ok"])]
            for c in claims.values() for p in c["part_rows"]]
    return _md_table(["claim", "part", "measured", "verdict"], rows)


def _part_verdict(ok) -> str:
    return "not measured" if ok is None else ("agree" if ok else "disagree")


def write_reproduction(runs_root: Union[str, Path], out: Union[str, Path], *,
                       figures: Optional[Union[str, Path]] = None) -> Path:
    """Evaluate every claim from the sweeps under ``runs_root`` (run folders or the committed data of
    :mod:`sweeps.evidence`) and write ``out`` (markdown) and its figures. Deterministic: the same data
    give the same bytes (no time stamp of its own)."""
    runs_root = Path(runs_root)
    out = Path(out)
    sweeps = find_sweeps(runs_root)
    from_data = any(d.is_data for d in sweeps.values())
    fig_dir = Path(figures) if figures else runs_root / "reproduction_figures"
    try:
        figs = _figures(sweeps, fig_dir)
        if (p := adaptation_compare.figure(sweeps, fig_dir)) is not None:
            figs["fig7_composite"] = p
    except Exception as exc:  # noqa: BLE001 - the verdicts are the product; a plot bug must not hide them
        figs = {}
        print(f"mrs report: warning: figures failed: {type(exc).__name__}: {exc}", file=sys.stderr)

    def rel(p: Path) -> str:
        return os.path.relpath(Path(p).resolve(), out.resolve().parent)

    claims = evaluate_claims(sweeps)
    L = ["# Reproduction of the paper's Section 4", "",
         "<!-- GENERATED FILE: do not edit by hand. Regenerate with `mrs report reproduction --from-data`; change "
         "the rules in sweeps/sweepdata.py and sweeps/claims.py. -->", ""]
    L += _provenance(sweeps, runs_root, from_data)
    if not sweeps:
        L += [f"**No sweep outputs were found under `{_shown(runs_root)}`**: every claim is *not measured*. Run "
              "`make reproduce`.", ""]
    L += ["## Summary", "",
          _md_table(["claim", "the paper (model §4)", "measured (headline)", "verdict"],
                    [[c["figure"], c["statement"], c.get("headline") or "-", f"**{c['verdict']}**"]
                     for c in claims.values()]), ""]
    L += ["## Verdicts per part", "",
          "A claim is *agree* only when every part agrees, *disagree* when none does, *partly* otherwise.", "",
          _parts_table(claims), ""]
    L += ["## How the verdicts are decided", "",
          "Metrics are computed from each run's `timeseries.csv` over its steady-state window "
          "(`metrics.steady_state_start_s`, default the second half of the run); definitions in `docs/sweeps.md`. "
          "Position and joint errors, in the numbers and the figures, are against the paper's reference r "
          "(`e_paper_*`, `rms_paper_*`: at t = 0 the hover start is 2 m from r in x), not the smooth-start "
          "reference the controller tracks for its first seconds; the attitude error is the controller's. "
          "A claim is *not measured* when its runs are missing; a run that stopped early counts against "
          "\"bounded\" claims. The thresholds (sweeps/sweepdata.py, `RULES`) turn the paper's words into numbers:", "",
          _md_table(["rule", "value", "meaning"], [
              ["bounded_growth", RULES["bounded_growth"], "max error norm over the last third of the window / first third"],
              ["periodic_residual", RULES["periodic_residual"], "RMS(e(t) - e(t - T)) / RMS(e), T the common period "
               "of the reference and the disturbance (column T of the Fig 4 table)"],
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
        L += [f"## {c['figure']}: {c['verdict']}", "", f"**The paper (model §4):** {c['statement']}", "",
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
            if cid == "fig7" and "sweep_fig4_composite" in sweeps:
                L += ["The same runs with composite adaptation: \"The paper's update and composite adaptation side "
                      "by side\" (Beyond the paper).", ""]
            if cid in ("fig4", "fig6") and (ref := _error_reference(sweeps)):
                L += [f"Errors in the figure: {ref}.", ""]
    L += ["## Beyond the paper", ""]
    L += _montecarlo_section(sweeps, figs, rel)
    L += adaptation_compare.section(sweeps, figs, rel)
    L += _attref_section(sweeps, figs, rel)
    used = {ps.name for ps in PAPER_SWEEPS} & set(sweeps)
    L += ["## Runs used", "",
          _md_table(["sweep", "folder", "path", "runs", "statuses", "sim [s]", "started", "code"],
                    [[nm, f"`{_shown(d.path)}`", d.path_kind, len(d.rows),
                      ", ".join(f"{v} {k}" for k, v in sorted(_count(d.rows).items())),
                      "/".join(sorted({_f(r.get('sim_s'), 4) for r in d.rows if r.get('sim_s') is not None})) or "-",
                      d.manifest.get("started"), _code_versions(d)]
                     for nm, d in sorted(sweeps.items()) if nm in used]) if used else "(none)", "",
          _versions_line(sweeps, used),
          "",
          *([f"Other sweep outputs under `{_shown(runs_root)}` (not used here): "
             + ", ".join(f"`{nm}`" for nm in sorted(set(sweeps) - used)), ""] if set(sweeps) - used else []),
          "`make reproduce` runs, or resumes, each of: " + ", ".join(f"`{ps.file or ps.name + ' (generated)'}`" for ps in PAPER_SWEEPS)
          + ".", ""]
    if figs:
        L += [f"Figures: `{rel(fig_dir)}/` (relative to this file), drawn by this command from the down-sampled "
              "traces.", ""]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(L) + "\n")
    return out


def _error_reference(sweeps: dict) -> Optional[str]:
    """What the error traces measure against, as the traces say (None without traces)."""
    for nm in ("sweep_fig4", "sweep_cw", "sweep_cr"):
        d = sweeps.get(nm)
        tr = d.series(d.rows[0]) if d and d.rows else None
        if tr is not None:
            return tr.get("error_reference")
    return None


def _versions_line(sweeps: dict, used: set) -> str:
    """The package versions the runs recorded (one line per distinct set)."""
    sets = sorted({", ".join(f"{k} {v}" for k, v in sorted((sweeps[nm].manifest.get("versions") or {}).items()))
                   for nm in used} - {""})
    return ("Package versions of the runs: " + "; ".join(sets) + ".") if sets else "Package versions: not recorded."


def _code_versions(d: SweepData) -> str:
    """The code versions the runs were made with: commit[+sha1 of the uncommitted tracked diff]."""
    vs = sorted({str(r.get("code")) for r in d.rows if r.get("code")})
    if not vs:
        g = d.manifest.get("git", {})
        return code_label(g.get("commit"), g.get("diff_sha1")) if g else "?"
    return ", ".join(f"`{v}`" for v in vs)


def _count(rows: list) -> dict:
    c: dict[str, int] = {}
    for r in rows:
        c[r.get("status") or "?"] = c.get(r.get("status") or "?", 0) + 1
    return c
