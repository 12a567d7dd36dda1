"""The RD2 robust adaptive input-output law (paper Sec. 3, Theorem 3.1), generic over assemblies.

One *loop* of the law is defined by an output map (``J_h``, ``b_h = Jdot_h q_dot + Omega_h_dot``),
an input Jacobian ``J_u^T``, internal-state selectors ``S_i`` with their estimated accelerations,
the model terms of an assembly (``M``, ``H``, ``J_lambda``, ``Jdot_lambda q_dot``), the regressor of
the uncertain inertial elements (``M_k``, ``H_k``) and a disturbance mapper ``W``.
:func:`loop_law` evaluates, at one sample:

* ``u_f`` (Eq 9b) with the weighted pseudo-inverse ``Lambda_u^dagger = O^-1/2 (Lambda_u O^-1/2)^+``;
* ``eps = k_i e_I + k_p e_P + e_D`` (Eq 48), ``G = c_w J_h M^-1 Phi_lambda W`` (Eq 50),
  ``R_eps^-1 = G G^T + (k_p + 1/a3^2)(K^T K)^-1 + C_R`` (Eq 57);
* ``psi_PID = -c1 R_eps^-1 K^T K eps`` — the inverse-optimal form (Eq 65 / A5), see docs/controller.md;
* ``F`` (Eq 28d) and ``L_1(psi_PID)`` (Eq 28b) from the regressor, with the accelerations of
  Eq 25 obtained from the square system ``[J_h; S_i; J_lambda] q_ddot = [.; q_ddot_i; -Jdot_lambda q_dot]``;
* ``psi_2 = (I - L_1*(theta_hat)) psi_PID - F theta_hat`` (Eq 59), ``u = u_f + Lambda_u^dagger psi_2`` (Eq 60);
* ``theta_hat_dot = Gamma^-1 (F + L_1(psi_PID))^T K^T K eps`` (Eq 61).

With ``model="certainty_equivalence"`` the model terms are evaluated at ``theta_hat``
(``M0 + sum theta_hat_k M_k``), so Eq 59's correction terms vanish (the remaining uncertainty is
``theta - theta_hat``) and the update law is unchanged; ``model="literal"`` keeps the nominal
model and Eq 59 as printed (spec 3.0 item 3).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from .lapack import lapack as _lapack


def _solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A^-1 B through LAPACK dgesv (the np.linalg wrapper costs more than the solve at this size)."""
    lu, piv, x, info = _lapack().dgesv(A, B)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix in the control law (dgesv info {info})")
    return x


def _inv(A: np.ndarray) -> np.ndarray:
    return _solve(A, np.eye(A.shape[0]))


#: s_W is designed to put the bound exactly at its limit at the initial configuration, where
#: lambda_max = 1 up to rounding: the run-time scaling acts only beyond that tie, so the Python
#: and compiled laws (whose rounding differs) agree on when G G^T is scaled.
BOUND_TIE_RTOL = 1e-9


class DesignError(ValueError):
    """The gain coefficients admit no RACLF design (names the offending quantity)."""


# ----------------------------------------------------------------------------- design (Sec. 3.2)
def design_coefficients(k: Sequence[float]):
    """alpha (3), beta (2) and the unique a = [a1, a2, a3] of the design conditions below Eq 55.

    Raises DesignError naming ``k`` when no positive ``a`` exists.
    """
    k = np.asarray(k, float)
    if k.shape != (5,):
        raise DesignError(f"k must have 5 entries [k_i, k_p, k_1, k_2, k_3], got shape {k.shape}")
    if np.any(k <= 0):
        raise DesignError(f"k = {k.tolist()} must be positive (Theorem 3.1)")
    ki, kp, k1, k2, k3 = k
    alpha = np.array([-ki * k2 * k3, k1 ** 2 + k2 ** 2 - ki * k3 ** 2 - kp * k2 * k3, k2 * k3 - kp * k3 ** 2])
    beta = np.array([k2 * k3 - ki * kp, k3 ** 2 + ki - kp ** 2])
    if beta[0] == 0 or beta[1] == 0:
        raise DesignError(f"k = {k.tolist()} gives beta = {beta.tolist()} with a zero entry: no a exists")
    a3sq = -alpha[1] / (2 * beta[0] * beta[1])
    if not a3sq > 0:
        raise DesignError(f"k = {k.tolist()}: 2 a3^2 beta1 beta2 + alpha2 = 0 has no positive a3^2 (got {a3sq:.4g})")
    a1 = -alpha[0] / (a3sq * beta[0] ** 2) - 1
    a2 = -alpha[2] / (a3sq * beta[1] ** 2) - 1
    if not (a1 > 0 and a2 > 0):
        raise DesignError(f"k = {k.tolist()}: design conditions give a1 = {a1:.4g}, a2 = {a2:.4g}; both must be > 0")
    return alpha, beta, np.array([a1, a2, np.sqrt(a3sq)])


