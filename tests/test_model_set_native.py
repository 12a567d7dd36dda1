"""The compiled stabilizable model set (controller_service/rd2_model_set.c) against the Python
reference (controller_service/model_set.py, StabilizableModels).

* At random configurations and estimates inside and outside the set (heavier models scaled toward the
  upper bounds), on both paths (the segment; the ridge path with random information, including a
  moving block without information, where it falls back to the segment): the same moved flag, the
  estimate within TOL_THETA, the same ``contains``; the moved estimates are inside the set and on
  its boundary to the bisection's resolution (the Python reference's ratio, a real property); the
  law's call (the terms read at the addresses of its compiled step's buffers) gives the same.
* Along a 1 s disturbed closed loop with no payload (composite, the observer, gain margin 2, the
  information path; the estimate is moved from the first tenths of a second on), both sets applied
  to the same step output at every sample give the same flag and estimate.
* The compiled set follows the law: used when the law is compiled, the Python one otherwise.
* A model whose mass matrix is not positive definite is refused by both (LinAlgError); terms of the
  wrong shape by the compiled one with a message naming them.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller_service import model_set_native
from controller_service.aerial import AerialManipulatorLaw
from controller_service.model_set import StabilizableModels, joint_inverse_inertia, plant_to_model_ratio
from cosim.closed_loop import harmonic_disturbance
from dynamics import aerial_manipulator as am
from dynamics.modules import PlantParams
from interfaces.contract import Q_SLICE, coordinate_slice, plant_inputs, state_slice
from interfaces.controller_params import ControllerParams

#: estimates (kg, kg m^2): the two implementations differ in the order of their floating-point sums
#: (LAPACK and BLAS against plain loops); a bisection decision flipped by round-off would show as a
#: difference of 2^-12 of the step, far above this
TOL_THETA = 1e-12
JOINTS, XI1 = coordinate_slice("delta"), state_slice("xi1")
NO_PAYLOAD = dataclasses.replace(PlantParams(), payload_mass=0.0)
SET = dict(adaptation="composite", attitude_reference_acceleration="uav_model", disturbance_observer="matched",
           stabilizable_models=True, stabilizable_gain_margin=2.0, stabilizable_path="information")


def _law(**over) -> AerialManipulatorLaw:
    law = AerialManipulatorLaw(ControllerParams(**dict(SET, **over)), NO_PAYLOAD)
    if not isinstance(law.model_set, model_set_native.NativeModelSet):
        pytest.skip("the compiled law is not available")
    return law


def _configuration(law, ws, rng):
    x = law.asm.initial_state()
    x[Q_SLICE][JOINTS] = rng.uniform(-1.5, 1.5, 3)        # joint angles
    xi = x[XI1]                                           # a tilted UAV: a random small rotation
    xi[:] = [1.0, *rng.normal(0.0, 0.2, 3)]
    xi /= np.linalg.norm(xi)
    M0, _, J, _, _, Mk, _ = ws.terms(x)
    return M0.copy(), Mk.copy(), J[:law.asm.nlam].copy()


def _estimate(law, rng) -> np.ndarray:
    """In the lowest tenth of the box (light models, mostly inside) or anywhere in it (mostly outside)."""
    lo, hi = law.bounds[:, 0], law.bounds[:, 1]
    u = rng.uniform(0.0, 1.0, len(lo))
    return lo + (hi - lo) * (0.1 * u if rng.uniform() < 0.5 else u)


def _information(rng, kind: str):
    if kind == "segment":
        return None
    A = rng.normal(size=(4, 4))
    Q = A @ A.T * 10.0 ** rng.uniform(-3, 3)
    if kind == "uninformed":                              # no information on the moving block: the segment
        Q = np.zeros((4, 4)); Q[0, 0] = 1.0
    return Q, rng.uniform(0.01, 2.0, 4), float(rng.choice([0.0, 1e-3]))


@pytest.mark.parametrize("kind", ["segment", "information", "uninformed"])
def test_project_and_contains_agree_at_random_states(kind):
    law = _law()
    nat, ref = law.model_set, law.model_set.reference
    assert isinstance(ref, StabilizableModels)
    ws = law.workspace()
    rng = np.random.default_rng({"segment": 1, "information": 2, "uninformed": 3}[kind])
    moved = kept = 0
    for _ in range(60):
        M0, Mk, J = _configuration(law, ws, rng)
        th = _estimate(law, rng)
        info = _information(rng, kind)
        tn, mn = nat.project(th, M0, Mk, J, info)
        tp, mp = ref.project(th, M0, Mk, J, info)
        ta, ma = nat.project_at(th, ws.native, info)        # the law's call: the terms at their buffers' addresses
        assert ma == mn and np.array_equal(ta, tn)
        assert mn == mp
        assert np.max(np.abs(tn - tp)) <= TOL_THETA
        assert nat.contains(th, M0, Mk, J) == ref.contains(th, M0, Mk, J) == (not mp)
        L = lambda t: joint_inverse_inertia(M0 + np.tensordot(t, Mk, axes=1), J)
        if mp:
            moved += 1
            kappa = plant_to_model_ratio(L(ref.light), L(tn))
            assert kappa <= ref.kappa_max                  # inside the set ...
            assert kappa > 0.5 * ref.kappa_max             # ... near its boundary (not thrown to theta_hat0)
        else:
            kept += 1
            assert np.array_equal(tn, th)
    assert moved >= 10 and kept >= 10                      # both branches exercised


def test_every_sample_of_a_no_payload_closed_loop_agrees():
    law = _law()
    nat, ref = law.model_set, law.model_set.reference
    calls = []

    class Both:
        """Both sets on the same step output; the loop flies the compiled one's result."""
        def project(self, theta, M0, Mk, J, info=None):
            a, b = nat.project(theta, M0, Mk, J, info), ref.project(theta, M0, Mk, J, info)
            calls.append((a[1], b[1], float(np.max(np.abs(a[0] - b[0])))))
            return a

    law.model_set = Both()
    asm = am.true_assembly(NO_PAYLOAD)
    loads, x, st, ws = asm.loads(), asm.initial_state(), law.initial_state(), law.workspace()
    h = law.h
    for k in range(int(round(1.0 / h))):
        u, st, _ = law.step(k * h, x, st, ws)
        act, dist = plant_inputs(law.p.variant, u, harmonic_disturbance(k * h))
        am.set_plant_loads(loads, asm, NO_PAYLOAD, act, dist)
        assert asm.step(x, loads, 0.5e-3, int(round(h / 0.5e-3))) is not None
    assert all(a == b for a, b, _ in calls)
    assert max(d for _, _, d in calls) <= TOL_THETA
    assert sum(a for a, _, _ in calls) >= 10               # the set acted along the flight


