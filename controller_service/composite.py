"""Prediction error of the filtered model: the second term of composite adaptation.

Composite adaptation (Slotine & Li, "Composite adaptive control of robot manipulators",
Automatica 25(4), 509-519, 1989) drives the estimate by the tracking error (Eq 61) and by the
error with which the model, at ``theta_hat``, predicts the generalized forces the plant received.
The model is linear in theta (spec 2.4): ``M = M0 + sum_k theta_k M_k``, ``H = H0 + sum_k theta_k H_k``.
With the constrained dynamics (Eq 1-2, 5-6)

    M q_ddot = H + J_u^T u + W_d w + J_lambda^T lambda,        J_lambda q_ddot = -Jdot_lambda q_dot,

any matrix N with ``J_lambda N = 0`` removes the multipliers. We take the basis of the velocities
the constraint leaves free, ``q_dot = N nu``, ``nu = [rho1_dot, omega1, delta_dot]`` (the UAV and
the joints; the arm base follows through the fixture, Eq 69):
``N = S_nu^T - S_c^T J_c^-1 J_nu`` with ``J_lambda = J_nu S_nu + J_c S_c`` split by columns
(``J_c``, the arm-base columns, is invertible for the fixture). Then ``N^T J_lambda^T = 0`` and

    Y theta = y,   Y = N^T [M_k q_ddot - H_k]_k  (9 x 4),   y = N^T (J_u^T u + H0 - M0 q_ddot)  (9)

exactly (w = 0, no unmodeled damping): the reduced (Kane / virtual-work) equations of the free
coordinates, in N (UAV force rows) and N m (UAV torque and joint rows). ``exact_regressor``
evaluates them from a given q_ddot; tests check ``Y theta_true = y`` against the true plant.

No acceleration is measured: both sides are filtered by ``lambda_f / (s + lambda_f)``. Over one
control period the integral of ``A q_ddot`` (A = N^T M0 or N^T M_k) is, with the trapezoid rule,
``(A_k-1 + A_k)/2 (q_dot_k - q_dot_k-1)``, i.e. ``A`` times the exact velocity increment; the other
terms are trapezoid averages of their end values, the command held over the period (zero-order
hold). The discrete filter ``z_f <- z_f + a (z - z_f)``, ``a = 1 - exp(-lambda_f h)``, acts on
these period means, so ``F[Y] theta = F[y]`` holds to the trapezoid rule's O(h^2) and the
prediction error ``e = F[Y] theta_hat - F[y] = F[Y] (theta_hat - theta)`` (plus the filtered
disturbance) is linear in the parameter error.

Unmodeled dissipation. The plant has viscous damping the control model lacks (spec 2: on the UAV's
translation and rotation and on the joints, ``-b_g q_dot_g``). It is linear in its coefficients, so
the prediction carries three nuisance parameters ``b`` with the columns ``N^T S_g q_dot``
(:func:`damping_columns`): ``[Y, C] [theta; b] = y``, estimated with theta (robot identification
practice: friction terms in the identification model, Khalil & Dombre, *Modeling, Identification
and Control of Robots*, 2002, ch. 12). By magnitude (0.005 N m s/rad at ~1.5 rad/s against
7.8e-4 kg m^2 at ~1 rad/s^2) the joint friction is about ten times the torque of theta_i on the
paper's trajectory. Uncompensated, the tracking term attributes it to theta_i; so under
``composite_damping: compensate`` the law uses the estimate (:func:`damping_in_law`, adaptive
friction compensation), projected onto b >= 0, averaged over the memory and shrunk by its
variance, because under the disturbance it is not identified (docs/controller.md).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from interfaces.contract import named_slices, velocity_slice

# index sets of q_dot (by name, interfaces.contract): the free velocities nu and the arm base
_FREE_NAMES = ("rho1_dot", "omega1", "delta_dot")
I_FREE = np.r_[tuple(velocity_slice(n) for n in _FREE_NAMES)]
I_BASE = np.r_[velocity_slice("rho2_dot"), velocity_slice("omega2")]   # fixed to the UAV by the fixture
N_FREE = len(I_FREE)
_NU = named_slices(*((n, velocity_slice(n).stop - velocity_slice(n).start) for n in _FREE_NAMES))  # nu = q_dot[I_FREE]
#: viscous damping groups of the plant (translation of the UAV, its rotation, the joints), in free
#: rows: the nuisance parameters of the prediction (module docstring)
DAMPING_GROUPS = tuple(np.r_[_NU[n]] for n in _FREE_NAMES)
N_DAMP = len(DAMPING_GROUPS)


def damping_columns(qd: np.ndarray) -> np.ndarray:
    """N^T S_g q_dot for each damping group g (9 x 3): the generalized force of a unit viscous
    coefficient on the group's free velocities (N = identity on the free rows)."""
    nu = qd[I_FREE]
    C = np.zeros((N_FREE, N_DAMP))
    for g, rows in enumerate(DAMPING_GROUPS):
        C[rows, g] = nu[rows]
    return C


