"""A payload of 0 kg under the disturbance: the stabilizable model set (controller_service/model_set.py).

* The set's numbers from an independent evaluation: the joint block of M^-1 Phi_lambda by a plain
  inverse (rd2.constrained_inverse on numpy's inverse) and the ratio by numpy's eigenvalues.
* Along a disturbed flight with no payload, at every sample checked, the model the law used is at
  most 2 / (h g_joint) times heavier than the plant in the joint rows (the zero-order-hold limit).
* The 10 s flight ends without a failure and its position RMS over the second half is below the
  stress benchmark's 0.2 m (sweeps/stress.py). Its joint error is not asserted there: over 10 s it is
  dominated by the bursts at the set's boundary and moves with round-off (0.29-0.57 rad measured).
* Slow: over 30 s the joint RMS of the second half is below the stress benchmark's 0.5 rad with the
  set, and 1.5 times larger without it (the numbers: docs/controller.md, benchmarks/payload_zero.py).
* The setting of scenarios/paper_disturbed_composite.yaml (composite, the observer) with the set at a
  gain margin of 2 on the information path: along a disturbed 10 s flight with no payload, at every
  10th sample, the model keeps both sampled loops (the joint rows, h g, and the observer's, a_d)
  at half their zero-order-hold limit on the true plant (the arm itself), recomputed independently;
  no joint torque at the actuator limit at any sample; joint and position RMS over [5, 10] s
  bounded (without the set the 30 s flight of benchmarks/payload_zero.py is at 6.6 rad).
* The set with the information path runs on the step's output of either implementation: the
  compiled and the Python law fly the same 2 s (states within 1e-7).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller_service.aerial import AerialManipulatorLaw
from controller_service.aerial_layout import FLAG_PROJECTED, I_DELTA, U_TAU, Y2
from controller_service.model_set import joint_inverse_inertia, plant_to_model_ratio
from controller_service.rd2 import constrained_inverse
from cosim.closed_loop import harmonic_disturbance, run_closed_loop
from dynamics.modules import PlantParams
from interfaces.controller_params import ControllerParams

NO_PAYLOAD = dataclasses.replace(PlantParams(), payload_mass=0.0)


def _reference_L(M: np.ndarray, J: np.ndarray) -> np.ndarray:
    return constrained_inverse(np.linalg.inv(M), J)[0][np.ix_(I_DELTA, I_DELTA)]


def _reference_ratio(L_light: np.ndarray, L_model: np.ndarray) -> float:
    return float(np.max(np.real(np.linalg.eigvals(L_light @ np.linalg.inv(L_model)))))


def test_set_numbers_agree_with_an_independent_evaluation():
    law = AerialManipulatorLaw(ControllerParams())
    ws = law.workspace()
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = law.asm.initial_state()
        x[12:15] = rng.uniform(-1.5, 1.5, 3)               # joint angles
        M0, _, J, _, _, Mk, _ = ws.terms(x)
        J = J[:law.asm.nlam]
        th = rng.uniform(law.bounds[:, 0], law.bounds[:, 1])
        M = M0 + np.tensordot(th, Mk, axes=1)
        L, Lr = joint_inverse_inertia(M, J), _reference_L(M, J)
        assert np.max(np.abs(L - Lr)) < 1e-10 * np.max(np.abs(Lr))
        L0 = _reference_L(M0, J)
        assert abs(plant_to_model_ratio(L0, Lr) - _reference_ratio(L0, Lr)) < 1e-9 * _reference_ratio(L0, Lr)


def _fly(stabilizable: bool, duration: float = 10.0):
    params = ControllerParams(stabilizable_models=stabilizable)   # the option (default off)
    return params, run_closed_loop(params, duration, NO_PAYLOAD, disturbance=harmonic_disturbance)


def _joint_rms(tr, start_s: float) -> float:
    k = int(start_s / (tr.t[1] - tr.t[0]))
    return float(np.sqrt(np.mean(np.sum(tr.joint_error[k:] ** 2, axis=1))))


def test_no_payload_flies_with_the_model_kept_stabilizing():
    params, tr = _fly(True)
    assert tr.failed is None
    law = AerialManipulatorLaw(params, NO_PAYLOAD)
    ws = law.workspace()
    g = law.g2
    g_joint = g.c1 * float(np.max(np.diag(g.base_KRK)[Y2["delta"]]))
    worst = 0.0
    for k in range(0, len(tr.t), 10):
        # the estimate of sample k (telemetry: after the update and the set) at sample k's state
        M0, _, J, _, _, Mk, _ = ws.terms(tr.x[k])
        J = J[:law.asm.nlam]
        L_light = _reference_L(M0, J)                       # the plant without payload is the arm itself
        L_model = _reference_L(M0 + np.tensordot(tr.theta_hat[k], Mk, axes=1), J)
        worst = max(worst, law.h * g_joint * _reference_ratio(L_light, L_model))
    assert worst <= 2.0 + 1e-6, worst
    half = len(tr.t) // 2
    assert float(np.sqrt(np.mean(np.sum(tr.position_error[half:] ** 2, axis=1)))) < 0.2


@pytest.mark.slow
def test_without_the_set_the_no_payload_flight_is_worse():
    """The cause, for the record: the same 30 s flight with the box projection only."""
    _, on = _fly(True, 30.0)
    _, off = _fly(False, 30.0)
    assert on.failed is None and _joint_rms(on, 15.0) < 0.5, _joint_rms(on, 15.0)
    assert _joint_rms(off, 15.0) > 1.5 * _joint_rms(on, 15.0), (_joint_rms(off, 15.0), _joint_rms(on, 15.0))


OBSERVER_SET = ControllerParams(adaptation="composite", attitude_reference_acceleration="uav_model",
                                disturbance_observer="matched", stabilizable_models=True, stabilizable_gain_margin=2.0,
                                stabilizable_path="information")


def test_no_payload_with_the_observer_keeps_both_sampled_loops_at_half_their_limit():
    tr = run_closed_loop(OBSERVER_SET, 10.0, NO_PAYLOAD, disturbance=harmonic_disturbance)
    assert tr.failed is None
    law = AerialManipulatorLaw(OBSERVER_SET, NO_PAYLOAD)
    ws = law.workspace()
    g = law.g2
    loop = max(law.h * g.c1 * float(np.max(np.diag(g.base_KRK)[Y2["delta"]])),
               1.0 - np.exp(-OBSERVER_SET.disturbance_observer_rad_s * law.h))
    th_true = NO_PAYLOAD.theta_true()
    worst = 0.0
    for k in range(0, len(tr.t), 10):
        M0, _, J, _, _, Mk, _ = ws.terms(tr.x[k])
        J = J[:law.asm.nlam]
        L_plant = _reference_L(M0 + np.tensordot(th_true, Mk, axes=1), J)      # the true plant: the arm, theta_M = 2 kg
        L_model = _reference_L(M0 + np.tensordot(tr.theta_hat[k], Mk, axes=1), J)
        worst = max(worst, loop * _reference_ratio(L_plant, L_model))
    assert worst <= 1.0 + 1e-2, worst
    assert np.max(np.abs(tr.u[:, U_TAU])) < OBSERVER_SET.joint_torque_limit - 1e-6   # never at the actuator limit
    assert _joint_rms(tr, 5.0) < 0.1, _joint_rms(tr, 5.0)
    half = len(tr.t) // 2
    assert float(np.sqrt(np.mean(np.sum(tr.position_error[half:] ** 2, axis=1)))) < 0.02


def test_the_information_path_flies_the_same_with_both_implementations():
    import os
    traces = []
    for env in ("1", ""):
        os.environ["MRS_COSIM_PYTHON_LAW"] = env
        try:
            traces.append(run_closed_loop(OBSERVER_SET, 2.0, NO_PAYLOAD, disturbance=harmonic_disturbance))
        finally:
            os.environ.pop("MRS_COSIM_PYTHON_LAW", None)
    a, b = traces
    assert a.failed is None and b.failed is None
    assert np.any(a.flags & FLAG_PROJECTED), "the set was meant to act in these 2 s"
    assert np.max(np.abs(a.x - b.x)) < 1e-7
