"""The UAV acceleration the attitude reference's derivatives use (Eq 70, Remark 3.2), by option.

The analytic attitude-reference derivatives (controller_service/aerial.py, ``_attitude_reference``)
need ``e_D_dot = rho1_ddot - r_ddot`` on the position rows, i.e. the acceleration of the UAV whose
position ``rho1`` the outer loop tracks. ``attitude_reference_acceleration`` chooses it:

* ``thrust`` (default): Eq 70 from the measured attitude and the thrust applied over the last
  period, ``T_R(xi1) e_z sum(u_f) / m_hat - c_G e_z``. With the total mass ``m_hat`` this is the
  acceleration of the whole system's centre of mass, not of the UAV (the arm's reaction is missing).
* ``uav_model``: the UAV's own acceleration from the model's constrained dynamics at ``theta_hat``
  and the current state: the total linear momentum balance (the rows of the free coordinate
  ``rho1_dot``, which moves the UAV and the arm base together, so the fixture's multipliers drop
  out) with the thrust force of the last period, the fixture's acceleration constraint
  ``J_lambda q_ddot = -Jdot_lambda q_dot``, the joints at their reference's acceleration
  ``r_delta_ddot`` (the feed-forward the reference generator knows; their feedback correction is
  not the joints' motion) and the UAV's angular acceleration at zero: the reference's own angular
  acceleration depends on this acceleration, so taking ``omega_dot_ref`` would close a one-sample
  loop of gain ~1.15 (benchmarks/attitude_acceleration.py), which diverges. No torque command
  enters: the arm's reaction is the model's (its velocity terms in H, the estimated damping under
  composite's friction compensation, the joints' reference motion).

Shapes: ``x`` (38), model terms of :class:`controller_service.aerial_state.ModelTerms`; the result
is a world-frame acceleration (3,). docs/controller.md, "The position rows".
"""
from __future__ import annotations

import numpy as np

from dynamics.quaternion import to_matrix
from interfaces.contract import velocity_slice
from interfaces.params import ATT_REF_ACCELERATIONS

from .aerial_layout import I_DELTA_DOT, I_OMEGA1, U_F, XI1
from .rd2 import _solve

ACCELERATIONS = ATT_REF_ACCELERATIONS   # the option's values, in the compiled law's order (rd2_acceleration.c)

I_RHO1_DOT = np.r_[velocity_slice("rho1_dot")]
I_RHO2_DOT = np.r_[velocity_slice("rho2_dot")]


def thrust_force(x: np.ndarray, thrust: float) -> np.ndarray:
    """The rotors' total force in the world frame, T_R(xi1) e_z T (3,) (Eq 68)."""
    return to_matrix(x[XI1])[:, 2] * thrust


def uav_model_acceleration(M: np.ndarray, H: np.ndarray, J: np.ndarray, Jd: np.ndarray, force: np.ndarray,
                           omega1_dot: np.ndarray, delta_ddot: np.ndarray) -> np.ndarray:
    """rho1_ddot (3) of the constrained model ``M q_ddot = H + J_u^T u + J^T lambda``,
    ``J q_ddot = -Jd`` (M: nq x nq, H: nq, J: nlam x nq, Jd = Jdot_lambda q_dot: nlam) under the UAV
    force ``force`` (world, 3), with ``omega1_dot`` and ``delta_ddot`` (3 each) prescribed.

    The momentum rows ``(S_rho1 + S_rho2)(M q_ddot - H) = force`` are the projection on the free
    translation of UAV and arm base together, which the fixture's rows of J do not resist (the
    multipliers drop out; the joint torques act on the delta rows only)."""
    nq = M.shape[0]
    S = np.zeros((3, nq))
    S[:, I_RHO1_DOT] += np.eye(3)
    S[:, I_RHO2_DOT] += np.eye(3)
    Sw = np.zeros((3, nq)); Sw[:, I_OMEGA1] = np.eye(3)
    Sd = np.zeros((3, nq)); Sd[:, I_DELTA_DOT] = np.eye(3)
    C = np.vstack([S @ M, Sw, Sd, J])
    rhs = np.concatenate([S @ H + force, omega1_dot, delta_ddot, -Jd])
    qdd = _solve(C, rhs[:, None])[:, 0]
    return qdd[I_RHO1_DOT]


class AccelerationRules:
    """The position rows' acceleration of AerialManipulatorLaw's attitude reference (a base class;
    it reads the law's parameters and plant)."""

    def _position_acceleration(self, x, st, mt, rj) -> np.ndarray:
        """rho1_ddot (3, world) for ``e_D_dot`` of the analytic attitude-reference derivatives
        (module docstring). ``rp``, ``rj``: position and joint references (rows: value, rate,
        acceleration, ...)."""
        mode = self.p.attitude_reference_acceleration
        g = self.plant.gravity
        mhat = self._m_hat(st.theta_hat)
        T_prev = float(np.sum(st.u_prev[U_F])) if st.u_prev is not None else mhat * g
        force = thrust_force(x, T_prev)
        if mode == "thrust":
            return force / mhat - np.array([0.0, 0.0, g])
        # the joints at their reference's acceleration, the UAV's rotation at none (docstring)
        return uav_model_acceleration(mt.M, mt.H, mt.J, mt.Jd, force, np.zeros(3), rj[2])