def damping_force(qd: np.ndarray, b_law: np.ndarray, nq: int) -> np.ndarray:
    """The generalized force of viscous damping with the coefficients ``b_law`` (3),
    ``-S^T C(q_dot) b_law`` (nq): what the law adds to its model's H under ``composite_damping:
    compensate`` (certainty equivalence on the friction estimate, docs/controller.md)."""
    f = np.zeros(nq)
    f[I_FREE] = -(damping_columns(qd) @ b_law)
    return f


def free_basis(J: np.ndarray) -> np.ndarray:
    """N (nq x 9) with J N = 0 and q_dot = N nu, nu = q_dot[I_FREE] (J: the 6 x 15 J_lambda)."""
    nq = J.shape[1]
    N = np.zeros((nq, N_FREE))
    N[I_FREE, :] = np.eye(N_FREE)
    N[I_BASE, :] = -np.linalg.solve(J[:, I_BASE], J[:, I_FREE])
    return N


def exact_regressor(N: np.ndarray, M0: np.ndarray, H0: np.ndarray, Mk: np.ndarray, Hk: np.ndarray,
                    tau: np.ndarray, qdd: np.ndarray):
    """(Y (9 x n_theta), y (9)) with Y theta = y for the exact model (module docstring).

    ``Mk``: n_theta x nq x nq, ``Hk``: nq x n_theta, ``tau``: the generalized input force J_u^T u."""
    NT = N.T
    Y = NT @ (np.einsum("kij,j->ik", Mk, qdd) - Hk)
    y = NT @ (tau + H0 - M0 @ qdd)
    return Y, y


@dataclass(frozen=True)
class PeriodRows:
    """What one sample contributes to the period mean (sample k, the command of sample k held).

    A0 = N^T M0 (9 x nq), Ak = N^T M_k (n_theta x 9 x nq), b0 = N^T (H0 + J_u^T u), bk = N^T H_k
    (9 x n_theta), qd = q_dot."""

    A0: np.ndarray
    Ak: np.ndarray
    b0: np.ndarray
    bk: np.ndarray
    qd: np.ndarray
    C: np.ndarray       # damping_columns(qd), 9 x 3


@dataclass(frozen=True)
class FilterState:
    """The composite term's memory (ControllerState.composite).

    ``rows``: the N^T-rows of the last sample, the start of the current period, with
    ``b0 = N^T (H0 + J_u^T u_held)``; ``u_held``: the command held over the current period;
    ``Yf``, ``yf``: F[[Y, C]] (9 x (n_theta + 3)), F[y] (9); ``Q``: the least-squares information,
    the exponentially forgotten mean of B^T B (B the whitened, scaled F[[Y, C]]); ``wsum``: the
    weight of that mean (1 - (1 - a_m)^k, so Q is an unbiased mean from the first period on);
    ``b_hat``: the damping estimates (3); ``r2``: the residual variance, the same mean of
    |e_w|^2 / 9; ``b_bar``: the same mean of max(b_hat, 0) (:func:`damping_in_law`)."""

    rows: Optional[PeriodRows]
    u_held: Optional[np.ndarray]
    Yf: np.ndarray
    yf: np.ndarray
    Q: np.ndarray
    b_hat: np.ndarray
    wsum: float = 0.0
    r2: float = 0.0     # the forgotten mean of |e_w|^2 / 9: the residual variance per whitened row
    b_bar: Optional[np.ndarray] = None   # the forgotten mean of max(b_hat, 0) (3): what the law may use


