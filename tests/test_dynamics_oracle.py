"""Independent oracle for the constrained modular dynamics (issue acceptance 4).

The same physical system as ``true_assembly`` — UAV (+ theta_M) and the arm (+ payload), rigidly
fixed by the constraint of Eq 69 — is built here as ONE Pinocchio kinematic tree: a free-flyer
body (UAV + mount, rigidly merged) carrying three revolute joints. The tree is built from the
``PlantParams`` numbers and spec 2.1-2.2 directly (rod inertias, COM offsets, joint placements and
axes written out below), not from ``dynamics.modules``, so the test shares no code with the model
under test except the parameter record.

Coordinate maps (ours <-> Pinocchio free-flyer):
    q_pin = [rho, quat (x, y, z, w), delta],   v_pin = [R^T rho_dot, omega_body, delta_dot],
    rho_ddot = R (a_lin + omega x v_lin)   (a_lin is d/dt of the body-frame v_lin),
    omega_dot = a_ang,   delta_ddot = a_joints.
A generalised force on our floating base [f_world, tau_body] is [R^T f_world, tau_body] on
Pinocchio's free-flyer.
"""
from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from dynamics.aerial_manipulator import build_assembly, set_plant_loads  # noqa: E402
from dynamics.modules import PlantParams  # noqa: E402
from dynamics.quaternion import to_matrix  # noqa: E402

N_STATES = 100
# Accelerations reach ~1e3 (joint 3 of the light distal links), so the 1e-8 bound on the
# accelerations is absolute; measured max error ~3e-10 (relative ~3e-13).
TOL_ACC = 1e-8
TOL_M = 1e-12

PARAMS = {
    "true": (PlantParams(), True),
    "nominal": (PlantParams(), False),
    # other numbers: catches a constant hard-wired somewhere instead of read from the parameters
    "perturbed": (PlantParams(m_uav=3.7, I_uav_xx=0.07, I_uav_yy=0.09, I_uav_zz=0.13, l1=0.2, l2=0.11,
                              l3=0.09, l4=0.13, m_mount=0.3, m_link1=0.25, m_link2=0.35, m_link3=0.2,
                              theta_M=1.3, payload_mass=0.6, payload_offset=0.04, gravity=9.7), True),
}


def _rod_com_inertia(mass: float, length: float, along: int) -> np.ndarray:
    """Thin rod along axis ``along``: m l^2 / 12 about the normal axes, 1e-5 about its own (spec 2.2)."""
    d = np.full(3, mass * length * length / 12.0)
    d[along] = 1e-5
    return np.diag(d)


def pinocchio_tree(p: PlantParams, truth: bool, with_uav: bool = True) -> pin.Model:
    """The aerial manipulator as one tree; ``with_uav=False``: the arm alone on a free-flying mount."""
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.0, 0.0, -p.gravity]), np.zeros(3))
    base = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base")
    if with_uav:
        m_uav = p.m_uav + (p.theta_M if truth else 0.0)  # theta_M: a point mass at the UAV COM
        model.appendBodyToJoint(base, pin.Inertia(m_uav, np.zeros(3), np.diag([p.I_uav_xx, p.I_uav_yy, p.I_uav_zz])),
                                pin.SE3.Identity())
    # mount: rigid with the base, from the origin to (0, 0, -l1)
    model.appendBodyToJoint(base, pin.Inertia(p.m_mount, np.array([0.0, 0.0, -p.l1 / 2]), _rod_com_inertia(p.m_mount, p.l1, 2)),
                            pin.SE3.Identity())
    j1 = model.addJoint(base, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([0.0, 0.0, -p.l1])), "joint1")
    model.appendBodyToJoint(j1, pin.Inertia(p.m_link1, np.array([p.l2 / 2, 0.0, 0.0]), _rod_com_inertia(p.m_link1, p.l2, 0)),
                            pin.SE3.Identity())
    j2 = model.addJoint(j1, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([p.l2, 0.0, 0.0])), "joint2")
    model.appendBodyToJoint(j2, pin.Inertia(p.m_link2, np.array([0.0, 0.0, -p.l3 / 2]), _rod_com_inertia(p.m_link2, p.l3, 2)),
                            pin.SE3.Identity())
    j3 = model.addJoint(j2, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0.0, 0.0, -p.l3])), "joint3")
    model.appendBodyToJoint(j3, pin.Inertia(p.m_link3, np.array([0.0, 0.0, -p.l4 / 2]), _rod_com_inertia(p.m_link3, p.l4, 2)),
                            pin.SE3.Identity())
    if truth and p.payload_mass > 0:  # point mass on the link-3 axis, d_p beyond its tip (spec 2.4)
        model.appendBodyToJoint(j3, pin.Inertia(p.payload_mass, np.array([0.0, 0.0, -(p.l4 + p.payload_offset)]), np.zeros((3, 3))),
                                pin.SE3.Identity())
    return model


