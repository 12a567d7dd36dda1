"""Physics checks of the constrained modular dynamics (paper Sec. 2.1 and 4.1, spec 1-2.5).

Energy conservation, Newton-Euler balance of the whole assembly, the mass matrix (symmetry,
definiteness, CRBA = column-wise RNEA, Hessian of an independently computed kinetic energy), the
constraint (residual over long hovers, J q_dot and Jdot q_dot against finite differences along a
trajectory, Baumgarte dynamics), unit quaternions, the regressor of spec 2.4 (acceptance 5), and a
fixed-base module against a floating one held by a world fixture. Seeded; tolerances stated.
"""
from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from dynamics import _native
from dynamics.aerial_manipulator import (nominal_assembly, set_plant_loads, theta_regressor,
                                         true_assembly)
from dynamics.assembly import Assembly, WorldFixture
from dynamics.modules import PlantParams, arm_module
from dynamics.quaternion import exp as qexp
from dynamics.quaternion import qconj, qmul, to_matrix

P = PlantParams()
ROOT = Path(__file__).resolve().parents[1]


def _load_benchmark():
    name = "constraint_drift"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / "constraint_drift.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


# ----------------------------------------------------------------------------- states
def unit(v):
    return v / np.linalg.norm(v)


def constrained_state(rng, vel: float = 1.0, at_origin: bool = False) -> np.ndarray:
    """On the constraint manifold: rho2 = rho1, xi2 = xi1, equal base velocities (q_dot in ker J)."""
    x = np.zeros(38)
    xi = unit(rng.normal(size=4))
    rho = np.zeros(3) if at_origin else rng.normal(size=3)
    x[0:3] = x[6:9] = rho
    x[12:15] = rng.uniform(-np.pi, np.pi, 3)
    x[15:18] = x[21:24] = vel * rng.normal(size=3)
    x[18:21] = x[24:27] = vel * rng.normal(size=3)
    x[27:30] = vel * rng.normal(size=3)
    x[30:34] = x[34:38] = xi
    return x


def free_state(rng) -> np.ndarray:
    """Any state: the two modules anywhere (off the constraint manifold)."""
    x = rng.normal(size=38)
    x[30:34] = unit(x[30:34])
    x[34:38] = unit(x[34:38])
    return x


def random_inputs(rng, p=P):
    return np.r_[rng.uniform(p.thrust_min, p.thrust_max, 4), rng.normal(size=3)], rng.normal(size=9)


def config_curve(asm: Assembly, x: np.ndarray, qd: np.ndarray, s: float) -> np.ndarray:
    """The configuration reached from x moving with the constant generalised velocity qd for s:
    rho + s rho_dot, xi (x) exp(s omega_body), delta + s delta_dot. Its velocity at s = 0 is qd."""
    y = x.copy()
    for m, mod in enumerate(asm.modules):
        o = asm.qoff[m]
        if mod.floating:
            y[o:o + 3] += s * qd[o:o + 3]
            sl = asm.xi_slice(m)
            y[sl] = qmul(x[sl], qexp(s * qd[o + 3:o + 6]))
            y[o + 6:o + asm.nv[m]] += s * qd[o + 6:o + asm.nv[m]]
        else:
            y[o:o + asm.nv[m]] += s * qd[o:o + asm.nv[m]]
    return y


D4 = np.array([1.0, -8.0, 8.0, -1.0]) / 12.0   # 4th-order central first derivative on s = -2, -1, 1, 2


def d_ds(f, h):
    """4th-order central difference of f(s) at 0 (f returns an array)."""
    return sum(c * f(k * h) for c, k in zip(D4, (-2, -1, 1, 2))) / h


