"""RD2 design (Sec. 3.2) and the input-output linearisation of the law (Eq 8, 9b, 60)."""
import numpy as np
import pytest

from controller_service import rd2
from controller_service.aerial import AerialManipulatorLaw, ControllerParams, desaturate
from controller_service.rd2 import DesignError
from dynamics import aerial_manipulator as am
from dynamics.modules import PlantParams
from dynamics.quaternion import exp

K_TABLE2 = [0.1, 0.75, 0.05, 0.05, 0.25]


def test_design_coefficients_match_spec_test_vector():
    alpha, beta, a = rd2.design_coefficients(K_TABLE2)
    np.testing.assert_allclose(alpha, [-0.00125, -0.010625, -0.034375], rtol=1e-12)
    np.testing.assert_allclose(beta, [-0.0625, -0.4], rtol=1e-12)
    np.testing.assert_allclose(a, [0.5059, 0.0110, 0.4610], atol=5e-5)
    assert a[2] ** 2 == pytest.approx(0.2125, rel=1e-12)
    ki, kp = K_TABLE2[0], K_TABLE2[1]
    assert kp + 1 / a[2] ** 2 == pytest.approx(5.4559, abs=1e-4)
    # the three design conditions below Eq 55 hold
    a1, a2, a3 = a
    assert 2 * a3 ** 2 * beta[0] * beta[1] + alpha[1] == pytest.approx(0, abs=1e-15)
    assert (1 + a1) * a3 ** 2 * beta[0] ** 2 + alpha[0] == pytest.approx(0, abs=1e-15)
    assert (1 + a2) * a3 ** 2 * beta[1] ** 2 + alpha[2] == pytest.approx(0, abs=1e-15)


def test_infeasible_k_names_k():
    with pytest.raises(rd2.DesignError, match="k ="):
        rd2.design_coefficients([0.1, 0.2, 0.05, 0.05, 0.25])


def test_P_e_positive_definite():
    K = np.diag(np.sqrt([2, 2, 2, 2, 3, 3, 3]))
    P = rd2.P_e_matrix(K_TABLE2, K)
    assert np.min(np.linalg.eigvalsh(P)) > 0


def test_raclf_derivative_from_error_dynamics_equals_eq58():
    """At 1000 random error states: dV/de . e_dot with e_dot from Eq 55 (worst-case disturbance,
    psi_PID of Eq 54) is negative and equals the closed form of Eq 56/58 (square completed
    correctly); the printed Eq 58 double-counts a cross term and differs (docs/controller.md)."""
    rng = np.random.default_rng(3)
    ny = 7
    K = np.diag(np.sqrt([2, 2, 2, 2, 3, 3, 3]))
    g = rd2.LoopGains(tuple(K_TABLE2), K, 1.5 * np.eye(ny), 0.1, 2.0)
    P = rd2.P_e_matrix(K_TABLE2, K)
    worst = 0.0
    for _ in range(1000):
        e = rng.normal(size=3 * ny) * rng.uniform(0.01, 10)
        G = rng.normal(size=(ny, 15)) * 0.3
        edot = rd2.error_dynamics_eq55(e, g, G)
        Vdot = float(e @ P @ edot)
        assert Vdot < 0
        assert Vdot == pytest.approx(rd2.raclf_derivative_eq58(e, g), rel=1e-9, abs=1e-12)
        worst = max(worst, abs(Vdot - rd2.raclf_derivative_eq58(e, g, printed=True)) / abs(Vdot))
    assert worst > 1e-3  # the printed form is not an identity


def _random_state(asm, rng):
    x = asm.initial_state()
    xi = exp(rng.normal(size=3) * 0.2)
    x[30:34] = xi
    x[34:38] = xi
    x[0:3] = x[6:9] = rng.normal(size=3)
    x[12:15] = rng.normal(size=3) * 0.5
    v = rng.normal(size=3) * 0.3
    x[15:18] = x[21:24] = v
    w = rng.normal(size=3) * 0.3
    x[18:21] = x[24:27] = w
    x[27:30] = rng.normal(size=3) * 0.3
    return x


@pytest.mark.parametrize("variant", ["underactuated", "fully_actuated"])
def test_law_linearises_the_outputs_of_the_model(variant, monkeypatch):
    """With the plant equal to the controller's model, the applied command gives exactly the output
    acceleration the law asks for: J_h q_ddot + b_h = r_ddot + psi_2 (Eq 8 with Eq 9b, 60)."""
    import controller_service.aerial as A
    p = PlantParams()
    # the Python law, whose loop_law can be spied on (the compiled law equals it: test_controller_native)
    law = AerialManipulatorLaw(ControllerParams(variant=variant, adaptation="off"), p, native=False)
    asm = law.asm
    captured = []
    orig = rd2.loop_law

    def spy(m, g, *args, **kw):
        r = orig(m, g, *args, **kw)
        captured.append((m, r, args))
        return r

    monkeypatch.setattr(A, "loop_law", spy)
    rng = np.random.default_rng(5)
    for _ in range(5):
        captured.clear()
        x = _random_state(asm, rng)
        law.step(0.37, x, law.initial_state())
        m, r, args = captured[-1]
        loads = asm.loads()
        loads.clear()
        if variant == "underactuated":
            loads.base_wrench_body[0] = asm.modules[0].rotor_wrench_map() @ r.u[0:4]
            loads.gen_force[12:15] = r.u[4:7]
        else:
            loads.base_force_world[0] = r.u[0:3]
            loads.base_wrench_body[0, 0:3] = r.u[3:6]
            loads.gen_force[12:15] = r.u[6:9]
        loads.damping[:] = 0
        qdd, _ = asm.accel(x, loads)
        r_dd = args[0].r_ddot
        np.testing.assert_allclose(m.Jh @ qdd + m.bh, r_dd + r.psi_2, rtol=1e-9, atol=1e-9)