def random_constrained_state(rng: np.random.Generator):
    """A state on the constraint manifold: arm base pose = UAV pose, equal base velocities.

    The arm quaternion is +-xi1 at random (both satisfy Eq 69b). Returns (x, parts).
    """
    xi = rng.normal(size=4)
    xi /= np.linalg.norm(xi)
    rho = rng.normal(size=3)
    rho_d = rng.normal(size=3)
    w = rng.normal(size=3)
    delta = rng.uniform(-np.pi, np.pi, 3)
    delta_d = 2.0 * rng.normal(size=3)
    sign = rng.choice([-1.0, 1.0])
    x = np.zeros(38)
    x[0:3] = x[6:9] = rho
    x[3:6] = rng.normal(size=3)   # quasi-coordinates phi: not used by the dynamics
    x[9:12] = rng.normal(size=3)
    x[12:15] = delta
    x[15:18] = x[21:24] = rho_d
    x[18:21] = x[24:27] = w
    x[27:30] = delta_d
    x[30:34] = xi
    x[34:38] = sign * xi
    return x, dict(xi=xi, rho=rho, rho_d=rho_d, w=w, delta=delta, delta_d=delta_d)


def to_pinocchio(s: dict):
    R = to_matrix(s["xi"])
    q = np.r_[s["rho"], s["xi"][1:], s["xi"][0], s["delta"]]
    v = np.r_[R.T @ s["rho_d"], s["w"], s["delta_d"]]
    return q, v, R


def pinocchio_generalised_force(asm, p: PlantParams, s: dict, u, w) -> np.ndarray:
    """The loads of ``set_plant_loads`` (rotors, joint torques, disturbances, damping, friction) as
    Pinocchio's tau, written from spec 2.1 / 2.5 (not from ``rotor_wrench_map``)."""
    R = to_matrix(s["xi"])
    L, k = p.rotor_arm, p.kappa
    f = u[0:4]
    tau_rot = np.array([L * (f[1] - f[3]), L * (f[2] - f[0]), k * (f[0] - f[1] + f[2] - f[3])])
    force_body = np.array([0.0, 0.0, f.sum()])
    force_world = w[0:3] - p.damping_force * s["rho_d"]
    torque_body = tau_rot + w[3:6] - p.damping_torque * s["w"]
    joints = u[4:7] + w[6:9] - p.joint_friction * s["delta_d"]
    return np.r_[force_body + R.T @ force_world, torque_body, joints]


@pytest.fixture(scope="module")
def samples():
    """Per parameter set: (asm, model, list of (x, s, u, w, qdd, lam, a_pin))."""
    out = {}
    for name, (p, truth) in PARAMS.items():
        asm = build_assembly(p, truth)
        model = pinocchio_tree(p, truth)
        data = model.createData()
        loads = asm.loads()
        rng = np.random.default_rng(20261213 + len(out))
        rows = []
        for _ in range(N_STATES):
            x, s = random_constrained_state(rng)
            u = np.r_[rng.uniform(p.thrust_min, p.thrust_max, 4), rng.normal(size=3)]
            w = rng.normal(size=9)
            set_plant_loads(loads, asm, p, u, w, dissipation=True)
            qdd, lam = asm.accel(x, loads)
            q, v, R = to_pinocchio(s)
            a = pin.aba(model, data, q, v, pinocchio_generalised_force(asm, p, s, u, w)).copy()
            rows.append((x, s, u, w, qdd, lam, q, v, a))
        out[name] = (p, truth, asm, model, rows)
    return out


@pytest.mark.parametrize("name", list(PARAMS))
def test_constrained_accelerations_match_pinocchio_aba(samples, name):
    p, truth, asm, model, rows = samples[name]
    err = 0.0
    for x, s, u, w, qdd, lam, q, v, a in rows:
        R = to_matrix(s["xi"])
        rho_dd = R @ (a[0:3] + np.cross(s["w"], v[0:3]))
        expect = np.r_[rho_dd, a[3:6], rho_dd, a[3:6], a[6:9]]
        np.testing.assert_allclose(qdd, expect, rtol=0, atol=TOL_ACC)
        err = max(err, np.max(np.abs(qdd - expect)))
    print(f"{name}: max |q_ddot - q_ddot_pin| over {len(rows)} states = {err:.2e}")