def P_e_matrix(k: Sequence[float], K: np.ndarray) -> np.ndarray:
    """P_e of Eq 47 (3 n_y x 3 n_y)."""
    ki, kp, k1, k2, k3 = np.asarray(k, float)
    KK = K.T @ K
    B = np.array([[k1 ** 2 + k2 ** 2 + ki ** 2, ki * kp + k2 * k3, ki],
                  [ki * kp + k2 * k3, k3 ** 2 + kp ** 2, kp],
                  [ki, kp, 1.0]])
    return np.kron(B, KK)


@dataclass(frozen=True)
class LoopGains:
    """Gains of one loop (Table 2)."""

    k: tuple
    K: np.ndarray       # n_y x n_y
    C_R: np.ndarray     # n_y x n_y
    c_w: float
    c1: float
    O: Optional[np.ndarray] = None  # n_u x n_u weighting of the pseudo-inverse (identity if None)
    robust_rows: Optional[np.ndarray] = None  # n_y 0/1: the output rows G of Eq 50 covers (all if None)

    def __post_init__(self):
        _, _, a = design_coefficients(self.k)
        object.__setattr__(self, "a", a)
        KK = self.K.T @ self.K
        object.__setattr__(self, "KK", KK)
        object.__setattr__(self, "KK_inv", np.linalg.inv(KK))
        w, V = np.linalg.eigh(KK)
        object.__setattr__(self, "KKh", V @ np.diag(np.sqrt(w)) @ V.T)  # (K^T K)^1/2
        object.__setattr__(self, "kp_a3", self.k[1] + 1.0 / a[2] ** 2)   # k_p + 1/a3^2 of Eq 57
        object.__setattr__(self, "base_Rinv", self.kp_a3 * np.linalg.inv(KK) + self.C_R)
        Kb = self.KKh @ self.base_Rinv @ self.KKh
        object.__setattr__(self, "base_KRK", 0.5 * (Kb + Kb.T))  # KKh base_Rinv KKh: the base eps-loop gains / c1
        object.__setattr__(self, "_whiteners", {})
        if self.c1 < 2:
            warnings.warn(f"c1 = {self.c1} < 2: Theorem 2.1 / 3.1 need c1 >= 2", stacklevel=3)

    def robust_G(self, A_h_W: np.ndarray, c_w: float) -> np.ndarray:
        """G of Eq 50, c_w J_h M^-1 Phi W, on the output rows the loop covers (robust_rows)."""
        G = c_w * A_h_W
        return G if self.robust_rows is None else G * self.robust_rows[:, None]

    def bound_whitener(self, room: float) -> Optional[np.ndarray]:
        """D^-1/2 with D = room I - KKh base_Rinv KKh, or None when D is not positive definite
        (the base gains alone reach the bound): lambda_max(KKh (s GG + base_Rinv) KKh) <= room
        exactly when s lambda_max(D^-1/2 KKh GG KKh D^-1/2) <= 1."""
        Dm = self._whiteners.get(room, False)
        if Dm is False:
            w, V = np.linalg.eigh(room * np.eye(self.base_KRK.shape[0]) - self.base_KRK)
            Dm = None if w[0] <= 0 else V @ np.diag(w ** -0.5) @ V.T
            self._whiteners[room] = Dm
        return Dm


def weighted_pinv(Lu: np.ndarray, O: Optional[np.ndarray]) -> np.ndarray:
    """Lambda_u^dagger = O^-1/2 (Lambda_u O^-1/2)^+ (Eq 9c); the inverse when square and O = I."""
    if O is None:
        if Lu.shape[0] == Lu.shape[1]:
            return _inv(Lu)
        return np.linalg.pinv(Lu)
    w, V = np.linalg.eigh(O)
    Oih = V @ np.diag(w ** -0.5) @ V.T
    return Oih @ np.linalg.pinv(Lu @ Oih)


