"""The fast path (one kinematic tree on its minimal coordinates, articulated-body algorithm)
against the Lagrange-multiplier form of the paper (Eq 5-6), which stays the reference.

On the constraint manifold both solve the same equations, so accelerations and multipliers agree
to round-off; the tests require 1e-10 at random states and loads (docs/dynamics.md, "The fast path").
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dynamics.aerial_manipulator import hover_thrust, set_plant_loads, true_assembly
from dynamics.assembly import Assembly, FixtureConstraint, WorldFixture
from dynamics.modules import PlantParams, arm_module, uav_module

TOL = 1e-10


def _on_manifold_state(asm: Assembly, rng, flip: bool = False) -> np.ndarray:
    """A random state satisfying every fixture: all bases share pose and velocity (module 0's)."""
    x = asm.initial_state()
    nq = asm.nq
    xi = rng.normal(size=4)
    xi /= np.linalg.norm(xi)
    rho, v = rng.normal(0.0, 2.0, 3), rng.normal(0.0, 2.0, 6)
    for m, mod in enumerate(asm.modules):
        o = asm.qoff[m]
        x[o:o + 3] = rho
        x[nq + o:nq + o + 6] = v
        x[asm.xi_slice(m)] = -xi if (flip and m > 0) else xi   # -xi is the same orientation
        nj = asm.nv[m] - 6
        x[o + 6:o + 6 + nj] = rng.uniform(-np.pi, np.pi, nj)
        x[nq + o + 6:nq + o + 6 + nj] = rng.normal(0.0, 3.0, nj)
    return x


def _random_loads(asm: Assembly, rng):
    L = asm.loads()
    for m in range(len(asm.modules)):
        L.base_wrench_body[m] = rng.normal(0.0, 20.0, 6)
        L.base_force_world[m] = rng.normal(0.0, 20.0, 3)
    L.gen_force[:] = rng.normal(0.0, 2.0, asm.nq)
    L.damping[:] = rng.uniform(0.0, 0.5, asm.nq)
    return L


def _close(a, b, what) -> float:
    """Max |a - b| relative to max(1, max |b|), asserted <= TOL; returned for the printout."""
    scale = max(1.0, float(np.max(np.abs(b))))
    err = float(np.max(np.abs(a - b)))
    assert err <= TOL * scale, f"{what}: max error {err:.3g} (scale {scale:.3g})"
    return err / scale


def _three_module_assembly(p: PlantParams) -> Assembly:
    """A UAV carrying two arms: a tree of two fixtures (the multipliers need the leaf peeling)."""
    uav, arm = uav_module(p, extra_mass=p.theta_M), arm_module(p, payload=True)
    arm2 = replace(arm, name="arm2")
    return Assembly([uav, arm, arm2], [FixtureConstraint("uav", "arm"), FixtureConstraint("arm2", "uav")],
                    gravity=p.gravity)


@pytest.mark.parametrize("flip", [False, True])
def test_fast_path_matches_lagrange_multipliers_at_random_states(flip):
    p = PlantParams()
    asm = true_assembly(p)
    rng = np.random.default_rng(11)
    eq, el = 0.0, 0.0
    for _ in range(200):
        x = _on_manifold_state(asm, rng, flip)
        L = _random_loads(asm, rng)
        assert asm.tree_applies(x)
        qdd_ref, lam_ref = asm.accel(x, L)
        qdd, lam = asm.accel_tree(x, L)
        eq = max(eq, _close(qdd, qdd_ref, "q_ddot"))
        el = max(el, _close(lam, lam_ref, "lambda"))
    print(f"\nfast path vs Lagrange multipliers, 200 random states (flip={flip}): q_ddot {eq:.2g}, lambda {el:.2g} (relative)")


def test_fast_path_matches_on_a_tree_of_two_fixtures():
    p = PlantParams()
    asm = _three_module_assembly(p)
    rng = np.random.default_rng(12)
    eq, el = 0.0, 0.0
    for _ in range(100):
        x = _on_manifold_state(asm, rng)
        L = _random_loads(asm, rng)
        qdd_ref, lam_ref = asm.accel(x, L)
        qdd, lam = asm.accel_tree(x, L)
        eq = max(eq, _close(qdd, qdd_ref, "q_ddot"))
        el = max(el, _close(lam, lam_ref, "lambda"))
    print(f"\nfast path vs Lagrange multipliers, UAV + two arms, 100 states: q_ddot {eq:.2g}, lambda {el:.2g} (relative)")


def test_step_follows_the_reference_trajectory():
    """1 s of 5 ms steps (10 RK4 substeps each) from a moving state: the fast step and the reference
    step (RK4 + Baumgarte + projection) stay together, and the fast path keeps r_lambda at round-off."""
    p = PlantParams()
    asm = true_assembly(p)
    rng = np.random.default_rng(13)
    x_fast = _on_manifold_state(asm, rng)
    x_fast[asm.nq:] *= 0.2
    x_fast[2 * asm.nq:] = asm.initial_state()[2 * asm.nq:]
    x_ref = x_fast.copy()
    L = asm.loads()
    for k in range(200):
        u = np.array([hover_thrust(p) + np.sin(0.05 * k)] * 4 + [0.2, -0.1, 0.05])
        set_plant_loads(L, asm, p, u, np.zeros(9))
        lam_fast = asm.step(x_fast, L, 5e-4, 10)
        lam_ref = asm.step_reference(x_ref, L, 5e-4, 10)
        assert lam_fast is not None and lam_ref is not None
    assert asm.tree_applies(x_fast)
    ex, el = _close(x_fast, x_ref, "x after 1 s"), _close(lam_fast, lam_ref, "lambda after 1 s")
    print(f"\nstep vs step_reference after 1 s: x {ex:.2g}, lambda {el:.2g} (relative), "
          f"residual {asm.residual_norm(x_fast):.2g} vs {asm.residual_norm(x_ref):.2g}")
    assert asm.residual_norm(x_fast) <= 1e-15    # the bases coincide by construction (round-off only)


def test_off_the_manifold_the_reference_step_runs_until_it_is_back():
    p = PlantParams()
    asm = true_assembly(p)
    L = asm.loads()
    set_plant_loads(L, asm, p, np.array([hover_thrust(p)] * 4 + [0.0] * 3), np.zeros(9))
    x = asm.initial_state()
    x[2] = 1e-3                                   # rho1_z != rho2_z
    assert not asm.tree_applies(x)
    x_ref = x.copy()
    asm.step(x, L, 5e-4, 10)
    asm.step_reference(x_ref, L, 5e-4, 10)
    np.testing.assert_array_equal(x, x_ref)       # off the manifold, step is the reference step
    for _ in range(10):
        asm.step(x, L, 5e-4, 10)
    assert asm.tree_applies(x), "Baumgarte terms and projection bring the state back to the manifold"


def test_without_a_tree_of_fixtures_step_is_the_reference():
    p = PlantParams()
    arm = arm_module(p, payload=True)
    asm = Assembly([arm], [WorldFixture("arm", position=(0.0, 0.0, 1.0))], gravity=p.gravity)
    x = asm.initial_state()
    x[asm.qoff[0] + 2] = 1.0
    x[6:9] = [0.3, -0.2, 0.5]
    L = asm.loads()
    assert not asm.tree_applies(x)
    with pytest.raises(ValueError, match="fast path does not apply"):
        asm.accel_tree(x, L)
    a, b = x.copy(), x.copy()
    np.testing.assert_array_equal(asm.step(a, L, 5e-4, 10), asm.step_reference(b, L, 5e-4, 10))
    np.testing.assert_array_equal(a, b)
