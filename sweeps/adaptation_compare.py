"""The paper's update (Eq 61) and composite adaptation side by side, from the data of the reproduction.

Sweeps (sweeps.sweepdata.PAPER_SWEEPS): ``sweep_fig4`` (the paper's update as configured by its
scenario) and ``sweep_fig4_composite`` (the same sweep with ``controller.adaptation: composite``;
docs/controller.md, "Composite adaptation"), read by their disturbance scale (0: w = 0, 1: disturbed);
``montecarlo`` (its rd2 rows) and ``montecarlo_composite`` (rd2 with composite adaptation, the same
payloads). Every number written here is read from their results (window means over the steady-state
window, sweeps.metrics); the verdicts use the rules of sweeps.sweepdata.RULES:

- Fig 7's claim, evaluated per update with the same parts and rules as the Fig 7 section
  (sweeps.claims._claim_fig7);
- per parameter, whether the window mean *reaches the truth*: abs(mean - true) / scale <=
  RULES["fa_small"] (the rule Fig 8's "small" uses).
"""
from __future__ import annotations
import math
from pathlib import Path
from typing import Optional

from sweeps.metrics import THETA_NAMES

from .claims import _claim_fig7, cite
from .format import _f, _md_table, _num, _pct, _plt
from .sweepdata import RULES, _complete, _verdict

#: (label, sweep name) of the two updates, the paper's first.
UPDATES = (("paper's update", "sweep_fig4"), ("composite", "sweep_fig4_composite"))
CASES = (("w = 0", 0), ("disturbed", 1))
MC = (("paper's update", "montecarlo", "rd2"), ("composite", "montecarlo_composite", "rd2"))


def _rows(sweeps: dict) -> dict:
    """(update label, case label) -> (SweepData, row) for the runs that exist."""
    out = {}
    for ulab, nm in UPDATES:
        d = sweeps.get(nm)
        for clab, scale in CASES:
            r = d.select(**{"disturbance.harmonic.scale": scale}) if d else None
            if r is not None:
                out[(ulab, clab)] = (d, r)
    return out


def _update_name(d, r) -> str:
    """The update as the run's resolved scenario configures it."""
    c = d.controller(r)
    sig, e = c.get("leakage_sigma"), c.get("leakage_e")
    leak = (f", leakage_sigma {_f(sig)} 1/s, leakage_e {_f(e)}" if c.get("adaptation") != "composite" and
            (sig or e) else "")
    return f"`adaptation: {c.get('adaptation', '?')}`{leak}"


def _reaches(r: dict, n: str) -> Optional[bool]:
    v = _num(r.get(f"{n}_relerr_mean_ss"))
    return (v <= RULES["fa_small"]) if (math.isfinite(v) and _complete(r)) else None


def figure(sweeps: dict, fig_dir: Path) -> Optional[Path]:
    """theta_hat of both updates against the true theta, w = 0 (upper row) and disturbed (lower)."""
    rows = _rows(sweeps)
    series = {k: d.series(r) for k, (d, r) in rows.items()}
    if not any(s is not None for s in series.values()):
        return None
    plt = _plt()
    fig, ax = plt.subplots(2, 4, figsize=(15, 6), sharex=True)
    for i_c, (clab, _) in enumerate(CASES):
        for i, n in enumerate(THETA_NAMES):
            a = ax[i_c, i]
            truth = math.nan
            for ulab, _nm in UPDATES:
                s = series.get((ulab, clab))
                if s is not None:
                    a.plot(s["t"], s["theta"][:, i], lw=0.7, label=ulab)
                    truth = _num(rows[(ulab, clab)][1].get(f"{n}_true"))
            if math.isfinite(truth):
                a.axhline(truth, color="k", ls="--", lw=0.8, label="true")
            a.set_title(f"{clab}: {n}", fontsize=9)
            a.grid(True, alpha=0.3)
            if i == 0 and a.get_legend_handles_labels()[0]:
                a.legend(fontsize=7)
    for i in range(4):
        ax[1, i].set_xlabel("t [s]")
    fig.suptitle("theta_hat: the paper's update and composite adaptation (dashed: the true theta)")
    fig.tight_layout()
    fig_dir.mkdir(parents=True, exist_ok=True)
    out = fig_dir / "fig7_composite_theta_hat.png"
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def _estimate_table(rows: dict) -> str:
    hdr = ["case", "update", *(f"{n}: mean (true) [error / scale]" for n in THETA_NAMES),
           f"reaches the truth (<= {RULES['fa_small']})", "theta err RMS", "pos RMS [m]", "joint RMS [rad]",
           "att RMS [rad]"]
    out = []
    for clab, _ in CASES:
        for ulab, _nm in UPDATES:
            if (ulab, clab) not in rows:
                out.append([clab, ulab, *(["not run"] * (len(hdr) - 2))])
                continue
            d, r = rows[(ulab, clab)]
            hit = [n for n in THETA_NAMES if _reaches(r, n)]
            out.append([clab, f"{ulab} ({_update_name(d, r)})",
                        *(f"{_f(r.get(f'{n}_mean_ss'))} ({_f(r.get(f'{n}_true'))}) [{_f(r.get(f'{n}_relerr_mean_ss'))}]"
                          for n in THETA_NAMES),
                        f"{len(hit)} of 4" + (f": {', '.join(hit)}" if hit else ""), _f(r.get("theta_err_rms_ss")),
                        _f(r.get("rms_paper_position_error_m")), _f(r.get("rms_paper_joint_error_rad")),
                        _f(r.get("rms_track_attitude_error_rad"))])
    return _md_table(hdr, out)


