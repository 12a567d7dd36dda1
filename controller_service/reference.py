"""Reference trajectories (paper Sec. 4.1, spec 3.1) and the attitude reference of the multi-loop law.

``PaperReference(t)`` returns the position, yaw and joint references with analytic time derivatives
up to the fourth (the attitude-reference derivatives need the jerk and snap of the position).

The attitude reference (roll, pitch) follows from the outer loop's virtual COM force and the yaw
reference: the body z axis along the force, ZYX Euler angles, then a quaternion (paper Sec. 4.1).
A smooth start (``reference_blend_s`` T > 0, default 3 s) blends from the measured state at the
controller's first sample t0 to the paper's reference: r_b = p0 + sigma((t - t0)/T) (r - p0) with
the C^4 polynomial of :func:`blend_weights`, so r_b starts at rest at x(t0) and equals r from t0 + T
on (docs/controller.md, "Smooth start").

Its body rate and acceleration come from one of three methods (docs/controller.md):
``analytic`` (default; the force is propagated along the ideal closed-loop error dynamics of the
outer loop and the analytic reference, then the closed-form attitude map is differentiated),
``filtered`` (differencing with a first-order filter, spec 3.0 rule 2) and ``raw`` (the paper's
numerical double differencing; unstable on this plant at 200 Hz, kept for reproduction).
"""
from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

from dynamics.quaternion import from_euler_zyx, qconj, qmul


@dataclass(frozen=True)
class PaperReference:
    """r_x = a1(cos w1 t - 0.5 sin w2 t), r_y = a1(sin w1 t - 0.5 sin w2 t), r_z = a2 sin w2 t,
    r_yaw = w1 t, r_delta1 = w3 t, r_delta2 = r_delta3 = a3 sin w2 t (a3: spec 3.1 reading)."""

    a_A: tuple = (2.0, 0.5, 1.0)
    omega_c: tuple = (0.5, 1.0, 1.5)

    def position(self, t: float, order: int = 4) -> np.ndarray:
        """(order+1) x 3: r_rho and its derivatives."""
        a1, a2, _ = self.a_A
        w1, w2, _ = self.omega_c
        out = np.zeros((order + 1, 3))
        for n in range(order + 1):
            out[n, 0] = a1 * (_dcos(w1, t, n) - 0.5 * _dsin(w2, t, n))
            out[n, 1] = a1 * (_dsin(w1, t, n) - 0.5 * _dsin(w2, t, n))
            out[n, 2] = a2 * _dsin(w2, t, n)
        return out

    def joints(self, t: float, order: int = 2) -> np.ndarray:
        """(order+1) x 3: r_delta and its derivatives."""
        _, _, a3 = self.a_A
        w1, w2, w3 = self.omega_c
        out = np.zeros((order + 1, 3))
        out[0, 0] = w3 * t
        if order >= 1:
            out[1, 0] = w3
        for n in range(order + 1):
            out[n, 1] = out[n, 2] = a3 * _dsin(w2, t, n)
        return out

    def yaw(self, t: float, order: int = 2) -> np.ndarray:
        w1 = self.omega_c[0]
        return np.array([w1 * t, w1, 0.0, 0.0, 0.0][: order + 1])


def blend_weights(t: float, T: float) -> np.ndarray:
    """sigma(t/T) and its first four time derivatives: the rest-to-rest polynomial of degree 9 with
    derivatives 1..4 zero at both ends (Biagiotti & Melchiorri, *Trajectory Planning for Automatic
    Machines and Robots*, Springer 2008, ch. 2); 0 before t = 0, 1 from t = T on."""
    if t <= 0.0:
        return np.zeros(5)
    if t >= T:
        return np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    s = t / T
    u = 1.0 - s
    return np.array([
        s ** 5 * (126.0 - 420.0 * s + 540.0 * s * s - 315.0 * s ** 3 + 70.0 * s ** 4),
        630.0 * s ** 4 * u ** 4 / T,
        2520.0 * s ** 3 * u ** 3 * (1.0 - 2.0 * s) / T ** 2,
        2520.0 * s * s * u * u * (3.0 - 14.0 * s + 14.0 * s * s) / T ** 3,
        5040.0 * s * u * (1.0 - 2.0 * s) * (3.0 - 21.0 * s + 21.0 * s * s) / T ** 4,
    ])


_BINOM = ((1,), (1, 1), (1, 2, 1), (1, 3, 3, 1), (1, 4, 6, 4, 1))


def blend(R: np.ndarray, p0: np.ndarray, sig: np.ndarray) -> np.ndarray:
    """r_b = p0 + sigma (R - p0) and its derivatives (Leibniz) for R: (order+1) x channels holding a
    reference and its derivatives, p0 the constant start values, sig from :func:`blend_weights`."""
    R = np.asarray(R, float)
    if sig[0] == 1.0 and not np.any(sig[1:]):
        return R.copy()                     # after the blend: exactly the reference
    D = R.copy()
    D[0] = R[0] - p0
    out = np.zeros_like(R)
    for n in range(R.shape[0]):
        acc = 0.0
        for k in range(n + 1):
            acc = acc + _BINOM[n][k] * sig[k] * D[n - k]
        out[n] = acc
    out[0] = p0 + out[0]
    return out