def initial_filter(n_theta: int) -> FilterState:
    n = n_theta + N_DAMP
    return FilterState(None, None, np.zeros((N_FREE, n)), np.zeros(N_FREE), np.zeros((n, n)), np.zeros(N_DAMP))


@dataclass(frozen=True)
class CompositeGains:
    """Constants of the prediction term. ``lam_f``: filter bandwidth (rad/s); ``gain``: rate of the
    least-squares estimate in an identified direction (1/s); ``memory_s``: forgetting time of the
    information Q; ``w_inv``: 1 / (the controller's disturbance scale per free row), the whitening
    of the prediction error (9); ``D``: the parameter scale (box widths, n_theta); ``floor``:
    directions with information below floor x tr(Q) are not driven (not identified);
    ``D_damp``: the scale of the damping coefficients (3)."""

    lam_f: float
    gain: float
    memory_s: float
    w_inv: np.ndarray
    D: np.ndarray
    D_damp: np.ndarray
    floor: float = 1e-6

    @property
    def n_eff(self) -> float:
        """Independent samples in the memory: memory_s over twice the filter's correlation time
        1 / lam_f (first-order filtered noise; Bendat & Piersol, *Random Data*, 4th ed., 2010, Sec. 8.2)."""
        return 0.5 * self.memory_s * self.lam_f


def sample_rows(N, M0, H0, Mk, Hk, qd) -> PeriodRows:
    """The N^T-rows of one sample (PeriodRows) without its command (``b0 = N^T H0``; the command
    is added by :func:`with_command` once it is known)."""
    NT = N.T
    return PeriodRows(NT @ M0, np.einsum("ij,kjl->kil", NT, Mk), NT @ H0, NT @ Hk, qd.copy(), damping_columns(qd))


def period_mean(start: PeriodRows, end: PeriodRows, N, H0, JuT, u_held, h: float):
    """([Y, C] (9 x (n_theta + 3)), y (9)): the period means of the reduced equations over the period
    from ``start`` (with its held command) to ``end`` (its rows without command), by the trapezoid
    rule with the exact velocity increment (module docstring); ``H0``, ``JuT``: H0 and J_u^T at the
    end sample."""
    dqd = (end.qd - start.qd) / h
    Y = np.einsum("kij,j->ik", 0.5 * (start.Ak + end.Ak), dqd) - 0.5 * (start.bk + end.bk)
    Y = np.hstack([Y, 0.5 * (start.C + end.C)])
    y = 0.5 * (start.b0 + N.T @ (H0 + JuT @ u_held)) - 0.5 * (start.A0 + end.A0) @ dqd
    return Y, y


def filter_step(fs: FilterState, N, M0, H0, Mk, Hk, JuT, qd, h: float, lam_f: float) -> FilterState:
    """Advance F[Y], F[y] by the period that ends at this sample (trapezoid rule, module docstring);
    ``JuT``: J_u^T at this sample (the command held over the period is ``fs.u_held``). The result's
    ``rows`` still lack the command of this sample (:func:`with_command`)."""
    end = sample_rows(N, M0, H0, Mk, Hk, qd)
    Yf, yf = fs.Yf, fs.yf
    if fs.rows is not None:
        Y, y = period_mean(fs.rows, end, N, H0, JuT, fs.u_held, h)
        a = 1.0 - np.exp(-lam_f * h)
        Yf = Yf + a * (Y - Yf)
        yf = yf + a * (y - yf)
    return FilterState(end, fs.u_held, Yf, yf, fs.Q, fs.b_hat, fs.wsum, fs.r2, fs.b_bar)


def command_rows(rows: PeriodRows, N, JuT, u) -> PeriodRows:
    """``rows`` with the command ``u`` of its sample held over the next period (adds N^T J_u^T u)."""
    return PeriodRows(rows.A0, rows.Ak, rows.b0 + N.T @ (JuT @ u), rows.bk, rows.qd, rows.C)


def with_command(fs: FilterState, N, JuT, u) -> FilterState:
    """Hold the command ``u`` of this sample over the next period (adds N^T J_u^T u to the rows)."""
    rows = command_rows(fs.rows, N, JuT, u)
    return FilterState(rows, np.array(u, float), fs.Yf, fs.yf, fs.Q, fs.b_hat, fs.wsum, fs.r2, fs.b_bar)


