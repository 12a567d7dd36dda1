"""Composite adaptation (controller_service/composite.py, docs/controller.md).

The derivation is checked against the true plant, independent of the loop: the constraint-free
regressor reproduces the plant's generalized forces at random states, and its filtered, sampled
form stays exact to the trapezoid rule along a flown trajectory. Then the estimate converges, in
closed loop, for payloads drawn at random (never used to choose any value of the method).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller_service import _native
from controller_service import composite as comp
from controller_service.aerial import AerialManipulatorLaw, ControllerParams
from cosim.closed_loop import harmonic_disturbance, plant_inputs, run_closed_loop
from dynamics import aerial_manipulator as am
from dynamics.modules import PlantParams, theta_elements
from dynamics.quaternion import from_euler_zyx

COMPOSITE = ControllerParams(adaptation="composite")


def _random_state(asm, N_of, rng):
    """A state with random attitude, joints and constraint-consistent velocities."""
    x = asm.initial_state().copy()
    x[12:15] = rng.uniform(-1.5, 1.5, 3)
    q = from_euler_zyx(*rng.uniform(-0.5, 0.5, 3))
    x[30:34] = q
    x[34:38] = q
    x[0:3] = x[6:9] = rng.uniform(-2, 2, 3)
    J = N_of(x)
    x[15:30] = comp.free_basis(J) @ rng.normal(size=comp.N_FREE)
    return x


def test_prediction_error_is_zero_for_the_exact_model_at_random_states():
    """Y theta_true + C b = y (composite.exact_regressor, damping_columns) with the plant's own
    accelerations, its payload and extra mass as bodies (not the element sum), random inputs and
    random damping: the constraint forces are eliminated exactly by N^T."""
    rng = np.random.default_rng(13)
    for trial in range(8):
        plant = PlantParams(payload_mass=rng.uniform(0.1, 0.5), payload_offset=rng.uniform(0.0, 0.05),
                            theta_M=rng.uniform(1.0, 4.0), damping_force=rng.uniform(0, 0.3),
                            damping_torque=rng.uniform(0, 0.03), joint_friction=rng.uniform(0, 0.02))
        tru = am.true_assembly(plant)
        nom = am.nominal_assembly(plant, projection=False)
        terms = nom.element_set(theta_elements(plant))
        x = _random_state(tru, lambda x: terms(x)[2].copy(), rng)
        u = np.concatenate([rng.uniform(0, 30, 4), rng.normal(size=3)])
        loads = tru.loads()
        am.set_plant_loads(loads, tru, plant, u, np.zeros(9))
        qdd, lam = tru.accel(x, loads)
        assert np.abs(lam).max() > 1.0          # the constraint forces are not small
        M0, H0, J, Jd, r, Mk, Hk = [np.array(a, copy=True) for a in terms(x)]
        N = comp.free_basis(J)
        assert np.abs(J @ N).max() < 1e-12
        tau = am.input_jacobian_T(nom, plant, x) @ u
        Y, y = comp.exact_regressor(N, M0, H0, Mk, Hk, tau, qdd)
        b = np.array([plant.damping_force, plant.damping_torque, plant.joint_friction])
        pred = Y @ plant.theta_true() + comp.damping_columns(x[15:30]) @ b
        np.testing.assert_allclose(pred, y, rtol=0, atol=1e-11 * max(1.0, np.abs(y).max()))
        # and the full-coordinate residual is the constraint force, which N^T removes
        full = np.einsum("kij,j->ik", Mk, qdd) - Hk
        assert np.abs(full @ plant.theta_true() - (tau + H0 - M0 @ qdd)).max() > 1e-3


def test_filtered_sampled_prediction_is_exact_to_the_trapezoid_rule():
    """Along 3 s of the flown paper trajectory (exact model, adaptation off), F[[Y, C]] [theta; b]
    equals F[y] to 1e-3 of |F[y]|: the period means and the zero-order-hold command are right."""
    plant = PlantParams()
    th = plant.theta_true()
    p = dataclasses.replace(COMPOSITE, adaptation="off", theta_hat0=tuple(th))
    tr = run_closed_loop(p, 3.0, plant=plant)
    assert tr.failed is None
    law = AerialManipulatorLaw(COMPOSITE, plant)
    b = np.array([plant.damping_force, plant.damping_torque, plant.joint_friction])
    fs = comp.initial_filter(4)
    worst = 0.0
    terms = law.workspace().terms
    for k in range(len(tr.t)):
        x = tr.x[k]
        M0, H0, J, Jd, r, Mk, Hk = terms(x)
        JuT = am.input_jacobian_T(law.asm, plant, x)
        N = comp.free_basis(J)
        fs = comp.filter_step(fs, N, M0, H0, Mk, Hk, JuT, x[15:30], p.h, COMPOSITE.composite_filter_rad_s)
        act, _ = plant_inputs(p.variant, tr.u[k], np.zeros(9))
        fs = comp.with_command(fs, N, JuT, act)
        if tr.t[k] >= 1.0:
            e = fs.Yf @ np.concatenate([th, b]) - fs.yf
            worst = max(worst, float(np.abs(e).max() / np.abs(fs.yf).max()))
    assert worst < 1e-3, worst


def test_compiled_law_implements_composite():
    """The compiled law runs composite by default (agreement: tests/test_controller_native.py)."""
    law = AerialManipulatorLaw(COMPOSITE)
    assert _native.supported(law) == ""
    assert law.backend == "native"


def test_composite_options_are_checked():
    with pytest.raises(ValueError, match="composite_gain"):
        AerialManipulatorLaw(dataclasses.replace(COMPOSITE, composite_gain=500.0))
    with pytest.raises(ValueError, match="composite_filter_rad_s"):
        AerialManipulatorLaw(dataclasses.replace(COMPOSITE, composite_filter_rad_s=0.0))


def _payloads(n: int, seed: int):
    """Random payloads over the issue's range (mass 0.1-0.5 kg, offset 0-0.05 m) and theta_M in
    [1, 4] kg, a seeded draw the method was never tuned on."""
    rng = np.random.default_rng(seed)
    return [PlantParams(payload_mass=float(rng.uniform(0.1, 0.5)), payload_offset=float(rng.uniform(0.0, 0.05)),
                        theta_M=float(rng.uniform(1.0, 4.0))) for _ in range(n)]


def _window_errors(plant: PlantParams, duration: float, disturbance=None):
    tr = run_closed_loop(COMPOSITE, duration, plant=plant, disturbance=disturbance)
    assert tr.failed is None, tr.failed
    th = plant.theta_true()
    mean = tr.theta_hat[tr.t >= duration / 2].mean(0)
    return abs(mean[0] - th[0]) / th[0], abs(mean[2] - th[2]) / th[2]


@pytest.mark.parametrize("plant", _payloads(2, seed=20261218), ids=lambda p: f"m{p.payload_mass:.3f}")
def test_composite_estimate_converges_for_random_payloads(plant):
    """Undisturbed, 16 s (window t >= 8 s): theta_M within 10 %, theta_m2 within 20 %."""
    eM, em2 = _window_errors(plant, 16.0)
    assert eM <= 0.10 and em2 <= 0.20, (eM, em2)


@pytest.mark.slow
@pytest.mark.parametrize("plant", _payloads(6, seed=7), ids=lambda p: f"m{p.payload_mass:.3f}")
def test_composite_estimate_converges_for_random_payloads_60s(plant):
    """The acceptance horizon: 60 s, window t >= 30 s; undisturbed theta_M within 10 % and
    theta_m2 within 20 %, under the spec 2.5 disturbance theta_M within 20 % (no divergence)."""
    eM, em2 = _window_errors(plant, 60.0)
    assert eM <= 0.10 and em2 <= 0.20, (eM, em2)
    eM, _ = _window_errors(plant, 60.0, harmonic_disturbance)
    assert eM <= 0.20, eM


def _damping_run(params: ControllerParams, duration: float):
    """(trace, the last composite FilterState, the law) of an undisturbed in-process run."""
    import cosim.closed_loop as cl
    last = {}
    law = AerialManipulatorLaw(params)
    step = cl.bound_step(law)

    def recording(t, x, st):
        u, s, tel = step(t, x, st)
        last["fs"] = s.composite
        return u, s, tel
    orig = cl.bound_step
    cl.bound_step = lambda _law: recording
    try:
        tr = run_closed_loop(params, duration)
    finally:
        cl.bound_step = orig
    return tr, last["fs"], law


def test_damping_estimate_converges_to_the_plants_damping_and_the_law_uses_it():
    """Undisturbed, 30 s: the prediction's damping estimates reach the plant's viscous coefficients
    (PlantParams: translation, rotation, joints; the control model has none) within 15 %; the law
    compensates translation and joints within 20 % (b_law: the mean over the memory, barely shrunk)
    and never more than the plant has; that lowers the joint error against the identification-only
    form."""
    plant = PlantParams()
    truth = np.array([plant.damping_force, plant.damping_torque, plant.joint_friction])
    tr, fs, law = _damping_run(COMPOSITE, 30.0)
    assert tr.failed is None
    b_law = comp.damping_in_law(fs, law.comp)
    assert np.all(np.abs(fs.b_hat - truth) <= 0.15 * truth), fs.b_hat
    assert abs(b_law[0] - truth[0]) <= 0.2 * truth[0] and abs(b_law[2] - truth[2]) <= 0.2 * truth[2], b_law
    assert np.all(b_law <= 1.2 * truth), b_law
    tr_id, _, _ = _damping_run(dataclasses.replace(COMPOSITE, composite_damping="identify"), 30.0)
    rms = lambda t: float(np.sqrt(np.mean(t.joint_error[t.t >= 5.0] ** 2)))
    assert rms(tr) < 0.7 * rms(tr_id), (rms(tr), rms(tr_id))


def test_damping_in_law_projects_and_shrinks():
    """b_law >= 0; an estimate within its standard deviation of zero is not used; with no residual
    (r2 = 0) the estimate is used as it is."""
    law = AerialManipulatorLaw(COMPOSITE, native=False)
    c = law.comp
    n = 4 + comp.N_DAMP
    fs = dataclasses.replace(comp.initial_filter(4), Q=np.eye(n), r2=0.0, b_bar=np.array([1.0, 0.0, 0.005]))
    assert np.allclose(comp.damping_in_law(fs, c), [1.0, 0.0, 0.005])
    # var_b = r2 / n_eff * P_bb * D_damp^2 with P_bb = 1 / (1 + floor n): choose r2 so var = 4 b^2 on the joints
    P = 1.0 / (1.0 + c.floor * n)
    r2 = 4 * 0.005 ** 2 * c.n_eff / (P * c.D_damp[2] ** 2)
    b = comp.damping_in_law(dataclasses.replace(fs, r2=r2), c)
    # the translation group (scale 1 N s/m against 0.05 on the joints): 1.0 is 5 standard deviations from 0
    assert b[2] == 0.0 and b[1] == 0.0 and abs(b[0] - 0.96) < 1e-9, b