@dataclass
class LoopModel:
    """Model terms of one loop at one sample (all in the assembly's coordinates)."""

    Minv: np.ndarray        # nq x nq
    H: np.ndarray           # nq
    J_lam: np.ndarray       # nlam x nq
    Jd_lam: np.ndarray      # nlam (Jdot_lambda q_dot)
    JuT: np.ndarray         # nq x nu
    Jh: np.ndarray          # ny x nq
    bh: np.ndarray          # ny (Jdot_h q_dot + Omega_h_dot)
    Si: np.ndarray          # ni x nq internal-state selector
    qdd_i: np.ndarray       # ni estimated internal accelerations
    Hk: np.ndarray          # nq x ntheta
    Mk: np.ndarray          # ntheta x nq x nq
    W: np.ndarray           # nq x nw
    MinvPhi_X: Optional[tuple] = None  # (M^-1 Phi, X) when shared between loops


@dataclass
class LoopResult:
    u: np.ndarray
    u_f: np.ndarray
    psi_pid: np.ndarray
    psi_2: np.ndarray
    theta_dot: np.ndarray
    eps: np.ndarray
    hg: float               # h c1 lambda_max(R_eps^-1 K^T K): the sampling bound of spec 3.0
    Rinv: np.ndarray
    Lam_u_dag: np.ndarray
    Kpsi: np.ndarray        # psi_PID = Kpsi @ [e_I, e_P, e_D]
    G_scale: float = 1.0    # < 1 when the run-time sampling bound scaled G G^T down
    A_h: Optional[np.ndarray] = None  # J_h M^-1 Phi_lambda
    lam_a: float = 0.0      # lambda_max(Gamma^-1/2 R^T K^T K R Gamma^-1/2), R the update's regressor (when asked)


def constrained_inverse(Minv: np.ndarray, J: np.ndarray):
    """M^-1 Phi_lambda (Eq 6) and X = M^-1 J^T Lambda_lambda^-1 (Eq 5)."""
    if J.shape[0] == 0:
        return Minv, np.zeros((Minv.shape[0], 0))
    MJ = Minv @ J.T
    Lam = J @ MJ
    X = _solve(Lam, MJ.T).T
    return Minv - X @ MJ.T, X


@dataclass(frozen=True)
class LoopInputs:
    """What one loop reads at one sample: the errors of Eq 48 (``e_I``, ``e_P``, ``e_D``, n_y each),
    the reference acceleration ``r_ddot`` (n_y) and the estimate ``theta_hat`` (n_theta)."""

    e_I: np.ndarray
    e_P: np.ndarray
    e_D: np.ndarray
    r_ddot: np.ndarray
    theta_hat: np.ndarray


@dataclass(frozen=True)
class LoopOptions:
    """How one loop evaluates the law, chosen once when the law is built (conventions: variants as
    strategies, not flags threaded through the hot function).

    ``Gamma_inv`` (n_theta x n_theta) and ``h`` (s) are the update gain and the control period;
    ``literal``: Eq 59 as printed with the nominal model (else certainty equivalence, the model at
    theta_hat); ``c_w``: the robust weight (None: the gains' own); ``enforce_bound``: the run-time
    sampling bound on h c1 lambda_max(R^-1 K^T K) (None: off); ``desired_regressor``: the update's
    regressor on the reference accelerations only; ``pd_update``: the update error k_p e_P + e_D
    instead of eps; ``adaptation_gain``: also compute ``lam_a`` of :class:`LoopResult`."""

    Gamma_inv: np.ndarray
    h: float
    literal: bool = False
    c_w: Optional[float] = None
    enforce_bound: Optional[float] = None
    desired_regressor: bool = False
    pd_update: bool = False
    adaptation_gain: bool = False


def _robust_Rinv(A_h: np.ndarray, m: LoopModel, g: LoopGains, c_w: float, o: LoopOptions):
    """(R_eps^-1 of Eq 57, the scale s of G G^T) with G of Eq 50, s < 1 when the run-time bound acts."""
    scale = 1.0
    if not c_w > 0:
        return g.base_Rinv, scale
    G = g.robust_G(A_h @ m.W, c_w)                                  # Eq 50
    GG = G @ G.T
    if o.enforce_bound is not None:
        # keep h c1 lambda_max(R^-1 K^T K) <= enforce_bound (spec 3.0 rule 1, at run time) with
        # the largest s in R^-1 = s GG + base: s <= 1 / lambda_max(D^-1/2 KKh GG KKh D^-1/2)
        # (bound_whitener; exact, unlike Weyl's sum of the two largest eigenvalues, which let the
        # largest base gain of one output cut G G^T in outputs far from the bound: docs/controller.md)
        Dm = g.bound_whitener(o.enforce_bound / (o.h * g.c1))
        if Dm is None:
            scale = 0.0
        else:
            S = Dm @ (g.KKh @ GG @ g.KKh) @ Dm
            if np.trace(S) > 1.0:  # trace >= lambda_max for a PSD matrix: cheap common case
                l_G = float(np.linalg.eigvalsh(S)[-1])
                if l_G > 1.0 + BOUND_TIE_RTOL:
                    scale = 1.0 / l_G
    return scale * GG + g.base_Rinv, scale                          # Eq 57


