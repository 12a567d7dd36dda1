"""The claims of the paper's Sec. 4 (docs/model.md section 4), each evaluated part by part against the measured numbers."""
from __future__ import annotations
import math
from typing import Optional
from sweeps.metrics import THETA_ERR_FLOOR, THETA_NAMES

from .format import _f, _md_table, _num
from .sweepdata import CLAIMS, PAPER_QUOTES, RULES, _complete, _failure_reason, _hl, _leakage_note, _ok, _run_state, _short, _sw_note, _verdict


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
            rows.append([lab, r.get("status"), _f(r.get("rms_paper_position_error_m")), _f(r.get("pos_osc")),
                         _f(r.get("pos_max_ss")), _f(r.get("pos_growth")), _f(r.get("pos_periodicity")),
                         _f(r.get("rms_paper_joint_error_rad")), _f(r.get("joint_rms_2")), _f(r.get("rms_track_attitude_error_rad")),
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
                  for g, k in (("position", "rms_paper_position_error_m"), ("joints", "rms_paper_joint_error_rad"),
                               ("attitude", "rms_track_attitude_error_rad"))}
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
        return [lab, (r or {}).get("status", "not run"), _f((r or {}).get("rms_paper_position_error_m")),
                _f((r or {}).get("pos_osc")), _f((r or {}).get("rms_paper_joint_error_rad")), _f((r or {}).get("joint_max_ss")),
                _f((r or {}).get("rms_track_attitude_error_rad")), _f((r or {}).get("att_osc")),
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
        j1, j2 = _num(r1.get("rms_paper_joint_error_rad")), _num(r2.get("rms_paper_joint_error_rad"))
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
            from interfaces.controller_params import ControllerParams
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
                    f"{_f(r1.get('rms_paper_position_error_m'))} / {_f(r1.get('rms_track_attitude_error_rad'))} to "
                    f"{_f(r2.get('rms_paper_position_error_m'))} / {_f(r2.get('rms_track_attitude_error_rad'))} (m / rad)")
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
            jc = _num(c_rows[2].get("rms_paper_joint_error_rad")) / _num(c_rows[1].get("rms_paper_joint_error_rad"))
            jw = _num(r2.get("rms_paper_joint_error_rad")) / _num(r1.get("rms_paper_joint_error_rad"))
            measured.append(f"(paper, informative) joint RMS ratio for doubling C_R: {_f(jc)}x, for doubling c_w: "
                            f"{_f(jw)}x (the paper: c_w targets the joints more than C_R)")
    head = ("joint RMS for c_w 0 / 0.1 / 0.2: " + " / ".join(_hl(r, _f((r or {}).get("rms_paper_joint_error_rad")) + " rad")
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
