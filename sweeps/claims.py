"""The claims of the paper's Sec. 4 (docs/model.md section 4), each evaluated part by part against the measured numbers."""
from __future__ import annotations
import math
from typing import Optional
from sweeps.metrics import THETA_ERR_FLOOR, THETA_NAMES

from .format import _f, _md_table, _num
from .sweepdata import CLAIMS, PAPER_QUOTES, RULES, _complete, _failure_reason, _hl, _leakage_note, _ok, _run_state, _short, _sw_note, _verdict


#: Labelled pointers for what the runs of this report do not measure: key -> (section of docs/controller.md,
#: the command that measures it). tests/test_report.py checks that each section and script exists.
CITES = {
    "joint_rate": ("Rate of the inner loop's z and joint rows (a rule this project adds: `joint_rate_kappa`, default 6)",
                   "python benchmarks/disturbance_phase.py"),
    "sampling": ("Sampling-rate rule for `W` (model §3.0 rule 1)",
                 "mrs run scenarios/paper_disturbed.yaml --in-process --out runs/sw (s_W and hg_max in summary.json)"),
    "cw_ensemble": ("The c_w study over 13 time shifts of the disturbance (`benchmarks/cw_ensemble.py`; before the "
                    "joint-rate rule)", "python benchmarks/cw_ensemble.py --c-w 0 0.1 0.2 --shifts 13"),
    "adaptation": ("Adaptation under the disturbance: drift, and the fix adopted",
                   "python benchmarks/disturbance_phase.py --set leakage_sigma=0"),
    "composite": ("Excitation: what the paper's trajectory identifies", "python benchmarks/excitation_gramian.py"),
    "fully_actuated": ("Measured (in-process closed loop, true plant of model §2, 200 Hz, x(0) = 0, r_x(0) = 2 m)",
                       "python benchmarks/fully_actuated_estimate.py --duration 600 --rate 2000"),
}


def cite(key: str, what: str) -> str:
    """A labelled pointer: ``what`` is stated by a section of docs/controller.md, not by these runs."""
    section, cmd = CITES[key]
    return f"Cited, not measured by these runs: {what} (docs/controller.md, section \"{section}\"; measured by `{cmd}`)"


class Parts(list):
    """The parts of one claim, each with its own verdict (True agree, False disagree, None not measured)."""

    def add(self, part: str, ok, measured: str = "-") -> None:
        self.append({"part": part, "ok": ok, "measured": measured})


def _claim_fig4(sw: dict) -> dict:
    d = sw.get("sweep_fig4")
    nom = d.select(**{"disturbance.harmonic.scale": 0}) if d else None
    dis = d.select(**{"disturbance.harmonic.scale": 1}) if d else None
    half = d.select(**{"disturbance.harmonic.scale": 0.5}) if d else None
    measured, reasons = [], []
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
    parts = Parts()
    _fig4_bounded(nom, dis, parts, measured, reasons)
    _fig4_periodic(nom, dis, parts, measured, reasons)
    _fig4_disturbance_effect(nom, dis, parts, measured, reasons)
    head = (f"position osc nominal {_hl(nom, _f((nom or {}).get('pos_osc')) + ' m')}, disturbed "
            f"{_hl(dis, _f((dis or {}).get('pos_osc')) + ' m')}; periodicity residual "
            f"{_f((nom or {}).get('pos_periodicity'))} / {_f((dis or {}).get('pos_periodicity'))}")
    return {"parts": parts, "measured": measured, "table": table, "reasons": reasons, "headline": head}


def _fig4_bounded(nom, dis, parts: Parts, measured: list, reasons: list) -> None:
    """Fig 4 (a): position and joint errors stay bounded (growth over the window)."""
    if nom is None or dis is None:
        parts.add("position and joint errors stay bounded", None)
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
        parts.add(f"position and joint errors stay bounded (growth <= {RULES['bounded_growth']})", all(bounded),
                  f"growth nominal {_f(nom.get('pos_growth'))} / {_f(nom.get('joint_growth'))}, disturbed "
                  f"{_f(dis.get('pos_growth'))} / {_f(dis.get('joint_growth'))}")
        measured.append(f"bounded: growth ratio (position, joints) nominal {_f(nom.get('pos_growth'))}, "
                        f"{_f(nom.get('joint_growth'))}; disturbed {_f(dis.get('pos_growth'))}, "
                        f"{_f(dis.get('joint_growth'))} (<= {RULES['bounded_growth']} counts as bounded)")