def test_the_compiled_set_follows_the_law(monkeypatch):
    law = _law()
    assert law.backend == "native"
    py = AerialManipulatorLaw(ControllerParams(**SET), NO_PAYLOAD, native=False)
    assert type(py.model_set) is StabilizableModels
    monkeypatch.setenv("MRS_COSIM_PYTHON_LAW", "1")
    assert type(AerialManipulatorLaw(ControllerParams(**SET), NO_PAYLOAD).model_set) is StabilizableModels
    assert AerialManipulatorLaw(ControllerParams(**dict(SET, stabilizable_models=False)), NO_PAYLOAD).model_set is None


def test_a_model_that_is_not_positive_definite_is_refused_by_both():
    law = _law()
    nat, ref = law.model_set, law.model_set.reference
    M0, Mk, J = _configuration(law, law.workspace(), np.random.default_rng(4))
    bad = -np.eye(len(M0))                                 # not a mass matrix
    for ms in (nat, ref):
        with pytest.raises(np.linalg.LinAlgError):
            ms.project(law.theta0, bad, Mk, J)
        with pytest.raises(np.linalg.LinAlgError):
            ms.contains(law.theta0, bad, Mk, J)
    with pytest.raises(ValueError, match="M0 has shape"):
        nat.project(law.theta0, M0[:3], Mk, J)
