"""The compiled delay predictor (controller_service/rd2_predictor.c) against the Python reference
(controller_service/predictor.py, backend="python").

* At random states, commands, estimates and covariances: the prediction, the identification step
  and the model error agree to round-off.
* Along a delayed closed loop (round trip 2 periods, the spec 2.5 disturbance, from the first
  sample: the delay estimate, the identification's start-up and the model error's first
  residuals): at every sample both predictors stepped from the same state give the same command,
  prediction, estimate, covariance and model error.
* Two independent closed loops, one per backend, fly the same trajectory to round-off.
* The compiled predictor is chosen when the law is compiled, as the law chooses its own.
"""
from __future__ import annotations

import numpy as np
import pytest

from controller_service.aerial import AerialManipulatorLaw, ControllerParams
from controller_service.predictor import DelayCompensatedLaw, PredictorState
from cosim.closed_loop import harmonic_disturbance
from dynamics import aerial_manipulator as am
from dynamics.modules import PlantParams

PLANT = PlantParams()
TOL_STATE = 1e-10      # predicted states, estimates, covariances, model errors (absolute)
TOL_U = 1e-8           # commands (N, N m): the law's gains scale a state's round-off by up to ~1e3


def _pair(params=None):
    law = AerialManipulatorLaw(params or ControllerParams(), PLANT)
    native, python = DelayCompensatedLaw(law), DelayCompensatedLaw(law, backend="python")
    if native.numerics != "native":
        pytest.skip("the compiled law is not available for these options")
    return native, python


def _settled_state(rng) -> np.ndarray:
    """A state on the constraint manifold with random velocities and attitude."""
    asm = am.true_assembly(PLANT)
    x = asm.initial_state()
    nq = asm.nq
    x[0:3] = rng.normal(0.0, 0.5, 3)
    x[12:15] = rng.normal(0.0, 0.5, 3)                     # joint angles
    x[nq:nq + 6] = rng.normal(0.0, 0.3, 6)                 # UAV velocity and rate
    x[nq + 12:nq + 15] = rng.normal(0.0, 0.8, 3)           # joint rates
    loads = asm.loads()
    am.set_plant_loads(loads, asm, PLANT, np.r_[np.full(4, am.hover_thrust(PLANT)), np.zeros(3)], np.zeros(9))
    assert asm.step(x, loads, 1e-3, 20) is not None        # onto the manifold (base follows the fixture)
    return x


def test_prediction_identification_and_model_error_agree_at_random_states():
    native, python = _pair()
    rng = np.random.default_rng(7)
    lo, hi = native.law.bounds[:, 0], native.law.bounds[:, 1]
    wn, wp = native.workspace(), python.workspace()
    for _ in range(20):
        x0 = _settled_state(rng)
        th = lo + rng.uniform(0.0, 1.0, lo.size) * (hi - lo)
        cmds = [np.r_[am.hover_thrust(PLANT) + rng.normal(0.0, 3.0, 4), rng.normal(0.0, 1.0, 3)] for _ in range(3)]
        q = rng.normal(0.0, 0.5, native.nq)
        a, b = native.predict(x0, cmds, th, q, wn), python.predict(x0, cmds, th, q, wp)
        assert a is not None and b is not None
        assert np.max(np.abs(a - b)) < TOL_STATE
        assert np.max(np.abs(a - x0)) > 1e-3                # the prediction moved
        x1 = b
        A = rng.normal(size=(lo.size, lo.size))
        P = A @ A.T + 0.1 * np.eye(lo.size)
        st = PredictorState(native.law.initial_state(), sent=((4, cmds[0]),), x_prev=x0, theta_p=th, P=P)
        (ta, Pa), (tb, Pb) = native.identify(st, x1, 5, 1, wn), python.identify(st, x1, 5, 1, wp)
        assert np.max(np.abs(ta - tb)) < TOL_STATE and np.max(np.abs(Pa - Pb)) < TOL_STATE * max(1.0, np.max(np.abs(Pb)))
        assert not np.allclose(ta, th)                      # the step did something
        qd_hat = x1[native.nq:2 * native.nq] + rng.normal(0.0, 0.1, native.nq)
        st = PredictorState(native.law.initial_state(), pending=((9, qd_hat, q),), theta_p=th)
        ma, mb = native.model_error(st, 9, x1, 2, True, wn), python.model_error(st, 9, x1, 2, True, wp)
        assert np.max(np.abs(ma - mb)) < TOL_STATE * max(1.0, np.max(np.abs(mb)))