def _fig7_per_update(sweeps: dict) -> tuple[str, list]:
    """Fig 7's parts evaluated per update (one column pair per update) and each update's verdict."""
    res = {ulab: _claim_fig7({"sweep_fig4": sweeps.get(nm)}) for ulab, nm in UPDATES}
    labels = [p["part"] for p in res[UPDATES[0][0]]["parts"]]
    rows = []
    for i, part in enumerate(labels):
        row = [part]
        for ulab, _ in UPDATES:
            p = res[ulab]["parts"][i]
            row += [p["measured"], "not measured" if p["ok"] is None else ("agree" if p["ok"] else "disagree")]
        rows.append(row)
    hdr = ["part (Fig 7, model §4)"] + [h for ulab, _ in UPDATES for h in (f"{ulab}: measured", f"{ulab}: verdict")]
    verdicts = [f"{ulab}: **{_verdict([p['ok'] for p in res[ulab]['parts']])}**" for ulab, _ in UPDATES]
    return _md_table(hdr, rows), verdicts


def _reach_lines(rows: dict) -> list:
    """Per update and case: which parameters' window means reach the truth, formatted from the data."""
    out = []
    for clab, _ in CASES:
        for ulab, _nm in UPDATES:
            if (ulab, clab) not in rows:
                out.append(f"{ulab}, {clab}: not run")
                continue
            r = rows[(ulab, clab)][1]
            if not _complete(r):
                out.append(f"{ulab}, {clab}: the run stopped early ({r.get('status')} at t = {_f(r.get('sim_s'), 4)} s)")
                continue
            yes = [n for n in THETA_NAMES if _reaches(r, n)]
            no = [f"{n} ({_f(r.get(f'{n}_relerr_mean_ss'))})" for n in THETA_NAMES if not _reaches(r, n)]
            out.append(f"{ulab}, {clab}: the window mean reaches the truth (within {RULES['fa_small']} of its scale) "
                       f"for {', '.join(yes) if yes else 'no parameter'}"
                       + (f"; not for {', '.join(no)} (mean error / scale)" if no else ""))
    return out


def _tracking_line(rows: dict) -> list:
    out = []
    for clab, _ in CASES:
        a, b = rows.get((UPDATES[0][0], clab)), rows.get((UPDATES[1][0], clab))
        if a is None or b is None:
            continue
        ja, jb = _num(a[1].get("rms_paper_joint_error_rad")), _num(b[1].get("rms_paper_joint_error_rad"))
        pa, pb = _num(a[1].get("rms_paper_position_error_m")), _num(b[1].get("rms_paper_position_error_m"))
        out.append(f"tracking, {clab}: joint RMS {_f(ja)} rad (paper's update) vs {_f(jb)} rad (composite), "
                   f"{_f(jb / ja)}x; position RMS {_f(pa)} m vs {_f(pb)} m, {_f(pb / pa)}x")
    return out