def test_desaturation_keeps_torques_when_feasible():
    u = np.array([45.0, 30.0, 20.0, 30.0])
    v, n = desaturate(u, 0.0, 40.0)
    assert n == 1 and np.all((v >= 0) & (v <= 40))
    d = lambda a: a - a.mean()
    np.testing.assert_allclose(d(v), d(u))


def test_gains_beyond_the_sampling_budget_leave_no_robust_term():
    """The sampling bound (0.5) is the budget of the robust term: when the loop's own gains already
    exceed it (C_R x2 of the Fig 6 sweep: h g = 0.573), s_W = 0 with a warning; beyond the hard
    rule h g <= 1 of spec 3.0 the design is refused, naming the bound."""
    import warnings
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        law = AerialManipulatorLaw(ControllerParams(C_R_scale=2.0))
    assert law.s_W == 0.0 and any("s_W = 0" in str(x.message) for x in w)
    x = law.asm.initial_state()
    _, _, tel = law.step(0.0, x, law.initial_state())
    assert 0.5 < tel.hg <= 1.0                       # the base gain alone; G G^T removed at run time
    with pytest.raises(DesignError, match="sampling bound"):
        AerialManipulatorLaw(ControllerParams(C_R_scale=8.0))


def test_joint_rate_rule_puts_the_inner_z_and_joint_rows_at_one_over_kappa():
    """docs/controller.md, joint-rate rule: recomputed from Eq 57 without G (R^-1 = (k_p + 1/a3^2)
    (K^T K)^-1 + C_R), the inner loop's z and joint rows have h c1 (R^-1 K^T K)_ii = 1/kappa; the
    attitude rows keep the time-scale rule (5x the outer position gain); null restores Table 2."""
    def row_hg(law):
        g = law.g2
        _, _, a = rd2.design_coefficients(g.k)
        KK = g.K.T @ g.K
        Rinv = (g.k[1] + 1.0 / a[2] ** 2) * np.linalg.inv(KK) + g.C_R
        return law.h * g.c1 * np.diag(Rinv @ KK)
    for kappa in (6.0, 4.0):
        law = AerialManipulatorLaw(ControllerParams(joint_rate_kappa=kappa), native=False)
        hg = row_hg(law)
        np.testing.assert_allclose(hg[0:4], 1.0 / kappa, rtol=1e-12)
        outer = law.h * law.g1.c1 * np.diag((law.g1.k[1] + 1.0 / law.g1.a[2] ** 2) * np.eye(6)
                                             + law.g1.C_R @ (law.g1.K.T @ law.g1.K))
        np.testing.assert_allclose(hg[4:7], 5.0 * outer[0], rtol=1e-12)
    table2 = AerialManipulatorLaw(ControllerParams(joint_rate_kappa=None), native=False)
    np.testing.assert_allclose(np.diag(table2.g2.C_R), 1.5)
    assert row_hg(table2)[0:4].max() < 1.0 / 6.0      # the rule only raises
    with pytest.raises(ValueError, match="joint_rate_kappa"):
        AerialManipulatorLaw(ControllerParams(joint_rate_kappa=0.5), native=False)


def test_run_time_bound_keeps_the_largest_robust_term_within_the_bound(monkeypatch):
    """Spec 3.0 rule 1 at run time: with G G^T scaled by s, h c1 lambda_max(R^-1 K^T K) never exceeds
    the bound, and when the scaling engages it lands on the bound (the largest admissible s), in
    both loops, at random states; lambda_max is recomputed here from R^-1 itself."""
    import controller_service.aerial as A
    bound = 0.5
    law = AerialManipulatorLaw(ControllerParams(c_w=0.2, s_W=1.0, sampling_bound=bound, adaptation="off"),
                               PlantParams(), native=False)
    captured = []
    orig = rd2.loop_law

    def spy(m, g, *args, **kw):
        r = orig(m, g, *args, **kw)
        captured.append((g, r))
        return r

    monkeypatch.setattr(A, "loop_law", spy)
    rng = np.random.default_rng(11)
    scaled = 0
    for _ in range(10):
        law.step(0.37, _random_state(law.asm, rng), law.initial_state())
    for g, r in captured:
        lam = np.linalg.eigvals(r.Rinv @ g.KK).real.max()          # spectrum of R^-1 K^T K
        hg = law.h * g.c1 * lam
        assert hg <= bound * (1 + 1e-9)
        if r.G_scale < 1.0:
            scaled += 1
            assert hg == pytest.approx(bound, rel=1e-9)
    assert scaled >= 10          # s_W = 1 (the printed W) needs the scaling in most samples
