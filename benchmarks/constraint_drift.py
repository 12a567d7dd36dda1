"""Constraint drift of the fixture constraint (Eq 69, spec 2.3) over long runs.

The true plant (UAV + theta_M, arm + payload) hovers under a simple stabilising controller for
600 s, stepped the way the plant is stepped in production: one ``Assembly.step`` call per 5 ms
communication step with ``nsub = 10`` RK4 sub-steps of 0.5 ms, loads held constant over the call
(zero-order hold), coordinate projection once per call. Two runs:

* ``hover``: rotor thrusts from a geometric hover controller (position PD -> thrust direction,
  attitude PD -> rotor torques, solved exactly through the 4x4 rotor map of spec 2.1), joint PD to
  delta = 0, air damping and joint friction on;
* ``hover+joint_torque``: the same with an oscillating joint torque added,
  ``u_tau += 0.1 [sin 3t, sin 5t, sin 7t]`` N m.

Printed per run: the max constraint residual |r_lambda|_inf (m and quaternion units), the max
quaternion norm error, and the energy balance ``E(T) - E(0) - W`` where ``W`` is the work of all
loads (thrusts, joint torques, damping; Simpson's rule per 5 ms step, sampling the power
``Q(x) . q_dot`` at the start, the midpoint and the end of each step, which is exact to O(h^4)
because the loads only jump at step boundaries). The last line is the project's yardstick:

    constraint_residual_max_600s: <number> 1

A third run repeats the second without the coordinate projection (Baumgarte terms only), for
comparison. Wall time ~4 min for 600 s (about 90 s per projected run on one core: the work
bookkeeping costs a half step extra per step).

Run: ``.venv/bin/python benchmarks/constraint_drift.py [--duration 600]``. The tests
(``tests/test_dynamics_physics.py``) import :func:`run` for a 60 s version.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

import numpy as np

from dynamics.aerial_manipulator import hover_thrust, set_plant_loads, true_assembly
from dynamics.modules import PlantParams
from dynamics.quaternion import qconj, qmul, to_matrix

H_COMM = 5e-3   # communication step (s), the controller's 200 Hz
H_INT = 0.5e-3  # RK4 step (s), spec 3 "plant integration step"
NSUB = int(round(H_COMM / H_INT))


@dataclass
class DriftResult:
    name: str
    duration: float
    residual_max: float        # max |r_lambda|_inf over the run (m / quaternion units)
    quat_norm_err_max: float   # max ||xi| - 1| over both quaternions
    energy_change: float       # E(T) - E(0) (J)
    work: float                # work of the loads (J)
    energy_balance: float      # E(T) - E(0) - W (J)
    max_tilt: float            # max angle between UAV body z and world z (rad)
    max_pos_err: float         # max |rho1| (m)
    max_joint_err: float       # max |delta|_inf (rad)
    wall: float                # wall time (s)


def residual_inf(x: np.ndarray) -> float:
    """|r_lambda|_inf of Eq 69 for the aerial manipulator's state layout, in numpy (independent of
    the kernel's ``constraints``): rho1 - rho2 and the vector part of xi1 (x) conj(xi2)."""
    e = qmul(x[30:34], qconj(x[34:38]))
    return float(max(np.max(np.abs(x[0:3] - x[6:9])), np.max(np.abs(e[1:]))))


def _cross(a, b) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class HoverController:
    """u = [u_f (4), u_tau (3)] holding rho1 = 0, yaw = 0, delta = 0 (a test controller, not RD2).

    Position PD -> desired world force F; thrust direction b3 = F/|F|, yaw 0; attitude error
    e_R = vee(Rd^T R - R^T Rd)/2 -> body torque -5 e_R - 1 omega1; collective thrust F . R e_z; the
    4x4 rotor map [tau; f_z] = B u_f (spec 2.1) solved exactly. Joints: PD to 0 (+ oscillation).
    """

    def __init__(self, asm, p: PlantParams, joint_osc: bool = False):
        self.m_tot = 4.0 * hover_thrust(p, truth=True) / p.gravity
        self.g = p.gravity
        self.B_inv = np.linalg.inv(asm.modules[0].rotor_wrench_map()[[0, 1, 2, 5]])
        self.joint_osc = joint_osc

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        rho, rho_d = x[0:3], x[15:18]
        w, delta, delta_d = x[18:21], x[12:15], x[27:30]
        R = to_matrix(x[30:34])
        F = self.m_tot * (np.array([0.0, 0.0, self.g]) - 4.0 * rho - 4.0 * rho_d)
        b3 = F / np.linalg.norm(F)
        b2 = _cross(b3, (1.0, 0.0, 0.0))
        b2 /= np.linalg.norm(b2)
        Rd = np.column_stack([_cross(b2, b3), b2, b3])
        E = 0.5 * (Rd.T @ R - R.T @ Rd)
        tau = -5.0 * np.array([E[2, 1], E[0, 2], E[1, 0]]) - 1.0 * w
        u_f = self.B_inv @ np.r_[tau, F @ R[:, 2]]
        u_tau = -0.2 * delta - 0.02 * delta_d
        if self.joint_osc:
            u_tau = u_tau + 0.1 * np.sin(np.array([3.0, 5.0, 7.0]) * t)
        return np.r_[u_f, u_tau]


