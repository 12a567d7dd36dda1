"""The design rules of the aerial manipulator law, applied once at construction (spec 3.0,
docs/controller.md): the time-scale separation of K2, the joint-rate rule of C_R2, the composite
adaptation's constants and s_W of the sampling bound. A base of
:class:`controller_service.aerial.AerialManipulatorLaw`; its step lives there."""
from __future__ import annotations

import warnings

import numpy as np

from dynamics import aerial_manipulator as am

from . import composite as _comp
from .aerial_layout import I_DELTA, I_OMEGA1, I_RHO1, I_Z, Y1, Y2, YFA
from .rd2 import DesignError, constrained_inverse, sampling_bound, solve_s_W

#: spec 3.0 rule 1: h c1 lambda_max(R_eps^-1 K^T K) <= 1 for the loop's own gains (a design error beyond)
HARD_SAMPLING_BOUND = 1.0


class DesignRules:
    """The construction-time rules of AerialManipulatorLaw (they read its parameters and gains)."""

    # ------------------------------------------------------------------ design
    def _separated_K2(self, C_R_scale: float) -> tuple:
        """K2 with its attitude entries raised, if needed, so that the inner loop's attitude gain
        c1 lambda(R^-1 K^T K) is at least ``time_scale_separation`` times the outer loop's position
        gain (the multi-loop premise of Sec. 4.1: the attitude responds "almost instantaneously"
        compared with the position loop; cascade design rule, docs/controller.md). Without G:
        c1 ((k_p + 1/a3^2) + C_R KK) per row, so KK_att = (N g_outer / c1 - (k_p + 1/a3^2)) / C_R2."""
        p = self.p
        K2 = list(p.K2_diag)
        N = p.time_scale_separation
        if not N:
            return tuple(K2)
        base = self.g1.kp_a3
        cr1 = C_R_scale * p.C_R1_scale
        cr2 = C_R_scale * p.C_R2_scale
        g_outer = p.c1 * (base + cr1 * max(p.K1_diag[0:3]))
        kk_att = (N * g_outer / p.c1 - base) / cr2
        for i in (4, 5, 6):
            K2[i] = max(K2[i], kk_att)
        return tuple(K2)

    def _joint_rate_C_R2(self, C_R_scale: float) -> np.ndarray:
        """Diagonal of C_R2, with the entries of the z and joint rows raised, if needed, so that their
        gain c1 lambda(R^-1 K^T K) (without G) is g_j = 1 / (h kappa), kappa = joint_rate_kappa.
        Rule (docs/controller.md): the sampled fast pole of a row, eps_k+1 = (1 - h g kappa) eps_k on a
        plant kappa times lighter than the model in that row, does not alternate in sign for
        h g kappa <= 1, a gain margin of 2 to the zero-order-hold limit h g kappa < 2. Per row,
        g = c1 (k_p + 1/a3^2 + C_R KK), so C_R_j = (g_j / c1 - (k_p + 1/a3^2)) / KK_j."""
        p = self.p
        c = np.full(7, C_R_scale * p.C_R2_scale)
        kappa = p.joint_rate_kappa
        if not kappa:
            return c
        if kappa < 1:
            raise ValueError(f"controller.joint_rate_kappa = {kappa}: expected >= 1 (or null)")
        base = self.g1.kp_a3
        g_j = 1.0 / (self.h * kappa)
        for i in (0, 1, 2, 3):   # z and the joints; the attitude rows have the time-scale rule
            c[i] = max(c[i], (g_j / p.c1 - base) / self.K2_diag[i])
        return c

    def _composite_gains(self) -> "_comp.CompositeGains":
        """The prediction term's constants (docs/controller.md, composite adaptation): the prediction
        error whitened by the controller's disturbance model, the printed W of Sec. 4.1 on the free
        rows (1 N, 0.5 N m, 0.05 N m: weighted least squares with that noise scale), and the
        parameters scaled by their projection box."""
        p = self.p
        for name in ("composite_filter_rad_s", "composite_gain", "composite_memory_s"):
            v = getattr(p, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"controller.{name} = {v}: expected > 0")
        if p.composite_gain * self.h > 1.0:
            raise ValueError(f"controller.composite_gain = {p.composite_gain}: h * gain must be <= 1 "
                             f"(h = {self.h} s), or the sampled update overshoots")
        w = np.diag(am.paper_W(1.0))[_comp.I_FREE]
        D = np.diff(self.bounds, axis=1)[:, 0]
        if np.any(D <= 0):
            raise ValueError("controller.theta_bounds: composite adaptation needs every box of positive width")
        # damping coefficients scaled by the same disturbance scale per unit velocity (1 s)
        D_damp = np.array([w[rows[0]] for rows in _comp.DAMPING_GROUPS])
        return _comp.CompositeGains(p.composite_filter_rad_s, p.composite_gain, p.composite_memory_s, 1.0 / w, D, D_damp)

    def _design_s_W(self) -> float:
        """Spec 3.0 rule 1: the torque blocks of W scaled so that h c1 lambda_max(R^-1 K^T K) <=
        sampling_bound at the initial configuration for c_w_design (the largest c_w of the study)."""
        cw = max(self.p.c_w_design, self.cw)
        if cw == 0:
            return 1.0
        x = self.asm.initial_state()
        th = np.asarray(self.p.theta_hat0, float)
        mt = self._model(self.workspace(), x, th)
        MinvPhi, _ = constrained_inverse(np.linalg.inv(mt.M), mt.J)
        out = []
        for Jh, g in self._design_outputs():
            A_h_W = lambda s, Jh=Jh: Jh @ MinvPhi @ am.paper_W(s)
            try:
                out.append(solve_s_W(A_h_W, g, cw, self.h, self.p.sampling_bound))
            except DesignError:
                # the loop's own gains (and W's force blocks) already use the budget of the robust
                # term: no torque blocks (s_W = 0; the run-time bound then removes G G^T). Gains
                # beyond the hard rule h g <= 1 of spec 3.0 stay a design error.
                hg0 = sampling_bound(A_h_W(0.0), g, cw, self.h)
                if hg0 > HARD_SAMPLING_BOUND:
                    raise DesignError(f"the sampling bound h c1 lambda_max = {hg0:.3g} exceeds {HARD_SAMPLING_BOUND} "
                                      "(spec 3.0 rule 1) even without the robust term: lower C_R, K or c1, "
                                      "or raise the control rate") from None
                warnings.warn(f"h c1 lambda_max = {hg0:.3g} exceeds sampling_bound = {self.p.sampling_bound} without "
                              "the robust term: s_W = 0 (no robust term)", stacklevel=3)
                out.append(0.0)
        return min(out)

    def _design_outputs(self):
        nq = self.asm.nq
        if self.p.variant == "underactuated":
            J1 = np.zeros((6, nq)); J1[Y1["rho1"], I_RHO1] = np.eye(3); J1[Y1["delta"], I_DELTA] = np.eye(3)
            J2 = np.zeros((7, nq)); J2[Y2["z"], I_Z] = 1.0; J2[Y2["delta"], I_DELTA] = np.eye(3)
            J2[Y2["xi_err"], I_OMEGA1] = 0.5 * np.eye(3)
            return [(J1, self.g1), (J2, self.g2)]
        J = np.zeros((9, nq)); J[YFA["rho1"], I_RHO1] = np.eye(3); J[YFA["xi_err"], I_OMEGA1] = 0.5 * np.eye(3)
        J[YFA["delta"], I_DELTA] = np.eye(3)
        return [(J, self.g1)]