def _regressor(m: LoopModel, qdd: np.ndarray) -> np.ndarray:
    """Y + L(q_ddot) = H_k - [M_k q_ddot] (nq x n_theta), the regressor of Eq 28 at q_ddot."""
    nth = m.Mk.shape[0]
    return m.Hk - (m.Mk.reshape(nth * m.Mk.shape[1], -1) @ qdd).reshape(nth, -1).T


def loop_law(m: LoopModel, g: LoopGains, inp: LoopInputs, o: LoopOptions) -> LoopResult:
    """One evaluation of Eq 9b, 50, 57, 54/65, 28, 59, 60 and 61 for one loop."""
    ki, kp = g.k[0], g.k[1]
    c_w = g.c_w if o.c_w is None else o.c_w
    r_dd, theta_hat = inp.r_ddot, inp.theta_hat
    MinvPhi, X = m.MinvPhi_X if m.MinvPhi_X is not None else constrained_inverse(m.Minv, m.J_lam)
    A_h = m.Jh @ MinvPhi                          # J_h M^-1 Phi_lambda
    Lam_u = A_h @ m.JuT                           # Lambda_u (Eq 9c)
    Lud = weighted_pinv(Lam_u, g.O)
    drift = m.Jh @ (X @ (-m.Jd_lam)) if X.shape[1] else 0.0
    u_f = Lud @ ((r_dd - m.bh) - A_h @ m.H - drift)               # Eq 9b (r_lambda_ddot = 0)
    eps = ki * inp.e_I + kp * inp.e_P + inp.e_D                     # Eq 48
    Rinv, scale = _robust_Rinv(A_h, m, g, c_w, o)
    RKK = Rinv @ g.KK
    B = -g.c1 * RKK
    psi = B @ eps                                                   # Eq 54 with the c1 of Eq 65
    # accelerations of Eq 25 through the square system [J_h; S_i; J_lambda]
    C = np.vstack([m.Jh, m.Si, m.J_lam])
    ni = m.Si.shape[0]
    rhs_ref = np.concatenate([r_dd - m.bh, m.qdd_i, -m.Jd_lam])
    rhs_o = np.concatenate([psi, np.zeros(ni + m.J_lam.shape[0])])
    sol = _solve(C, np.column_stack([rhs_ref, rhs_o]))
    qdd_pred = sol[:, 0] + sol[:, 1]
    # F + L_1(psi_PID) = J_h M^-1 Phi (Y + L_i + L_o(psi)), L(q_ddot) = -[M_k q_ddot]
    FL = A_h @ _regressor(m, qdd_pred)                               # n_y x n_theta
    if o.literal:
        psi2 = psi - FL @ theta_hat                                  # Eq 59
    else:
        psi2 = psi                                                   # model evaluated at theta_hat
    u = u_f + Lud @ psi2                                             # Eq 60
    eps_a = eps if not o.pd_update else kp * inp.e_P + inp.e_D
    if o.desired_regressor:
        # desired-compensation form (Sadegh & Horowitz, IJRR 1990): the regressor on the reference
        # accelerations only, F of Eq 28d without L_1(psi_PID), so that the disturbance response in
        # eps does not correlate with its own regressor (docs/controller.md)
        Reg = A_h @ _regressor(m, sol[:, 0])
    else:
        Reg = FL
    theta_dot = o.Gamma_inv @ (Reg.T @ (g.KK @ eps_a))               # Eq 61
    lam_a = 0.0
    if o.adaptation_gain:
        # gain of the adaptation loop theta -> eps -> theta (docs/controller.md, normalized update)
        gs = np.sqrt(np.diag(o.Gamma_inv))
        lam_a = float(np.linalg.eigvalsh(gs[:, None] * (Reg.T @ g.KK @ Reg) * gs[None, :])[-1])
    lam_max = float(np.linalg.eigvalsh(g.KKh @ Rinv @ g.KKh)[-1])  # spectrum of R^-1 K^T K
    Kpsi = np.hstack([ki * B, kp * B, B])
    return LoopResult(u, u_f, psi, psi2, theta_dot, eps, o.h * g.c1 * lam_max, Rinv, Lud, Kpsi, scale, A_h, lam_a)


