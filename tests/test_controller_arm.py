"""RD2 on the fixed-base arm (paper F1; issue 3, acceptance 2): the generic law on a second assembly.

* structure: the arm module on a floating base held by a WorldFixture (nq = 9, 6 constraint rows),
  the law of rd2.py unchanged, the regressor exact;
* (a) exact model, theta known, no disturbance: regulation to a set point decays exponentially at
  the slowest rate of the sampled error system, and is below 1e-4 rad within 60 s; under a moving
  reference the sampled law leaves an O(h) floor (measured, not hidden);
* (b) theta unknown (theta_hat(0) = 0), projected adaptation, periodic reference: the estimate
  converges to the payload's [-0.0625, 0.3125, 7.8125e-4] (long version: ``-m slow``).

Derivations and measured numbers: docs/controller_arm.md.
"""
import inspect

import numpy as np
import pytest

from controller_service import arm as A
from controller_service import rd2
from controller_service.arm import (ArmLaw, ArmParams, arm_initial_state,
                                    fixed_arm_assembly, gravity_stiffness, predicted_decay_rate,
                                    set_point_Rinv, zoh_error_matrix)
from cosim.arm_loop import arm_theta_true, run_arm_closed_loop
from dynamics.modules import PlantParams

P = PlantParams()
TH = arm_theta_true(P)
SET_POINT = (0.3, 0.4, -0.5)


def _random_state(rng):
    return arm_initial_state(rng.uniform(-1.5, 1.5, 3), rng.normal(size=3))


# ----------------------------------------------------------------------------- (c) structure
def test_true_payload_parameters():
    np.testing.assert_allclose(TH, [-0.0625, 0.3125, 7.8125e-4], rtol=1e-12)


def test_arm_is_a_constrained_fully_actuated_assembly():
    law = ArmLaw(ArmParams(), P)
    asm = law.asm
    assert (asm.nq, asm.nlam, asm.nxi) == (9, 6, 4)
    m = law.model(_random_state(np.random.default_rng(0)), TH)
    assert m.J_lam.shape == (6, 9) and m.Si.shape == (0, 9) and m.W.shape == (9, 3)
    C = np.vstack([m.Jh, m.Si, m.J_lam])         # the square system of Eq 25
    assert C.shape == (9, 9) and np.linalg.matrix_rank(C) == 9
    np.testing.assert_array_equal(m.W[6:9], 0.05 * np.eye(3))
    np.testing.assert_array_equal(m.W[0:6], 0.0)


def test_regressor_is_exact_for_the_payload():
    """M_true = M0 + sum theta_k M_k, H_true = H0 + sum theta_k H_k at random states (spec 2.4)."""
    law = ArmLaw(ArmParams(), P)
    true = fixed_arm_assembly(P, payload=True, projection=False)
    rng, ws = np.random.default_rng(1), law.workspace()
    for _ in range(5):
        x = _random_state(rng)
        M0, H0, _, _, _, Mk, Hk = ws.terms(x)
        Mt, Ht, _, _, _ = true.terms(x)
        np.testing.assert_allclose(M0 + np.tensordot(TH, Mk, axes=1), Mt, atol=1e-13)
        np.testing.assert_allclose(H0 + Hk @ TH, Ht, atol=1e-12)


def test_projection_box_keeps_the_model_mass_matrix_positive_definite():
    law = ArmLaw(ArmParams(), P)
    b = np.asarray(law.p.theta_bounds)
    rng = np.random.default_rng(2)
    corners = np.array(np.meshgrid(*b)).reshape(3, -1).T
    worst, ws = np.inf, law.workspace()
    for _ in range(20):
        M0, _, _, _, _, Mk, _ = ws.terms(_random_state(rng))
        for c in corners:
            worst = min(worst, np.linalg.eigvalsh(M0 + np.tensordot(c, Mk, axes=1))[0])
    assert worst > 0


