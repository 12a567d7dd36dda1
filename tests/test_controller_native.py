"""The compiled RD2 law (controller_service/rd2_kernel.c) against the Python law it was ported from.

The Python law (aerial.py, rd2.py) is the reference: at every state of a disturbed closed loop both
must give the same command, controller state and telemetry to rounding. Rounding differs because
the operations are ordered differently (LAPACK vs the kernel's own Cholesky/LU, numpy's sums);
the attitude-reference acceleration is a second difference with step 1e-3 s of the attitude map,
which amplifies a 1e-16 rounding difference by ~1e6, so it gets its own, looser, bound.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller_service.aerial import FLAG_TORQUE_LIMITED, AerialManipulatorLaw, ControllerParams
from cosim.closed_loop import harmonic_disturbance, plant_inputs, run_closed_loop
from dynamics import aerial_manipulator as am
from dynamics.modules import PlantParams

BASE = ControllerParams()
CASES = {
    "default": BASE,
    "adaptive_pid": dataclasses.replace(BASE, law="adaptive_pid"),
    "pd": dataclasses.replace(BASE, law="pd"),
    "literal": dataclasses.replace(BASE, adaptation="literal"),
    "off": dataclasses.replace(BASE, adaptation="off"),
    "desired_pd_deadzone": dataclasses.replace(BASE, update_regressor="desired", update_error="pd", adaptation_deadzone=0.05),
    "no_leakage": dataclasses.replace(BASE, leakage_sigma=0.0, leakage_e=0.0),
    "cw02": dataclasses.replace(BASE, c_w=0.2),
    "cw02_outer_all_rows": dataclasses.replace(BASE, c_w=0.2, outer_robust_rows="all", joint_rate_kappa=None),
    "normalized": dataclasses.replace(BASE, adaptation_normalization=0.5),
    # a joint torque limit below the start transient's torques: the clamp and the frozen integrals
    "torque_limited": dataclasses.replace(BASE, joint_torque_limit=0.3, reference_blend_s=0.0),
    "fully_actuated_torque_limited": dataclasses.replace(BASE, variant="fully_actuated", rate_hz=2000.0, leakage_sigma=0.0,
                                                         leakage_e=0.0, joint_torque_limit=0.02),
    "fully_actuated": dataclasses.replace(BASE, variant="fully_actuated", rate_hz=2000.0, leakage_sigma=0.0, leakage_e=0.0),
    "fully_actuated_normalized": dataclasses.replace(BASE, variant="fully_actuated", rate_hz=2000.0, leakage_sigma=0.0,
                                                     leakage_e=0.0, adaptation_normalization=0.5),
    "composite": dataclasses.replace(BASE, adaptation="composite"),
    "composite_pd": dataclasses.replace(BASE, adaptation="composite", law="pd"),
    "composite_identify": dataclasses.replace(BASE, adaptation="composite", composite_damping="identify"),
    "fully_actuated_composite": dataclasses.replace(BASE, variant="fully_actuated", rate_hz=2000.0, adaptation="composite"),
    # the attitude reference's UAV acceleration (controller_service/aerial_acceleration.py, rd2_acceleration.c)
    "uav_model": dataclasses.replace(BASE, attitude_reference_acceleration="uav_model"),
    "composite_uav_model": dataclasses.replace(BASE, adaptation="composite", attitude_reference_acceleration="uav_model"),
    # the disturbance observer (controller_service/disturbance_observer.py, rd2_dob.c): D4 + D5 / D4 alone,
    # with composite's period rows, with the paper's update (its own rows), with the UAV model's acceleration
    "dob_on_composite": dataclasses.replace(BASE, adaptation="composite", disturbance_observer="on"),
    "dob_matched_composite_uav_model": dataclasses.replace(BASE, adaptation="composite", disturbance_observer="matched",
                                                           attitude_reference_acceleration="uav_model"),
    "dob_on": dataclasses.replace(BASE, disturbance_observer="on"),
    "dob_matched_uav_model": dataclasses.replace(BASE, disturbance_observer="matched",
                                                 attitude_reference_acceleration="uav_model"),
    "dob_matched_composite_identify": dataclasses.replace(BASE, adaptation="composite", composite_damping="identify",
                                                          disturbance_observer="matched"),
    "dob_literal": dataclasses.replace(BASE, adaptation="literal", disturbance_observer="matched"),
    "fully_actuated_dob_composite": dataclasses.replace(BASE, variant="fully_actuated", rate_hz=2000.0, adaptation="composite",
                                                        disturbance_observer="on"),
    "fully_actuated_dob": dataclasses.replace(BASE, variant="fully_actuated", rate_hz=2000.0, leakage_sigma=0.0,
                                              leakage_e=0.0, disturbance_observer="matched"),
}


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(1e-9, float(np.max(np.abs(a)))))


@pytest.mark.parametrize("name", list(CASES))
def test_native_law_equals_python_law_along_a_disturbed_run(name):
    params = CASES[name]
    py = AerialManipulatorLaw(params, native=False)
    nat = AerialManipulatorLaw(params, native=True)
    assert (py.backend, nat.backend) == ("python", "native")
    plant = PlantParams()
    asm = am.true_assembly(plant)
    loads = asm.loads()
    x, st, h = asm.initial_state(), py.initial_state(), params.h
    n = 400 if params.variant == "fully_actuated" else 200         # 0.2 s / 1 s, incl. the start transient
    nsub = max(1, int(round(h / 0.5e-3)))
    worst: dict[str, float] = {}
    flags_seen = set()
    for k in range(n):
        t = k * h
        up, sp, tp = py.step(t, x, st)
        un, sn, tn = nat.step(t, x, st)
        pairs = {"u": (up, un), "e_I1": (sp.e_I1, sn.e_I1), "e_I2": (sp.e_I2, sn.e_I2), "theta": (sp.theta_hat, sn.theta_hat),
                 "xi_ref": (tp.xi_ref, tn.xi_ref), "u_vf": (tp.u_vf, tn.u_vf), "hg": ([tp.hg], [tn.hg]),
                 "att": (tp.attitude_error, tn.attitude_error), "eps": ([tp.eps_norm], [tn.eps_norm]),
                 "wd_ref": (sp.wd_ref_prev, sn.wd_ref_prev),
                 "ref_origin": (sp.ref_origin, sn.ref_origin)}
        if sp.composite is not None:   # the composite filters, information and damping estimates
            for key in ("Yf", "yf", "Q", "b_hat", "r2", "b_bar"):
                pairs[key] = (np.atleast_1d(getattr(sp.composite, key)), np.atleast_1d(getattr(sn.composite, key)))
            # the stored rows (the start of the next period) with the scale of their mass-matrix part
            # (b0 itself is ~0 at hover: the weight balanced by the thrust)
            pairs["rows"] = (np.concatenate([sp.composite.rows.A0.ravel(), sp.composite.rows.b0]),
                             np.concatenate([sn.composite.rows.A0.ravel(), sn.composite.rows.b0]))
        if sp.dob is not None:   # the observer's estimate (D3) and its rows
            pairs["d_hat"] = (sp.dob.d_hat, sn.dob.d_hat)
            pairs["dob_rows"] = (np.concatenate([sp.dob.rows.A0.ravel(), sp.dob.rows.b0]),
                                 np.concatenate([sn.dob.rows.A0.ravel(), sn.dob.rows.b0]))
        for key, (a, b) in pairs.items():
            worst[key] = max(worst.get(key, 0.0), _rel(a, b))
        assert tp.flags == tn.flags, f"flags differ at step {k}: {tp.flags} vs {tn.flags}"
        flags_seen.add(tp.flags)
        st = sp
        act, dist = plant_inputs(params.variant, up, harmonic_disturbance(t))
        am.set_plant_loads(loads, asm, plant, act, dist)
        if asm.step(x, loads, min(h, 0.5e-3), nsub) is None:
            # the literal form of Eq 59 diverges within ~50 ms on this plant (spec 3.0 item 3)
            assert name == "literal" and k >= 5, f"plant failed at step {k}"
            break
    if params.joint_torque_limit is not None and params.joint_torque_limit < 1.0:
        assert any(f & FLAG_TORQUE_LIMITED for f in flags_seen), "the case was meant to reach the torque limit"
    wd = worst.pop("wd_ref")
    assert max(worst.values()) < 1e-9, worst
    assert wd < 1e-6, wd


@pytest.mark.parametrize("name", ["default", "dob_matched_composite_uav_model"])
def test_closed_loops_agree(name):
    """Two seconds of the disturbed paper scenario, Python law vs compiled law: the same flight (the
    defaults; the setting of scenarios/paper_disturbed_composite.yaml, with the disturbance observer)."""
    from cosim.closed_loop import harmonic_disturbance as w
    import os
    traces = []
    for env in ("1", ""):
        os.environ["MRS_COSIM_PYTHON_LAW"] = env
        try:
            traces.append(run_closed_loop(CASES[name], 2.0, disturbance=w))
        finally:
            os.environ.pop("MRS_COSIM_PYTHON_LAW", None)
    a, b = traces
    assert a.failed is None and b.failed is None
    assert np.max(np.abs(a.x - b.x)) < 1e-7
    assert np.max(np.abs(a.u - b.u)) < 1e-6


def test_backend_selection():
    filtered = dataclasses.replace(BASE, attitude_reference_derivative="filtered")
    assert AerialManipulatorLaw(filtered).backend == "python"          # not compiled: falls back
    with pytest.raises(ValueError, match="attitude_reference_derivative"):
        AerialManipulatorLaw(filtered, native=True)
    assert AerialManipulatorLaw(BASE).backend == "native"
    assert AerialManipulatorLaw(dataclasses.replace(BASE, update_regressor="measured")).backend == "python"


def test_native_law_reports_an_indefinite_model():
    """theta_hat outside the box can make the model's mass matrix indefinite: a LinAlgError, as in Python."""
    law = AerialManipulatorLaw(BASE, native=True)
    x = law.asm.initial_state()
    st = dataclasses.replace(law.initial_state(), theta_hat=np.array([-50.0, 0.0, 0.0, 0.0]))
    with pytest.raises(np.linalg.LinAlgError):
        law.step(0.0, x, st)
    with pytest.raises(np.linalg.LinAlgError):
        AerialManipulatorLaw(BASE, native=False).step(0.0, x, st)


