"""The aerial manipulator of the paper (Sec. 4.1, spec section 2) assembled from its two modules.

* ``true_assembly(p)``: the plant — UAV with the unknown extra mass theta_M, arm with the payload.
* ``nominal_assembly(p)``: the controller's model — the same modules without theta_M and payload.
* ``theta_regressor(asm, p, x)``: M_k, H_k of the estimated elements (spec 2.4), so that
  ``M_true = M0 + sum theta_k M_k`` exactly.
* ``plant_loads(...)``: rotor thrusts (saturated), joint torques, disturbances (spec 2.5), air
  damping and joint friction as constant-over-the-step loads.
* ``input_jacobian(p, x)``: J_u^T (nq x 7) with ``M q_ddot = H + J_u^T u + ...`` (Eq 66, 68).
"""
from __future__ import annotations

import numpy as np

from .assembly import Assembly, FixtureConstraint, Loads
from .modules import PlantParams, TreeModule, arm_module, theta_elements, uav_module
from .quaternion import to_matrix

N_U = 7  # [u_f (4), u_tau (3)]
N_W = 9  # [w_1f (3, world), w_1tau (3, UAV body), w_2tau (3, joints)]


def build_assembly(p: PlantParams, truth: bool, alpha: float = 20.0, beta: float = 20.0, projection: bool = True) -> Assembly:
    uav = uav_module(p, extra_mass=p.theta_M if truth else 0.0)
    arm = arm_module(p, payload=truth)
    return Assembly([uav, arm], [FixtureConstraint("uav", "arm")], gravity=p.gravity,
                    baumgarte_alpha=alpha, baumgarte_beta=beta, projection=projection)


def true_assembly(p: PlantParams, **kw) -> Assembly:
    return build_assembly(p, truth=True, **kw)


def nominal_assembly(p: PlantParams, **kw) -> Assembly:
    return build_assembly(p, truth=False, **kw)


def theta_regressor(asm: Assembly, p: PlantParams, x: np.ndarray):
    """Lists (M_k, H_k) of the four estimated elements at x."""
    out = []
    for module, el in theta_elements(p):
        out.append(asm.element_terms(module, el, x))
    return out


def saturate(u_f: np.ndarray, p: PlantParams):
    """Rotor thrusts clipped to [thrust_min, thrust_max] and the number clipped."""
    c = np.clip(u_f, p.thrust_min, p.thrust_max)
    return c, int(np.count_nonzero(c != u_f))


def set_plant_loads(loads: Loads, asm: Assembly, p: PlantParams, u: np.ndarray, w: np.ndarray, dissipation: bool = True) -> int:
    """Fill ``loads`` from the command u (7) and the disturbance w (9). Returns rotors clipped."""
    uav: TreeModule = asm.modules[0]
    u_f, nsat = saturate(np.asarray(u[:4], float), p)
    loads.clear()
    B = uav.rotor_wrench_map()
    # B u_f column by column in a fixed order (not a BLAS matmul, whose summation order depends on
    # the machine): the same bits as the FMU's compiled mapping (dynamics/comm_step.c)
    loads.base_wrench_body[0] = ((B[:, 0] * u_f[0] + B[:, 1] * u_f[1]) + B[:, 2] * u_f[2]) + B[:, 3] * u_f[3]
    loads.base_wrench_body[0, 0:3] += w[3:6]
    loads.base_force_world[0] = w[0:3]
    o = asm.qoff[1] + 6
    loads.gen_force[o:o + 3] = np.asarray(u[4:7], float) + w[6:9]
    if dissipation:
        loads.damping[0:3] = p.damping_force
        loads.damping[3:6] = p.damping_torque
        loads.damping[o:o + 3] = p.joint_friction
    else:
        loads.damping[:] = 0.0
    return nsat


def input_jacobian_T(asm: Assembly, p: PlantParams, x: np.ndarray) -> np.ndarray:
    """J_u^T (nq x 7): generalised force of the command u = [u_f, u_tau] (Eq 66, 68)."""
    uav: TreeModule = asm.modules[0]
    R = to_matrix(x[asm.xi_slice(0)])
    B = uav.rotor_wrench_map()
    JT = np.zeros((asm.nq, N_U))
    JT[0:3, 0:4] = R @ B[3:6]          # J_uf,T^T = T_R [0 0 1]^T 1^T
    JT[3:6, 0:4] = B[0:3]              # J_uf,R^T
    o = asm.qoff[1] + 6
    JT[o:o + 3, 4:7] = np.eye(3)
    return JT


def disturbance_jacobian_T(asm: Assembly, x: np.ndarray) -> np.ndarray:
    """Generalised force of the disturbance w = [w_1f (world), w_1tau (body), w_2tau] (nq x 9)."""
    G = np.zeros((asm.nq, N_W))
    G[0:3, 0:3] = np.eye(3)
    G[3:6, 3:6] = np.eye(3)
    o = asm.qoff[1] + 6
    G[o:o + 3, 6:9] = np.eye(3)
    return G


def paper_W(s_W: float = 1.0) -> np.ndarray:
    """The controller's disturbance mapper W (15 x 15, spec 2.5 / paper Sec. 4.1), torque blocks scaled by s_W."""
    d = np.concatenate([np.ones(3), 0.5 * s_W * np.ones(3), np.ones(3), 0.5 * s_W * np.ones(3), 0.05 * s_W * np.ones(3)])
    return np.diag(d)


def hover_thrust(p: PlantParams, truth: bool = True) -> float:
    """Per-rotor thrust that balances the weight of the whole system."""
    m = p.m_uav + p.m_mount + p.m_link1 + p.m_link2 + p.m_link3
    if truth:
        m += p.theta_M + p.payload_mass
    return m * p.gravity / 4.0
