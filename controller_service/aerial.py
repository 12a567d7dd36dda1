"""RD2 on the aerial manipulator (paper Sec. 4.1, spec section 3): multi-loop and fully actuated.

Multi-loop (Fig 3): the outer loop ``y1 = [rho1, delta]``, ``u1 = [u_vf (world force at the UAV
COM), u_tau]`` gives the virtual force, hence the attitude reference (with the yaw reference); the
inner loop ``y2 = [z, delta, xi_err]``, ``u2 = [u_f, u_tau]`` computes the rotor thrusts and joint
torques. Only the outer loop drives the parameter update (spec 3.0). Fully actuated (Fig 8):
``y = [rho1, xi_err, delta]``, ``u = [u_vf, u_vtau (body torque, Jacobian of w_1tau), u_tau]``.

The law is a pure step: ``step(t, x, state, ws) -> (command, new_state, telemetry)`` with
everything it remembers in :class:`ControllerState` and its per-step scratch in a
:class:`LawWorkspace` the caller owns (the law is the immutable model, the workspace its data, as
Pinocchio's Model/Data); no sockets, no clocks.
"""
from __future__ import annotations

import os
from dataclasses import replace
from typing import Optional

import numpy as np

from dynamics import aerial_manipulator as am
from dynamics.modules import PlantParams, theta_elements
from dynamics.quaternion import qconj, qmul
from interfaces.contract import N_Q, N_X, Q_DOT_SLICE, Q_SLICE
from interfaces.controller_params import ControllerParams

from . import _native
from . import composite as _comp
from . import model_set as _model_set
from . import model_set_native as _model_set_native
from .rd2 import LoopGains, LoopInputs, LoopModel, LoopOptions, constrained_inverse, loop_law
from .reference import PaperReference, analytic_attitude_reference, attitude_from_force, blended_references, limit_tilt

from .aerial_layout import (E1, E1_D_RHO1, FLAG_BOUND_EXCEEDED, FLAG_FROZEN, FLAG_G_SCALED, FLAG_PROJECTED,  # noqa: F401
                            FLAG_SATURATED, FLAG_TILT_LIMITED, FLAG_TORQUE_LIMITED, I_DELTA, I_DELTA_DOT, I_OMEGA1, I_RHO1, I_XY, I_Z, U1,
                            U_F, U_TAU, UFA, XI1, Y1, Y2, YFA)
from .aerial_design import HARD_SAMPLING_BOUND, DesignRules  # noqa: F401
from .aerial_update import UpdateRules
from .aerial_acceleration import AccelerationRules
from . import aerial_acceleration as _acc
from .disturbance_observer import ObserverRules
from .aerial_state import ControllerState, LawWorkspace, ModelTerms, Telemetry, _Attitude  # noqa: F401
from .aerial_math import _att_error, _inv_spd, clamp_joint_torques, desaturate  # noqa: F401


