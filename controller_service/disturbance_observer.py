"""Disturbance observer on the reduced equations of the free coordinates (``disturbance_observer: on``).

A disturbance observer (DOB; Ohnishi, Shibata & Murakami, "Motion control for advanced
mechatronics", IEEE/ASME Trans. Mechatronics 1(1), 56-67, 1996; survey: Chen, Yang, Guo & Li,
"Disturbance-observer-based control and related methods - an overview", IEEE Trans. Ind.
Electron. 63(2), 1083-1095, 2016) estimates the lumped generalized force the model misses from
the measured motion and the applied input, through a low-pass Q-filter, and the law cancels it.

**The rows (D1).** The constrained plant (Eq 1-2, 5-6, spec 2.5) is

    M q_ddot = H - S^T C(q_dot) b + J_u^T u + W_d w + J_lambda^T lambda,

W_d (``dynamics.aerial_manipulator.disturbance_jacobian_T``) putting w_1f (world N) on the rho1
rows, w_1tau (body N m) on the omega1 rows and w_2tau on the joint rows. With the free basis N of
``controller_service/composite.py`` (``J_lambda N = 0``, ``q_dot = N nu``, N the identity on the
free rows nu = [rho1_dot, omega1, delta_dot]) and the model linear in theta (spec 2.4) the reduced
equations of composite.py read, for any theta_hat and b,

    d := [Y, C] [theta_hat; b] - y = N^T W_d w + Y (theta_hat - theta) + C (b - b_true),     (D1)

Y = N^T [M_k q_ddot - H_k]_k, C = N^T S^T C(q_dot), y = N^T (J_u^T u + H0 - M0 q_ddot): the
lumped disturbance of the 9 free rows (N, N m, N m), the true disturbance plus the model's error.
Since W_d acts on free rows only, N^T W_d = I_9: with theta_hat = theta and b = b_true, d = w.

**No acceleration is measured (D2).** Over one control period the period means of Y and y are
composite.py's (:func:`composite.period_mean`: the trapezoid rule with the exact velocity
increment, the held command), so the period residual is

    r_k = [Y, C]_k [theta_hat; b_law] - y_k,                                                 (D2)

the mean of d over [t_k-1, t_k] to O(h^2), with theta_hat and b_law those of the law's own model
(b_law: composite.damping_in_law under ``composite_damping: compensate``, else 0).

**The Q-filter (D3).** ``Q(s) = lambda_d / (s + lambda_d)``, sampled exactly for a piecewise
constant input (Kempf & Kobayashi, "Disturbance observer and feedforward design for a high-speed
direct-drive positioning table", IEEE TCST 7(5), 513-526, 1999, on the sampled DOB):

    d_hat_k = d_hat_k-1 + a_d (r_k - d_hat_k-1),   a_d = 1 - exp(-lambda_d h),               (D3)

Against a harmonic of frequency omega
the cancellation leaves ``|1 - Q e^{-j omega h}|`` ~ omega / lambda_d (omega << lambda_d): the
rule ``lambda_d`` a few times the highest frequency to reject and well below the sampled limit
pi / h (docs/controller.md).

**The cancellation (D4).** Certainty equivalence on the estimate: the law's model becomes

    H_law = H + S_free^T d_hat                                                               (D4)

(``S_free^T`` puts the 9 rows on the free coordinates: the generalized force ``W_d w_hat``), so
each loop's inverse dynamics cancels it with the inputs that reach it: N^T J_u^T maps the joint
torques to the joint rows and the thrusts to the UAV's torque and z force; the horizontal force
is under-actuated and is cancelled (``on``) through the attitude reference of Eq 70 (D5), whose thrust vector
becomes ``m_hat (r_ddot + psi_2 + g e_z) - d_F`` (d_F: the rho1 rows, world N), its
measured acceleration ``R e_z T / m_hat - g e_z + d_F / m_hat``, and the inner loop's horizontal
acceleration of the tilted thrust (:func:`xy_acceleration`). In the reference's derivatives d_F is
held (its rate is not fed forward: the rate of a first-order Q-filter's output has gain lambda_d on
the unfiltered period residual, and with it the attitude reference's rate jittered and the joints
lost their tracking, docs/controller.md). The fully actuated law cancels all 9 rows through its own u.

``matched``: D4 alone, without D5: the estimate is in the model (so the inner loop's inverse
dynamics cancel the z force, the UAV torque and the joint rows, the rows its inputs reach
directly), and the attitude reference does not tilt for the horizontal force, which is left to the
outer loop (docs/controller.md: with D5 the position error grew, undisturbed too).

The compiled law ports this file to ``controller_service/rd2_dob.c`` (D2-D4; D5 in rd2_kernel.c),
on the period means of rd2_composite.c; tests/test_controller_native.py checks the agreement.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from dynamics import aerial_manipulator as am
from interfaces.contract import Q_DOT_SLICE, named_slices

from . import composite as _comp

#: the 9 free rows of the reduced equations by name: UAV force (world N), UAV torque (body N m), joints (N m)
ROWS = named_slices(("force", 3), ("torque", 3), ("joints", 3))


@dataclass(frozen=True)
class ObserverState:
    """The observer's memory (ControllerState.dob). ``rows``: the N^T-rows of the last sample with its
    command (composite.PeriodRows); ``u_held``: that command; ``d_hat``: the estimate (9, D3)."""

    rows: Optional[_comp.PeriodRows]
    u_held: Optional[np.ndarray]
    d_hat: np.ndarray


def initial_state() -> ObserverState:
    return ObserverState(None, None, np.zeros(_comp.N_FREE))


def observe(s: ObserverState, N, M0, H0, Mk, Hk, JuT, qd, theta, b, h: float, lam_d: float) -> ObserverState:
    """Advance the estimate by the period that ends at this sample (D2, D3). ``N``: the free basis
    (15 x 9); ``M0, H0, Mk, Hk``: the model's terms at this sample; ``JuT``: J_u^T here (the
    command held over the period is ``s.u_held``); ``theta`` (4), ``b`` (3): the law's model."""
    end = _comp.sample_rows(N, M0, H0, Mk, Hk, qd)
    if s.rows is None:
        return ObserverState(end, None, s.d_hat)
    Y, y = _comp.period_mean(s.rows, end, N, H0, JuT, s.u_held, h)
    r = Y @ np.concatenate([theta, b]) - y
    return ObserverState(end, s.u_held, s.d_hat + (1.0 - np.exp(-lam_d * h)) * (r - s.d_hat))


