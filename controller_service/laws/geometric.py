"""Geometric tracking control on SE(3) for the UAV and computed-torque PD for the arm: the baseline.

UAV: T. Lee, M. Leok, N. H. McClamroch, "Geometric tracking control of a quadrotor UAV on SE(3)",
49th IEEE CDC, 2010, Sec. III (arXiv:1003.2005), rewritten for this project's z-up world frame
(thrust along +R e3, gravity along -e3), with the position integral of F. Goodarzi, D. Lee, T. Lee,
"Geometric nonlinear PID control of a quadrotor UAV on SE(3)", ECC 2013 (``integral_ratio`` 0 gives
the CDC 2010 law). The arm rides along as a disturbance: the translational model is the rigid
nominal mass (UAV + arm, no theta_M, no payload), the rotational model the UAV's own inertia.

Arm: computed-torque PD with gravity compensation on the nominal arm (no payload) on a base held at
the measured base pose (Craig, *Introduction to Robotics*, 3rd ed., Sec. 10.4; Siciliano et al.,
*Robotics: Modelling, Planning and Control*, 2009, Sec. 8.5.2): the UAV's motion is a disturbance.

Gains follow one bandwidth rule (docs/laws.md): the fastest loops (attitude, joints) have natural
frequency ``omega_h / h``, the position loop is ``separation`` times slower, the integral pole
``integral_ratio`` times the position frequency. Nothing here is tuned to the benchmark.

The law is pure: ``step(t, x, state) -> (u, state, telemetry)``, u = [u_f1..4 (N), u_tau1..3 (N m)].
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from dynamics.assembly import Assembly
from dynamics.modules import arm_module, uav_module
from dynamics.quaternion import from_matrix, qconj, qmul, skew, to_matrix
from interfaces.contract import STATE_INDEX, state_slice
from interfaces.params import ParamSpec

from ..aerial import FLAG_SATURATED, desaturate
from ..reference import blended_references, body_rate_and_accel
from .base import LawSetup, LawTelemetry, check_measurement, nominal_plant, resolve_options

E3 = np.array([0.0, 0.0, 1.0])
I_RHO1, I_RHO1_DOT = state_slice("rho1"), state_slice("rho1_dot")
I_OMEGA1, I_XI1 = state_slice("omega1"), state_slice("xi1")
I_DELTA = np.array([STATE_INDEX[f"delta_{i}"] for i in (1, 2, 3)])
I_DELTA_DOT = np.array([STATE_INDEX[f"delta_dot_{i}"] for i in (1, 2, 3)])
# the arm-alone model's state [rho2, phi2, delta, rho2_dot, omega2, delta_dot, xi2] from x
_ARM_Q = np.concatenate([np.arange(STATE_INDEX["rho2_x"], STATE_INDEX["rho2_x"] + 6), I_DELTA])
I_XI2 = state_slice("xi2")


def vee(S: np.ndarray) -> np.ndarray:
    """The vector of a skew-symmetric 3 x 3 matrix (inverse of ``skew``)."""
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def attitude_errors(R: np.ndarray, Rd: np.ndarray, W: np.ndarray, Wd: np.ndarray):
    """Lee et al. 2010, Sec. III: e_R = vee(Rd^T R - R^T Rd) / 2, e_W = W - R^T Rd Wd (3 each).

    R, Rd: body-to-world rotations (3 x 3); W, Wd: body rates in their own body frames."""
    e_R = 0.5 * vee(Rd.T @ R - R.T @ Rd)
    e_W = W - R.T @ Rd @ Wd
    return e_R, e_W


def desired_attitude(F: np.ndarray, yaw: float) -> np.ndarray:
    """R_d = [b1d, b2d, b3d]: b3d along the desired force F, b1d the projection of the heading
    [cos yaw, sin yaw, 0] onto the plane normal to b3d (Lee et al. 2010, Sec. III)."""
    b3 = F / np.linalg.norm(F)
    b1c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    b2 = np.cross(b3, b1c)
    b2 = b2 / np.linalg.norm(b2)
    return np.column_stack([np.cross(b2, b3), b2, b3])


def desired_rates(F, Fd, Fdd, yaw: np.ndarray, d: float = 1e-3):
    """R_d, Omega_d, Omega_d_dot of :func:`desired_attitude` along the local quadratic model
    F(t+s) = F + s Fd + s^2/2 Fdd, yaw(t+s) likewise (central differences of an analytic path,
    not of measurements)."""
    def at(s):
        return from_matrix(desired_attitude(F + s * Fd + 0.5 * s * s * Fdd, yaw[0] + s * yaw[1] + 0.5 * s * s * yaw[2]))
    q0 = at(0.0)
    Wd, Wdd = body_rate_and_accel(at(-d), q0, at(d), d)
    return to_matrix(q0), Wd, Wdd


@dataclass(frozen=True)
class GeometricGains:
    """Gains of the bandwidth rule (docs/laws.md); m (kg) and J (kg m^2) the nominal model."""

    m: float
    J: np.ndarray
    kx: float
    kv: float
    ki: float
    kR: float
    kW: float
    kp_j: float
    kd_j: float
    i_limit: float     # bound on |k_i e_i| per axis (N)


def bandwidth_gains(o: dict, h: float, m: float, J: np.ndarray, g: float) -> GeometricGains:
    """Position loop (s + w_i)(s^2 + 2 zeta_x w_x s + w_x^2) times m; attitude k_R = J_xx w_R^2,
    k_W = 2 zeta_R J_xx w_R; joints K_p = w_j^2, K_d = 2 zeta_j w_j on the computed-torque error
    dynamics; w_R = w_j = omega_h / h, w_x = w_R / separation, w_i = integral_ratio w_x."""
    w_fast = o["omega_h"] / h
    w_x = w_fast / o["separation"]
    w_i = o["integral_ratio"] * w_x
    z = o["zeta_x"]
    Jxx = float(J[0, 0])
    return GeometricGains(m=m, J=J, kx=m * (w_x ** 2 + 2 * z * w_x * w_i), kv=m * (2 * z * w_x + w_i),
                          ki=m * w_x ** 2 * w_i, kR=Jxx * w_fast ** 2, kW=2 * o["zeta_R"] * Jxx * w_fast,
                          kp_j=w_fast ** 2, kd_j=2 * o["zeta_j"] * w_fast, i_limit=o["integral_limit"] * m * g)


@dataclass(frozen=True)
class GeometricState:
    e_i: np.ndarray                          # integral of the position error (m s, world)
    ref_origin: Optional[np.ndarray] = None  # smooth start (reference.blended_references)
    k: int = 0


class GeometricLaw:
    """Geometric SE(3) tracking for the UAV + computed-torque PD for the arm (module docstring)."""

    PARAMS = (
        ParamSpec("GEO_OMEGA_H", "omega_h", lo=0.01, hi=1.0, unit="1",
                  doc="natural frequency of the attitude and joint loops times the control period"),
        ParamSpec("GEO_SEPARATION", "separation", lo=1.0, hi=20.0, unit="1",
                  doc="attitude bandwidth / position bandwidth"),
        ParamSpec("GEO_ZETA_X", "zeta_x", lo=0.1, hi=3.0, unit="1", doc="position loop damping ratio"),
        ParamSpec("GEO_ZETA_R", "zeta_R", lo=0.1, hi=3.0, unit="1", doc="attitude loop damping ratio"),
        ParamSpec("GEO_ZETA_J", "zeta_j", lo=0.1, hi=3.0, unit="1", doc="joint loop damping ratio"),
        ParamSpec("GEO_INT_RATIO", "integral_ratio", lo=0.0, hi=1.0, unit="1",
                  doc="integral pole / position bandwidth (0: the CDC 2010 law)"),
        ParamSpec("GEO_INT_LIMIT", "integral_limit", lo=0.0, hi=2.0, unit="1",
                  doc="bound on the integral force per axis, fraction of the nominal weight"),
        ParamSpec("GEO_MIN_LIFT", "min_lift", lo=0.05, hi=1.0, unit="1",
                  doc="desired vertical force >= this fraction of the nominal weight"),
    )
    DEFAULTS = {"omega_h": 2 * math.pi / 30, "separation": 5.0, "zeta_x": 1 / math.sqrt(2), "zeta_R": 1.0,
                "zeta_j": 1.0, "integral_ratio": 0.2, "integral_limit": 0.5, "min_lift": 0.3}

    def __init__(self, options: Optional[dict], setup: LawSetup):
        self.o = resolve_options(type(self), options)
        self.setup = setup
        self.h = setup.h
        p = self.plant = nominal_plant(setup.plant)
        uav = uav_module(p)
        self.m_nominal = p.m_uav + p.m_mount + p.m_link1 + p.m_link2 + p.m_link3
        J = np.diag([p.I_uav_xx, p.I_uav_yy, p.I_uav_zz])
        self.gains = bandwidth_gains(self.o, self.h, self.m_nominal, J, p.gravity)
        B = uav.rotor_wrench_map()                      # rows [torque (3); force (3)]
        self.mixer_inv = np.linalg.inv(np.vstack([B[5], B[0:3]]))   # [f, M] -> u_f
        self.arm = Assembly([arm_module(p, payload=False)], gravity=p.gravity, projection=False)
        self.s_W = math.nan

    def initial_state(self) -> GeometricState:
        return GeometricState(e_i=np.zeros(3))

    # ------------------------------------------------------------------ the law
    def step(self, t: float, x: np.ndarray, st: GeometricState):
        x = check_measurement(x)
        s = self.setup
        rp, rj, ryaw, ro = blended_references(s.reference, s.reference_blend_s, t, x, st.ref_origin, 4)
        f, M, e_x, e_att, e_i = self._uav(x, rp, ryaw, st.e_i)
        tau = self._arm(x, rj)
        u_f, nsat = desaturate(self.mixer_inv @ np.concatenate([[f], M]), self.plant.thrust_min, self.plant.thrust_max)
        if nsat == 0:        # conditional integration (anti-windup): frozen while the rotors saturate
            lim = self.gains.i_limit / self.gains.ki if self.gains.ki > 0 else 0.0
            e_i = np.clip(e_i, -lim, lim)
        else:
            e_i = st.e_i
        u = np.concatenate([u_f, tau])
        tel = LawTelemetry(position_error=e_x, joint_error=x[I_DELTA] - rj[0], attitude_error=e_att,
                           flags=FLAG_SATURATED if nsat else 0)
        return u, replace(st, e_i=e_i, ref_origin=ro, k=st.k + 1), tel

    def _uav(self, x, rp, ryaw, e_i):
        """Thrust f (N), body torque M (N m), e_x, the attitude error 2 vec(conj(q_d) q) and the
        integral after this period (Lee et al. 2010, Sec. III, z up)."""
        G, g = self.gains, self.plant.gravity
        R, W = to_matrix(x[I_XI1]), x[I_OMEGA1]
        e_x, e_v = x[I_RHO1] - rp[0], x[I_RHO1_DOT] - rp[1]
        a_fb = -G.kx * e_x - G.kv * e_v - G.ki * e_i            # m e_x_ddot of the ideal closed loop
        F = a_fb + G.m * (g * E3 + rp[2])
        F[2] = max(F[2], self.o["min_lift"] * G.m * g)
        ev_d = a_fb / G.m
        Fd = -G.kx * e_v - G.kv * ev_d - G.ki * e_x + G.m * rp[3]
        ev_dd = (-G.kx * e_v - G.kv * ev_d - G.ki * e_x) / G.m
        Fdd = -G.kx * ev_d - G.kv * ev_dd - G.ki * e_v + G.m * rp[4]
        Rd, Wd, Wdd = desired_rates(F, Fd, Fdd, ryaw)
        e_R, e_W = attitude_errors(R, Rd, W, Wd)
        f = float(F @ R[:, 2])
        J = G.J
        RtRd = R.T @ Rd
        M = -G.kR * e_R - G.kW * e_W + np.cross(W, J @ W) - J @ (skew(W) @ RtRd @ Wd - RtRd @ Wdd)
        qe = qmul(qconj(from_matrix(Rd)), x[I_XI1])
        e_att = 2.0 * (qe[1:] if qe[0] >= 0 else -qe[1:])
        return f, M, e_x, e_att, e_i + self.h * e_x

    def _arm(self, x, rj):
        """tau = M_a(delta) (r_ddot - K_d e_dot - K_p e) - H_a: the nominal arm on a base held at the
        measured pose (base velocity zero), so H_a holds gravity and the joints' own Coriolis terms."""
        G = self.gains
        xa = np.concatenate([x[_ARM_Q], np.zeros(6), x[I_DELTA_DOT], x[I_XI2]])
        Ma, Ha, *_ = self.arm.terms(xa)
        e, ed = x[I_DELTA] - rj[0], x[I_DELTA_DOT] - rj[1]
        v = rj[2] - G.kd_j * ed - G.kp_j * e
        return Ma[6:9, 6:9] @ v - Ha[6:9]


