"""The stabilizable model set: the estimate kept where the sampled joint rows are stable on every
physical plant (docs/controller.md, "A payload of 0 kg: the model kept stabilizing").

Under certainty equivalence the joint torques are the model's inertia times the commanded joint
acceleration, so a plant ``kappa`` times lighter than the model (in the joint rows) sees the
design's loop gain ``g`` multiplied by ``kappa``. A sampled first-order row
``eps_(k+1) = (1 - h g kappa) eps_k`` is stable only for ``h g kappa < 2`` (the zero-order-hold
limit; K. J. Astrom and B. Wittenmark, *Computer-Controlled Systems*, 3rd ed., 1997, Ch. 2). The
paper's update does not identify the payload (issue 13, item 1): its estimate lands near the same
values whatever the payload, so with no payload the model is up to 20 times heavier than the plant
and the joint rows oscillate at the Nyquist frequency, torques alternating sign each sample.

Every physical plant is at least as heavy as the arm without a payload (a payload adds inertia:
the nominal assembly, theta = theta_hat0 for the arm's elements). With ``L(theta)`` the joint block
of the model's ``M^-1 Phi_lambda`` (its joint-space inverse inertia, Eq 6),

    kappa_phys(theta) = lambda_max(L(theta_arm = 0) L(theta)^-1)

bounds the plant-to-model ratio for every physical plant. The set

    S = {theta in the box : h g_joint kappa_phys(theta) <= 2}

contains every model under which the sampled joint rows of every physical plant stay within the
zero-order-hold limit. After each update the estimate is moved, when it left S, along the segment
toward theta_hat0 (inside S: kappa_phys = 1 there) to the boundary of S (bisection on the segment).
Only the elements that act on the joints move (theta_M, at the UAV's centre of mass, is left).
S is not shown convex, so this is not the orthogonal projection of Ioannou & Sun (1996, Sec. 8.5);
it only ever moves the estimate toward theta_hat0, so the estimate stays bounded.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from .aerial_layout import I_DELTA, Y2, YFA
from .lapack import lapack as _lapack   # scipy on first use: the orchestrator imports this module to validate a scenario

_JOINTS = np.asarray(I_DELTA)
_COLS = np.arange(len(_JOINTS))

#: the zero-order-hold limit of a sampled first-order row: h g kappa < 2
ZOH_LIMIT = 2.0
#: bisection steps on the segment toward theta_hat0 (resolution 2^-12 of the step)
BISECTION_STEPS = 12


def _chol_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A^-1 B for a symmetric positive definite A (LAPACK dpotrf/dpotrs)."""
    c, info = _lapack().dpotrf(A, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError("the model's mass matrix is not positive definite")
    return _lapack().dpotrs(c, B, lower=1)[0]


def joint_inverse_inertia(M: np.ndarray, J: np.ndarray) -> np.ndarray:
    """The joint block (3 x 3) of M^-1 Phi_lambda = M^-1 - M^-1 J^T (J M^-1 J^T)^-1 J M^-1 (Eq 5, 6):
    the joint accelerations per unit joint torque. M (nq x nq) SPD, J (n_lambda x nq); one Cholesky
    factor of M solved for the joint columns and J^T only."""
    nd = len(_JOINTS)
    rhs = np.zeros((M.shape[0], nd + J.shape[0]))
    rhs[_JOINTS, _COLS] = 1.0
    rhs[:, nd:] = J.T
    B = _chol_solve(M, rhs)
    BJd = B[_JOINTS, nd:]                       # rows delta of M^-1 J^T
    L = B[_JOINTS, :nd]
    if J.shape[0]:
        L = L - BJd @ _chol_solve(J @ B[:, nd:], BJd.T)
    return 0.5 * (L + L.T)


def _lambda_max_sym3(S: np.ndarray) -> float:
    """Largest eigenvalue of a symmetric 3 x 3 matrix in closed form (the trigonometric solution of
    the characteristic cubic; O. K. Smith, "Eigenvalues of a symmetric 3 x 3 matrix", CACM 4(4), 1961)."""
    q = (S[0, 0] + S[1, 1] + S[2, 2]) / 3.0
    p1 = S[0, 1] ** 2 + S[0, 2] ** 2 + S[1, 2] ** 2
    p2 = (S[0, 0] - q) ** 2 + (S[1, 1] - q) ** 2 + (S[2, 2] - q) ** 2 + 2.0 * p1
    if p2 <= 1e-300:
        return q
    p = math.sqrt(p2 / 6.0)
    B = (S - q * np.eye(3)) / p
    r = 0.5 * (B[0, 0] * (B[1, 1] * B[2, 2] - B[1, 2] * B[2, 1]) - B[0, 1] * (B[1, 0] * B[2, 2] - B[1, 2] * B[2, 0])
               + B[0, 2] * (B[1, 0] * B[2, 1] - B[1, 1] * B[2, 0]))
    phi = math.acos(min(1.0, max(-1.0, r))) / 3.0
    return q + 2.0 * p * math.cos(phi)


def plant_to_model_ratio(L_light: np.ndarray, L_model: np.ndarray) -> float:
    """lambda_max(L_model^-1 L_light): how many times lighter than the model the lightest plant is
    in the joint rows (both 3 x 3 symmetric positive definite). With L_model = C C^T it is the
    largest eigenvalue of the symmetric C^-1 L_light C^-T."""
    C = np.linalg.cholesky(L_model)
    Ci = _lapack().dtrtri(C, lower=1)[0]
    return _lambda_max_sym3(Ci @ L_light @ Ci.T)


class StabilizableModels:
    """The set S of the module docstring for one law.

    Args:
        g_joint: the design's largest joint-row loop gain c1 (k_p + 1/a3^2 + C_R KK) (1/s), without G.
        h: the control period (s).
        theta0: theta_hat0 (n_theta,), the point the estimate is moved toward.
        joint_elements: (n_theta,) bool, the elements that act on the joints (the others stay).
    """

    def __init__(self, g_joint: float, h: float, theta0: np.ndarray, joint_elements: np.ndarray):
        if not (g_joint > 0 and h > 0):
            raise ValueError(f"stabilizable model set: g_joint = {g_joint}, h = {h}: expected > 0")
        self.kappa_max = ZOH_LIMIT / (h * g_joint)
        self.theta0 = np.asarray(theta0, float)
        self.move = np.asarray(joint_elements, bool)
        self.light = np.where(self.move, 0.0, self.theta0)   # the arm without a payload

    def _model(self, theta, M0, Mk, J) -> np.ndarray:
        return joint_inverse_inertia(M0 + (theta @ Mk.reshape(len(theta), -1)).reshape(M0.shape), J)

    def contains(self, theta, M0, Mk, J) -> bool:
        """Whether theta is in S at the configuration of M0, Mk, J (as in :meth:`project`)."""
        L_light = self._model(self.light, M0, Mk, J)
        return plant_to_model_ratio(L_light, self._model(np.asarray(theta, float), M0, Mk, J)) <= self.kappa_max

    def project(self, theta: np.ndarray, M0: np.ndarray, Mk: np.ndarray, J: np.ndarray):
        """(theta in S, moved?) at the configuration whose nominal M0 (nq x nq), element terms Mk
        (n_theta x nq x nq) and constraint Jacobian J (n_lambda x nq) are given."""
        theta = np.asarray(theta, float)
        L_light = self._model(self.light, M0, Mk, J)
        if plant_to_model_ratio(L_light, self._model(theta, M0, Mk, J)) <= self.kappa_max:
            return theta, False
        d = np.where(self.move, theta - self.theta0, 0.0)
        lo, hi = 0.0, 1.0          # theta - s d: s = 0 outside S, s = 1 at theta_hat0 (inside)
        for _ in range(BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            if plant_to_model_ratio(L_light, self._model(theta - mid * d, M0, Mk, J)) <= self.kappa_max:
                hi = mid
            else:
                lo = mid
        return theta - hi * d, True


def for_law(law) -> Optional[StabilizableModels]:
    """The set of an AerialManipulatorLaw (None when its update is off or literal: no estimate in the
    model). The joint rows' gain is the loop's that applies the joint torques: the inner loop
    (underactuated) or the single loop (fully actuated)."""
    if law.p.adaptation not in ("projection", "composite") or law.p.law == "pd":
        return None
    g = law.g2 if law.g2 is not None else law.g1
    rows = Y2["delta"] if law.g2 is not None else YFA["delta"]
    g_joint = g.c1 * float(np.max(np.diag(g.base_KRK)[rows]))
    ws = law.workspace()
    M0, _, J, _, _, Mk, _ = ws.terms(law.asm.initial_state())
    acts = np.array([np.any(Mk[i][np.ix_(I_DELTA, I_DELTA)] != 0.0) for i in range(Mk.shape[0])])
    ms = StabilizableModels(g_joint, law.h, law.theta0, acts)
    if not ms.contains(law.theta0, M0, Mk, J):
        raise ValueError(f"controller.theta_hat0 = {law.theta0.tolist()}: outside the stabilizable model set at x(0) "
                         f"(a model more than {ms.kappa_max:.3g} times heavier than the arm without payload in the "
                         "joint rows); lower it or set controller.stabilizable_models: false")
    return ms