def prediction_update(fs: FilterState, theta_hat: np.ndarray, c: CompositeGains, h: float):
    """(theta_hat_dot of the prediction term, whitened prediction error e_w (9), new FilterState).

    e = F[[Y, C]] [theta_hat; b_hat] - F[y]; in the scaled parameters phi = [theta / D; b / D_damp]
    and with the whitened rows B = diag(w_inv) F[[Y, C]] diag(D, D_damp), e_w = diag(w_inv) e, the
    least-squares gain with exponential forgetting (Slotine & Li 1989; Ioannou & Sun 1996,
    Sec. 4.3.6): phi_dot = -gain (Q + floor tr(Q) I)^-1 B^T e_w, Q the forgotten mean of B^T B.
    In every direction with information well above the floor the estimate error decays at
    ``gain`` (1/s). The damping estimates b_hat advance here (Euler); theta's rate is returned."""
    n_th = len(theta_hat)
    scale = np.concatenate([c.D, c.D_damp])
    B = c.w_inv[:, None] * fs.Yf * scale[None, :]
    e_w = c.w_inv * (fs.Yf @ np.concatenate([theta_hat, fs.b_hat]) - fs.yf)
    a_m = 1.0 - np.exp(-h / c.memory_s)
    wsum = fs.wsum + a_m * (1.0 - fs.wsum)
    Q = fs.Q + (a_m / wsum) * (B.T @ B - fs.Q)      # the mean with weights normalized to wsum
    r2 = fs.r2 + (a_m / wsum) * (float(e_w @ e_w) / N_FREE - fs.r2)
    b_pos = np.maximum(fs.b_hat, 0.0)   # projected onto b >= 0 (viscous damping dissipates)
    b_bar = b_pos if fs.b_bar is None else fs.b_bar
    b_bar = b_bar + (a_m / wsum) * (b_pos - b_bar)
    n = Q.shape[0]
    tr = float(np.trace(Q))
    if tr <= 0.0:
        return np.zeros(n_th), e_w, FilterState(fs.rows, fs.u_held, fs.Yf, fs.yf, Q, fs.b_hat, wsum, r2, b_bar)
    rate = -c.gain * scale * np.linalg.solve(Q + c.floor * tr * np.eye(n), B.T @ e_w)
    b_hat = fs.b_hat + h * rate[n_th:]
    return rate[:n_th], e_w, FilterState(fs.rows, fs.u_held, fs.Yf, fs.yf, Q, b_hat, wsum, r2, b_bar)


def damping_in_law(fs: FilterState, c: CompositeGains) -> np.ndarray:
    """The damping coefficients the law compensates (3): the estimate projected onto b >= 0 (viscous
    damping dissipates), its mean over the least-squares memory (``b_bar``, the window its
    information Q covers), shrunk by its statistical significance,

        b_law = b_bar (1 - var_b / b_bar^2)_+,   var_b = r2 / n_eff [(Q + floor tr(Q) I)^-1]_bb D_damp^2,

    the least-squares variance of the estimate (residual variance ``r2`` per whitened row over
    ``n_eff`` independent samples of the memory, Ljung, *System Identification*, 2nd ed., 1999,
    Sec. 9.3; its use to judge identified parameters: Khalil & Dombre 2002, Sec. 12.5) in the
    positive-part James-Stein shrinkage (Efron & Morris, JASA 68, 1973) of each group: an estimate
    within its standard deviation of 0 is not used, a well identified one is used as it is. Under the
    disturbance the joint damping is not identified (docs/controller.md) and this removes it."""
    n = fs.Q.shape[0]
    tr = float(np.trace(fs.Q))
    b = fs.b_bar
    if tr <= 0.0 or b is None:
        return np.zeros_like(fs.b_hat)
    n_th = n - len(b)
    E = np.zeros((n, len(b)))
    E[n_th:, :] = np.eye(len(b))
    Pd = np.linalg.solve(fs.Q + c.floor * tr * np.eye(n), E)[n_th:, :]
    var = (fs.r2 / c.n_eff) * np.diag(Pd) * c.D_damp ** 2
    out = np.zeros_like(b)
    for g in range(len(b)):
        if b[g] > 0.0:
            out[g] = b[g] * max(0.0, 1.0 - var[g] / (b[g] * b[g]))
    return out