def hold(s: ObserverState, N, JuT, u) -> ObserverState:
    """The command ``u`` of this sample held over the next period."""
    return ObserverState(_comp.command_rows(s.rows, N, JuT, u), np.array(u, float), s.d_hat)


def generalized_force(d_hat: np.ndarray, nq: int) -> np.ndarray:
    """S_free^T d_hat (nq): the estimate as a generalized force on the free coordinates (D4)."""
    f = np.zeros(nq)
    f[_comp.I_FREE] = d_hat
    return f


def xy_acceleration(rho_dd_z: float, g: float, f_cmd: np.ndarray, d_F: np.ndarray, m: float) -> np.ndarray:
    """The UAV's horizontal acceleration (2) with the thrust along the reference direction ``f_cmd``
    (world) and the estimated force ``d_F`` (world N): the thrust T that gives ``rho_dd_z``,
    ``T e_3^T R e_z = m (rho_dd_z + g) - d_F,z``, then ``(T (R e_z)_xy + d_F,xy) / m``; with
    d_F = 0 the inner loop's ``(rho_dd_z + g) f_xy / f_z``."""
    fz = f_cmd[2] if abs(f_cmd[2]) > 1e-6 else 1e-6
    return (rho_dd_z + g - d_F[2] / m) * f_cmd[0:2] / fz + d_F[0:2] / m


class ObserverRules:
    """The observer's hooks in AerialManipulatorLaw (``self.dob_lam``: lambda_d, or None when off)."""

    def _observed(self, mt, x, st):
        """(model terms with the estimate in H (D4), the state with the advanced observer) at this
        sample; unchanged when the observer is off."""
        if self.dob_lam is None:
            return mt, st
        qd = x[Q_DOT_SLICE]
        N = _comp.free_basis(mt.J)
        s = st.dob if st.dob is not None else initial_state()
        s = observe(s, N, mt.M0, mt.H0, mt.Mk, mt.Hk, self._dob_input_T(x), qd, self._dob_theta(st), self._dob_damping(st),
                    self.h, self.dob_lam)
        return mt._replace(H=mt.H + generalized_force(s.d_hat, len(mt.H))), replace(st, dob=s)

    def _observer_hold(self, new_state, mt, x, u):
        """``new_state`` with this sample's command held in the observer's rows."""
        if self.dob_lam is None:
            return new_state
        s = hold(new_state.dob, _comp.free_basis(mt.J), self._dob_input_T(x), u)
        return replace(new_state, dob=s)

    def _observed_force(self, st):
        """d_F: the estimate's UAV force rows (world N, 3) for the attitude reference (D5), or None (off,
        or ``matched``: the horizontal force is not cancelled through the tilt)."""
        if st.dob is None or self.p.disturbance_observer != "on":
            return None
        return st.dob.d_hat[ROWS["force"]]

    def _observed_xy_acceleration(self, st, rho_dd_z: float, f_cmd):
        """The inner loop's horizontal acceleration of the tilted thrust with the estimate (2)."""
        return xy_acceleration(rho_dd_z, self.plant.gravity, f_cmd, st.dob.d_hat[ROWS["force"]],
                               self._m_hat(st.theta_hat))

    def _dob_input_T(self, x):
        """J_u^T of the applied command at x (nq x 7 under-actuated, nq x 9 fully actuated)."""
        if self.p.variant == "underactuated":
            return am.input_jacobian_T(self.asm, self.plant, x)
        return self.JuT_fa

    def _dob_theta(self, st):
        """theta of the law's model: theta_hat, or 0 under ``adaptation: literal`` (M0, H0 alone)."""
        return np.zeros_like(st.theta_hat) if self.p.adaptation == "literal" else st.theta_hat

    def _dob_damping(self, st):
        """The damping the law's model compensates (3): composite's b_law, else 0 (aerial_update._compensated)."""
        if self.comp is None or self.p.composite_damping != "compensate" or st.composite is None:
            return np.zeros(_comp.N_DAMP)
        return _comp.damping_in_law(st.composite, self.comp)