def sampling_bound(A_h_W: np.ndarray, g: LoopGains, c_w: float, h: float) -> float:
    """h c1 lambda_max(R_eps^-1 K^T K) for a given J_h M^-1 Phi W (spec 3.0 rule 1)."""
    G = g.robust_G(A_h_W, c_w)
    Rinv = G @ G.T + g.base_Rinv
    return h * g.c1 * float(np.max(np.real(np.linalg.eigvals(Rinv @ g.KK))))


def solve_s_W(A_h_W_of_s, g: LoopGains, c_w: float, h: float, target: float) -> float:
    """Largest s_W in (0, 1] with sampling_bound <= target (bisection; 1 if already met).

    ``A_h_W_of_s(s)`` returns J_h M^-1 Phi W(s) at the design configuration.
    """
    if sampling_bound(A_h_W_of_s(1.0), g, c_w, h) <= target:
        return 1.0
    if sampling_bound(A_h_W_of_s(0.0), g, c_w, h) > target:
        raise DesignError(f"the sampling bound h c1 lambda_max = {sampling_bound(A_h_W_of_s(0.0), g, c_w, h):.3g} "
                          f"exceeds {target} even with s_W = 0: lower C_R, K or c1, or raise the control rate")
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if sampling_bound(A_h_W_of_s(mid), g, c_w, h) <= target:
            lo = mid
        else:
            hi = mid
    return lo


def project_box(theta: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, bool]:
    """Projection onto the box ``bounds`` (n x 2) (Ioannou & Sun 1996, Sec. 8.5.1 for a convex set)."""
    p = np.clip(theta, bounds[:, 0], bounds[:, 1])
    return p, bool(np.any(p != theta))


def error_dynamics_eq55(e: np.ndarray, g: LoopGains, G: np.ndarray) -> np.ndarray:
    """The closed-loop error dynamics of the auxiliary system (Eq 55) with the worst-case
    disturbance w_eps = (K^T K G)^T eps (Eq 53) and psi_PID = -R_eps^-1 K^T K eps (Eq 54).

    e = [e_I, e_P, e_D] (3 n_y); returns e_dot. Used to check the RACLF derivative (Eq 58).
    """
    ki, kp = g.k[0], g.k[1]
    n = g.K.shape[0]
    eI, eP, eD = e[:n], e[n:2 * n], e[2 * n:]
    eps = ki * eI + kp * eP + eD
    Rinv = G @ G.T + g.base_Rinv
    eD_dot = -Rinv @ g.KK @ eps + G @ (g.KK @ G).T @ eps
    return np.concatenate([eP, eD, eD_dot])


def raclf_derivative_eq58(e: np.ndarray, g: LoopGains, printed: bool = False) -> float:
    """The closed form of the RACLF derivative (Eq 56 completed to a square, as Eq 58 does).

    Eq 56 carries the cross term eps^T K^T K s once (s = beta1 e_I + beta2 e_P); Eq 58 as printed
    completes the square as if it were there twice, -(eps/a3 - a3 s)^T K^T K (eps/a3 - a3 s), which
    does not equal Eq 56 (measured: docs/controller.md). The correct completion is
    -(eps/a3 - a3 s/2)^T K^T K (eps/a3 - a3 s/2) - (3/4) a3^2 s^T K^T K s, still negative definite,
    so Theorem 3.1's conclusion stands. ``printed=True`` returns Eq 58 as printed.
    """
    ki, kp = g.k[0], g.k[1]
    alpha, beta, a = design_coefficients(g.k)
    a1, a2, a3 = a
    n = g.K.shape[0]
    eI, eP, eD = e[:n], e[n:2 * n], e[2 * n:]
    eps = ki * eI + kp * eP + eD
    KK = g.KK
    s = beta[0] * eI + beta[1] * eP
    common = -a1 * a3 ** 2 * beta[0] ** 2 * eI @ KK @ eI - a2 * a3 ** 2 * beta[1] ** 2 * eP @ KK @ eP - eps @ KK @ g.C_R @ KK @ eps
    if printed:
        v = eps / a3 - a3 * s
        return float(common - v @ KK @ v)
    v = eps / a3 - 0.5 * a3 * s
    return float(common - v @ KK @ v - 0.75 * a3 ** 2 * s @ KK @ s)
