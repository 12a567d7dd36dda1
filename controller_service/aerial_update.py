"""The parameter update of the aerial manipulator law (Eq 61 with its robust modifications, the
measured-acceleration form and the composite prediction term). A base of
:class:`controller_service.aerial.AerialManipulatorLaw`; see docs/controller.md."""
from __future__ import annotations

from typing import TYPE_CHECKING

from interfaces.contract import Q_DOT_SLICE

from . import composite as _comp
from .aerial_layout import FLAG_PROJECTED
from .rd2 import project_box

if TYPE_CHECKING:
    from .aerial import ControllerState, ModelTerms


class UpdateRules:
    """The update steps of AerialManipulatorLaw (they read its parameters, gains and bounds)."""

    def _measured_update(self, qd, st):
        """theta_dot of Eq 61 one period late, with the measured acceleration over that period.

        The regressor F + L_1 needs the acceleration the plant actually had (Remark 3.2); the mean
        acceleration over [t_k-1, t_k] is (q_dot_k - q_dot_k-1)/h, the response to the command
        computed at t_k-1, so it is paired with the regressor and eps of t_k-1 (stored in the state).
        """
        if st.reg_prev is None:
            return None
        A_h, Hk, Mk, KKeps = st.reg_prev
        qdd = (qd - st.qd_prev) / self.h
        nth = Mk.shape[0]
        Z = Hk - (Mk.reshape(nth * Mk.shape[1], -1) @ qdd).reshape(nth, -1).T
        return self.Gamma_inv @ ((A_h @ Z).T @ KKeps)

    def _adapt(self, th, td, res, e: float, td_pred=None):
        """One Euler step of the update: dead zone, sigma-modification toward theta_hat0
        (Ioannou & Sun 1996, Sec. 8.5.2), e-modification, normalization, then projection onto the box.
        ``e`` = ||K1 eps|| of ``res``; ``td_pred``: the prediction term of composite adaptation,
        added after those (which act on the tracking term; under composite no leakage: the
        prediction term is the robustness, docs/controller.md). (theta_new, flags)."""
        p = self.p
        td = self._deadzone(e) * td
        leak = self.comp is None
        if leak and p.leakage_sigma > 0:
            td = td - p.leakage_sigma * (th - self.theta0)
        if leak and p.leakage_e > 0:
            # e-modification (Narendra & Annaswamy, IEEE TAC 1987): the leakage grows with the error
            # that drives the update, so it acts in the bursts of the joint errors (docs/controller.md)
            td = td - (p.leakage_e * e) * (th - self.theta0)
        if self.lam_a_max > 0:
            # normalized update: the step shrinks where the adaptation loop's gain lam_a would break
            # h^2 lam_a <= nu h g_min (docs/controller.md; Ioannou & Sun 1996, Sec. 4.6)
            td = td / (1.0 + res.lam_a / self.lam_a_max)
        if td_pred is not None:
            td = td + td_pred
        th_new = th + self.h * td
        if p.adaptation in ("projection", "composite"):
            th_new, proj = project_box(th_new, self.bounds)
            if proj:
                return th_new, FLAG_PROJECTED
        return th_new, 0

    def _composite_term(self, st: ControllerState, mt: ModelTerms, JuT, qd, th):
        """(theta_dot of the prediction term, FilterState) at this sample, before this sample's
        command is known (controller_service/composite.py; ``JuT``: J_u^T of the applied command)."""
        fs = st.composite if st.composite is not None else _comp.initial_filter(len(th))
        N = _comp.free_basis(mt.J)
        fs = _comp.filter_step(fs, N, mt.M0, mt.H0, mt.Mk, mt.Hk, JuT, qd, self.h, self.comp.lam_f)
        td, _, fs = _comp.prediction_update(fs, th, self.comp, self.h)
        return td, fs, N

    def _compensated(self, mt: ModelTerms, x, st: ControllerState) -> ModelTerms:
        """The model terms with the composite prediction's damping estimate in H (``composite_damping:
        compensate``; adaptive friction compensation by certainty equivalence, Slotine & Li, IJRR 6(3),
        1987; Canudas de Wit, Noel, Aubin & Brogliato, IJRR 10(3), 1991): H - S^T C(q_dot) b_law, with
        b_law the previous sample's estimate projected onto b >= 0 and shrunk by its significance
        (composite.damping_in_law). Otherwise ``mt`` unchanged (docs/controller.md)."""
        if self.comp is None or self.p.composite_damping != "compensate" or st.composite is None:
            return mt
        f = _comp.damping_force(x[Q_DOT_SLICE], _comp.damping_in_law(st.composite, self.comp), len(mt.H))
        return mt._replace(H=mt.H + f)

    def _deadzone(self, n: float) -> float:
        """Continuous dead zone on the update (Ioannou & Sun 1996, Sec. 8.5.4): the update is scaled
        by max(0, 1 - d0 / ||K eps||) (``n`` = ||K eps||), so errors inside the ball the
        disturbance alone sustains do not drive the estimate."""
        d0 = self.p.adaptation_deadzone
        if d0 <= 0:
            return 1.0
        return max(0.0, 1.0 - d0 / n) if n > 0 else 0.0