def _fig4_periodic(nom, dis, parts: Parts, measured: list, reasons: list) -> None:
    """Fig 4 (b): the steady-state position error is periodic with the common period T."""
    per_label = f"steady-state position error periodic (residual <= {RULES['periodic_residual']})"
    if nom is None or dis is None or not (_complete(nom) and _complete(dis)):
        parts.add(per_label, None if (nom is None or dis is None) else False)
    else:
        pr = [_num(nom.get("pos_periodicity")), _num(dis.get("pos_periodicity"))]
        if not all(math.isfinite(p) for p in pr):
            parts.add(per_label, None, f"window {_f(nom.get('window_s'), 4)} s < 1.2 T")
            reasons.append(f"periodicity not measurable: the steady-state window ({_f(nom.get('window_s'), 4)} s) is "
                           f"shorter than 1.2 common periods T = {_f(nom.get('period_s'), 4)} s")
        else:
            per = all(p <= RULES["periodic_residual"] for p in pr)
            parts.add(per_label, per, f"residual {_f(pr[0])} nominal, {_f(pr[1])} disturbed")
            measured.append(f"periodic: RMS(e(t) - e(t - T)) / RMS(e) = {_f(pr[0])} nominal, {_f(pr[1])} disturbed "
                            f"(T = {_f(nom.get('period_s'), 4)} s; <= {RULES['periodic_residual']} counts as periodic)")
            if not per:
                reasons.append(f"the steady-state error is not periodic with the common period T = "
                               f"{_f(nom.get('period_s'), 4)} s (residual {_f(max(pr))} > {RULES['periodic_residual']})")


def _fig4_disturbance_effect(nom, dis, parts: Parts, measured: list, reasons: list) -> None:
    """Fig 4 (c) the position oscillation is larger under disturbance, (d) the joints are the most
    disturbed outputs."""
    larger_label = f"position oscillation larger under disturbance (>= {RULES['disturbed_larger']}x)"
    most_label = "the joints are the most disturbed outputs (largest disturbed / nominal RMS ratio)"
    if _ok(nom) and dis is not None and math.isfinite(_num(dis.get("pos_osc"))):
        ratio = _num(dis.get("pos_osc")) / _num(nom.get("pos_osc")) if _num(nom.get("pos_osc")) > 0 else math.nan
        larger = math.isfinite(ratio) and ratio >= RULES["disturbed_larger"]
        parts.add(larger_label, larger if _complete(dis) else None,
                  f"{_f(dis.get('pos_osc'))} m vs {_f(nom.get('pos_osc'))} m ({_f(ratio)}x)")
        measured.append(f"larger under disturbance: position oscillation {_f(dis.get('pos_osc'))} m vs "
                        f"{_f(nom.get('pos_osc'))} m ({_f(ratio)}x; >= {RULES['disturbed_larger']}x counts)")
        if math.isfinite(ratio) and not larger:
            n_, d_ = _num(nom.get("pos_osc")), _num(dis.get("pos_osc"))
            reasons.append(f"the disturbance adds {_f(math.sqrt(d_ * d_ - n_ * n_))} m RMS (in quadrature) to the "
                           f"{_f(n_)} m position oscillation of the undisturbed run" if d_ > n_ else
                           f"the disturbed run's position oscillation ({_f(d_)} m) is not larger than the undisturbed "
                           f"run's ({_f(n_)} m)")
            reasons.append(cite("joint_rate", "the inner loop's z row, raised by the joint-rate rule, rejects the "
                                              "force disturbance"))
        ratios = {g: _num(dis.get(k)) / _num(nom.get(k)) if _num(nom.get(k)) > 0 else math.nan
                  for g, k in (("position", "rms_paper_position_error_m"), ("joints", "rms_paper_joint_error_rad"),
                               ("attitude", "rms_track_attitude_error_rad"))}
        most = max((v, g) for g, v in ratios.items() if math.isfinite(v))[1] if any(
            math.isfinite(v) for v in ratios.values()) else None
        d2 = _num(dis.get("joint_rms_2")) / _num(nom.get("joint_rms_2")) if _num(nom.get("joint_rms_2")) > 0 else math.nan
        parts.add(most_label, (most == "joints") if _complete(dis) and most else None,
                  ", ".join(f"{g} {_f(v)}x" for g, v in ratios.items()))
        measured.append("disturbed / nominal RMS: " + ", ".join(f"{g} {_f(v)}x" for g, v in ratios.items())
                        + f"; delta_2 alone {_f(d2)}x: the most disturbed output group is **{most}**")
        if most and most != "joints":
            reasons.append(f"the {most} errors grow more ({_f(ratios[most])}x) than the joint errors "
                           f"({_f(ratios['joints'])}x) under the disturbance; the joint rows of W are scaled by "
                           f"{_sw_note(dis)} in these runs")
            reasons.append(cite("sampling", "the scaling s_W of W's torque blocks, which weakens the robust term on "
                                            "the joints against the paper's printed W"))
    else:
        parts.add(larger_label, None)
        parts.add(most_label, None)


