"""The delay predictor (controller_service/predictor.py) and the joint torque limit of the law.

* With the exact model (the controller's nominal assembly at the true theta, a plant without the
  dissipation the model leaves out) the prediction over d periods is the delayed plant's state,
  checked against an independent integration (scipy's DOP853 on the true assembly's equations).
* In a closed loop with a d-period round trip (commands applied d periods late, the plant's
  command age reported as the link does), the law on the predicted state flies as the undelayed
  loop does, and every prediction matches the plant d periods later.
* The measured delay: command ages with loss (larger ages) give the transport delay (minimum).
* The joint torque clamp: limited torques, the flag, and frozen integrals while clamped.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controller_service.aerial import (FLAG_FROZEN, FLAG_TORQUE_LIMITED, AerialManipulatorLaw, ControllerParams,
                                       clamp_joint_torques)
from controller_service.predictor import DelayCompensatedLaw, PredictorState
from controller_service.reference import PaperReference
from dynamics import aerial_manipulator as am
from dynamics.modules import PlantParams

#: a plant whose only differences from the controller's model are the estimated elements
PLANT = PlantParams(damping_force=0.0, damping_torque=0.0, joint_friction=0.0)
EXACT = ControllerParams(adaptation="off", theta_hat0=tuple(PLANT.theta_true()))


def _commands(law: AerialManipulatorLaw, x: np.ndarray, n: int) -> list:
    """n commands of the law from x (a realistic input sequence)."""
    st, out = law.initial_state(), []
    for k in range(n):
        u, st, _ = law.step(k * law.h, x, st)
        out.append(u)
    return out


def test_prediction_equals_an_independent_integration_of_the_true_plant():
    law = AerialManipulatorLaw(EXACT, PLANT)
    pred = DelayCompensatedLaw(law)
    asm = am.true_assembly(PLANT)
    x0 = asm.initial_state()
    x0[asm.nq + 12:asm.nq + 15] = [1.0, -0.5, 0.8]    # joint rates
    x0[asm.nq:asm.nq + 3] = [0.3, -0.2, 0.1]           # UAV velocity (the base's follows the fixture)
    lam = asm.step(x0, asm.loads(), 1e-4, 1)            # settle onto the constraint manifold
    assert lam is not None
    d = 3
    cmds = _commands(law, x0, d)
    xp = pred.predict(x0, cmds, np.asarray(EXACT.theta_hat0))
    # independent: the true assembly's equations, adaptive DOP853, period by period (ZOH inputs)
    x = x0.copy()
    loads = asm.loads()
    for u in cmds:
        am.set_plant_loads(loads, asm, PLANT, u, np.zeros(9), dissipation=False)
        sol = solve_ivp(lambda t, y: asm.deriv(y, loads), (0.0, law.h), x, method="DOP853", rtol=1e-11, atol=1e-12)
        x = sol.y[:, -1]
    nq = asm.nq
    assert np.max(np.abs(xp[:2 * nq] - x[:2 * nq])) < 1e-7
    assert np.max(np.abs(np.abs(xp[2 * nq:]) - np.abs(x[2 * nq:]))) < 1e-7


def _delayed_loop(params, d: int, n: int, predictor: bool = True, disturbance=None, own_estimate: bool = False):
    """Closed loop with a round trip of d periods: the command of state k applied from period k+d,
    the state's command age = k - (step of the command applied over the previous period)."""
    law = AerialManipulatorLaw(params, PLANT)
    pred = DelayCompensatedLaw(law, own_estimate=own_estimate)
    ws = pred.workspace()
    asm = am.true_assembly(PLANT)
    loads = asm.loads()
    x, st, h = asm.initial_state(), (pred.initial_state() if predictor else law.initial_state()), params.h
    applied, cmd_step = np.r_[np.full(4, am.hover_thrust(PLANT)), np.zeros(3)], -1
    sent, preds, worst, xs = {}, {}, 0.0, []
    AGES.clear()
    for k in range(n):
        if k in preds:
            worst = max(worst, float(np.max(np.abs(preds.pop(k)[:30] - x[:30]))))
        age = k - cmd_step if cmd_step >= 0 else 0
        if predictor:
            u, st, _ = pred.step(k * h, x, st, k, age, ws)
            if st.delay_periods:
                preds[k + st.delay_periods] = ws.x.copy()    # the prediction, integrated in the workspace
        else:
            u, st, _ = law.step(k * h, x, st)
        sent[k] = u
        if k - d in sent:
            cmd_step, applied = k - d, sent.pop(k - d)
        xs.append(x.copy())
        AGES.append(age)
        w = disturbance(k * h) if disturbance else np.zeros(9)
        am.set_plant_loads(loads, asm, PLANT, applied, w, dissipation=False)
        assert asm.step(x, loads, 0.5e-3, int(round(h / 0.5e-3))) is not None, f"plant failed at step {k}"
    return np.array(xs), worst, st