@pytest.mark.parametrize("name", list(PARAMS))
def test_arm_block_mass_matrix_and_kinetic_energy(samples, name):
    """M_2 (the arm module, Eq 3) = T^T M_pin,arm T with T = blkdiag(R^T, I, I); the constrained
    system's kinetic energy 0.5 q_dot^T M q_dot = Pinocchio's, and G^T M G = M_pin (G: v_pin ->
    our 15 velocities on the constraint manifold)."""
    p, truth, asm, model, rows = samples[name]
    arm = pinocchio_tree(p, truth, with_uav=False)
    d_arm, d_all = arm.createData(), model.createData()
    o = asm.qoff[1]
    for x, s, u, w, qdd, lam, q, v, a in rows[:25]:
        R = to_matrix(s["xi"])
        M = asm.mass_matrix(x)
        T = np.eye(9)
        T[0:3, 0:3] = R.T
        M_pin_arm = pin.crba(arm, d_arm, q)
        M_pin_arm = np.triu(M_pin_arm) + np.triu(M_pin_arm, 1).T
        np.testing.assert_allclose(M[o:o + 9, o:o + 9], T.T @ M_pin_arm @ T, rtol=0, atol=TOL_M)
        G = np.zeros((15, 9))
        G[0:3, 0:3] = G[6:9, 0:3] = R
        G[3:6, 3:6] = G[9:12, 3:6] = np.eye(3)
        G[12:15, 6:9] = np.eye(3)
        M_pin = pin.crba(model, d_all, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        np.testing.assert_allclose(G.T @ M @ G, M_pin, rtol=0, atol=TOL_M)
        qd = x[15:30]
        T_ours = 0.5 * qd @ M @ qd
        T_pin = pin.computeKineticEnergy(model, d_all, q, v)
        np.testing.assert_allclose(T_ours, T_pin, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("name", list(PARAMS))
def test_constraint_force_is_the_interaction_wrench(samples, name):
    """lambda (Eq 5) against the wrench the UAV exerts on the arm, from Pinocchio: inverse dynamics
    of the arm alone (free-flying mount) at the whole tree's ABA accelerations gives, in the
    free-flyer rows, the base wrench [f_local, tau_local] the arm needs — which only the fixture
    supplies — and, in the joint rows, the applied joint torques back."""
    p, truth, asm, model, rows = samples[name]
    arm = pinocchio_tree(p, truth, with_uav=False)
    d_arm = arm.createData()
    for x, s, u, w, qdd, lam, q, v, a in rows:
        R = to_matrix(s["xi"])
        tau_arm = pin.rnea(arm, d_arm, q, v, a)
        J = asm.terms(x)[2]
        F = J.T @ lam  # generalised constraint force on both modules
        wrench_on_arm = np.r_[R @ tau_arm[0:3], tau_arm[3:6]]   # [f_world, tau_body]
        scale = max(1.0, np.max(np.abs(wrench_on_arm)))
        np.testing.assert_allclose(F[6:12], wrench_on_arm, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(F[0:6], -wrench_on_arm, rtol=0, atol=1e-9 * scale)  # action = -reaction
        np.testing.assert_allclose(F[12:15], 0.0, atol=0)  # the fixture does not act on the joints
        joints = u[4:7] + w[6:9] - p.joint_friction * s["delta_d"]
        np.testing.assert_allclose(tau_arm[6:9], joints, rtol=0, atol=1e-9 * scale)
        # lambda itself: force rows are the world force on the UAV; torque rows give the body
        # torque 0.5 e0 R^T lambda_t on the UAV (J_xi at e = [e0, 0]: B = 0.5 e0 R, e0 = +-1)
        e0 = np.sign(x[30:34] @ x[34:38])
        np.testing.assert_allclose(lam[0:3], -wrench_on_arm[0:3], rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(0.5 * e0 * R.T @ lam[3:6], -wrench_on_arm[3:6], rtol=0, atol=1e-9 * scale)


def test_loads_generalised_matches_input_jacobian_and_kernel(samples):
    """Q from ``Loads.generalised`` = J_u^T u + G_w w - D q_dot (Eq 66, 68) = M q_ddot - H - J^T lambda
    (what the kernel solved)."""
    from dynamics.aerial_manipulator import disturbance_jacobian_T, input_jacobian_T

    p, truth, asm, model, rows = samples["true"]
    loads = asm.loads()
    for x, s, u, w, qdd, lam, q, v, a in rows[:20]:
        set_plant_loads(loads, asm, p, u, w)
        Q = loads.generalised(x)
        D = np.zeros(15)
        D[0:3], D[3:6], D[12:15] = p.damping_force, p.damping_torque, p.joint_friction
        np.testing.assert_allclose(Q, input_jacobian_T(asm, p, x) @ u + disturbance_jacobian_T(asm, x) @ w - D * x[15:30],
                                   rtol=0, atol=1e-12)
        M, H, J, _, _ = asm.terms(x)
        np.testing.assert_allclose(M @ qdd - H - J.T @ lam, Q, rtol=0, atol=1e-9)
