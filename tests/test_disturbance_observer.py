"""The disturbance observer (controller_service/disturbance_observer.py, docs/controller.md).

Its estimate is checked against the disturbance the plant actually received, which the loop
(not the law) knows: on the true plant without dissipation and with the law's model exact
(theta_hat = theta_true), the lumped disturbance of the free rows (D1) is N^T W_d w, W_d the
plant's own disturbance Jacobian; after the filter's transient the estimate equals those rows
through the same Q-filter one period late (D3), to the trapezoid rule's error. The default path
(observer off) keeps the compiled law and carries no observer state.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller_service import composite as comp
from controller_service import disturbance_observer as dob
from controller_service.aerial import AerialManipulatorLaw, ControllerParams
from cosim.closed_loop import harmonic_disturbance, plant_inputs
from dynamics import aerial_manipulator as am
from dynamics.modules import PlantParams

THETA_TRUE = (2.0, -0.0625, 0.3125, 7.8125e-4)


def _fly(p: ControllerParams, plant: PlantParams, duration: float):
    """(t, true free rows N^T W_d w per sample (9), d_hat per sample (9)) of a closed-loop run."""
    law = AerialManipulatorLaw(p, plant)
    tru = am.true_assembly(plant)
    loads, x, st, ws = tru.loads(), tru.initial_state(), law.initial_state(), law.workspace()
    T, rows, est = [], [], []
    for k in range(int(round(duration / p.h))):
        t = k * p.h
        u, st, _ = law.step(t, x, st, ws)
        w = harmonic_disturbance(t)
        J = ws.terms(x)[2]
        N = comp.free_basis(np.array(J, copy=True))
        T.append(t)
        rows.append(N.T @ am.disturbance_jacobian_T(tru, x) @ w)   # N^T W_d w with the plant's W_d
        est.append(st.dob.d_hat.copy())
        act, dist = plant_inputs(p.variant, u, w)
        am.set_plant_loads(loads, tru, plant, act, dist)
        assert tru.step(x, loads, 0.5e-3, int(round(p.h / 0.5e-3))) is not None
    return np.array(T), np.array(rows), np.array(est)


def test_estimate_is_the_true_disturbance_rows_for_the_exact_model():
    """theta_hat = theta_true, adaptation off, a plant without dissipation: d_hat equals the Q-filtered
    rows N^T W_d w of the disturbance the plant received (held over the period, one period late), within 0.1 % of their RMS
    per group after the transient (t >= 0.5 s = 20 / lambda_d), and N^T W_d is the identity."""
    plant = PlantParams(damping_force=0.0, damping_torque=0.0, joint_friction=0.0)
    p = ControllerParams(adaptation="off", theta_hat0=THETA_TRUE, disturbance_observer="on")
    t, rows, est = _fly(p, plant, 1.5)
    a = 1.0 - np.exp(-p.disturbance_observer_rad_s * p.h)
    F = np.zeros_like(rows)
    for k in range(1, len(rows)):      # the estimate at sample k is of the period [t_k-1, t_k] (D2),
        F[k] = F[k - 1] + a * (rows[k - 1] - F[k - 1])   # over which the loop held w(t_k-1)
    sel = t >= 0.5
    for name, r in dob.ROWS.items():
        err = np.sqrt(np.mean((est[sel][:, r] - F[sel][:, r]) ** 2))
        scale = np.sqrt(np.mean(F[sel][:, r] ** 2))
        assert err <= 1e-3 * scale, (name, err, scale)
    w = np.array([harmonic_disturbance(s) for s in t])
    assert np.abs(rows - w).max() < 1e-12      # W_d acts on the free rows only: N^T W_d = I_9


def test_observer_off_by_default_keeps_the_compiled_law():
    """The default options: observer off, the compiled law, no observer state after a step; 'on' and
    'matched' run compiled too (controller_service/rd2_dob.c), both variants, and carry the estimate."""
    p = ControllerParams()
    assert p.disturbance_observer == "off"
    law = AerialManipulatorLaw(p)
    st = law.initial_state()
    _, st, _ = law.step(0.0, law.asm.initial_state(), st, law.workspace())
    assert st.dob is None
    if law.backend == "native":
        for mode in ("on", "matched"):
            for variant in ("underactuated", "fully_actuated"):
                on = AerialManipulatorLaw(dataclasses.replace(p, disturbance_observer=mode, variant=variant))
                assert on.backend == "native", (mode, variant)
                s = on.step(0.0, on.asm.initial_state(), on.initial_state(), on.workspace())[1]
                assert s.dob is not None and s.dob.rows is not None and np.all(s.dob.d_hat == 0.0)   # no period yet


@pytest.mark.parametrize("over, msg", [({"disturbance_observer": "yes"}, "controller.disturbance_observer"),
                                       ({"disturbance_observer_rad_s": 0.0}, "controller.disturbance_observer_rad_s")])
def test_bad_options_name_the_field(over, msg):
    with pytest.raises(ValueError, match=msg):
        AerialManipulatorLaw(dataclasses.replace(ControllerParams(), **over))


def test_xy_acceleration_without_estimate_is_the_inner_loops():
    """With d_F = 0 the horizontal acceleration of the tilted thrust is (rho_dd_z + g) f_xy / f_z; with
    an estimate, total force over mass: (T R e_z + d_F) / m with T from the z row."""
    f = np.array([1.0, -2.0, 40.0])
    m, g, az = 4.5, 9.81, 0.3
    assert np.allclose(dob.xy_acceleration(az, g, f, np.zeros(3), m), (az + g) * f[0:2] / f[2], rtol=0, atol=1e-15)
    d = np.array([0.7, -0.4, 1.1])
    T_ez = (m * (az + g) - d[2]) * f / f[2]          # the thrust vector along f that gives az
    assert np.allclose(dob.xy_acceleration(az, g, f, d, m), (T_ez[0:2] + d[0:2]) / m, rtol=1e-14)
    assert np.isclose((T_ez[2] + d[2]) / m - g, az)