def _claim_fig5(sw: dict) -> dict:
    d = sw.get("sweep_fig4")
    dis = d.select(**{"disturbance.harmonic.scale": 1}) if d else None
    src = "sweep_fig4, scale 1"
    if dis is None and sw.get("sweep_cw"):
        dis, src = sw["sweep_cw"].select(**{"controller.c_w": 0.1}), "sweep_cw, c_w = 0.1"
    measured, reasons, parts = [_run_state(dis, f"disturbed run ({src})")], [], Parts()
    thrust_label = f"rotor inputs never exceed {RULES['thrust_max_N']:g} N"
    torque_label = f"joint torques below {RULES['torque_max_Nm']:g} N m (steady-state window)"
    if dis is None or dis.get("status") not in ("ok", "failed"):
        parts.add(thrust_label, None)
        parts.add(torque_label, None)
        return {"parts": parts, "measured": measured, "table": "", "reasons": reasons, "headline": _hl(dis, "")}
    tmax = _num(dis.get("max_rotor_thrust_N"))
    a = tmax <= RULES["thrust_max_N"] + 1e-9
    bound = _num(dis.get("thrust_bound_frac"))
    parts.add(thrust_label, a if _complete(dis) else (False if not a else None),
              f"max {_f(tmax)} N; a rotor at 0 or {RULES['thrust_max_N']:g} N {_f(100 * bound)} % of the time")
    measured.append(f"rotor thrust: max {_f(tmax)} N, min {_f(dis.get('min_rotor_thrust_N'))} N over the run; a rotor "
                    f"is at a bound (0 or {RULES['thrust_max_N']:g} N) {_f(100 * bound)} % of the time")
    ss, run_max = _num(dis.get("torque_max_ss")), _num(dis.get("max_joint_torque_Nm"))
    start = _num(dis.get("steady_state_start_s"))
    b_ss = ss < RULES["torque_max_Nm"]
    parts.add(torque_label, b_ss if _complete(dis) else (False if not b_ss else None),
              f"max {_f(ss)} N m for t >= {_f(start, 4)} s; {_f(run_max)} N m over the run")
    measured.append(f"joint torques: max |tau| {_f(ss)} N m in the steady-state window (99th percentile "
                    f"{_f(dis.get('torque_p99_ss'))}), {_f(run_max)} N m over the whole run")
    if not _complete(dis):
        reasons.append(_failure_reason(dis))
    if b_ss and run_max >= RULES["torque_max_Nm"]:
        reasons.append(f"the whole-run maximum {_f(run_max)} N m lies before the steady-state window (t < "
                       f"{_f(start, 4)} s: the window's maximum is {_f(ss)} N m); the part is judged on the window")
    elif not b_ss:
        reasons.append(f"joint torques reach {_f(ss)} N m >= {RULES['torque_max_Nm']:g} N m in steady state")
    if a and bound > 0.05:
        reasons.append(f"a rotor sits on a bound {_f(100 * bound)} % of the run: the thrust part holds because the "
                       "input is saturated")
    head = (f"max thrust {_f(tmax)} N (a rotor at a bound {_f(100 * bound)} % of the "
            f"time); max abs(tau) {_f(ss)} N m in steady state, {_f(run_max)} N m over the run"
            + ("" if _complete(dis) else f" ({dis.get('status')} at t = {_f(dis.get('sim_s'), 4)} s)"))
    return {"parts": parts, "measured": measured, "table": "", "reasons": reasons, "headline": head}