def _main() -> int:
    """Print the gains of the bandwidth rule at the default options (docs/laws.md's table)."""
    from interfaces.controller_params import ControllerParams
    from dynamics.modules import PlantParams

    from . import law_setup

    law = GeometricLaw({}, law_setup(ControllerParams(), PlantParams()))
    g = law.gains
    w_f = law.o["omega_h"] / law.h
    print(f"w_f {w_f:.4g} rad/s, w_x {w_f / law.o['separation']:.4g} rad/s, "
          f"w_i {law.o['integral_ratio'] * w_f / law.o['separation']:.4g} rad/s, m {g.m:.4g} kg")
    print(f"k_x {g.kx:.4g} N/m, k_v {g.kv:.4g} N s/m, k_i {g.ki:.4g} N/(m s), k_R {g.kR:.4g} N m/rad, "
          f"k_W {g.kW:.4g} N m s/rad, K_p {g.kp_j:.4g} 1/s2, K_d {g.kd_j:.4g} 1/s")
    # the joint PD's loop (K_p + K_d s) / s^2 crosses over where w^4 = K_d^2 w^2 + K_p^2
    wc = math.sqrt((g.kd_j ** 2 + math.sqrt(g.kd_j ** 4 + 4 * g.kp_j ** 2)) / 2)
    print(f"joint PD crossover {wc:.4g} rad/s, phase margin {math.atan2(g.kd_j * wc, g.kp_j):.3g} rad, "
          f"phase of one period of delay there {wc * law.h:.3g} rad")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