def test_generic_law_linearises_the_arm_outputs(monkeypatch):
    """The law of rd2.py, called once per sample, unchanged: with the plant equal to the model
    (payload known), the torques give exactly J_h q_ddot = r_ddot + psi_2 (Eq 8, 9b, 60) and keep
    the base on its constraint (its accelerations vanish)."""
    calls = []
    orig = rd2.loop_law

    def spy(*args, **kw):
        r = orig(*args, **kw)
        calls.append((args, r))
        return r

    monkeypatch.setattr(A, "loop_law", spy)
    law = ArmLaw(ArmParams(theta_hat0=tuple(TH), adaptation="off"), P)
    true = fixed_arm_assembly(P, payload=True)
    loads = true.loads()
    rng = np.random.default_rng(3)
    for _ in range(5):
        calls.clear()
        x = _random_state(rng)
        t = rng.uniform(0, 10)
        u, _, _ = law.step(t, x, law.initial_state())
        assert len(calls) == 1
        args, r = calls[0]
        np.testing.assert_array_equal(u, r.u)
        loads.clear(); loads.damping[:] = 0.0; loads.gen_force[6:9] = u
        qdd, _ = true.accel(x, loads)
        np.testing.assert_allclose(qdd[6:9], args[2].r_ddot + r.psi_2, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(qdd[0:6], 0.0, atol=1e-9)


def test_rd2_has_no_arm_specific_algebra():
    src = inspect.getsource(rd2).lower()
    for word in ("arm", "joint", "link", "payload", "delta", "uav", "rotor"):
        assert word not in src.replace("harm", ""), word


# ----------------------------------------------------------------------------- (a) exact model
def _regulation(c_w, rate=200.0, duration=60.0):
    params = ArmParams(rate_hz=rate, c_w=c_w, reference="regulation", set_point=SET_POINT,
                       theta_hat0=tuple(TH), adaptation="off")
    law = ArmLaw(params, P)
    tr = run_arm_closed_loop(params, duration, P, law=law, x0=arm_initial_state((0.0, 0.0, 0.0)))
    return law, tr


@pytest.fixture(scope="module", params=[0.0, 0.1], ids=["c_w=0", "c_w=0.1"])
def regulation(request):
    return _regulation(request.param)


def test_regulation_decays_at_the_rate_the_gains_predict(regulation):
    """The slowest root of the error system (e_D_dot = psi_PID = -c1 R^-1 K^T K eps with R^-1 of
    Eq 57 at the set point, G included for c_w > 0), continuous and sampled, against the slope of
    log ||e_P|| fitted over t in [20, 55] s. Tolerance 3 %: the zero-order hold moves the gravity-
    loaded joints' slow roots by O(h) (to -0.1735 .. -0.180 1/s at 200 Hz, test below)."""
    law, tr = regulation
    assert tr.failed is None
    Rinv = set_point_Rinv(law, SET_POINT, TH)
    pred_c = predicted_decay_rate(law.g, None, Rinv)
    pred_s = predicted_decay_rate(law.g, law.h, Rinv)
    assert pred_c == pytest.approx(-0.1727, abs=2e-4)        # Table 2's k, K, C_R (docs)
    assert pred_s == pytest.approx(pred_c, rel=1e-3)
    n = np.linalg.norm(tr.joint_error, axis=1)
    sel = (tr.t >= 20) & (tr.t <= 55)
    slope = np.polyfit(tr.t[sel], np.log(n[sel]), 1)[0]
    assert slope == pytest.approx(pred_s, rel=0.03)
    # straight line: the decay is exponential over three decades
    resid = np.log(n[sel]) - np.polyval(np.polyfit(tr.t[sel], np.log(n[sel]), 1), tr.t[sel])
    assert np.max(np.abs(resid)) < 0.05


def test_regulation_error_below_1e4_within_60s(regulation):
    law, tr = regulation
    n = np.linalg.norm(tr.joint_error, axis=1)
    assert n[0] > 0.5                                  # a real initial error (0.707 rad)
    assert n[-1] < 1e-4
    t_in = tr.t[np.argmax(n < 1e-4)]
    assert np.all(n[tr.t >= t_in] < 1e-4) and t_in < 60.0


def test_zoh_error_map_predicts_the_measured_decay(regulation):
    """The sampled law's error system with the plant's first-order response inside the hold
    (zoh_error_matrix, D from the true plant), iterated from the measured e(20 s), predicts the
    measured ||e_P|| over [20, 55] s within 1 % (the gain-only map ignores D)."""
    law, tr = regulation
    u, _, _ = law.step(0.0, arm_initial_state(SET_POINT), law.initial_state())
    D = gravity_stiffness(fixed_arm_assembly(P, payload=True), SET_POINT, u)
    Az = zoh_error_matrix(law.g, law.h, D, set_point_Rinv(law, SET_POINT, TH))
    k0 = int(np.argmax(tr.t >= 20.0))
    k1 = int(np.argmax(tr.t >= 55.0))
    e = np.concatenate([tr.e_I[k0], tr.joint_error[k0], tr.joint_rate_error[k0]])
    pred = np.zeros(k1 - k0)
    for j in range(k1 - k0):
        pred[j] = np.linalg.norm(e[3:6])
        e = Az @ e
    meas = np.linalg.norm(tr.joint_error[k0:k1], axis=1)
    assert np.max(np.abs(np.log(pred / meas))) < 0.01
    # its slow eigenvalues bracket the fitted slope
    z = np.sort(np.log(np.abs(np.linalg.eigvals(Az))) / law.h)[-3:]
    slope = np.polyfit(tr.t[k0:k1], np.log(meas), 1)[0]
    assert z[0] - 1e-3 <= slope <= z[-1] + 1e-3


def test_tracking_floor_is_the_zero_order_hold():
    """Exact model, periodic reference, started on the reference: the error does not vanish but
    sits at an O(h) floor (the torque is held while gravity and the reference move): halving h
    halves it. (Why the 1e-4 criterion is checked on a regulation reference.)"""
    rms = {}
    for rate in (200.0, 400.0):
        params = ArmParams(rate_hz=rate, c_w=0.0, theta_hat0=tuple(TH), adaptation="off")
        law = ArmLaw(params, P)
        r = law.reference(0.0)
        tr = run_arm_closed_loop(params, 8.0, P, law=law, x0=arm_initial_state(r[0], r[1]))
        assert tr.failed is None
        n = np.linalg.norm(tr.joint_error, axis=1)
        rms[rate] = np.sqrt(np.mean(n[tr.t >= 3.0] ** 2))
    assert 1e-3 < rms[200.0] < 2e-2
    assert rms[200.0] / rms[400.0] == pytest.approx(2.0, rel=0.1)


# ----------------------------------------------------------------------------- (b) adaptation
def _adaptive(rate, duration):
    params = ArmParams(rate_hz=rate)                       # theta_hat(0) = 0, projection, c_w = 0.1
    assert params.theta_hat0 == (0.0, 0.0, 0.0) and params.adaptation == "projection"
    return run_arm_closed_loop(params, duration, P, record_every=max(1, int(rate // 100)))


def _rel_err(tr, t0, t1):
    sel = (tr.t >= t0) & (tr.t <= t1)
    return np.max(np.abs(tr.theta_hat[sel] - TH) / np.abs(TH), axis=0)


def test_adaptation_estimate_converges_short():
    """400 Hz, 60 s: the estimate error shrinks from 100 % and more (theta_m1 and theta_i first
    run to their bounds) to a few percent (measured over [55, 60] s: 2.2 %, 0.7 %, 3.5 %; at
    200 Hz the O(h) tracking floor leaves 5.5 %, 1.6 %, 9.5 %); inside the projection box."""
    tr = _adaptive(400.0, 60.0)
    assert tr.failed is None
    b = np.asarray(ArmParams().theta_bounds)
    assert np.all(tr.theta_hat >= b[:, 0]) and np.all(tr.theta_hat <= b[:, 1])
    early = _rel_err(tr, 0.0, 10.0)
    late = _rel_err(tr, 55.0, 60.0)
    assert np.all(early > 0.15)
    np.testing.assert_array_less(late, [0.05, 0.02, 0.10])
    assert np.linalg.norm(tr.joint_error[-1]) < 0.02


@pytest.mark.slow
def test_adaptation_estimate_converges_long():
    """1000 Hz, 120 s: every component within 1 % of the payload's value over t in [90, 120] s
    (measured max 0.55 %; mean over [120, 240] s of a 240 s run: 0.12 %, 0.03 %, 0.12 %)."""
    tr = _adaptive(1000.0, 120.0)
    assert tr.failed is None
    np.testing.assert_array_less(_rel_err(tr, 90.0, 120.0), [0.01, 0.01, 0.01])