#: the command ages of the last _delayed_loop (a replay of its states needs them)
AGES: list = []


def _joint_rms(params, xs: np.ndarray, start: int) -> float:
    ref = PaperReference(tuple(params.a_A), tuple(params.omega_c))
    e = [xs[k, 12:15] - ref.joints(k * params.h, 0)[0] for k in range(start, len(xs))]
    return float(np.sqrt(np.mean(np.sum(np.square(e), axis=1))))


def test_delayed_loop_with_the_exact_model_flies_as_the_undelayed_one():
    n, d = 800, 2                              # 4 s; errors over [3, 4] s, after the smooth start
    x_ref, _, _ = _delayed_loop(EXACT, 0, n)
    x_del, worst, st = _delayed_loop(EXACT, d, n)
    assert isinstance(st, PredictorState) and st.delay_periods == d
    assert worst < 1e-9                       # every prediction is the plant's state d periods later
    j_ref, j_del = _joint_rms(EXACT, x_ref, 600), _joint_rms(EXACT, x_del, 600)
    assert j_del < 1.1 * j_ref, (j_del, j_ref)


def test_prediction_model_identifies_the_plant_in_the_delayed_loop():
    """The default law (the paper's update, whose estimate does not learn) in a 2-period loop: the
    predictor's own least-squares estimate of its model converges to the plant's theta."""
    params = ControllerParams()
    _, _, st = _delayed_loop(params, 2, 1600, own_estimate=True)      # 8 s
    th, true = st.theta_p, PLANT.theta_true()
    assert np.all(np.abs(th - true) < np.array([0.01, 0.1, 0.05, 0.2]) * np.abs(true)), (th, true)


def _textbook_rls(pred: DelayCompensatedLaw, st: PredictorState, x, step: int, age: int):
    """The recursion of DelayCompensatedLaw.identify as Astrom & Wittenmark write it, on the rows
    y = N^T b, A = N^T Phi with N an SVD basis of null(J): K = P A^T (lambda I + A P A^T)^-1,
    theta+ = theta + K (y - A theta), P+ = (P - K A P) / lambda (the reference of the predictor's
    information form)."""
    law = pred.law
    th = st.theta_p if st.theta_p is not None else law.theta0.copy()
    P = st.P if st.P is not None else np.diag(np.square(law.bounds[:, 1] - law.bounds[:, 0]))
    xp, nq = st.x_prev, pred.nq
    u = np.array([v for s, v in st.sent if s == step - age][0], float)
    u[0:4] = am.saturate(u[0:4], pred.plant)[0]
    terms = am.nominal_assembly(pred.plant, projection=False).element_set(law.elements)
    M0, H0, J, _, _, Mk, Hk = terms(xp)
    a = (x[nq:2 * nq] - xp[nq:2 * nq]) / law.h
    b = am.input_jacobian_T(pred.asm, pred.plant, xp) @ u + H0 - M0 @ a
    Phi = np.stack([Mk[i] @ a - Hk[:, i] for i in range(Mk.shape[0])], axis=1)
    N = np.linalg.svd(J)[2][J.shape[0]:].T
    y, A = N.T @ b, N.T @ Phi
    lam = 1.0 - law.h / pred.excitation_period_s
    K = np.linalg.solve(lam * np.eye(len(y)) + A @ P @ A.T, A @ P).T
    th = th + K @ (y - A @ th)
    P = (P - K @ A @ P) / lam
    return np.clip(th, law.bounds[:, 0], law.bounds[:, 1]), 0.5 * (P + P.T)


def test_identification_information_form_equals_the_textbook_recursion():
    """Every identification step of a 2-period disturbed loop (3 s): the predictor's information
    form against the textbook recursion on N^T, from the same predictor state."""
    from cosim.closed_loop import harmonic_disturbance

    params = ControllerParams()
    xs, _, _ = _delayed_loop(params, 2, 600, disturbance=harmonic_disturbance, own_estimate=True)
    ages = list(AGES)
    law = AerialManipulatorLaw(params, PLANT)
    pred = DelayCompensatedLaw(law)
    ws = pred.workspace()
    st, checked, worst = pred.initial_state(), 0, 0.0
    for k, (x, age) in enumerate(zip(xs, ages)):
        if st.x_prev is not None and age > 0 and any(s == k - age for s, _ in st.sent):
            th1, P1 = pred.identify(st, x, k, age, ws)
            th2, P2 = _textbook_rls(pred, st, x, k, age)
            worst = max(worst, float(np.max(np.abs(th1 - th2) / (law.bounds[:, 1] - law.bounds[:, 0]))),
                        float(np.max(np.abs(P1 - P2)) / np.max(np.abs(P2))))
            checked += 1
        _, st, _ = pred.step(k * law.h, x, st, k, age, ws)
    assert checked > 500 and worst < 1e-9, (checked, worst)