def _loop(preds, n: int, d: int = 2):
    """A delayed closed loop driven by preds[0]; every predictor in ``preds`` is stepped from the
    same state, predictor state and workspace of its own: per sample [(u, new state)] of each."""
    h = ControllerParams().h
    asm = am.true_assembly(PLANT)
    loads = asm.loads()
    x = asm.initial_state()
    st = preds[0].initial_state()
    wss = [p.workspace() for p in preds]
    applied, cmd_step, sent, out = np.r_[np.full(4, am.hover_thrust(PLANT)), np.zeros(3)], -1, {}, []
    for k in range(n):
        age = k - cmd_step if cmd_step >= 0 else 0
        res = [p.step(k * h, x, st, k, age, w)[:2] for p, w in zip(preds, wss)]
        out.append(res)
        u, st = res[0]
        sent[k] = u
        if k - d in sent:
            cmd_step, applied = k - d, sent.pop(k - d)
        am.set_plant_loads(loads, asm, PLANT, applied, harmonic_disturbance(k * h))
        assert asm.step(x, loads, 0.5e-3, int(round(h / 0.5e-3))) is not None
    return out


def test_every_sample_of_a_delayed_closed_loop_agrees():
    native, python = _pair()
    steps = _loop([native, python], 600)                    # 3 s from the first sample
    worst = dict(u=0.0, x=0.0, theta=0.0, P=0.0, Q=0.0)
    predicted = 0
    for (un, sn), (up, sp) in steps:
        worst["u"] = max(worst["u"], float(np.max(np.abs(un - up))))
        assert sn.delay_periods == sp.delay_periods
        if sn.theta_p is not None:
            worst["theta"] = max(worst["theta"], float(np.max(np.abs(sn.theta_p - sp.theta_p))))
            worst["P"] = max(worst["P"], float(np.max(np.abs(sn.P - sp.P))))
        if sn.q_model_error is not None:
            worst["Q"] = max(worst["Q"], float(np.max(np.abs(sn.q_model_error - sp.q_model_error))))
        if sn.pending:
            assert sn.pending[-1][0] == sp.pending[-1][0]
            worst["x"] = max(worst["x"], float(np.max(np.abs(sn.pending[-1][1] - sp.pending[-1][1]))))
            predicted += 1
    assert predicted > 500 and steps[-1][0][1].delay_periods == 2
    assert steps[-1][0][1].q_model_error is not None       # the model error ran
    assert worst["u"] < TOL_U, worst
    assert max(worst["x"], worst["theta"], worst["P"], worst["Q"]) < TOL_STATE, worst


def test_closed_loops_of_both_backends_fly_the_same_trajectory():
    native, python = _pair()
    a = _loop([native], 400)
    b = _loop([python], 400)
    ua = np.array([s[0][0] for s in a])
    ub = np.array([s[0][0] for s in b])
    assert np.max(np.abs(ua - ub)) < TOL_U
    assert np.max(np.abs(a[-1][0][1].theta_p - b[-1][0][1].theta_p)) < TOL_STATE


def test_the_compiled_predictor_follows_the_law():
    law = AerialManipulatorLaw(ControllerParams(), PLANT)
    assert DelayCompensatedLaw(law).numerics == ("native" if law.backend == "native" else "python")
    assert DelayCompensatedLaw(law, backend="python").numerics == "python"
    py_law = AerialManipulatorLaw(ControllerParams(), PLANT, native=False)
    assert py_law.backend == "python" and DelayCompensatedLaw(py_law).numerics == "python"
    with pytest.raises(ValueError, match="backend"):
        DelayCompensatedLaw(law, backend="fortran")
