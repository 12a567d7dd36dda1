"""The geometric baseline (controller_service/laws/geometric.py): its maps against independent
computations, and the closed loop on the undisturbed paper plant (in-process)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from interfaces.controller_params import ControllerParams
from controller_service.laws import make_law
from controller_service.laws.geometric import attitude_errors, desired_attitude, desired_rates
from cosim.closed_loop import run_closed_loop
from dynamics.modules import PlantParams, uav_module
from interfaces.contract import X0_DEFAULT, STATE_INDEX


def test_attitude_error_is_sin_angle_times_axis():
    """e_R = vee(Rd^T R - R^T Rd)/2 equals sin(angle) * axis of Rd^T R (scipy's rotation vector)."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        Rd = Rotation.random(random_state=rng)
        rel = Rotation.from_rotvec(rng.uniform(-1, 1, 3) * rng.uniform(0.01, 3.0))
        R = Rd * rel
        W, Wd = rng.normal(size=3), rng.normal(size=3)
        e_R, e_W = attitude_errors(R.as_matrix(), Rd.as_matrix(), W, Wd)
        rv = rel.as_rotvec()
        ang = np.linalg.norm(rv)
        np.testing.assert_allclose(e_R, math.sin(ang) * rv / ang, atol=1e-12)
        # e_W: the body rate minus the desired rate expressed in the body frame
        np.testing.assert_allclose(e_W, W - rel.inv().apply(Wd), atol=1e-12)


def test_desired_attitude_axes():
    rng = np.random.default_rng(4)
    for _ in range(20):
        F = rng.normal(size=3) + np.array([0, 0, 4.0])
        yaw = rng.uniform(-3, 3)
        Rd = desired_attitude(F, yaw)
        np.testing.assert_allclose(Rd.T @ Rd, np.eye(3), atol=1e-12)
        assert np.linalg.det(Rd) == pytest.approx(1.0)
        np.testing.assert_allclose(Rd[:, 2], F / np.linalg.norm(F), atol=1e-12)
        # the heading lies in the plane of b1d and b3d, on the b1d side
        b1c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        assert abs(Rd[:, 1] @ b1c) < 1e-12 and Rd[:, 0] @ b1c > 0


def test_desired_rates_of_a_yaw_ramp_under_a_tilted_constant_force():
    """Constant force, yaw(t) = 0.3 + 0.5 t: R_d turns about b3d only; Omega_d and its rate equal fine
    differences of desired_attitude itself."""
    F = np.array([1.0, -2.0, 30.0])
    Rd, W, Wdot = desired_rates(F, np.zeros(3), np.zeros(3), np.array([0.3, 0.5, 0.0]))
    # the heading projection does not rotate exactly about b3: compare with a fine difference of the map
    def rate(t, d=1e-5):     # vee(R_d^T dR_d/dt) by a fine central difference of the map itself
        Rp, Rm, R0 = (desired_attitude(F, 0.3 + 0.5 * s) for s in (t + d, t - d, t))
        S = R0.T @ (Rp - Rm) / (2 * d)
        return np.array([S[2, 1], S[0, 2], S[1, 0]])
    np.testing.assert_allclose(W, rate(0.0), atol=1e-6)
    assert abs(W[0]) < 1e-9 and abs(W[1]) < 1e-9     # a rotation about the body z axis only
    np.testing.assert_allclose(Wdot, (rate(1e-3) - rate(-1e-3)) / 2e-3, atol=1e-5)


def test_mixer_inverts_the_rotor_map():
    law = make_law(ControllerParams(law="geometric"), PlantParams())
    B = uav_module(PlantParams()).rotor_wrench_map()
    fM = np.array([60.0, 0.3, -0.2, 0.05])
    u = law.mixer_inv @ fM
    np.testing.assert_allclose(B @ u, [*fM[1:], 0, 0, fM[0]], atol=1e-12)


def test_arm_gravity_compensation_matches_the_pendulum_formula():
    """At rest on the reference, tau = the gravity torques of the nominal arm (no payload):
    joint 2: g [(m2 l3/2 + m3 l3) sin d2 + m3 l4/2 sin(d2 + d3)], joint 3: g m3 l4/2 sin(d2 + d3), joint 1: 0."""
    p = PlantParams()
    law = make_law(ControllerParams(law="geometric", reference_blend_s=0.0, a_A=(0.0, 0.0, 0.0),
                                    omega_c=(0.5, 1.0, 0.0)), p)
    x = np.array(X0_DEFAULT)
    d2, d3 = 0.7, -0.3
    x[STATE_INDEX["delta_2"]], x[STATE_INDEX["delta_3"]] = d2, d3
    tau = law._arm(x, np.array([[0.0, d2, d3], [0, 0, 0], [0, 0, 0]]))
    g = p.gravity
    t3 = g * p.m_link3 * p.l4 / 2 * math.sin(d2 + d3)
    t2 = g * (p.m_link2 * p.l3 / 2 + p.m_link3 * p.l3) * math.sin(d2) + t3
    np.testing.assert_allclose(tau, [0.0, t2, t3], atol=1e-9)


def test_tracks_the_undisturbed_paper_plant():
    """True plant (theta_M = 2 kg, payload 0.25 kg), no disturbance, 10 s in-process: bounded errors."""
    tr = run_closed_loop(ControllerParams(law="geometric"), 10.0)
    assert tr.failed is None
    late = tr.t >= 4.0
    pos = np.linalg.norm(tr.position_error[late], axis=1)
    joint = np.linalg.norm(tr.joint_error[late], axis=1)
    assert pos.max() < 0.05, pos.max()           # the 2.25 kg the model lacks, held by the integral
    assert joint.max() < 0.5, joint.max()        # the payload's gravity torque is unmodelled
    assert tr.u[:, 0:4].min() >= 0.0 and tr.u[:, 0:4].max() <= 40.0


def test_without_integral_the_height_sags_by_the_missing_weight_over_k_x():
    """integral_ratio = 0 (the CDC 2010 law): the mean height error is -(m_true - m_nominal) g / k_x."""
    p = PlantParams()
    ctrl = ControllerParams(law="geometric", law_options=(("integral_ratio", 0.0),))
    law = make_law(ctrl, p)
    tr = run_closed_loop(ctrl, 2 * math.pi * 2 + 4.0, p)     # two periods of r_z after the blend
    sel = tr.t >= tr.t[-1] - 4 * math.pi
    missing = p.theta_M + p.payload_mass
    expected = -missing * p.gravity / law.gains.kx
    assert np.mean(tr.position_error[sel, 2]) == pytest.approx(expected, rel=0.15)