# ----------------------------------------------------------------------------- energy
def test_energy_conserved_without_dissipation():
    """Gravity on; damping, friction and inputs off; random velocities on the constraint manifold:
    |E(t) - E(0)| < 1e-6 J over 10 s = 2000 steps of 5 ms with nsub = 10 (0.5 ms RK4).
    Measured: ~2e-9 J (the system falls ~490 m: KE and PE each ~4e4 J at the end)."""
    asm = true_assembly(P)
    loads = asm.loads()
    set_plant_loads(loads, asm, P, np.zeros(7), np.zeros(9), dissipation=False)
    rng = np.random.default_rng(11)
    for _ in range(2):
        x = constrained_state(rng, at_origin=True)
        E0 = asm.energy(x)
        drift = res = qn = 0.0
        for _ in range(2000):
            assert asm.step(x, loads, 0.5e-3, 10) is not None
            drift = max(drift, abs(asm.energy(x) - E0))
            res = max(res, asm.residual_norm(x))
            qn = max(qn, abs(np.linalg.norm(x[30:34]) - 1), abs(np.linalg.norm(x[34:38]) - 1))
        print(f"energy drift over 10 s: {drift:.2e} J, residual max {res:.1e}, |xi|-1 max {qn:.1e}")
        assert drift < 1e-6
        assert res < 1e-12
        assert qn < 1e-14


def test_energy_matches_kinetic_plus_potential():
    """energy(x) = 0.5 q_dot^T M q_dot - sum_b m_b g . c_b (COM of every body from body_poses)."""
    asm = true_assembly(P)
    rng = np.random.default_rng(12)
    bodies = [b for mod in asm.modules for b in mod.bodies]
    for _ in range(10):
        x = free_state(rng)
        M = asm.mass_matrix(x)
        qd = x[15:30]
        U = 0.0
        for (R, pos), b in zip(asm.body_poses(x), bodies):
            m, h = b.inertia[0], np.asarray(b.inertia[1:4])
            U += P.gravity * (m * pos[2] + (R @ h)[2])
        np.testing.assert_allclose(asm.energy(x), 0.5 * qd @ M @ qd + U, rtol=1e-13, atol=1e-12)


# ----------------------------------------------------------------------------- Newton-Euler balance
def body_motion(asm: Assembly, x: np.ndarray, qdd: np.ndarray):
    """World-frame COM position/velocity/acceleration, angular velocity/acceleration and COM
    inertia of every body, by a forward recursion written here (from body_poses, the modules'
    parents and axes): omega_i = omega_p + z_i d_i, alpha_i = alpha_p + z_i dd_i + omega_p x z_i d_i,
    a_i = a_p + alpha_p x r + omega_p x (omega_p x r) for the body origins."""
    poses = asm.body_poses(x)
    out = []
    k = 0
    for m, mod in enumerate(asm.modules):
        o = asm.qoff[m]
        qd, a = x[asm.nq + o:asm.nq + o + asm.nv[m]], qdd[o:o + asm.nv[m]]
        R0 = poses[k][0]
        if mod.floating:
            v0, w0, a0, al0, j0 = qd[0:3], R0 @ qd[3:6], a[0:3], R0 @ a[3:6], 6
        else:
            v0, w0, a0, al0, j0 = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 0
        V, W, Acc, Al = [v0], [w0], [a0], [al0]
        for i, b in enumerate(mod.bodies):
            R, pos = poses[k + i]
            if i > 0:
                pa = b.parent
                r = pos - poses[k + pa][1]
                z = R @ unit(np.asarray(b.axis, float))
                dq, ddq = qd[j0 + i - 1], a[j0 + i - 1]
                W.append(W[pa] + z * dq)
                Al.append(Al[pa] + z * ddq + np.cross(W[pa], z) * dq)
                V.append(V[pa] + np.cross(W[pa], r))
                Acc.append(Acc[pa] + np.cross(Al[pa], r) + np.cross(W[pa], np.cross(W[pa], r)))
            mass, h = b.inertia[0], np.asarray(b.inertia[1:4])
            c = h / mass if mass > 0 else np.zeros(3)
            Io = np.array(b.inertia[4:10])
            Io = np.array([[Io[0], Io[3], Io[4]], [Io[3], Io[1], Io[5]], [Io[4], Io[5], Io[2]]])
            Ic = Io - mass * (c @ c * np.eye(3) - np.outer(c, c))
            d = R @ c
            out.append(dict(m=mass, c=pos + d, v=V[i] + np.cross(W[i], d),
                            a=Acc[i] + np.cross(Al[i], d) + np.cross(W[i], np.cross(W[i], d)),
                            w=W[i], al=Al[i], I=R @ Ic @ R.T))
        k += len(mod.bodies)
    return out


