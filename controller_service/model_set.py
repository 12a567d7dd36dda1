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

**The observer's loop and the gain margin** (``stabilizable_gain_margin`` m, default 1). With the
disturbance observer on, its sampled loop ``d_k = (1 - a_d kappa) d_k-1`` (a_d = 1 - exp(-lambda_d h),
docs/controller.md) has the same limit ``a_d kappa < 2`` in the same joint rows, so the set bounds
both loops, with a gain margin m on the lightest plant:

    S_m = {theta in the box : m max(h g_joint, a_d) kappa_phys(theta) <= 2}.

m = 1 is the limit itself; m = 2 is the joint-rate rule's margin (h g kappa <= 1: the fast pole does
not alternate in sign; a gain margin of 2, Astrom & Murray, *Feedback Systems*, 2008, Sec. 9.3).

This module is the reference; with the compiled law the set runs compiled (``rd2_model_set.c``, the
same steps; ``model_set_native.py``, ``tests/test_model_set_native.py``).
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
#: bisection steps on the path toward theta_hat0 (resolution 2^-12 of the step)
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
        a_d: the disturbance observer's per-sample gain 1 - exp(-lambda_d h), 0 when it is off.
        margin: the gain margin m >= 1 kept on the lightest plant (module docstring).
        bounds: the projection box (n_theta x 2) the information path is clipped to, or None.
    """

    def __init__(self, g_joint: float, h: float, theta0: np.ndarray, joint_elements: np.ndarray, a_d: float = 0.0,
                 margin: float = 1.0, bounds: Optional[np.ndarray] = None):
        if not (g_joint > 0 and h > 0):
            raise ValueError(f"stabilizable model set: g_joint = {g_joint}, h = {h}: expected > 0")
        if not (margin >= 1.0 and 0.0 <= a_d < 1.0):
            raise ValueError(f"controller.stabilizable_gain_margin = {margin}, a_d = {a_d}: expected margin >= 1, "
                             "0 <= a_d < 1")
        self.kappa_max = ZOH_LIMIT / (margin * max(h * g_joint, a_d))
        self.theta0 = np.asarray(theta0, float)
        self.move = np.asarray(joint_elements, bool)
        self.light = np.where(self.move, 0.0, self.theta0)   # the arm without a payload
        self.bounds = None if bounds is None else np.asarray(bounds, float)

    def _model(self, theta, M0, Mk, J) -> np.ndarray:
        return joint_inverse_inertia(M0 + (theta @ Mk.reshape(len(theta), -1)).reshape(M0.shape), J)

    def contains(self, theta, M0, Mk, J) -> bool:
        """Whether theta is in S at the configuration of M0, Mk, J (as in :meth:`project`)."""
        L_light = self._model(self.light, M0, Mk, J)
        return plant_to_model_ratio(L_light, self._model(np.asarray(theta, float), M0, Mk, J)) <= self.kappa_max

    def project(self, theta: np.ndarray, M0: np.ndarray, Mk: np.ndarray, J: np.ndarray, info=None):
        """(theta in S, moved?) at the configuration whose nominal M0 (nq x nq), element terms Mk
        (n_theta x nq x nq) and constraint Jacobian J (n_lambda x nq) are given. ``info``: None (the
        segment toward theta_hat0) or (Q, D, floor), composite's information in the scaled parameters
        theta / D (n_theta x n_theta, n_theta) and its floor, for the path in its metric (:meth:`_path`)."""
        theta = np.asarray(theta, float)
        L_light = self._model(self.light, M0, Mk, J)
        if plant_to_model_ratio(L_light, self._model(theta, M0, Mk, J)) <= self.kappa_max:
            return theta, False
        path = self._path(theta, info)
        lo, hi = 0.0, 1.0          # path(0) = theta outside S, path(1) = theta_hat0 (inside)
        for _ in range(BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            if plant_to_model_ratio(L_light, self._model(path(mid), M0, Mk, J)) <= self.kappa_max:
                hi = mid
            else:
                lo = mid
        return path(hi), True

    def _path(self, theta: np.ndarray, info):
        """s -> the model at s in [0, 1] from theta (s = 0) to theta_hat0 (s = 1) on the moving elements.

        Without ``info``: the segment theta - s (theta - theta_hat0). With composite's information
        (Q, D, floor): the ridge path (Tikhonov regularization toward theta_hat0; Hoerl & Kennard,
        Technometrics 12(1), 1970), in the scaled parameters phi = theta / D of the moving block j,

            phi_j(lam) = argmin (phi - phi_hat)^T Q_jj (phi - phi_hat) + lam |phi - phi_0|^2
                       = (Q_jj + lam I)^-1 (Q_jj phi_hat + lam phi_0),   lam = tr(Q_jj) s / (1 - s),

        (Q_jj with composite's floor, floor tr(Q) I): the least-squares estimate constrained
        toward the lightest plant, which gives way first in the directions the data identify least
        and keeps the identified ones (the MAP model under a prior at theta_hat0 of precision lam).
        Unlike the segment, the ridge path can leave the projection box: each point is clipped to it
        (``bounds``; theta_hat0 is inside, so s = 1 still ends there)."""
        mv = self.move
        if info is None:
            d = np.where(mv, theta - self.theta0, 0.0)
            return lambda s: theta - s * d
        Q, D, floor = info
        Qjj = np.asarray(Q, float)[np.ix_(mv, mv)]
        tr = float(np.trace(Qjj))
        if not tr > 0.0:
            d = np.where(mv, theta - self.theta0, 0.0)
            return lambda s: theta - s * d
        Qjj = Qjj + floor * float(np.trace(Q)) * np.eye(len(Qjj))
        Dj = np.asarray(D, float)[mv]
        phi_hat, phi0 = theta[mv] / Dj, self.theta0[mv] / Dj
        b = Qjj @ phi_hat

        def at(s: float) -> np.ndarray:
            out = theta.copy()
            if s >= 1.0:
                out[mv] = self.theta0[mv]
                return out
            lam = tr * s / (1.0 - s)
            out[mv] = Dj * np.linalg.solve(Qjj + lam * np.eye(len(Qjj)), b + lam * phi0)
            return out if self.bounds is None else np.clip(out, self.bounds[:, 0], self.bounds[:, 1])
        return at


def for_law(law) -> Optional[StabilizableModels]:
    """The set of an AerialManipulatorLaw (None when its update is off or literal: no estimate in the
    model). The joint rows' gain is the loop's that applies the joint torques: the inner loop
    (underactuated) or the single loop (fully actuated); with the disturbance observer on, its a_d
    enters the bound too (module docstring)."""
    if law.p.adaptation not in ("projection", "composite") or law.p.law == "pd":
        return None
    g = law.g2 if law.g2 is not None else law.g1
    rows = Y2["delta"] if law.g2 is not None else YFA["delta"]
    g_joint = g.c1 * float(np.max(np.diag(g.base_KRK)[rows]))
    ws = law.workspace()
    M0, _, J, _, _, Mk, _ = ws.terms(law.asm.initial_state())
    acts = np.array([np.any(Mk[i][np.ix_(I_DELTA, I_DELTA)] != 0.0) for i in range(Mk.shape[0])])
    a_d = 1.0 - math.exp(-law.dob_lam * law.h) if law.dob_lam is not None else 0.0
    if law.p.stabilizable_path not in ("segment", "information"):
        raise ValueError(f"controller.stabilizable_path = {law.p.stabilizable_path!r}: expected 'segment' or 'information'")
    if law.p.stabilizable_path == "information" and law.comp is None:
        raise ValueError("controller.stabilizable_path = 'information' needs adaptation: composite (its least-squares "
                         f"information); adaptation is {law.p.adaptation!r}")
    ms = StabilizableModels(g_joint, law.h, law.theta0, acts, a_d, float(law.p.stabilizable_gain_margin), law.bounds)
    if not ms.contains(law.theta0, M0, Mk, J):
        raise ValueError(f"controller.theta_hat0 = {law.theta0.tolist()}: outside the stabilizable model set at x(0) "
                         f"(a model more than {ms.kappa_max:.3g} times heavier than the arm without payload in the "
                         "joint rows); lower it or set controller.stabilizable_models: false")
    return ms
