"""Helpers of the aerial manipulator's RD2 law (controller_service/aerial.py): the attitude error
output (vector part of the error quaternion, with its Jacobian), rotor thrust desaturation (torque
priority), the joint torque limit, and the inverse of the SPD mass matrix.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
from .lapack import lapack as _lapack

from dynamics.quaternion import qconj, qmul, skew

def _att_error(xi: np.ndarray, xi_r: np.ndarray, w: np.ndarray, w_r: np.ndarray, wd_r: np.ndarray):
    """y = vec(q_e), q_e = conj(xi_r) (x) xi (w_e >= 0): y, y_dot, J_h (wrt omega body), b_h."""
    qe = qmul(qconj(xi_r), xi)
    if qe[0] < 0:
        qe = -qe
    pw = np.array([0.0, *w])
    pwr = np.array([0.0, *w_r])
    qe_d = 0.5 * qmul(qe, pw) - 0.5 * qmul(pwr, qe)
    Jh = 0.5 * (qe[0] * np.eye(3) + skew(qe[1:]))
    b = (0.5 * qmul(qe_d, pw) - 0.5 * qmul(np.array([0.0, *wd_r]), qe) - 0.5 * qmul(pwr, qe_d))[1:]
    return qe[1:], qe_d[1:], Jh, b


def desaturate(u_f: np.ndarray, lo: float, hi: float):
    """Rotor thrusts within [lo, hi] keeping the body torques when possible (torque priority).

    u_f = c 1 + d with d the differential part (zero sum, all three torques): first the collective c
    is shifted into the feasible band; if the spread of d exceeds the band, d is scaled down to fit
    (yaw last is not singled out: all torques scale together). Standard multirotor mixer
    desaturation (e.g. Faessler, Falanga & Scaramuzza, IEEE RA-L 2017, Sec. III). Returns the thrusts
    and the number of rotors whose original command was outside the band.
    """
    nsat = int(np.count_nonzero((u_f < lo) | (u_f > hi)))
    if nsat == 0:
        return u_f, 0
    c = float(np.mean(u_f))
    d = u_f - c
    span = float(d.max() - d.min())
    band = hi - lo
    if span > band:
        d = d * (band / span)
    c = min(max(c, lo - d.min()), hi - d.max())
    return np.clip(c + d, lo, hi), nsat


def clamp_joint_torques(u_tau: np.ndarray, limit: Optional[float]):
    """Joint torques within the actuator limit: each component clipped to [-limit, limit]
    (independent joint drives, so per-component clipping is the actuator's own behaviour).
    Returns the torques and the number clipped (0 when ``limit`` is None)."""
    if limit is None:
        return u_tau, 0
    n = int(np.count_nonzero(np.abs(u_tau) > limit))
    return (np.clip(u_tau, -limit, limit), n) if n else (u_tau, 0)


def _inv_spd(M: np.ndarray) -> np.ndarray:
    """Inverse of the (block-diagonal, Eq 3) mass matrix through LAPACK's Cholesky routines."""
    c, info = _lapack().dpotrf(M, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError("the model's mass matrix is not positive definite")
    inv, info = _lapack().dpotri(c, lower=1)
    return np.tril(inv) + np.tril(inv, -1).T