def test_momentum_balance():
    """d/dt of the total linear momentum sum_b m_b v_com,b = gravity + thrust (world) + disturbance
    force + air damping, and d/dt of the angular momentum about the world origin = the moments of
    those forces + body torques (rotor, disturbance, damping): the constraint forces and the joint
    torques are internal and cancel. Exact accelerations (Assembly.accel), analytic derivatives;
    tolerance 1e-9 relative to the force/torque scale (measured ~1e-14)."""
    asm = true_assembly(P)
    loads = asm.loads()
    rng = np.random.default_rng(13)
    g = np.array([0.0, 0.0, -P.gravity])
    B = asm.modules[0].rotor_wrench_map()
    worst = 0.0
    for _ in range(50):
        x = constrained_state(rng)
        u, w = random_inputs(rng)
        set_plant_loads(loads, asm, P, u, w)
        qdd, _ = asm.accel(x, loads)
        bm = body_motion(asm, x, qdd)
        R1, rho1 = to_matrix(x[30:34]), x[0:3]
        f_uav = R1 @ (B[3:6] @ u[:4]) + w[0:3] - P.damping_force * x[15:18]
        t_uav = R1 @ (B[0:3] @ u[:4] + w[3:6] - P.damping_torque * x[18:21])
        F = sum(b["m"] * g for b in bm) + f_uav
        Tq = sum(np.cross(b["c"], b["m"] * g) for b in bm) + np.cross(rho1, f_uav) + t_uav
        dp = sum(b["m"] * b["a"] for b in bm)
        dL = sum(b["m"] * np.cross(b["c"], b["a"]) + b["I"] @ b["al"] + np.cross(b["w"], b["I"] @ b["w"]) for b in bm)
        sF, sT = np.max(np.abs(F)) + 1.0, np.max(np.abs(Tq)) + 1.0
        np.testing.assert_allclose(dp, F, rtol=0, atol=1e-9 * sF)
        np.testing.assert_allclose(dL, Tq, rtol=0, atol=1e-9 * sT)
        worst = max(worst, np.max(np.abs(dp - F)) / sF, np.max(np.abs(dL - Tq)) / sT)
    print(f"momentum balance: max relative error {worst:.1e}")


# ----------------------------------------------------------------------------- mass matrix
def test_mass_matrix_symmetric_positive_definite():
    rng = np.random.default_rng(14)
    for asm in (true_assembly(P), nominal_assembly(P)):
        for _ in range(20):
            x = free_state(rng)
            M = asm.mass_matrix(x)
            np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-14)  # CRBA's base block: round-off only
            assert np.linalg.eigvalsh(M).min() > 0
            np.testing.assert_array_equal(M[0:6, 6:15], 0.0)  # block diagonal (Eq 3)