def yaw_of(xi: np.ndarray, near: float) -> float:
    """ZYX yaw of the unit quaternion xi on the 2 pi branch nearest ``near``."""
    w, x, y, z = (float(v) for v in xi)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return yaw + 2.0 * math.pi * round((near - yaw) / (2.0 * math.pi))


def _dsin(w, t, n):
    return w ** n * math.sin(w * t + n * math.pi / 2)


def _dcos(w, t, n):
    return w ** n * math.cos(w * t + n * math.pi / 2)


def attitude_from_force(f: np.ndarray, yaw: float) -> np.ndarray:
    """Quaternion whose body z axis is along f, with ZYX yaw ``yaw`` (roll, pitch from f)."""
    c, s = np.cos(yaw), np.sin(yaw)
    fp = np.array([c * f[0] + s * f[1], -s * f[0] + c * f[1], f[2]])  # Rz(yaw)^T f
    pitch = np.arctan2(fp[0], fp[2])
    roll = np.arctan2(-fp[1], np.hypot(fp[0], fp[2]))
    return from_euler_zyx(roll, pitch, yaw)


def body_rate_and_accel(xi_m, xi_0, xi_p, d: float):
    """Body rate and acceleration from three samples of a smooth quaternion path at -d, 0, +d."""
    if np.dot(xi_m, xi_0) < 0:
        xi_m = -xi_m
    if np.dot(xi_p, xi_0) < 0:
        xi_p = -xi_p
    xd = (xi_p - xi_m) / (2 * d)
    xdd = (xi_p - 2 * xi_0 + xi_m) / (d * d)
    w = 2 * qmul(qconj(xi_0), xd)[1:]
    wd = 2 * (qmul(qconj(xd), xd) + qmul(qconj(xi_0), xdd))[1:]
    return w, wd


def limit_tilt(f: np.ndarray, max_tilt: float, fz_min: float) -> np.ndarray:
    """The force direction limited to ``max_tilt`` from vertical, with f_z >= fz_min (a smooth
    envelope is not needed: the map is applied before differentiation, so derivatives stay exact
    away from the switching surface)."""
    fz = max(f[2], fz_min)
    r = float(np.hypot(f[0], f[1]))
    lim = fz * np.tan(max_tilt)
    if r > lim:
        return np.array([f[0] * lim / r, f[1] * lim / r, fz])
    return np.array([f[0], f[1], fz])


def analytic_attitude_reference(f: np.ndarray, fd: np.ndarray, fdd: np.ndarray, yaw: np.ndarray, d: float = 1e-3,
                                limiter=None):
    """xi_ref, omega_ref, omega_dot_ref of the attitude map applied to the local quadratic model
    f(t + s) = f + s fd + s^2/2 fdd, yaw(t + s) = yaw0 + s yaw1 + s^2/2 yaw2."""
    lim = limiter or (lambda v: v)

    def at(s):
        return attitude_from_force(lim(f + s * fd + 0.5 * s * s * fdd), yaw[0] + s * yaw[1] + 0.5 * s * s * yaw[2])
    x0 = at(0.0)
    w, wd = body_rate_and_accel(at(-d), x0, at(d), d)
    return x0, w, wd


def blended_references(ref: PaperReference, blend_s: float, t: float, x: np.ndarray, ref_origin, pos_order: int = 4):
    """(rp, rj, ryaw, ref_origin): the paper's position (pos_order+1 x 3), joint (3 x 3) and yaw (3)
    references at t, blended from the state latched at the first sample when blend_s > 0.

    ``ref_origin`` is None at the first sample; then [t0, rho1 (3), delta (3), yaw] is latched from
    ``x`` (38, interfaces.contract order) and returned, to be kept in the law's state."""
    from interfaces.contract import STATE_INDEX, state_slice

    rp = ref.position(t, pos_order)
    rj = ref.joints(t, 2)
    ryaw = ref.yaw(t, 2)
    if not blend_s or blend_s <= 0:
        return rp, rj, ryaw, ref_origin
    ro = ref_origin
    if ro is None:
        delta = [x[STATE_INDEX[f"delta_{i}"]] for i in (1, 2, 3)]
        ro = np.concatenate([[t], x[state_slice("rho1")], delta, [yaw_of(x[state_slice("xi1")], ryaw[0])]])
    sig = blend_weights(t - ro[0], blend_s)
    rp = blend(rp, ro[1:4], sig)
    rj = blend(rj, ro[4:7], sig)
    ryaw = blend(ryaw[:, None], ro[7:8], sig)[:, 0]
    return rp, rj, ryaw, ro
