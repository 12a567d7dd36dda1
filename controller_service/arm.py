"""RD2 on a second assembly from the same modules: the 3-DOF arm on a fixed base (paper F1).

No new derivation: the arm module of ``dynamics.modules`` (the same one the aerial manipulator
uses), its floating base held to the world by a :class:`~dynamics.assembly.WorldFixture`
constraint, and the generic law :func:`controller_service.rd2.loop_law` unchanged. The law
therefore sees a *constrained* assembly: ``nq = 9`` (base 6 + joints 3), ``J_lambda`` 6 x 9,
``nxi = 4``.

* True plant: the arm with the payload of spec 2.4 (point mass 0.25 kg at ``l4 + d_p`` on link 3);
  the controller's model: the arm without it.
* ``theta = [theta_m1, theta_m2, theta_i]``: the three arm elements of
  :func:`dynamics.modules.theta_elements`; the payload maps exactly onto
  ``[-0.0625, 0.3125, 7.8125e-4]`` (``PlantParams.theta_true()[1:]``).
* Output ``y = delta`` (3), input ``u_tau`` (3): fully actuated, the square system
  ``[J_h; J_lambda]`` of Eq 25 is 9 x 9 and there are no internal states (``S_i`` is 0 x 9).
* ``W`` (9 x 3): ``W_joint I`` on the joint rows (model §2.5's ``w_2tau`` block, 0.05), zero on the
  base rows. Gains: Table 2's ``k``, ``K = diag(2,2,2)^0.5``, ``C_R = 1.5 I``, ``c1 = 2``,
  ``Gamma = 0.5 diag(1e2, 1e2, 1e5)`` (Table 2's entries for the three elements).
* Reference (``reference``): ``"periodic"`` (default) ``r_delta = [w3 t, a sin(w2 t), a sin(w2 t)]``,
  the spec 3.1 joint reference with ``w3 = 1.5``, ``w2 = 1``, ``a = 1`` rad (configurable), or
  ``"regulation"``: the constant ``set_point``.

The law is a pure step ``ArmLaw(params).step(t, x, state, ws) -> (u, new_state, telemetry)``, its
per-step scratch in an :class:`ArmWorkspace` the caller owns (``law.workspace()``; the law is the
immutable model, the workspace its data, as Pinocchio's Model/Data and the aerial law's
``LawWorkspace``);
:func:`cosim.arm_loop.run_arm_closed_loop` steps it with the true plant (RK4 at 0.5 ms, zero-order
hold over the control period; joint friction on or off). See docs/controller_arm.md.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from dynamics.assembly import Assembly, WorldFixture
from dynamics.modules import PlantParams, arm_module, theta_elements

from interfaces.contract import named_slices

from .rd2 import LoopGains, LoopInputs, LoopModel, LoopOptions, loop_law, project_box

#: the fixed-base arm's q (and q_dot): the base (rho world 3, phi body 3), then the joints
Q_ARM = named_slices(("rho", 3), ("phi", 3), ("delta", 3))
N_Q = Q_ARM["delta"].stop   # 9
N_X = 2 * N_Q + 4           # q (9), q_dot (9), xi (4)
I_DELTA = np.r_[Q_ARM["delta"]]

FLAG_PROJECTED = 1 << 1
FLAG_BOUND_EXCEEDED = 1 << 2
FLAG_G_SCALED = 1 << 5


@dataclass(frozen=True)
class ArmParams:
    """Options of the fixed-base arm controller (defaults: Table 2 where it applies)."""

    rate_hz: float = 1000.0
    c_w: float = 0.1
    c1: float = 2.0
    k: tuple = (0.1, 0.75, 0.05, 0.05, 0.25)
    K_diag: tuple = (2.0, 2.0, 2.0)          # K = diag(K_diag)^0.5
    C_R_scale: float = 1.5                   # C_R = C_R_scale I
    W_joint: float = 0.05                    # W = W_joint I on the joint rows (spec w_2tau block)
    Gamma_diag: tuple = (50.0, 50.0, 5.0e4)  # 0.5 diag(1e2, 1e2, 1e5)
    theta_hat0: tuple = (0.0, 0.0, 0.0)
    adaptation: str = "projection"           # "projection" | "literal" | "off"
    theta_bounds: tuple = ((-0.2, 0.2), (0.0, 1.0), (0.0, 0.01))  # spec 3.0
    sampling_bound: float = 0.95
    enforce_sampling_bound: bool = True      # scale G G^T down at run time (rd2.loop_law)
    reference: str = "periodic"              # "periodic" | "regulation"
    ref_rate: float = 1.5                    # w3: r_delta1 = w3 t
    ref_amplitude: float = 1.0               # a: r_delta2 = r_delta3 = a sin(w2 t)
    ref_omega: float = 1.0                   # w2
    set_point: tuple = (0.0, 0.0, 0.0)       # the "regulation" reference

    @property
    def h(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class ArmState:
    e_I: np.ndarray
    theta_hat: np.ndarray
    k: int = 0


@dataclass
class ArmTelemetry:
    e_I: np.ndarray               # the integral error used at this sample
    joint_error: np.ndarray       # e_P = delta - r
    joint_rate_error: np.ndarray  # e_D
    theta_hat: np.ndarray
    hg: float                     # h c1 lambda_max(R^-1 K^T K) (spec 3.0 rule 1)
    G_scale: float
    flags: int


def fixed_arm_assembly(p: PlantParams, payload: bool, projection: bool = True, position=(0.0, 0.0, 0.0),
                       alpha: float = 20.0, beta: float = 20.0) -> Assembly:
    """The arm module on a floating base held to the world (nq = 9, 6 constraint rows)."""
    return Assembly([arm_module(p, payload=payload, floating=True)], [WorldFixture("arm", tuple(position))],
                    gravity=p.gravity, baumgarte_alpha=alpha, baumgarte_beta=beta, projection=projection)


def arm_elements(p: PlantParams) -> tuple:
    """The three arm elements of theta_elements: theta = [theta_m1, theta_m2, theta_i]."""
    return tuple(e for e in theta_elements(p) if e[0] == "arm")


class ArmWorkspace:
    """The scratch one :class:`ArmLaw` step fills: the model-term evaluator's buffers (M0, H0,
    J_lambda, ..., the regressor; ``Assembly.element_set``). A caller that steps the law repeatedly
    owns one (``law.workspace()``) and passes it to ``step``; concurrent callers each own theirs."""

    __slots__ = ("terms",)

    def __init__(self, law: "ArmLaw"):
        self.terms = law.asm.element_set(law.elements)


class ArmLaw:
    """The generic RD2 loop configured for the fixed-base arm. Immutable after construction (its
    scratch lives in an :class:`ArmWorkspace`)."""

    def __init__(self, params: ArmParams = ArmParams(), plant: Optional[PlantParams] = None):
        if params.adaptation not in ("projection", "literal", "off"):
            raise ValueError(f"arm.adaptation = {params.adaptation!r}: expected 'projection', 'literal' or 'off'")
        if params.reference not in ("periodic", "regulation"):
            raise ValueError(f"arm.reference = {params.reference!r}: expected 'periodic' or 'regulation'")
        self.p = params
        self.plant = plant or PlantParams()
        self.asm = fixed_arm_assembly(self.plant, payload=False, projection=False)
        assert self.asm.nq == N_Q and self.asm.nlam == 6
        self.elements = arm_elements(self.plant)
        self.h = params.h
        self.g = LoopGains(tuple(params.k), np.diag(np.sqrt(np.asarray(params.K_diag, float))),
                           params.C_R_scale * np.eye(3), params.c_w, params.c1)
        self.enforce = params.sampling_bound if params.enforce_sampling_bound else None
        self.Gamma_inv = np.diag(1.0 / np.asarray(params.Gamma_diag, float))
        self.opt = LoopOptions(self.Gamma_inv, self.h, params.adaptation == "literal", params.c_w, self.enforce)
        self.bounds = np.asarray(params.theta_bounds, float)
        self.Jh = np.zeros((3, N_Q)); self.Jh[:, I_DELTA] = np.eye(3)
        self.JuT = self.Jh.T.copy()
        self.W = params.W_joint * self.Jh.T
        self.Si = np.zeros((0, N_Q))
        self.qdd_i = np.zeros(0)
        self.bh = np.zeros(3)

    # ------------------------------------------------------------------ reference
    def reference(self, t: float) -> np.ndarray:
        """3 x 3: r_delta, its first and second derivatives."""
        p = self.p
        if p.reference == "regulation":
            r = np.zeros((3, 3)); r[0] = p.set_point
            return r
        a, w, w3 = p.ref_amplitude, p.ref_omega, p.ref_rate
        s, c = np.sin(w * t), np.cos(w * t)
        return np.array([[w3 * t, a * s, a * s],
                         [w3, a * w * c, a * w * c],
                         [0.0, -a * w * w * s, -a * w * w * s]])

    def workspace(self) -> ArmWorkspace:
        """A new scratch workspace for :meth:`step` (one per caller that steps this law)."""
        return ArmWorkspace(self)

    # ------------------------------------------------------------------ model
    def model(self, x: np.ndarray, theta: np.ndarray, copy: bool = True,
              ws: Optional[ArmWorkspace] = None) -> LoopModel:
        """The loop's model terms at x: M, H at theta (certainty equivalence) or nominal (literal),
        evaluated into ``ws`` (None: a workspace for this call). ``copy=False`` (the step's hot path)
        leaves views of the workspace's buffers, which its next evaluation overwrites."""
        M0, H0, J, Jd, _, Mk, Hk = (ws or self.workspace()).terms(x)
        if self.p.adaptation != "literal":
            M = M0 + (theta @ Mk.reshape(len(theta), -1)).reshape(M0.shape)
            H = H0 + Hk @ theta
        else:
            M, H = M0.copy(), H0.copy()
        if copy:
            J, Jd, Hk, Mk = J.copy(), Jd.copy(), Hk.copy(), Mk.copy()
        return LoopModel(np.linalg.inv(M), H, J, Jd, self.JuT, self.Jh, self.bh,
                         self.Si, self.qdd_i, Hk, Mk, self.W)

    def initial_state(self) -> ArmState:
        return ArmState(e_I=np.zeros(3), theta_hat=np.asarray(self.p.theta_hat0, float).copy())

    # ------------------------------------------------------------------ the law
    def step(self, t: float, x: np.ndarray, state: ArmState, ws: Optional[ArmWorkspace] = None):
        """One sample: (joint torques u (3), new state, ArmTelemetry).

        ``ws``: the caller's workspace (``self.workspace()``); None makes one for this call."""
        x = np.asarray(x, float)
        if x.shape != (N_X,) or not np.all(np.isfinite(x)):
            raise ValueError(f"arm measurement must be {N_X} finite values [q (9), q_dot (9), xi (4)]")
        p, h = self.p, self.h
        th = state.theta_hat
        m = self.model(x, th, copy=False, ws=ws)
        r = self.reference(t)
        eP = x[I_DELTA] - r[0]
        eD = x[N_Q + I_DELTA] - r[1]
        res = loop_law(m, self.g, LoopInputs(state.e_I, eP, eD, r[2], th), self.opt)
        flags = 0
        th_new = th
        if p.adaptation != "off":
            th_new = th + h * res.theta_dot
            if p.adaptation == "projection":
                th_new, proj = project_box(th_new, self.bounds)
                flags |= FLAG_PROJECTED if proj else 0
        if res.G_scale < 1.0:
            flags |= FLAG_G_SCALED
        if res.hg > 1.0:
            flags |= FLAG_BOUND_EXCEEDED
        new = replace(state, e_I=state.e_I + h * eP, theta_hat=th_new, k=state.k + 1)
        return res.u, new, ArmTelemetry(state.e_I, eP, eD, th_new, res.hg, res.G_scale, flags)


def arm_initial_state(delta0=(0.0, 0.0, 0.0), delta_dot0=(0.0, 0.0, 0.0)) -> np.ndarray:
    x = np.zeros(N_X)
    x[I_DELTA] = delta0
    x[N_Q + I_DELTA] = delta_dot0
    x[2 * N_Q] = 1.0
    return x


# ----------------------------------------------------------------------------- predicted decay
def sampled_error_matrix(g: LoopGains, h: float, Rinv: Optional[np.ndarray] = None) -> np.ndarray:
    """The one-period map of the sampled law's error system at a set point with the exact model:
    e_D_dot = psi_k = -c1 R^-1 K^T K eps_k held over the period (zero-order hold of the torque that
    realises it), e_I integrated by the controller's Euler step. e = [e_I, e_P, e_D] (3 n_y)."""
    n = g.K.shape[0]
    Rinv = g.base_Rinv if Rinv is None else Rinv
    ki, kp = g.k[0], g.k[1]
    B = -g.c1 * Rinv @ g.KK
    I, Z = np.eye(n), np.zeros((n, n))
    Kpsi = np.hstack([ki * B, kp * B, B])                  # psi = Kpsi e
    A = np.block([[I, h * I, Z], [Z, I, h * I], [Z, Z, I]])
    A[n:2 * n] += 0.5 * h * h * Kpsi
    A[2 * n:] += h * Kpsi
    return A


def continuous_error_matrix(g: LoopGains, Rinv: Optional[np.ndarray] = None) -> np.ndarray:
    """e_dot = A e of the ideal (continuous) error system: [e_P; e_D; psi_PID]."""
    n = g.K.shape[0]
    Rinv = g.base_Rinv if Rinv is None else Rinv
    B = -g.c1 * Rinv @ g.KK
    A = np.zeros((3 * n, 3 * n))
    A[0:n, n:2 * n] = np.eye(n); A[n:2 * n, 2 * n:] = np.eye(n)
    A[2 * n:] = np.hstack([g.k[0] * B, g.k[1] * B, B])
    return A


def predicted_decay_rate(g: LoopGains, h: Optional[float] = None, Rinv: Optional[np.ndarray] = None) -> float:
    """The slowest decay rate (1/s, negative) of the error system: max Re(eig(A)) in continuous time,
    or max ln|z| / h of the sampled map when h is given."""
    if h is None:
        return float(np.max(np.real(np.linalg.eigvals(continuous_error_matrix(g, Rinv)))))
    z = np.linalg.eigvals(sampled_error_matrix(g, h, Rinv))
    return float(np.max(np.log(np.abs(z))) / h)


def set_point_Rinv(law: ArmLaw, delta, theta) -> np.ndarray:
    """R_eps^-1 of Eq 57 as the law evaluates it at rest at joint angles ``delta`` with the model at
    ``theta`` (including a run-time scaling of G G^T, if the sampling bound forces one)."""
    x = arm_initial_state(delta)
    m = law.model(x, np.asarray(theta, float))
    z = np.zeros(3)
    res = loop_law(m, law.g, LoopInputs(z, z, z, z, np.asarray(theta, float)), law.opt)
    return res.Rinv


def gravity_stiffness(asm: Assembly, delta, torque, eps: float = 1e-6) -> np.ndarray:
    """D = d q_ddot_joints / d delta (3 x 3) of ``asm`` at rest at ``delta`` under the held joint
    torque ``torque`` (central differences; the base stays on its constraint)."""
    loads = asm.loads()
    loads.clear()
    loads.damping[:] = 0.0
    loads.gen_force[I_DELTA] = torque
    D = np.zeros((3, 3))
    for j in range(3):
        cols = []
        for s in (1.0, -1.0):
            d = np.array(delta, float)
            d[j] += s * eps
            qdd, _ = asm.accel(arm_initial_state(d), loads)
            cols.append(qdd[I_DELTA])
        D[:, j] = (cols[0] - cols[1]) / (2 * eps)
    return D


def zoh_error_matrix(g: LoopGains, h: float, D: np.ndarray, Rinv: Optional[np.ndarray] = None) -> np.ndarray:
    """The one-period map of the sampled law with the plant's first-order response inside the period.

    At the sample the exact model realises ``e_D_dot = psi_k``; with the torque held, the joint
    accelerations then drift with the configuration, ``e_D_dot(t) = psi_k + D (e_P(t) - e_P,k)``
    (``D`` from :func:`gravity_stiffness`; velocity terms are second order at rest). This linear
    ODE over one period is discretised exactly (matrix exponential); e_I takes the controller's
    Euler step. ``D = 0`` gives :func:`sampled_error_matrix`.
    """
    from scipy.linalg import expm
    n = g.K.shape[0]
    Rinv = g.base_Rinv if Rinv is None else Rinv
    B = -g.c1 * Rinv @ g.KK
    Kpsi = np.hstack([g.k[0] * B, g.k[1] * B, B])
    I, Z = np.eye(n), np.zeros((n, n))
    # augmented [e_P, e_D, v]: e_P' = e_D, e_D' = D e_P + v, v' = 0, with v = psi_k - D e_P,k
    Aa = np.block([[Z, I, Z], [D, Z, I], [Z, Z, Z]])
    E = expm(Aa * h)
    Phi, Gam = E[0:2 * n, 0:2 * n], E[0:2 * n, 2 * n:3 * n]
    V = Kpsi.copy()
    V[:, n:2 * n] -= D                                      # v = Kpsi e - D e_P
    A = np.zeros((3 * n, 3 * n))
    A[0:n, 0:n] = I; A[0:n, n:2 * n] = h * I
    A[n:3 * n, n:3 * n] = Phi
    A[n:3 * n] += Gam @ V
    return A


def decay_rate_of(A: np.ndarray, h: float) -> float:
    """max ln|z| / h over the eigenvalues z of a one-period map."""
    return float(np.max(np.log(np.abs(np.linalg.eigvals(A)))) / h)