def test_crba_equals_column_rnea():
    """CRBA (am_set_crba(1), the default) = M assembled column by column from RNEA with unit
    accelerations (am_set_crba(0)), for the assembly and for every regressor element: 1e-12."""
    lib = _native.lib()
    rng = np.random.default_rng(15)
    asm = true_assembly(P)
    nom = nominal_assembly(P)
    for _ in range(20):
        x = free_state(rng)
        lib.am_set_crba(1)
        Mc = asm.mass_matrix(x)
        Kc = [Mk for Mk, _ in theta_regressor(nom, P, x)]
        try:
            lib.am_set_crba(0)
            Mr = asm.mass_matrix(x)
            Kr = [Mk for Mk, _ in theta_regressor(nom, P, x)]
        finally:
            lib.am_set_crba(1)
        np.testing.assert_allclose(Mc, Mr, rtol=0, atol=1e-12)
        for a, b in zip(Kc, Kr):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def kinetic_energy_from_poses(asm: Assembly, x: np.ndarray, qd: np.ndarray) -> float:
    """sum_b 0.5 (m v_com^2 + omega^T I_com omega), with v_com and omega from 4th-order finite
    differences of the body poses (body_poses) along the configuration curve of qd."""
    bodies = [b for mod in asm.modules for b in mod.bodies]
    h = 1e-3
    poses = {k: asm.body_poses(config_curve(asm, x, qd, k * h)) for k in (-2, -1, 1, 2)}
    base = asm.body_poses(x)
    T = 0.0
    for j, b in enumerate(bodies):
        m, hv = b.inertia[0], np.asarray(b.inertia[1:4])
        c = hv / m
        Io = np.array(b.inertia[4:10])
        Io = np.array([[Io[0], Io[3], Io[4]], [Io[3], Io[1], Io[5]], [Io[4], Io[5], Io[2]]])
        Ic = Io - m * (c @ c * np.eye(3) - np.outer(c, c))
        com = {k: poses[k][j][1] + poses[k][j][0] @ c for k in poses}
        Rs = {k: poses[k][j][0] for k in poses}
        v = sum(cf * com[k] for cf, k in zip(D4, (-2, -1, 1, 2))) / h
        Rd = sum(cf * Rs[k] for cf, k in zip(D4, (-2, -1, 1, 2))) / h
        R = base[j][0]
        Wb = R.T @ Rd                       # [omega_body]x
        wb = 0.5 * np.array([Wb[2, 1] - Wb[1, 2], Wb[0, 2] - Wb[2, 0], Wb[1, 0] - Wb[0, 1]])
        T += 0.5 * (m * v @ v + wb @ Ic @ wb)
    return T