def test_one_predictor_serves_interleaved_runs_with_their_workspaces():
    """Two delayed runs (undisturbed, disturbed) replayed through one predictor, interleaved sample
    by sample with a workspace each, give bit for bit what each gives alone."""
    from cosim.closed_loop import harmonic_disturbance

    params = ControllerParams()
    runs = []
    for dist in (None, harmonic_disturbance):
        xs, _, _ = _delayed_loop(params, 2, 300, disturbance=dist, own_estimate=True)
        runs.append((xs, list(AGES)))
    pred = DelayCompensatedLaw(AerialManipulatorLaw(params, PLANT))
    h = params.h

    def alone(xs, ages):
        ws, st, out = pred.workspace(), pred.initial_state(), []
        for k, (x, a) in enumerate(zip(xs, ages)):
            u, st, _ = pred.step(k * h, x, st, k, a, ws)
            out.append(u)
        return np.array(out)

    ref = [alone(*r) for r in runs]
    wss = [pred.workspace(), pred.workspace()]
    sts = [pred.initial_state(), pred.initial_state()]
    got = [[], []]
    for k in range(300):
        for i, (xs, ages) in enumerate(runs):
            u, sts[i], _ = pred.step(k * h, xs[k], sts[i], k, ages[k], wss[i])
            got[i].append(u)
    for i in range(2):
        assert np.array_equal(np.array(got[i]), ref[i])
    assert not np.array_equal(ref[0], ref[1])


def test_measured_delay_is_the_minimum_age_and_survives_loss():
    pred = DelayCompensatedLaw(AerialManipulatorLaw(ControllerParams(), PlantParams()), window=5)
    st = pred.initial_state()
    assert pred._delay(st, 0) == ((), 0)                 # unknown age: no sample, no prediction
    ages = (3, 3, 5, 3, 4)                               # round trip 2, two commands lost
    for a in ages:
        w, d = pred._delay(st, a)
        st = dataclasses.replace(st, ages=w)
    assert d == 2
    sent = ((7, "u7"), (9, "u9"))                        # state 8 got no command (lost)
    assert pred._in_force(sent, 11, 2) == ["u9", "u9"]   # periods 11, 12: commands of states <= 9, <= 10
    assert pred._in_force(sent, 10, 2) == ["u7", "u9"]
    assert pred._in_force(sent, 9, 2) == ["u7", "u7"]
    assert pred._in_force(sent, 8, 2) is None            # period 8 needs a command of state <= 6


def test_no_delay_gives_the_plain_law_bit_for_bit():
    params = ControllerParams()
    law = AerialManipulatorLaw(params, PlantParams())
    pred = DelayCompensatedLaw(law)
    x = am.true_assembly(PlantParams()).initial_state()
    s1, s2 = law.initial_state(), pred.initial_state()
    for k in range(20):
        u1, s1, _ = law.step(k * law.h, x, s1)
        u2, s2, _ = pred.step(k * law.h, x, s2, k, 1 if k else 0)
        assert np.array_equal(u1, u2)


def test_joint_torque_clamp_limits_flags_and_freezes_the_integrals():
    u, n = clamp_joint_torques(np.array([2.5, -3.0, 1.0]), 2.0)
    assert n == 2 and np.array_equal(u, [2.0, -2.0, 1.0])
    assert clamp_joint_torques(np.array([5.0, 0, 0]), None)[1] == 0
    # without the smooth start the first samples at rest ask for up to 0.6 N m
    for native in (False, True):
        params = ControllerParams(reference_blend_s=0.0, joint_torque_limit=0.3)
        law = AerialManipulatorLaw(params, PlantParams(), native=native)
        x = am.true_assembly(PlantParams()).initial_state()
        st = law.initial_state()
        seen = False
        for k in range(10):
            u, new, tel = law.step(k * law.h, x, st)
            assert np.all(np.abs(u[4:7]) <= 0.3 + 1e-12)
            if tel.flags & FLAG_TORQUE_LIMITED:
                seen = True
                assert tel.flags & FLAG_FROZEN
                assert np.array_equal(new.e_I2, st.e_I2) and np.array_equal(new.theta_hat, st.theta_hat)
            st = new
        assert seen, f"the limit was not reached (native={native})"


def test_invalid_options_are_refused():
    with pytest.raises(ValueError, match="joint_torque_limit"):
        AerialManipulatorLaw(ControllerParams(joint_torque_limit=0.0))
    with pytest.raises(ValueError, match="delay_compensation"):
        AerialManipulatorLaw(ControllerParams(delay_compensation="smith"))