def _claim_fig6(sw: dict) -> dict:
    cw, cr = sw.get("sweep_cw"), sw.get("sweep_cr")
    measured, reasons = [], []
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
    parts = Parts()
    _fig6_cw0_peak(r0, parts, measured, reasons)
    _fig6_cw_doubling(cw, r1, r2, parts, measured, reasons)
    _fig6_cr(cr, c_rows, r1, r2, parts, measured, reasons)
    head = ("joint RMS for c_w 0 / 0.1 / 0.2: " + " / ".join(_hl(r, _f((r or {}).get("rms_paper_joint_error_rad")) + " rad")
                                                            for r in (r0, r1, r2))
            + "; position osc for C_R x 0.5 / 1 / 2: " + " / ".join(_hl(r, _f((r or {}).get("pos_osc")) + " m")
                                                                 for r in c_rows))
    return {"parts": parts, "measured": measured, "table": "\n\n".join(tables), "reasons": reasons,
            "headline": head}


def _fig6_cw0_peak(r0, parts: Parts, measured: list, reasons: list) -> None:
    """Fig 6 (a): with c_w = 0 the joint-error norm peaks above the rule (steady-state window)."""
    peak_label = f"c_w = 0: the joint-error norm peaks above {RULES['cw0_joint_peak_rad']} rad (steady-state window)"
    if r0 is None:
        parts.add(peak_label, None)
        measured.append(_run_state(r0, "c_w = 0"))
    else:
        pk = _num(r0.get("joint_max_ss"))
        a = pk > RULES["cw0_joint_peak_rad"]
        parts.add(peak_label, a if _complete(r0) else False,  # a diverging run "peaks" trivially: no agreement
                  f"{_f(pk)} rad for t >= {_f(r0.get('steady_state_start_s'), 4)} s")
        if _complete(r0) and not a:
            reasons.append(f"c_w = 0: the joint-error norm peaks at {_f(pk)} rad in steady state, below "
                           f"{RULES['cw0_joint_peak_rad']} rad; over the whole run it peaks at "
                           f"{_f(r0.get('joint_max_run'))} rad, which includes the initial error (x(0) against r(0))")
        elif not _complete(r0):
            reasons.append(f"c_w = 0: {_failure_reason(r0)}")
        measured.append(f"c_w = 0: joint-error norm peaks at {_f(pk)} rad in steady state "
                        f"({_f(r0.get('joint_max_run'))} rad over the run, from the initial error)"
                        + ("" if _complete(r0) else " (the run stopped early)"))


