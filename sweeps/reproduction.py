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
import os
import sys
from pathlib import Path
from typing import Optional, Union
from sweeps.metrics import THETA_ERR_FLOOR

from .evidence import REPRODUCE_FILE
from .format import ROOT, _f, _md_table, _num, _pct, _read_json
from .provenance import code_label
from .sweepdata import PAPER_SWEEPS, RULES, SweepData, _complete, _short, find_sweeps
from .claims import evaluate_claims
from . import adaptation_compare
from .reproduction_figures import figures as _figures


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
    figs = _draw_figures(sweeps, fig_dir)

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
    L += _summary_sections(claims)
    L += _rules_section()
    for cid, c in claims.items():
        L += _claim_section(cid, c, sweeps, figs, rel)
    L += ["## Beyond the paper", ""]
    L += _montecarlo_section(sweeps, figs, rel)
    L += adaptation_compare.section(sweeps, figs, rel)
    L += _attref_section(sweeps, figs, rel)
    L += _runs_used_section(sweeps, runs_root, figs, fig_dir, rel)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(L) + "\n")
    return out


def _draw_figures(sweeps: dict, fig_dir: Path) -> dict:
    """The report's figures ({key: path}); a failure is a warning and no figures, never a lost report."""
    try:
        figs = _figures(sweeps, fig_dir)
        if (p := adaptation_compare.figure(sweeps, fig_dir)) is not None:
            figs["fig7_composite"] = p
    except Exception as exc:  # noqa: BLE001 - the verdicts are the product; a plot bug must not hide them
        figs = {}
        print(f"mrs report: warning: figures failed: {type(exc).__name__}: {exc}", file=sys.stderr)
    return figs


def _summary_sections(claims: dict) -> list:
    return ["## Summary", "",
            _md_table(["claim", "the paper (model §4)", "measured (headline)", "verdict"],
                      [[c["figure"], c["statement"], c.get("headline") or "-", f"**{c['verdict']}**"]
                       for c in claims.values()]), "",
            "## Verdicts per part", "",
            "A claim is *agree* only when every part agrees, *disagree* when none does, *partly* otherwise.", "",
            _parts_table(claims), ""]


def _rules_section() -> list:
    """How the verdicts are decided: the metrics' window, the references, the thresholds of RULES."""
    return ["## How the verdicts are decided", "",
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


def _claim_section(cid: str, c: dict, sweeps: dict, figs: dict, rel) -> list:
    """One claim: the paper's statement and quote, our numbers, the verdict, why, and its figure."""
    L = [f"## {c['figure']}: {c['verdict']}", "", f"**The paper (model §4):** {c['statement']}", "",
         f"Paper, Sec. 4.2: {c['quote']}", "", "**Measured:**", ""]
    L += [f"- {m}" for m in c["measured"]] + [""]
    if c["table"]:
        L += [c["table"], ""]
    L += [f"**Verdict: {c['verdict']}.**" + ("" if c["reasons"] else
                                              (" Every part agrees." if c["verdict"] == "agree" else "")), ""]
    if c["reasons"]:
        L += ["Why:", ""] + [f"- {r}" for r in c["reasons"]] + [""]
    if cid in figs:     # the claims are keyed by their figure (fig4 .. fig8)
        L += [f"![{c['figure']}]({rel(figs[cid])})", ""]
        if cid == "fig7" and "sweep_fig4_composite" in sweeps:
            L += ["The same runs with composite adaptation: \"The paper's update and composite adaptation side "
                  "by side\" (Beyond the paper).", ""]
        if cid in ("fig4", "fig6") and (ref := _error_reference(sweeps)):
            L += [f"Errors in the figure: {ref}.", ""]
    return L


def _runs_used_section(sweeps: dict, runs_root: Path, figs: dict, fig_dir: Path, rel) -> list:
    """The sweeps the report used (folder, path, statuses, code), the versions, and how to re-run them."""
    used = {ps.name for ps in PAPER_SWEEPS} & set(sweeps)
    L = ["## Runs used", "",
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
    return L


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
