"""The UAV acceleration of the attitude reference's derivatives (controller_service/aerial_acceleration.py).

``uav_model_acceleration`` is checked against the plant's own constrained forward dynamics (an
independent computation: the plant's compiled kernels with its multipliers): given the plant's
accelerations of the UAV's rotation and of the joints, the momentum rows must return the plant's
UAV acceleration, whatever the joint and rotor torques and the fixture's forces are. The Eq 70
form (thrust over the total mass) misses the arm's reaction: the test shows by how much.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller_service import aerial_acceleration as acc
from controller_service.aerial import AerialManipulatorLaw, ControllerParams
from dynamics import aerial_manipulator as am
from dynamics.modules import PlantParams
from interfaces.contract import velocity_slice
from test_controller_composite import _random_state  # random attitude, joints, constraint-consistent velocities


def test_uav_model_acceleration_is_the_plants_at_random_states():
    rng = np.random.default_rng(70)
    plant = PlantParams()
    asm = am.true_assembly(plant)
    loads = asm.loads()
    m_total = sum(b.inertia[0] for mod in asm.modules for b in mod.bodies)
    worst, com_err = 0.0, []
    for _ in range(8):
        x = _random_state(asm, lambda x: asm.terms(x)[2], rng)
        u = np.concatenate([rng.uniform(5, 35, 4), rng.uniform(-1, 1, 3)])
        am.set_plant_loads(loads, asm, plant, u, np.zeros(9), dissipation=False)
        qdd, lam = asm.accel(x, loads)
        assert np.max(np.abs(lam)) > 1.0          # the fixture carries real forces
        M, H, J, Jd, _ = asm.terms(x)
        force = acc.thrust_force(x, float(np.sum(u[:4])))
        a = acc.uav_model_acceleration(M, H, J, Jd, force, qdd[velocity_slice("omega1")], qdd[velocity_slice("delta_dot")])
        a_plant = qdd[velocity_slice("rho1_dot")]
        worst = max(worst, float(np.max(np.abs(a - a_plant)) / max(1.0, float(np.max(np.abs(a_plant))))))
        com_err.append(float(np.max(np.abs(force / m_total - np.array([0, 0, plant.gravity]) - a_plant))))
    assert worst < 1e-9
    # the centre-of-mass form (Eq 70 with the total mass) is off by the arm's reaction
    assert np.median(com_err) > 0.05


@pytest.mark.parametrize("mode", ["uav_model"])
def test_option_reaches_both_laws_and_bad_values_are_refused(mode):
    p = dataclasses.replace(ControllerParams(), attitude_reference_acceleration=mode)
    assert AerialManipulatorLaw(p, native=True).backend == "native"
    with pytest.raises(ValueError, match="attitude_reference_acceleration"):
        AerialManipulatorLaw(dataclasses.replace(p, attitude_reference_acceleration="imu"), native=False)