def _fig6_cw_doubling(cw, r1, r2, parts: Parts, measured: list, reasons: list) -> None:
    """Fig 6 (b): doubling c_w (0.1 -> 0.2) greatly reduces the joint errors."""
    dbl_label = f"doubling c_w (0.1 -> 0.2) greatly reduces the joint errors (joint RMS ratio <= {RULES['cw_double_reduction']})"
    if r1 is None or r2 is None:
        parts.add(dbl_label, None)
    else:
        j1, j2 = _num(r1.get("rms_paper_joint_error_rad")), _num(r2.get("rms_paper_joint_error_rad"))
        red = j2 / j1 if j1 > 0 else math.nan
        ok = _complete(r1) and _complete(r2)
        b = ok and math.isfinite(red) and red <= RULES["cw_double_reduction"]
        parts.add(dbl_label, b if ok else False, f"{_f(j1)} -> {_f(j2)} rad ({_f(red)}x)")
        measured.append(f"doubling c_w 0.1 -> 0.2: joint RMS {_f(j1)} -> {_f(j2)} rad ({_f(red)}x; <= "
                        f"{RULES['cw_double_reduction']} counts as a great reduction)")
        if not ok:
            for lab, r in (("c_w = 0.1", r1), ("c_w = 0.2", r2)):
                if not _complete(r):
                    reasons.append(f"{lab}: {_failure_reason(r)}")
        elif not b:
            sw_ = _num(r2.get("s_W"))
            reasons.append(f"doubling c_w changes the joint RMS by {_f(red)}x, not <= {RULES['cw_double_reduction']}x"
                           + (f"; W's torque blocks are scaled by s_W = {sw_:.3g} in these runs, so c_w = 0.2 weighs the "
                              f"joint rows like c_w = {0.2 * sw_:.3g} with the paper's printed W" if math.isfinite(sw_)
                              else ""))
            reasons.append(cite("sampling", "why W is scaled (the sampling-rate rule for c_w = 0.2)"))
            reasons.append(cite("cw_ensemble", "how much one run per c_w can say: the joint RMS of one c_w moves with "
                                               "the phase of the disturbance by more than a doubling of c_w changes it"))
            b_run = _num(c.get("sampling_bound")) if (c := cw.controller(r2)) else math.nan
            hg1, hg2 = _num(r1.get("hg_max")), _num(r2.get("hg_max"))
            if math.isfinite(hg2) and math.isfinite(b_run) and hg2 >= 0.95 * b_run:
                reasons.append(
                    f"at c_w = 0.2 the loop gain h c1 lambda_max(R_eps^-1 K^T K) reaches {_f(hg2)} (c_w = 0.1: "
                    f"{_f(hg1)}) against the sampling bound b = {_f(b_run)} of these runs; position / attitude RMS go "
                    f"from {_f(r1.get('rms_paper_position_error_m'))} / {_f(r1.get('rms_track_attitude_error_rad'))} to "
                    f"{_f(r2.get('rms_paper_position_error_m'))} / {_f(r2.get('rms_track_attitude_error_rad'))} (m / rad)")