def _montecarlo_table(sweeps: dict) -> list:
    rows, durs = [], []
    for ulab, nm, law in MC:
        d = sweeps.get(nm)
        if not d or not d.rows:
            rows.append([ulab, f"`{nm}`: not run", *(["-"] * 7)])
            continue
        rs = [r for r in d.rows if r.get("controller.law") == law]
        ok = [r for r in rs if _complete(r)]
        if rs and _num(rs[0].get("rate_hz")) > 0:
            durs.append(_num(rs[0].get("steps_planned")) / _num(rs[0].get("rate_hz")))
        bias = lambda n: _pct([_num(r.get(f"{n}_mean_ss")) - _num(r.get(f"{n}_true")) for r in ok])  # noqa: E731
        rows.append([ulab, f"`{nm}` ({law})", f"{len(ok)}/{len(rs)}",
                     _pct([_num(r.get("rms_paper_position_error_m")) for r in ok]),
                     _pct([_num(r.get("rms_paper_joint_error_rad")) for r in ok]),
                     _pct([_num(r.get("theta_err_rms_ss")) for r in ok]), bias("theta_M"), bias("theta_m2"),
                     _pct([_num(r.get("theta_M_relerr_mean_ss")) for r in ok])])
    hdr = ["update", "sweep (law)", "finished", "pos RMS [m]", "joint RMS [rad]", "theta err", "theta_M bias [kg]",
           "theta_m2 bias [kg]", "theta_M mean error / scale"]
    head = ("Monte Carlo over the payload, disturbed, the same payloads (numpy PCG64 master seed of "
            "sweeps/montecarlo.py) flown by RD2 with each update"
            + (f"; {'/'.join(sorted({_f(x, 4) for x in durs}))} s runs" if durs else "")
            + ". Median [10th, 90th percentile] over the runs that finished; window: the second half of each run.")
    mc_codes = sorted({str(r.get("code")) for _u, nm, _l in MC if (d := sweeps.get(nm)) for r in d.rows if r.get("code")})
    head += (f" Both sweeps: code `{mc_codes[0]}`." if len(mc_codes) == 1 else
             f" Code versions: {', '.join(f'`{c}`' for c in mc_codes)}.")
    return [head, "", _md_table(hdr, rows), ""]


def section(sweeps: dict, figs: dict, rel) -> list:
    """The markdown lines of the side-by-side section."""
    L = ["### The paper's update and composite adaptation side by side", "",
         "Fig 7's runs (`sweep_fig4`, disturbance scale 0 and 1) flown with the paper's update as its scenarios "
         "configure it and again with `controller.adaptation: composite` (`sweep_fig4_composite`; the method: "
         "docs/controller.md, section \"Composite adaptation\"). Window means over the steady-state window "
         "against the true theta; *reaches the truth*: abs(mean - true) / scale <= "
         f"{RULES['fa_small']} (the rule of Fig 8's \"small\").", ""]
    rows = _rows(sweeps)
    if not rows:
        return L + ["Not run (`make reproduce`).", ""]
    codes = {ulab: sorted({str(r.get("code")) for (u, _c), (_d, r) in rows.items() if u == ulab}) for ulab, _ in UPDATES}
    flat = sorted({c for v in codes.values() for c in v})
    L += [(f"Both updates' runs were made with code `{flat[0]}`." if len(flat) == 1 else
           "The updates' runs come from different code versions: " + "; ".join(
               f"{u} {', '.join(f'`{c}`' for c in v)}" for u, v in codes.items()) + "."), ""]
    L += [_estimate_table(rows), ""]
    L += [f"- {x}" for x in _reach_lines(rows) + _tracking_line(rows)] + [""]
    table, verdicts = _fig7_per_update(sweeps)
    L += ["Fig 7's claim (under-actuated: the estimate oscillates near the true theta without converging), part by "
          "part, per update; verdict " + ", ".join(verdicts) + ".", "", table, ""]
    fa = sweeps.get("fully_actuated")
    fa_upd = _update_name(fa, fa.rows[0]) if fa and fa.rows else "not run"
    L += ["The paper claims convergence only for the fully actuated case (Fig 8); this report's Fig 8 run "
          f"(`fully_actuated`) is flown with {fa_upd} only.", "",
          "- " + cite("composite", "which parameters the paper's trajectory excites, and so which estimates "
                                   "composite adaptation can be expected to identify"), ""]
    if "fig7_composite" in figs:
        L += [f"![theta_hat, both updates]({rel(figs['fig7_composite'])})", ""]
    L += _montecarlo_table(sweeps)
    return L