class PlantLoads:
    """``set_plant_loads(loads, asm, p, u, w=0)`` with the rotor map computed once.

    (``set_plant_loads`` rebuilds ``rotor_wrench_map()`` on every call, ~0.3 ms, more than the ten
    RK4 sub-steps of a 5 ms step; :func:`run` checks this copy against it on the first step.)
    """

    def __init__(self, asm, p: PlantParams, loads):
        self.p, self.loads = p, loads
        self.B = asm.modules[0].rotor_wrench_map()
        self.o = asm.qoff[1] + 6
        set_plant_loads(loads, asm, p, np.zeros(7), np.zeros(9))  # damping, friction

    def __call__(self, u: np.ndarray) -> None:
        u_f = np.clip(u[:4], self.p.thrust_min, self.p.thrust_max)
        self.loads.base_wrench_body[0] = self.B @ u_f
        self.loads.gen_force[self.o:self.o + 3] = u[4:7]


def run(duration: float = 600.0, joint_osc: bool = False, energy: bool = True,
        p: PlantParams | None = None, projection: bool = True) -> DriftResult:
    """Hover the true plant for ``duration`` seconds; return the drift figures."""
    p = p or PlantParams()
    asm = true_assembly(p, projection=projection)
    loads = asm.loads()
    x = asm.initial_state()
    w0 = np.zeros(9)
    n = int(round(duration / H_COMM))
    E0 = asm.energy(x)
    work = 0.0
    res = qerr = perr = jerr = 0.0
    cos_tilt = 1.0
    nq = asm.nq
    xm = np.empty_like(x)
    ctrl = HoverController(asm, p, joint_osc)
    fill = PlantLoads(asm, p, loads)
    ref = asm.loads()
    u = ctrl(x, 0.0)
    set_plant_loads(ref, asm, p, u, w0)
    fill(u)
    for a, b in ((ref.base_wrench_body, loads.base_wrench_body), (ref.base_force_world, loads.base_force_world),
                 (ref.gen_force, loads.gen_force), (ref.damping, loads.damping)):
        np.testing.assert_array_equal(a, b)
    t0 = time.perf_counter()
    for k in range(n):
        fill(ctrl(x, k * H_COMM))
        if energy:
            P0 = loads.generalised(x) @ x[nq:2 * nq]
            xm[:] = x
            if asm.step(xm, loads, H_INT, NSUB // 2) is None:
                raise FloatingPointError(f"step failed at t = {k * H_COMM}")
            Pm = loads.generalised(xm) @ xm[nq:2 * nq]
        if asm.step(x, loads, H_INT, NSUB) is None:
            raise FloatingPointError(f"step failed at t = {k * H_COMM}")
        if energy:
            P1 = loads.generalised(x) @ x[nq:2 * nq]
            work += H_COMM / 6.0 * (P0 + 4.0 * Pm + P1)
        res = max(res, residual_inf(x))
        xi1, xi2 = x[30:34], x[34:38]
        qerr = max(qerr, abs(float(np.sqrt(xi1 @ xi1)) - 1.0), abs(float(np.sqrt(xi2 @ xi2)) - 1.0))
        cos_tilt = min(cos_tilt, 1.0 - 2.0 * (xi1[1] ** 2 + xi1[2] ** 2))  # R_zz of xi1
        perr = max(perr, float(np.sqrt(x[0:3] @ x[0:3])))
        jerr = max(jerr, float(np.max(np.abs(x[12:15]))))
    wall = time.perf_counter() - t0
    tilt = float(np.arccos(np.clip(cos_tilt, -1.0, 1.0)))
    dE = asm.energy(x) - E0
    np.testing.assert_allclose(residual_inf(x), asm.residual_norm(x), rtol=0, atol=1e-15)  # = kernel's r_lambda
    name = "hover+joint_torque" if joint_osc else "hover"
    return DriftResult(name, duration, res, qerr, dE, work if energy else float("nan"),
                       dE - work if energy else float("nan"), tilt, perr, jerr, wall)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="simulated seconds per run (default 600)")
    args = ap.parse_args(argv)
    worst = 0.0
    for osc in (False, True):
        r = run(args.duration, joint_osc=osc)
        worst = max(worst, r.residual_max)
        print(f"{r.name:>20}: T = {r.duration:g} s, residual max {r.residual_max:.3e}, "
              f"|xi|-1 max {r.quat_norm_err_max:.1e}, E(T)-E(0) {r.energy_change:+.6e} J, "
              f"work {r.work:+.6e} J, balance {r.energy_balance:+.3e} J, "
              f"max tilt {r.max_tilt:.3f} rad, max |rho1| {r.max_pos_err:.3f} m, "
              f"max |delta| {r.max_joint_err:.3f} rad, wall {r.wall:.1f} s")
    # Baumgarte alone (no projection), for comparison with the projected runs above
    r = run(args.duration, joint_osc=True, energy=False, projection=False)
    print(f"{'no projection':>20}: residual max {r.residual_max:.3e} (Baumgarte alpha = beta = 20 1/s only)")
    print(f"constraint_residual_max_{args.duration:g}s: {worst:.3e} 1")
    return 0


if __name__ == "__main__":
    sys.exit(main())