def test_kinetic_energy_and_mass_matrix_from_body_poses():
    """0.5 q_dot^T M q_dot = the kinetic energy from finite-differenced body poses (1e-10 rel.), and
    M = its Hessian w.r.t. q_dot, by exact polarisation of the quadratic form (1e-9 abs)."""
    asm = true_assembly(P)
    rng = np.random.default_rng(16)
    n = asm.nq
    for _ in range(3):
        x = free_state(rng)
        M = asm.mass_matrix(x)
        for _ in range(3):
            qd = rng.normal(size=n)
            np.testing.assert_allclose(0.5 * qd @ M @ qd, kinetic_energy_from_poses(asm, x, qd), rtol=1e-10)
        E = np.eye(n)
        Ti = [kinetic_energy_from_poses(asm, x, E[i]) for i in range(n)]
        Hs = np.zeros((n, n))
        for i in range(n):
            Hs[i, i] = 2 * Ti[i]
            for j in range(i + 1, n):
                Hs[i, j] = Hs[j, i] = kinetic_energy_from_poses(asm, x, E[i] + E[j]) - Ti[i] - Ti[j]
        np.testing.assert_allclose(Hs, M, rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- constraint
def test_constraint_residual_hover_60s():
    """60 s hover of the true plant with an oscillating joint torque (benchmarks/constraint_drift.py,
    5 ms steps, nsub = 10): |r_lambda|_inf < 1e-9, unit quaternions, and the energy balance
    E(T) - E(0) - W(loads) small. The 600 s version is marked slow (and is the benchmark)."""
    r = _load_benchmark().run(60.0, joint_osc=True, energy=True)
    print(r)
    assert r.residual_max < 1e-9
    assert r.quat_norm_err_max < 1e-14
    assert abs(r.energy_balance) < 1e-5
    assert r.max_tilt < 0.5 and r.max_pos_err < 1.0  # the test controller did hover


def _slow_selected(config) -> bool:
    """Slow tests run only when asked for: ``-m slow`` or MRS_RUN_SLOW=1 (so that
    ``-o addopts=""``, which drops the default ``-m 'not slow'``, still gives the short set)."""
    expr = config.getoption("markexpr", "") or ""
    return os.environ.get("MRS_RUN_SLOW") == "1" or ("slow" in expr and "not slow" not in expr)


@pytest.mark.slow
@pytest.mark.parametrize("joint_osc", [False, True])
def test_constraint_residual_hover_600s(joint_osc, request):
    """~90 s each (the benchmark's two runs)."""
    if not _slow_selected(request.config):
        pytest.skip("600 s run: select with -m slow or MRS_RUN_SLOW=1")
    r = _load_benchmark().run(600.0, joint_osc=joint_osc, energy=True)
    print(r)
    assert r.residual_max < 1e-9
    assert r.quat_norm_err_max < 1e-14
    assert abs(r.energy_balance) < 1e-4


def trajectory(asm, loads, x0, dt, ks):
    """States x(k dt) for the integers ks (negative: integrated backwards), RK4 at dt / 4."""
    out = {0: x0.copy()}
    for sgn in (1, -1):
        x = x0.copy()
        for k in range(1, max(abs(k) for k in ks) + 1):
            assert asm.step(x, loads, sgn * dt / 4, 4) is not None
            out[sgn * k] = x.copy()
    return out


def test_jacobian_and_jdot_qdot_along_a_trajectory():
    """Off the manifold (relative rotation ~0.5 rad, unequal velocities; no projection, no
    Baumgarte), along the integrated trajectory x(t):
    d r_lambda/dt = J_lambda q_dot (Eq 4), d/dt[J_lambda(x(t))] q_dot(0) = Jdot_lambda q_dot, and
    J q_ddot + Jdot q_dot = 0 (r_lambda_ddot = 0 without Baumgarte terms). 4th-order central
    differences, dt = 0.25 ms (truncation error ~2e-11, it falls as dt^4): tolerance 1e-9."""
    asm = true_assembly(P, alpha=0.0, beta=0.0, projection=False)
    loads = asm.loads()
    rng = np.random.default_rng(17)
    dt = 0.25e-3
    for _ in range(5):
        x0 = constrained_state(rng)
        x0[34:38] = qmul(x0[30:34], qexp(rng.normal(size=3) * 0.3))
        x0[6:9] += rng.normal(size=3) * 0.1
        x0[21:27] += rng.normal(size=6)
        u, w = random_inputs(rng)
        set_plant_loads(loads, asm, P, u, w)
        X = trajectory(asm, loads, x0, dt, (-2, -1, 1, 2))
        M, H, J, Jd, r = asm.terms(x0)
        qd = x0[15:30]
        r_dot = sum(c * asm.terms(X[k])[4] for c, k in zip(D4, (-2, -1, 1, 2))) / dt
        Jdot = sum(c * asm.terms(X[k])[2] for c, k in zip(D4, (-2, -1, 1, 2))) / dt
        np.testing.assert_allclose(r_dot, J @ qd, rtol=0, atol=1e-9)
        np.testing.assert_allclose(Jdot @ qd, Jd, rtol=0, atol=1e-9)
        assert np.max(np.abs(Jd[3:])) > 1e-2   # non-trivial off the manifold
        qdd, _ = asm.accel(x0, loads)
        np.testing.assert_allclose(J @ qdd + Jd, 0.0, atol=1e-10)


def test_baumgarte_residual_dynamics():
    """With alpha = beta (critical damping) and no projection, every residual component follows
    r_ddot + 2 alpha r_dot + beta^2 r = 0 exactly: r(t) = (r0 + (r_dot0 + alpha r0) t) exp(-alpha t).
    RK4 at 0.25 ms over 0.3 s: tolerance 1e-11 (residuals ~1e-3)."""
    a = 20.0
    asm = true_assembly(P, alpha=a, beta=a, projection=False)
    loads = asm.loads()
    rng = np.random.default_rng(18)
    x = constrained_state(rng)
    x[34:38] = qmul(x[30:34], qexp(np.array([1e-3, -2e-3, 1.5e-3])))
    x[6:9] += [1e-3, 2e-3, -1e-3]
    x[21:27] += 1e-2 * rng.normal(size=6)
    u, w = random_inputs(rng)
    set_plant_loads(loads, asm, P, u, w)
    _, _, J, _, r0 = asm.terms(x)
    v0 = J @ x[15:30]
    h = 0.25e-3
    for k in range(1, 1201):
        asm.step(x, loads, h, 1)
        if k % 100 == 0:
            t = k * h
            np.testing.assert_allclose(asm.terms(x)[4], (r0 + (v0 + a * r0) * t) * np.exp(-a * t), rtol=0, atol=1e-11)


def test_projection_restores_the_manifold():
    """One step call from a state off the manifold (1e-4 in position and angle, 1e-3 in velocity;
    no Baumgarte terms) ends on it: the projection (one Gauss-Newton step, once per call) is exact
    for the linear position rows and leaves O(|r0|^2) ~ 1e-9 in the quaternion rows; a second call
    takes that to round-off. The velocity projection is linear: J q_dot ~ 1e-16 after each call."""
    asm = true_assembly(P, alpha=0.0, beta=0.0, projection=True)
    loads = asm.loads()
    rng = np.random.default_rng(19)
    x = constrained_state(rng)
    x[34:38] = qmul(x[30:34], qexp(1e-4 * unit(rng.normal(size=3))))
    x[6:9] += 1e-4 * unit(rng.normal(size=3))
    x[21:27] += 1e-3 * rng.normal(size=6)
    set_plant_loads(loads, asm, P, *random_inputs(rng))
    asm.step(x, loads, 0.5e-3, 10)
    _, _, J, _, r = asm.terms(x)
    assert np.max(np.abs(r[0:3])) < 1e-15
    assert np.max(np.abs(r[3:6])) < 1e-8
    assert np.max(np.abs(J @ x[15:30])) < 1e-13
    asm.step(x, loads, 0.5e-3, 10)
    _, _, J, _, r = asm.terms(x)
    assert np.max(np.abs(r)) < 1e-15
    assert np.max(np.abs(J @ x[15:30])) < 1e-13


def test_quaternion_kinematics_and_unit_norm():
    """xi_dot = J_xi q_dot = 0.5 xi (x) [0, omega] (Eq 2/67) in deriv; |xi| = 1 after steps."""
    asm = true_assembly(P)
    loads = asm.loads()
    rng = np.random.default_rng(20)
    for _ in range(10):
        x = constrained_state(rng, vel=3.0)
        set_plant_loads(loads, asm, P, *random_inputs(rng))
        xd = asm.deriv(x, loads)
        np.testing.assert_allclose(xd[30:38], asm.Jxi(x) @ x[15:30], rtol=0, atol=1e-15)
        np.testing.assert_allclose(xd[30:34], 0.5 * qmul(x[30:34], np.r_[0.0, x[18:21]]), rtol=0, atol=1e-15)
        for _ in range(50):
            asm.step(x, loads, 0.5e-3, 10)
        for sl in (slice(30, 34), slice(34, 38)):
            assert abs(np.linalg.norm(x[sl]) - 1.0) < 1e-15


# ----------------------------------------------------------------------------- regressor (acceptance 5)
def test_theta_true_is_the_spec_table():
    np.testing.assert_allclose(P.theta_true(), [2.0, -0.0625, 0.3125, 7.8125e-4], rtol=1e-15, atol=1e-18)


def test_regressor_exact():
    """M_true = M0 + sum theta_k M_k and H_true = H0 + sum theta_k H_k (spec 2.4, Eq 21-22) with
    theta = PlantParams().theta_true(), at 20 random states: 1e-12 (H relative to its scale)."""
    tru, nom = true_assembly(P), nominal_assembly(P)
    theta = P.theta_true()
    rng = np.random.default_rng(21)
    for _ in range(20):
        x = free_state(rng)
        M, H = tru.mass_matrix(x), tru.bias(x)
        M0, H0 = nom.mass_matrix(x), nom.bias(x)
        K = theta_regressor(nom, P, x)
        Ms = M0 + sum(t * Mk for t, (Mk, _) in zip(theta, K))
        Hs = H0 + sum(t * Hk for t, (_, Hk) in zip(theta, K))
        np.testing.assert_allclose(Ms, M, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Hs, H, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(H))))