def _fig6_cr(cr, c_rows: list, r1, r2, parts: Parts, measured: list, reasons: list) -> None:
    """Fig 6 (c): raising C_R reduces the position and the quaternion error oscillation, separately."""
    po_label, ao_label = ("raising C_R (x 0.5 -> 1 -> 2) reduces the position error oscillation (strictly)",
                          "raising C_R (x 0.5 -> 1 -> 2) reduces the quaternion error oscillation (strictly)")
    if not cr or any(r is None for r in c_rows):
        parts.add(po_label, None)
        parts.add(ao_label, None)
    else:
        ok = all(_complete(r) for r in c_rows)
        po = [_num(r.get("pos_osc")) for r in c_rows]
        ao = [_num(r.get("att_osc")) for r in c_rows]
        dec = lambda v: all(math.isfinite(x) for x in v) and v[0] > v[1] > v[2]  # noqa: E731
        parts.add(po_label, ok and dec(po), " / ".join(_f(x) for x in po) + " m")
        parts.add(ao_label, ok and dec(ao), " / ".join(_f(x) for x in ao) + " rad")
        measured.append(f"C_R x 0.5 / 1 / 2: position oscillation {' / '.join(_f(x) for x in po)} m, attitude "
                        f"(quaternion) oscillation {' / '.join(_f(x) for x in ao)} rad (must decrease)")
        if not ok:
            for sc, r in zip((0.5, 1, 2), c_rows):
                if not _complete(r):
                    reasons.append(f"C_R x {sc}: {_failure_reason(r)}")
        elif not (dec(po) and dec(ao)):
            reasons.append("the oscillation does not decrease monotonically with C_R: "
                           + " and ".join(([f"position ({' / '.join(_f(x) for x in po)} m)"] if not dec(po) else [])
                                          + ([f"attitude ({' / '.join(_f(x) for x in ao)} rad)"] if not dec(ao) else []))
                           + "; these runs do not establish why")
        if r1 is not None and r2 is not None and all(_ok(r) for r in c_rows) and _ok(r1) and _ok(r2):
            jc = _num(c_rows[2].get("rms_paper_joint_error_rad")) / _num(c_rows[1].get("rms_paper_joint_error_rad"))
            jw = _num(r2.get("rms_paper_joint_error_rad")) / _num(r1.get("rms_paper_joint_error_rad"))
            measured.append(f"(paper, informative) joint RMS ratio for doubling C_R: {_f(jc)}x, for doubling c_w: "
                            f"{_f(jw)}x (the paper: c_w targets the joints more than C_R)")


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
    measured, reasons, parts = [], [], Parts()
    for lab, r in (("nominal", nom), ("disturbed", dis)):
        measured.append(_run_state(r, lab))
        near_label = f"{lab}: the estimate oscillates near the true theta (each parameter's mean error <= {RULES['theta_near']} of its scale)"
        conv_label = (f"{lab}: the estimate does not converge (error RMS > {RULES['theta_converged']} or trend > "
                      f"{RULES['theta_trend']})")
        if r is None or r.get("status") not in ("ok", "failed"):
            parts.add(near_label, None)
            parts.add(conv_label, None)
            continue
        e, tr = _num(r.get("theta_err_rms_ss")), _num(r.get("theta_err_trend"))
        rel = {n: _num(r.get(f"{n}_relerr_mean_ss")) for n in THETA_NAMES}
        far = [n for n, v in rel.items() if not (math.isfinite(v) and v <= RULES["theta_near"])]
        near = not far
        converged = math.isfinite(e) and e <= RULES["theta_converged"] and (not math.isfinite(tr) or tr <= RULES["theta_trend"])
        parts.add(near_label, near if _complete(r) else False,
                  ", ".join(f"{n} {_f(v)}" for n, v in rel.items()))
        parts.add(conv_label, (not converged) if _complete(r) else None, f"error RMS {_f(e)}, trend {_f(tr)}")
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
                    )
                c_ad = cite("adaptation", "how the update, its projection and its leakage move the estimate under "
                                          "the disturbance (the leakage keeps it bounded at the price of a bias)")
                if c_ad not in reasons:
                    reasons.append(c_ad)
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
    measured, reasons, parts = [_run_state(r, "fully actuated")], [], Parts()
    label = "{}: the estimate error is small over the window (mean error <= %s of its scale)" % RULES["fa_small"]
    if r is None or r.get("status") not in ("ok", "failed"):
        for n in THETA_NAMES:
            parts.add(label.format(n), None)
        return {"parts": parts, "measured": measured, "table": "", "reasons": reasons, "headline": _hl(r, "")}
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
    for n in THETA_NAMES:
        parts.add(label.format(n), small[n] if _complete(r) else False, f"{_f(bias[n])} of its scale")
    return {"parts": parts, "measured": measured, "table": table, "reasons": reasons, "headline": head}


def evaluate_claims(sweeps: dict) -> dict:
    """claim id -> {figure, statement, quote, measured, table, verdict, reasons}."""
    out = {}
    for cid, fn in (("fig4", _claim_fig4), ("fig5", _claim_fig5), ("fig6", _claim_fig6), ("fig7", _claim_fig7),
                    ("fig8", _claim_fig8)):
        res = fn(sweeps)
        res["part_rows"] = list(res["parts"])
        res["parts"] = [p["ok"] for p in res["part_rows"]]
        res["verdict"] = _verdict(res["parts"])
        res["figure"], res["statement"] = CLAIMS[cid]
        res["quote"] = PAPER_QUOTES[cid]
        out[cid] = res
    return out