class AerialManipulatorLaw(DesignRules, UpdateRules, AccelerationRules, ObserverRules):
    """The RD2 law configured for the aerial manipulator. Immutable after construction."""

    def __init__(self, params: ControllerParams, plant: Optional[PlantParams] = None, native: Optional[bool] = None):
        """``native``: True to require the compiled law (controller_service/rd2_kernel.c), False for
        the Python law, None (default) for the compiled one whenever it implements ``params`` and
        MRS_COSIM_PYTHON_LAW is not set to 1. Both compute the same law (docs/controller.md)."""
        self.p = params
        self.plant = plant or PlantParams()
        if params.variant not in ("underactuated", "fully_actuated"):
            raise ValueError(f"controller.variant = {params.variant!r}: expected 'underactuated' or 'fully_actuated'")
        if params.law not in ("rd2", "adaptive_pid", "pd"):
            raise ValueError(f"controller.law = {params.law!r}: expected 'rd2', 'adaptive_pid' or 'pd'")
        if params.adaptation not in ("projection", "literal", "off", "composite"):
            raise ValueError(f"controller.adaptation = {params.adaptation!r}: expected 'projection', 'literal', 'off' "
                             "or 'composite'")
        if params.attitude_reference_derivative not in ("analytic", "filtered", "raw"):
            raise ValueError(f"controller.attitude_reference_derivative = {params.attitude_reference_derivative!r}")
        if params.attitude_reference_acceleration not in _acc.ACCELERATIONS:
            raise ValueError(f"controller.attitude_reference_acceleration = {params.attitude_reference_acceleration!r}: "
                             f"expected one of {', '.join(_acc.ACCELERATIONS)}")
        if params.joint_torque_limit is not None and not params.joint_torque_limit > 0:
            raise ValueError(f"controller.joint_torque_limit = {params.joint_torque_limit}: expected > 0 (N m) or null (off)")
        if params.composite_damping not in ("compensate", "identify"):
            raise ValueError(f"controller.composite_damping = {params.composite_damping!r}: expected 'compensate' or 'identify'")
        if params.delay_compensation not in ("auto", "off"):
            raise ValueError(f"controller.delay_compensation = {params.delay_compensation!r}: expected 'auto' or 'off'")
        if params.disturbance_observer not in ("off", "on", "matched"):
            raise ValueError(f"controller.disturbance_observer = {params.disturbance_observer!r}: expected 'off', 'on' "
                             "or 'matched'")
        if not params.disturbance_observer_rad_s > 0:
            raise ValueError(f"controller.disturbance_observer_rad_s = {params.disturbance_observer_rad_s}: expected > 0 (rad/s)")
        # the disturbance observer's Q-filter bandwidth lambda_d, or None (off; disturbance_observer.py)
        self.dob_lam = float(params.disturbance_observer_rad_s) if params.disturbance_observer != "off" else None
        self.asm = am.nominal_assembly(self.plant, projection=False)
        self.elements = theta_elements(self.plant)
        self.ref = PaperReference(tuple(params.a_A), tuple(params.omega_c))
        self.h = params.h
        self.cw = params.effective_c_w()
        self.enforce = params.sampling_bound if params.enforce_sampling_bound else None
        self.Gamma_inv = np.diag(1.0 / np.asarray(params.Gamma_diag, float))
        self.bounds = np.asarray(params.theta_bounds, float)
        self.theta0 = np.asarray(params.theta_hat0, float)
        self.m_nominal = sum(b.inertia[0] for mod in self.asm.modules for b in mod.bodies)
        self.comp = self._composite_gains() if params.adaptation == "composite" else None
        s = params.C_R_scale
        if params.variant == "underactuated":
            if params.outer_robust_rows not in ("position", "all"):
                raise ValueError(f"controller.outer_robust_rows = {params.outer_robust_rows!r}: expected 'position' or 'all'")
            # the outer loop applies only u_vf; its u_tau is discarded (the inner loop's torques are
            # applied), so by default its robust term covers the position rows (docs/controller.md)
            rows = None
            if params.outer_robust_rows == "position":
                rows = np.zeros(6)
                rows[Y1["rho1"]] = 1.0
            self.g1 = LoopGains(tuple(params.k), np.diag(np.sqrt(params.K1_diag)), s * params.C_R1_scale * np.eye(6), self.cw,
                                params.c1, robust_rows=rows)
            self.K2_diag = self._separated_K2(s)
            self.C_R2_diag = self._joint_rate_C_R2(s)
            self.g2 = LoopGains(tuple(params.k), np.diag(np.sqrt(self.K2_diag)), np.diag(self.C_R2_diag), self.cw, params.c1)
        else:
            self.g1 = LoopGains(tuple(params.k), np.diag(np.sqrt(params.K_fa_diag)), s * params.C_R1_scale * np.eye(9), self.cw, params.c1)
            self.g2 = None
        # normalized update (docs/controller.md): the sampled adaptation loop theta -> eps -> theta
        # is stable while h^2 lam_a < h g_min (g_min the driving loop's slowest eps-loop gain)
        nu = float(params.adaptation_normalization or 0.0)
        if nu < 0:
            raise ValueError(f"controller.adaptation_normalization = {nu}: expected >= 0 (0: off)")
        g_min = params.c1 * float(np.linalg.eigvalsh(self.g1.base_KRK)[0])
        self.lam_a_max = nu * g_min / self.h if nu > 0 else 0.0
        # the loops' evaluation options, chosen once (rd2.LoopOptions): the loop that drives the
        # update (outer / fully actuated) and the inner loop
        literal = params.adaptation == "literal"
        self.opt1 = LoopOptions(self.Gamma_inv, self.h, literal, self.cw, self.enforce, params.update_regressor == "desired",
                                params.update_error == "pd", self.lam_a_max > 0)
        self.opt2 = LoopOptions(self.Gamma_inv, self.h, literal, self.cw, self.enforce)
        self._constant_selectors(self.asm.nq)
        self.s_W = float(params.s_W) if params.s_W is not None else self._design_s_W()
        self.W = am.paper_W(self.s_W)
        self._native = None
        required = bool(native)
        if native is None:
            native = os.environ.get("MRS_COSIM_PYTHON_LAW", "") != "1"
        if native:
            why = _native.supported(self)
            if not why:
                self._native = _native.NativeLaw(self)
            elif required:
                raise ValueError(f"the compiled control law does not implement {why}; use the Python law (native=False)")
        # the estimate kept where the sampled joint rows are stable on every physical plant
        # (compiled when the law is: controller_service/model_set_native.py)
        self.model_set = _model_set.for_law(self) if params.stabilizable_models else None
        self.model_set = _model_set_native.for_law(self.model_set, self)

    def _constant_selectors(self, nq: int) -> None:
        """The loops' constant output and input Jacobians (q / q_dot indexed by name)."""
        self.S_omega1 = np.zeros((3, nq)); self.S_omega1[:, I_OMEGA1] = np.eye(3)
        self.J_outer = np.zeros((6, nq)); self.J_outer[Y1["rho1"], I_RHO1] = np.eye(3); self.J_outer[Y1["delta"], I_DELTA] = np.eye(3)
        self._A_cl = np.zeros((18, 18)); self._A_cl[E1["e_I"], E1["e_P"]] = np.eye(6); self._A_cl[E1["e_P"], E1["e_D"]] = np.eye(6)
        self.S_xy = np.zeros((2, nq)); self.S_xy[0, I_XY[0]] = self.S_xy[1, I_XY[1]] = 1.0
        self.JuT1 = np.zeros((nq, 6)); self.JuT1[I_RHO1, U1["u_vf"]] = np.eye(3); self.JuT1[I_DELTA, U1["u_tau"]] = np.eye(3)
        self.JuT_fa = np.zeros((nq, 9)); self.JuT_fa[I_RHO1, UFA["u_vf"]] = np.eye(3)
        self.JuT_fa[I_OMEGA1, UFA["u_vtau"]] = np.eye(3); self.JuT_fa[I_DELTA, UFA["u_tau"]] = np.eye(3)

    def workspace(self) -> LawWorkspace:
        """A new scratch workspace for :meth:`step` (one per caller that steps this law)."""
        return LawWorkspace(self)

    @property
    def backend(self) -> str:
        """'native' (compiled) or 'python': which implementation ``step`` runs."""
        return "native" if self._native is not None else "python"

    def _model(self, ws: LawWorkspace, x, theta) -> ModelTerms:
        """The model terms at x (ModelTerms), evaluated into ``ws``."""
        M0, H0, J, Jd, r, Mk, Hk = ws.terms(x)
        if self.p.adaptation != "literal":
            M = M0 + (theta @ Mk.reshape(len(theta), -1)).reshape(M0.shape)
            H = H0 + Hk @ theta
        else:
            M, H = M0.copy(), H0.copy()
        return ModelTerms(M, H, J, Jd, r, M0, H0, Mk, Hk)

    # ------------------------------------------------------------------ state
    def initial_state(self) -> ControllerState:
        n1 = 6 if self.p.variant == "underactuated" else 9
        return ControllerState(e_I1=np.zeros(n1), e_I2=np.zeros(7), theta_hat=np.asarray(self.p.theta_hat0, float).copy(),
                               wd_ref_prev=np.zeros(3))

    # ------------------------------------------------------------------ the law
    def step(self, t: float, x: np.ndarray, state: ControllerState, ws: Optional[LawWorkspace] = None):
        """One sample: (command u (7 underactuated: [u_f, u_tau]; 9 fully actuated), new state, Telemetry).

        ``ws``: the caller's workspace (``self.workspace()``); None makes one for this call."""
        x = np.asarray(x, float)
        if x.shape != (N_X,) or not np.all(np.isfinite(x)):
            raise ValueError(f"controller measurement must be {N_X} finite values (interfaces.contract.STATE_NAMES)")
        if ws is None:
            ws = self.workspace()
        if self._native is not None:
            out = self._step_native(t, x, state, ws)
        elif self.p.variant == "fully_actuated":
            out = self._step_fa(t, x, state, ws)
        else:
            out = self._step_ua(t, x, state, ws)
        return out if self.model_set is None else self._stabilizable(out, ws)

    def _stabilizable(self, out, ws: LawWorkspace):
        """The new estimate moved into the stabilizable model set (controller_service/model_set.py) at
        this sample's configuration (the workspace's terms, evaluated by the step): (u, state, Telemetry)."""
        u, new_state, tel = out
        tm = ws.terms
        info = self.model_set_information(new_state)
        if ws.native is not None and isinstance(self.model_set, _model_set_native.NativeModelSet):
            th, moved = self.model_set.project_at(new_state.theta_hat, ws.native, info)   # the same terms' buffers
        else:
            th, moved = self.model_set.project(new_state.theta_hat, tm.M, tm.Mk, tm.J[:self.asm.nlam], info)
        if not moved:
            return out
        tel.theta_hat, tel.flags = th, tel.flags | FLAG_PROJECTED
        return u, replace(new_state, theta_hat=th), tel

    def model_set_information(self, new_state: ControllerState):
        """The ``info`` of the set's path (model_set.StabilizableModels.project) for a step's new state:
        composite's information (Q of theta (n_theta x n_theta), D, floor) on the information path, else None."""
        if self.p.stabilizable_path != "information" or new_state.composite is None:
            return None
        n = len(new_state.theta_hat)
        return new_state.composite.Q[:n, :n], self.comp.D, self.comp.floor

    def _step_native(self, t, x, st: ControllerState, ws: LawWorkspace):
        """The compiled law: the same numbers as _step_ua / _step_fa (to rounding)."""
        u, eI1, eI2, th, wd, u_prev, ro, tv, cf, ob = self._native.step(t, x, st, ws.native)
        if self.p.variant == "underactuated":
            new_state = ControllerState(e_I1=eI1, e_I2=eI2, theta_hat=th, wd_ref_prev=wd, u_prev=u_prev,
                                        ref_origin=ro, k=st.k + 1, composite=cf, dob=ob)
        else:
            new_state = replace(st, e_I1=eI1, theta_hat=th, ref_origin=ro, k=st.k + 1, composite=cf, dob=ob)
        tel = Telemetry(tv[0:3], tv[3:6], tv[6:9], tv[9:13].copy(), float(tv[13]), float(tv[14]), int(tv[15]),
                        tv[16:20], tv[20:23], float(tv[23]))
        return u, new_state, tel

    def _step_ua(self, t, x, st: ControllerState, ws: LawWorkspace):
        """The multi-loop law (Fig 3): outer loop, attitude reference, inner loop, update."""
        th = st.theta_hat
        mt, st = self._observed(self._compensated(self._model(ws, x, th), x, st), x, st)
        Minv = _inv_spd(mt.M)
        shared = constrained_inverse(Minv, mt.J)
        rp, rj, ryaw, ref_origin = self._references(t, x, st, 4)
        res1, eP1, eD1 = self._outer_loop(x, st, mt, Minv, shared, rp, rj)
        acc = self._position_acceleration(x, st, mt, rj)
        att = self._attitude_reference(x, st, res1, eP1, eD1, rp, ryaw, acc)
        m2, res2, eP2, ya, u, nsat, nclamp = self._inner_loop(x, st, mt, Minv, shared, rp, rj, res1, att)
        return self._update_ua(x, st, mt, m2, res1, res2, eP1, eP2, ya, u, nsat, nclamp, att, ref_origin)

    def _outer_loop(self, x, st: ControllerState, mt: ModelTerms, Minv, shared, rp, rj):
        """Outer loop: y1 = [rho1, delta], u1 = [u_vf, u_tau]: (LoopResult, e_P1, e_D1)."""
        q, qd = x[Q_SLICE], x[Q_DOT_SLICE]
        m1 = LoopModel(Minv, mt.H, mt.J, mt.Jd, self.JuT1, self.J_outer, np.zeros(6), self.S_omega1, st.wd_ref_prev,
                       mt.Hk, mt.Mk, self.W, shared)
        y1 = np.concatenate([q[I_RHO1], q[I_DELTA]])
        yd1 = np.concatenate([qd[I_RHO1], qd[I_DELTA_DOT]])
        r1 = np.concatenate([rp[0], rj[0]]); rd1 = np.concatenate([rp[1], rj[1]]); rdd1 = np.concatenate([rp[2], rj[2]])
        eP1, eD1 = y1 - r1, yd1 - rd1
        res1 = loop_law(m1, self.g1, LoopInputs(st.e_I1, eP1, eD1, rdd1, st.theta_hat), self.opt1)
        return res1, eP1, eD1

    def _attitude_reference(self, x, st: ControllerState, res1, eP1, eD1, rp, ryaw, acc) -> "_Attitude":
        """The attitude reference from the yaw reference and the thrust direction of Eq 70:
        m [rho_ddot + c_G e_z] = T_R e_z sum(u_f), with rho_ddot the outer loop's commanded
        acceleration r_ddot + psi_2 (what u_vf achieves under the model). Using u_vf itself would
        feed the measured attitude back into its own reference (docs/controller.md). ``acc``: the
        UAV acceleration (3, world) for e_D_dot (controller_service/aerial_acceleration.py)."""
        p, h = self.p, self.h
        mhat = self._m_hat(st.theta_hat)
        g = self.plant.gravity
        f_raw = mhat * (rp[2] + res1.psi_2[Y1["rho1"]] + np.array([0.0, 0.0, g]))
        d_F = self._observed_force(st)    # the disturbance observer's UAV force (world), or None
        if d_F is not None:
            f_raw = f_raw - d_F
        limiter = lambda v: limit_tilt(v, p.max_tilt_rad, p.min_lift_fraction * mhat * g)
        f_cmd = limiter(f_raw)
        tilt_limited = bool(np.any(np.abs(f_cmd - f_raw) > 1e-12))
        mode = p.attitude_reference_derivative
        new = {}
        if mode == "analytic":
            e1 = np.concatenate([st.e_I1, eP1, eD1])
            A_cl = self._A_cl.copy()
            A_cl[E1["e_D"], :] = res1.Kpsi
            # e1_dot with the measured e_P, e_D and, for the position rows, the UAV acceleration
            # ``acc`` (by default Eq 70 from the measured attitude and the thrust applied over the
            # last period, Remark 3.2); the joint rows and the jerk follow the ideal loop (e_D_dot = psi).
            ideal = A_cl @ e1
            if d_F is not None:
                acc = acc + d_F / mhat
            de = ideal.copy()
            de[E1_D_RHO1] = acc - rp[2]
            psi_d = res1.Kpsi @ de
            dde = A_cl @ de
            dde[E1_D_RHO1] = psi_d[Y1["rho1"]]
            psi_dd = res1.Kpsi @ dde
            fd = mhat * (rp[3] + psi_d[Y1["rho1"]])
            fdd = mhat * (rp[4] + psi_dd[Y1["rho1"]])
            xi_r, w_r, wd_r = analytic_attitude_reference(f_raw, fd, fdd, ryaw, limiter=limiter)
        else:
            xi_r = attitude_from_force(f_cmd, ryaw[0])
            if st.xi_ref_prev is None:
                w_raw, wd_raw = np.zeros(3), np.zeros(3)
            else:
                xp = st.xi_ref_prev if np.dot(st.xi_ref_prev, xi_r) >= 0 else -st.xi_ref_prev
                w_raw = 2 * qmul(qconj(xp), xi_r)[1:] / h
                wd_raw = (w_raw - st.w_ref_prev) / h if st.w_ref_prev is not None else np.zeros(3)
            new["xi_ref_prev"], new["w_ref_prev"] = xi_r, w_raw
            if mode == "raw":
                w_r, wd_r = w_raw, wd_raw
            else:
                a = h / (p.filter_tau_s + h)
                w_r = w_raw if st.w_ref_f is None else st.w_ref_f + a * (w_raw - st.w_ref_f)
                wd_r = wd_raw if st.wd_ref_f is None else st.wd_ref_f + a * (wd_raw - st.wd_ref_f)
                new["w_ref_f"], new["wd_ref_f"] = w_r, wd_r
        return _Attitude(xi_r, w_r, wd_r, f_cmd, tilt_limited, new)

    def _inner_loop(self, x, st: ControllerState, mt: ModelTerms, Minv, shared, rp, rj, res1, att: "_Attitude"):
        """Inner loop: y2 = [z, delta, xi_err], u2 = [u_f, u_tau]; the thrusts desaturated.
        (LoopModel, LoopResult, e_P2, attitude error y, command u, number of saturated rotors)."""
        p = self.p
        q, qd = x[Q_SLICE], x[Q_DOT_SLICE]
        zero3 = np.zeros(3)
        ya, yda, Ja, ba = _att_error(x[XI1], att.xi_r, qd[I_OMEGA1], att.w_r, att.wd_r)
        J2 = np.zeros((7, N_Q)); J2[Y2["z"], I_Z] = 1.0; J2[Y2["delta"], I_DELTA] = np.eye(3); J2[Y2["xi_err"], I_OMEGA1] = Ja
        b2 = np.concatenate([[0.0], zero3, ba])
        # Eq 70: the x/y accelerations from the thrust direction and the outer loop's z acceleration
        rho_dd_z = rp[2, 2] + res1.psi_2[Y1["rho1"]][2]
        f_cmd = att.f_cmd
        fz = f_cmd[2] if abs(f_cmd[2]) > 1e-6 else 1e-6
        qdd_i2 = (rho_dd_z + self.plant.gravity) * f_cmd[0:2] / fz
        if st.dob is not None:
            qdd_i2 = self._observed_xy_acceleration(st, rho_dd_z, f_cmd)
        m2 = LoopModel(Minv, mt.H, mt.J, mt.Jd, am.input_jacobian_T(self.asm, self.plant, x), J2, b2, self.S_xy, qdd_i2,
                       mt.Hk, mt.Mk, self.W, shared)
        y2 = np.concatenate([[q[I_Z]], q[I_DELTA], ya])
        yd2 = np.concatenate([[qd[I_Z]], qd[I_DELTA_DOT], yda])
        r2 = np.concatenate([[rp[0, 2]], rj[0], zero3]); rd2 = np.concatenate([[rp[1, 2]], rj[1], zero3])
        rdd2 = np.concatenate([[rp[2, 2]], rj[2], zero3])
        eP2, eD2 = y2 - r2, yd2 - rd2
        res2 = loop_law(m2, self.g2, LoopInputs(st.e_I2, eP2, eD2, rdd2, st.theta_hat), self.opt2)
        u = res2.u.copy()
        if p.law == "pd":
            u = self._pd(m2, res2, eP2, eD2)
        u_f_sat, nsat = desaturate(u[U_F], self.plant.thrust_min, self.plant.thrust_max)
        u[U_F] = u_f_sat
        u[U_TAU], nclamp = clamp_joint_torques(u[U_TAU], p.joint_torque_limit)
        return m2, res2, eP2, ya, u, nsat, nclamp

    def _update_ua(self, x, st: ControllerState, mt: ModelTerms, m2, res1, res2, eP1, eP2, ya, u, nsat, nclamp,
                   att: "_Attitude", ref_origin):
        """Integrals and parameter update (outer loop only), frozen while an actuator is at its limit
        (conditional integration, anti-windup; docs/controller.md) or the tilt is limited;
        flags, new state and telemetry: (u, ControllerState, Telemetry)."""
        p, h, th = self.p, self.h, st.theta_hat
        qd = x[Q_DOT_SLICE]
        flags = (FLAG_SATURATED if nsat else 0) | (FLAG_TORQUE_LIMITED if nclamp else 0)
        tilt_limited = att.tilt_limited
        enorm = float(np.linalg.norm(self.g1.K @ res1.eps))   # ||K1 eps||: the update and telemetry
        eI1, eI2, th_new = st.e_I1, st.e_I2, th
        td_pred, comp_state = None, st.composite
        if self.comp is not None:
            td_pred, comp_state, N = self._composite_term(st, mt, m2.JuT, qd, th)
            comp_state = _comp.with_command(comp_state, N, m2.JuT, u)
        if tilt_limited:
            flags |= FLAG_TILT_LIMITED
        at_limit = bool(nsat or nclamp or tilt_limited)
        if not at_limit and p.law != "pd":
            eI1 = st.e_I1 + h * eP1
            eI2 = st.e_I2 + h * eP2
            if p.adaptation != "off":
                if p.update_regressor == "measured":
                    td = self._measured_update(qd, st)
                    td = np.zeros_like(th) if td is None else td
                else:
                    td = res1.theta_dot
                th_new, f = self._adapt(th, td, res1, enorm, td_pred)
                flags |= f
        elif at_limit:
            flags |= FLAG_FROZEN
            if td_pred is not None and p.law != "pd":
                # the tracking term is frozen (conditional integration); the prediction term uses
                # the command actually applied, which saturation does not invalidate
                th_new, f = self._adapt(th, np.zeros_like(th), res1, enorm, td_pred)
                flags |= f
        hg = max(res1.hg, res2.hg)
        if min(res1.G_scale, res2.G_scale) < 1.0:
            flags |= FLAG_G_SCALED
        if hg > 1.0:
            flags |= FLAG_BOUND_EXCEEDED
        new_state = replace(st, e_I1=eI1, e_I2=eI2, theta_hat=th_new, wd_ref_prev=att.wd_r, u_prev=u.copy(), qd_prev=qd.copy(), k=st.k + 1, ref_origin=ref_origin,
                            composite=comp_state,
                            reg_prev=(res1.A_h, mt.Hk.copy(), mt.Mk.copy(), self.g1.KK @ res1.eps)
                            if p.update_regressor == "measured" else None, **att.new)
        new_state = self._observer_hold(new_state, mt, x, u)
        tel = Telemetry(eP1[Y1["rho1"]], eP1[Y1["delta"]], 2 * ya, th_new, self.s_W, hg, flags, att.xi_r,
                        res1.u[U1["u_vf"]], enorm)
        return u, new_state, tel

    def _m_hat(self, theta) -> float:
        """The model's total mass (kg): the nominal modules' plus the estimated theta_M, theta_m1,
        theta_m2 (Eq 70's m_hat)."""
        return self.m_nominal + theta[0] + theta[1] + theta[2]

    def _references(self, t, x, st: ControllerState, pos_order: int):
        """(rp, rj, ryaw, ref_origin): the paper's references, blended from the state latched at the
        first sample when reference_blend_s > 0 (reference.blended_references)."""
        return blended_references(self.ref, self.p.reference_blend_s, t, x, st.ref_origin, pos_order)

    def _pd(self, m: LoopModel, res, eP, eD):
        """Model-based PD of Eq 10 with the RD2 loop's gains at c_w = 0 and no integral/adaptation:
        K_P = c1 R^-1 K^T K k_p, K_D = c1 R^-1 K^T K (docs/controller.md)."""
        B = -self.p.c1 * self.g2.base_Rinv @ self.g2.KK
        psi = B @ (self.g2.k[1] * eP + eD)
        return res.u_f + res.Lam_u_dag @ psi

    def _step_fa(self, t, x, st: ControllerState, ws: LawWorkspace):
        """The fully actuated law (Fig 8): y = [rho1, xi_err, delta], u = [u_vf, u_vtau, u_tau]."""
        p, h = self.p, self.h
        q, qd = x[Q_SLICE], x[Q_DOT_SLICE]
        th = st.theta_hat
        mt, st = self._observed(self._compensated(self._model(ws, x, th), x, st), x, st)
        Minv = _inv_spd(mt.M)
        rp, rj, ryaw, ref_origin = self._references(t, x, st, 2)
        xi_r = np.array([np.cos(0.5 * ryaw[0]), 0.0, 0.0, np.sin(0.5 * ryaw[0])])  # roll = pitch = 0, the yaw reference
        w_r, wd_r = np.array([0.0, 0.0, ryaw[1]]), np.array([0.0, 0.0, ryaw[2]])
        ya, yda, Ja, ba = _att_error(x[XI1], xi_r, qd[I_OMEGA1], w_r, wd_r)
        Jh = np.zeros((9, N_Q)); Jh[YFA["rho1"], I_RHO1] = np.eye(3); Jh[YFA["xi_err"], I_OMEGA1] = Ja
        Jh[YFA["delta"], I_DELTA] = np.eye(3)
        bh = np.concatenate([np.zeros(3), ba, np.zeros(3)])
        m = LoopModel(Minv, mt.H, mt.J, mt.Jd, self.JuT_fa, Jh, bh, np.zeros((0, N_Q)), np.zeros(0), mt.Hk, mt.Mk, self.W)
        y = np.concatenate([q[I_RHO1], ya, q[I_DELTA]])
        yd = np.concatenate([qd[I_RHO1], yda, qd[I_DELTA_DOT]])
        z3 = np.zeros(3)
        r = np.concatenate([rp[0], z3, rj[0]]); rd = np.concatenate([rp[1], z3, rj[1]]); rdd = np.concatenate([rp[2], z3, rj[2]])
        eP, eD = y - r, yd - rd
        res = loop_law(m, self.g1, LoopInputs(st.e_I1, eP, eD, rdd, th), self.opt1)
        u = res.u.copy()
        u[UFA["u_tau"]], nclamp = clamp_joint_torques(u[UFA["u_tau"]], p.joint_torque_limit)
        flags = FLAG_TORQUE_LIMITED | FLAG_FROZEN if nclamp else 0
        th_new = th
        enorm = float(np.linalg.norm(self.g1.K @ res.eps))
        td_pred, comp_state = None, st.composite
        if self.comp is not None:
            td_pred, comp_state, N = self._composite_term(st, mt, self.JuT_fa, qd, th)
            comp_state = _comp.with_command(comp_state, N, self.JuT_fa, u)   # the command applied
        if p.adaptation != "off":
            if not nclamp:
                th_new, f = self._adapt(th, res.theta_dot, res, enorm, td_pred)
                flags |= f
            elif td_pred is not None:   # clamped: the tracking term frozen, the prediction term not
                th_new, f = self._adapt(th, np.zeros_like(th), res, enorm, td_pred)
                flags |= f
        if res.hg > 1.0:
            flags |= FLAG_BOUND_EXCEEDED
        e_I1 = st.e_I1 if nclamp else st.e_I1 + h * eP
        new_state = replace(st, e_I1=e_I1, theta_hat=th_new, k=st.k + 1, ref_origin=ref_origin, composite=comp_state)
        new_state = self._observer_hold(new_state, mt, x, u)
        tel = Telemetry(eP[YFA["rho1"]], eP[YFA["delta"]], 2 * ya, th_new, self.s_W, res.hg, flags, xi_r,
                        res.u[UFA["u_vf"]], enorm)
        return u, new_state, tel


def step(t: float, measurement: np.ndarray, reference, controller_state: ControllerState, params: ControllerParams):
    """The pure form of the law: (command, new controller state). ``reference`` is unused (the
    paper's reference generator is part of params); kept for the signature of conventions.md."""
    law = _law_cache(params)
    u, s, _ = law.step(t, measurement, controller_state)
    return u, s


_CACHE: dict = {}


def _law_cache(params: ControllerParams) -> AerialManipulatorLaw:
    law = _CACHE.get(params)
    if law is None:
        law = _CACHE[params] = AerialManipulatorLaw(params)
    return law