def test_blend_is_c4_and_joins_the_reference():
    """The smooth start: derivatives consistent with finite differences of the value, at rest at
    t0 (value p0, derivatives 1-4 zero), equal to the reference from t0 + T on."""
    from controller_service.reference import PaperReference, blend, blend_weights
    ref, T, p0 = PaperReference(), 3.0, np.array([0.3, -0.2, 0.1])
    rb = lambda t: blend(ref.position(t, 4), p0, blend_weights(t, T))
    np.testing.assert_allclose(rb(0.0)[0], p0, atol=0)
    assert np.all(rb(0.0)[1:] == 0.0)
    np.testing.assert_array_equal(rb(T + 0.1), ref.position(T + 0.1, 4))
    d = 1e-5
    for t in (0.2, 1.1, 1.5, 2.7):
        for n in range(4):
            fd = (rb(t + d)[n] - rb(t - d)[n]) / (2 * d)
            np.testing.assert_allclose(fd, rb(t)[n + 1], rtol=1e-6, atol=1e-6 * (1 + abs(rb(t)[n + 1]).max()))
    # continuity of every derivative at both ends
    for n in range(5):
        np.testing.assert_allclose(rb(1e-9)[n], rb(0.0)[n], atol=1e-6)
        np.testing.assert_allclose(rb(T - 1e-9)[n], ref.position(T, 4)[n], atol=1e-5)