def test_element_set_matches_terms_and_element_terms():
    """``Assembly.element_set`` (one compiled call, the controller's hot path) returns the same
    M, H, J, Jdot q_dot, r as ``terms`` and the same M_k, H_k (H_k as columns) as ``element_terms``."""
    from dynamics.modules import theta_elements

    nom = nominal_assembly(P)
    ev = nom.element_set(theta_elements(P))
    theta = P.theta_true()
    tru = true_assembly(P)
    rng = np.random.default_rng(23)
    for _ in range(20):
        x = free_state(rng)
        M, H, J, Jd, r, Mk, Hk = ev(x)
        for a, b in zip((M, H, J, Jd, r), nom.terms(x)):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)
        for k, (Mk_ref, Hk_ref) in enumerate(theta_regressor(nom, P, x)):
            np.testing.assert_allclose(Mk[k], Mk_ref, rtol=0, atol=1e-14)
            np.testing.assert_allclose(Hk[:, k], Hk_ref, rtol=0, atol=1e-14)
        np.testing.assert_allclose(M + np.tensordot(theta, Mk, 1), tru.mass_matrix(x), rtol=0, atol=1e-12)
        Ht = tru.bias(x)
        np.testing.assert_allclose(H + Hk @ theta, Ht, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(Ht))))


# ----------------------------------------------------------------------------- fixed base
def test_fixed_base_arm_equals_floating_arm_with_world_fixture():
    """The arm on a base fixed at (R, p) (fixed-base module) and the same arm on a floating base
    held at (R, p) by a WorldFixture: the same joint accelerations (1e-9 rel.), the floating base
    does not move, and 0.25 s of integrated motion agrees (1e-9 rel.; the motion is chaotic, so
    round-off differences grow: measured ~1e-11 here)."""
    rng = np.random.default_rng(22)
    for _ in range(10):
        xi = unit(rng.normal(size=4))
        R, pos = to_matrix(xi), rng.normal(size=3)
        fixed = Assembly([arm_module(P, payload=True, floating=False, base_R=R, base_p=pos)], gravity=P.gravity)
        flo = Assembly([arm_module(P, payload=True)], [WorldFixture("arm", tuple(pos), tuple(xi))], gravity=P.gravity)
        assert fixed.nq == 3 and flo.nq == 9 and flo.nlam == 6
        d, dd, tau = rng.uniform(-np.pi, np.pi, 3), 2 * rng.normal(size=3), 0.1 * rng.normal(size=3)
        xf = np.r_[d, dd]
        xg = flo.initial_state()
        xg[0:3], xg[6:9], xg[15:18], xg[18:22] = pos, d, dd, xi
        lf, lg = fixed.loads(), flo.loads()
        lf.gen_force[:] = tau
        lg.gen_force[6:9] = tau
        af, _ = fixed.accel(xf, lf)
        ag, _ = flo.accel(xg, lg)
        scale = max(1.0, np.max(np.abs(af)))
        np.testing.assert_allclose(ag[6:9], af, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(ag[0:6], 0.0, atol=1e-9 * scale)
        np.testing.assert_allclose(flo.mass_matrix(xg)[6:9, 6:9], fixed.mass_matrix(xf), rtol=0, atol=1e-13)
        for _ in range(50):
            fixed.step(xf, lf, 0.5e-3, 10)
            flo.step(xg, lg, 0.5e-3, 10)
        print(f"fixed vs fixture after 0.25 s: {np.max(np.abs(xg[6:9] - xf[0:3])):.1e} rad, "
              f"{np.max(np.abs(xg[15:18] - xf[3:6])):.1e} rad/s (|delta_dot| {np.max(np.abs(xf[3:6])):.1f})")
        np.testing.assert_allclose(xg[6:9], xf[0:3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(xg[15:18], xf[3:6], rtol=0, atol=1e-9 * max(1.0, np.max(np.abs(xf[3:6]))))
        np.testing.assert_allclose(xg[0:3], pos, atol=1e-12)
        np.testing.assert_allclose(np.abs(qmul(xg[18:22], qconj(xi))[0]), 1.0, atol=1e-12)
