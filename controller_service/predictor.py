"""Delay compensation: the measured state predicted over the link's round trip (a Smith predictor).

A link that holds each message for ``d_up`` periods to the controller and ``d_down`` back applies
the command computed from ``x_k`` over ``[t_(k+d), t_(k+d+1)]``, ``d = d_up + d_down``. The law
was designed for ``d = 0``; with ``d = 2`` (one period each way) it diverges (docs/controller.md).
The classic remedy for a known dead time is to control the prediction of the undelayed plant
(O. J. M. Smith, "Closer control of loops with dead time", Chem. Eng. Prog. 53, 1957); for a
state-space plant the predictor is the state at the time the command takes effect,

    x_hat(t_(k+d)) = x_k + integral over [t_k, t_(k+d)] of f(x, u_applied)          (Smith; Manitius &
                                                                                  Olbrot, IEEE TAC 24(4),
                                                                                  1979; Artstein, IEEE TAC
                                                                                  27(4), 1982)

with ``u_applied`` over those ``d`` periods the commands already sent but not yet applied (those
answering the states ``k-d .. k-1``), and ``f`` the controller's own model: the nominal assembly
with the estimated elements at ``theta_p`` (M = M0 + sum theta_i M_i, spec 2.4), the rotor and
joint inputs, no dissipation (not in the law's model), plus ``Q_hat``, the lumped generalised force
the model missed over the previous horizon (:meth:`DelayCompensatedLaw.model_error`). ``theta_p``
is the predictor's own least-squares estimate (:meth:`DelayCompensatedLaw.identify`;
``own_estimate=False``: the law's ``theta_hat``, which with the paper's update does not learn and
ran the delayed loop away, docs/controller.md). The law is then stepped at ``(t_(k+d), x_hat)``.
With an exact model the prediction is the plant's state at ``t_(k+d)``
(tests/test_delay_predictor.py), so the loop is the undelayed one shifted by ``d``.

**The delay is measured, not set.** ``PLANT_STATE_B.command_age`` = ``k`` minus the step that the
command applied over ``[t_(k-1), t_k]`` answered (interfaces/mavlink/mrs_cosim.xml); that command
answered state ``k-1-d``, so ``d = command_age - 1``. A lost command shows as a larger age (the plant
holds an older one), so the estimate is the minimum over the last ``window`` ages (a windowed
minimum filter, as TCP estimates the propagation delay from round-trip samples; e.g. Cardwell et
al., "BBR: congestion-based congestion control", ACM Queue 14(5), 2016), capped at
``max_periods``. Age 0 (no command applied yet, or a plant that does not send the field) is not a
sample; with no sample the law runs unpredicted, so a link without delay gives exactly the plain
law's numbers.

The wrapper is pure like the law: ``step(t, x, state, step, command_age, ws) -> (u, state, telemetry)``;
its :class:`PredictorState` holds the law's state, the commands sent and the age window, and its
scratch (the prediction model whose inertias it sets, the identification's element terms, the law's
workspace) lives in a :class:`PredictorWorkspace` the caller owns (``workspace()``), as the law's
``LawWorkspace``: one predictor serves interleaved or concurrent runs.

**Compiled numerics.** :meth:`~DelayCompensatedLaw.identify`, :meth:`~DelayCompensatedLaw.model_error`
and :meth:`~DelayCompensatedLaw.predict` run in C (``rd2_predictor.c`` through
:mod:`controller_service.predictor_native`) when the law is compiled, as the law chooses its own;
their Python bodies here stay the reference (``backend="python"``; tests/test_predictor_native.py:
agreement to round-off).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from dynamics import aerial_manipulator as am
from dynamics.modules import theta_elements
from interfaces.contract import BY_NAME

from . import predictor_native
from .aerial import U_F, AerialManipulatorLaw, ControllerState
from .aerial_state import reseeded

#: Integration step of the prediction: the plant's own RK4 step (the contract's step_size).
PREDICTION_STEP_S = float(BY_NAME["step_size"].start)


@dataclass(frozen=True)
class PredictorState:
    """What the delay-compensated law remembers: the law's state, the last commands it sent as
    ``(step, u)`` pairs (oldest first), the last command ages and the delay in use (periods)."""

    law: ControllerState
    sent: tuple = ()
    ages: tuple = ()
    delay_periods: int = 0
    pending: tuple = ()                   # (target step, predicted q_dot, generalised force used) of recent predictions
    q_model_error: Optional[np.ndarray] = None   # Q_hat (nq): lumped generalised force the model misses
    theta_p: Optional[np.ndarray] = None  # the prediction model's estimate (least squares, identify())
    P: Optional[np.ndarray] = None        # its covariance
    x_prev: Optional[np.ndarray] = None   # the previous measured state (identification)

    @property
    def theta_hat(self) -> np.ndarray:
        return self.law.theta_hat

    @property
    def k(self) -> int:
        return self.law.k


class PredictorWorkspace:
    """The scratch of one caller of :class:`DelayCompensatedLaw` (Pinocchio's Data to its Model):
    the prediction model (an assembly whose estimated bodies' inertias :meth:`~DelayCompensatedLaw.set_theta`
    overwrites), its loads and state buffer ``x`` (38,), the identification's element terms and the
    law's :class:`~controller_service.aerial.LawWorkspace`."""

    __slots__ = ("asm", "loads", "x", "id_terms", "law", "theta_set")

    def __init__(self, pred: "DelayCompensatedLaw"):
        self.asm = am.nominal_assembly(pred.plant)   # integrated as the plant integrates (Baumgarte, projection)
        self.loads = self.asm.loads()
        self.x = np.zeros(self.asm.nx)
        self.id_terms = am.nominal_assembly(pred.plant, projection=False).element_set(theta_elements(pred.plant))
        self.law = pred.law.workspace()
        self.theta_set: Optional[np.ndarray] = None   # the theta the model's inertias are at


class BoundPredictor:
    """A :class:`DelayCompensatedLaw` with one caller's workspace bound in (the service's):
    ``step(t, x, state, step, command_age)``; everything else is the predictor's."""

    def __init__(self, pred: "DelayCompensatedLaw"):
        self.pred, self.ws = pred, pred.workspace()

    def step(self, t: float, x: np.ndarray, state: PredictorState, step: int, command_age: int = 0):
        return self.pred.step(t, x, state, step, command_age, self.ws)

    def __getattr__(self, name):
        return getattr(self.pred, name)


class DelayCompensatedLaw:
    """:class:`AerialManipulatorLaw` behind a state predictor over the measured link delay.

    Args:
        law: the (pure) law; its nominal model, plant parameters and theta_hat are used.
        window: command ages over which the delay is the minimum (periods; 0.2 s at 200 Hz).
        max_periods: largest round trip compensated (periods).
        step_s: integration step of the prediction (RK4), at most this.
        backend: "auto" (the compiled numerics, ``rd2_predictor.c``, when the law is compiled, as the
            law chooses its own) or "python" (this module's reference implementation).
    """

    def __init__(self, law: AerialManipulatorLaw, window: int = 40, max_periods: int = 16,
                 step_s: float = PREDICTION_STEP_S, correct: bool = True, own_estimate: bool = True,
                 backend: str = "auto"):
        if law.p.variant != "underactuated":
            raise ValueError("delay compensation: implemented for the underactuated variant (its command is the "
                             "plant's input u = [u_f, u_tau])")
        if window < 1 or max_periods < 0 or not step_s > 0:
            raise ValueError(f"delay compensation: window = {window} (>= 1), max_periods = {max_periods} (>= 0), "
                             f"step_s = {step_s} (> 0)")
        self.law = law
        self.p, self.h, self.plant = law.p, law.h, law.plant
        self.window, self.max_periods = int(window), int(max_periods)
        self.correct = bool(correct)
        self.own_estimate = bool(own_estimate)
        self.nsub = max(1, int(math.ceil(self.h / step_s - 1e-9)))
        # the model's layout (read only; what a step writes is in a PredictorWorkspace)
        self.asm = am.nominal_assembly(self.plant)
        self.nq = self.asm.nq
        self._bodies = self._estimated_bodies()
        moving = [w for w in law.p.omega_c if w > 0]
        if not moving:
            raise ValueError("the reference has no frequency above 0 (omega_c): no excitation period to identify over")
        self.excitation_period_s = 2 * math.pi / min(moving)   # the reference's period (4 pi s)
        if backend not in ("auto", "python"):
            raise ValueError(f"delay compensation: backend = {backend!r} (auto or python)")
        self._native = None
        if backend == "auto" and not predictor_native.supported(self):
            self._native = predictor_native.NativePredictor(self)

    @property
    def numerics(self) -> str:
        """'native' when identify, model_error and predict run compiled (rd2_predictor.c), else 'python'."""
        return "native" if self._native is not None else "python"

    # the law's interface, for the service
    @property
    def s_W(self) -> float:
        return self.law.s_W

    @property
    def m_nominal(self) -> float:
        return self.law.m_nominal

    @property
    def backend(self) -> str:
        return self.law.backend

    def workspace(self) -> PredictorWorkspace:
        """A new scratch workspace for :meth:`step` (one per caller that steps this predictor)."""
        return PredictorWorkspace(self)

    def bound(self) -> BoundPredictor:
        """This predictor with a workspace of its own bound in (for one caller, the service)."""
        return BoundPredictor(self)

    def initial_state(self) -> PredictorState:
        return PredictorState(self.law.initial_state())

    def wrap(self, law_state: ControllerState) -> PredictorState:
        """A predictor state around an existing law state (parameters changed mid-run)."""
        return PredictorState(law_state)

    # ------------------------------------------------------------------ model
    def _estimated_bodies(self) -> list:
        """[(module, body, nominal 10 params, [(theta index, element params)])] of the bodies that
        carry estimated elements (dynamics.modules.theta_elements)."""
        out: dict = {}
        for i, (module, el) in enumerate(theta_elements(self.plant)):
            key = (module, el.body)
            if key not in out:
                mod = self.asm.modules[self.asm.index(module)]
                base = np.asarray(mod.bodies[mod.body_index(el.body)].inertia, float)
                out[key] = (module, el.body, base, [])
            out[key][3].append((i, np.asarray(el.params, float)))
        return list(out.values())

    def identify(self, st: PredictorState, x: np.ndarray, step: int, command_age: int,
                 ws: Optional[PredictorWorkspace] = None) -> tuple:
        """(theta_p, P): one recursive least-squares step on the equations of motion over the last period.

        Over [t_(k-1), t_k] the plant applied the command answering state k - command_age (known:
        the controller sent it); with the mean acceleration a = (q_dot_k - q_dot_(k-1)) / h and the
        model linear in theta (M = M0 + sum theta_i M_i, H = H0 + sum theta_i H_i, spec 2.4),
        M a - H - J_u^T u = J^T lambda + w, projected on the null space N of the constraint Jacobian
        J (which removes lambda): N^T (J_u^T u + H0 - M0 a) = sum_i theta_i N^T (M_i a - H_i) + N^T w,
        i.e. y = A theta + e with y = N^T b, A = N^T Phi.
        Recursive least squares with exponential forgetting over one period of the reference
        (T = 4 pi s, the excitation's period: lambda = 1 - h / T) and the projection box of the law
        (Astrom & Wittenmark, Adaptive Control, 2nd ed. 1995, Sec. 2.2; the prediction-error
        identification of Slotine & Li's composite adaptation, Automatica 25(4), 1989). The
        disturbance w is the equation error.

        Computed in the information form (n_theta x n_theta; the same recursion by the matrix
        inversion lemma): with G = A^T A and r = A^T y, P+ = (lambda I + P G)^-1 P and
        theta+ = theta + P+ (r - G theta). G and r need no basis N: N N^T = I - J^T (J J^T)^-1 J
        (the orthogonal projector onto null(J)), so G = Phi^T N N^T Phi and r = Phi^T N N^T b
        (tests/test_delay_predictor.py checks it against the textbook recursion on N^T)."""
        th = st.theta_p if st.theta_p is not None else self.law.theta0.copy()
        P = st.P if st.P is not None else np.diag(np.square(self.law.bounds[:, 1] - self.law.bounds[:, 0]))
        xp = st.x_prev
        if xp is None or command_age <= 0:
            return th, P
        applied = [u for s, u in st.sent if s == step - command_age]
        if not applied:
            return th, P
        if self._native is not None:
            return self._native.identify(th, P, xp, x, applied[0])
        ws = ws if ws is not None else self.workspace()
        nq = self.nq
        a = (x[nq:2 * nq] - xp[nq:2 * nq]) / self.h
        M0, H0, J, _, _, Mk, Hk = ws.id_terms(xp)
        u = np.array(applied[0], float)
        u[U_F] = am.saturate(u[U_F], self.plant)[0]
        nth = Mk.shape[0]
        B = np.empty((nq, nth + 1))                                 # [Phi | b]
        B[:, :nth] = (Mk.reshape(nth * nq, nq) @ a).reshape(nth, nq).T - Hk   # Phi_i = M_i a - H_i
        B[:, nth] = am.input_jacobian_T(self.asm, self.plant, xp) @ u + H0 - M0 @ a
        if J.shape[0]:
            B -= J.T @ np.linalg.solve(J @ J.T, J @ B)              # N N^T [Phi | b]
        Gr = B[:, :nth].T @ B                                        # [G | r] (N N^T is idempotent)
        G, r = Gr[:, :nth], Gr[:, nth]
        lam = 1.0 - self.h / self.excitation_period_s
        P = np.linalg.solve(lam * np.eye(nth) + P @ G, P)
        th = th + P @ (r - G @ th)
        return np.clip(th, self.law.bounds[:, 0], self.law.bounds[:, 1]), 0.5 * (P + P.T)

    def set_theta(self, theta_hat: np.ndarray, ws: PredictorWorkspace) -> None:
        """The workspace model's inertias at theta_hat: M = M0 + sum theta_i M_i exactly (inertias are
        linear); nothing to write when they are already at theta_hat."""
        if ws.theta_set is not None and np.array_equal(ws.theta_set, theta_hat):
            return
        for module, body, base, els in self._bodies:
            ws.asm.set_body_inertia(module, body, base + sum(theta_hat[i] * e for i, e in els))
        ws.theta_set = np.array(theta_hat, float)

    def predict(self, x: np.ndarray, commands: list, theta_hat: np.ndarray,
                q_extra: Optional[np.ndarray] = None, ws: Optional[PredictorWorkspace] = None) -> Optional[np.ndarray]:
        """The model's state after applying ``commands`` (each u (7) for one period, in order) from ``x``
        (38,), with the generalised force ``q_extra`` (nq) added over the horizon; None if the
        integration failed (the measured state is then used). Integrated in ``ws.x``."""
        ws = ws if ws is not None else self.workspace()
        if self._native is not None:
            return self._native.predict(x, commands, theta_hat, q_extra, ws.x)
        self.set_theta(theta_hat, ws)
        xp = ws.x
        xp[:] = x
        zero_w = np.zeros(am.N_W)
        for u in commands:
            am.set_plant_loads(ws.loads, ws.asm, self.plant, u, zero_w, dissipation=False)
            if q_extra is not None:
                ws.loads.gen_force[:] += q_extra
            if ws.asm.step(xp, ws.loads, self.h / self.nsub, self.nsub) is None:
                return None
        return xp.copy()

    def model_error(self, st: PredictorState, step: int, x: np.ndarray, d: int, consistent: bool,
                    ws: Optional[PredictorWorkspace] = None) -> Optional[np.ndarray]:
        """Q_hat: the lumped generalised force the model missed over the last horizon (payload and
        mass errors, the disturbance, damping), from the prediction residual of the state of ``step``:
        the plant's q_dot minus the one predicted d periods ago with Q_used gives
        Q_hat = Q_used + M(x) (q_dot - q_dot_hat) / (d h) (M at theta_hat; a constant force over the
        horizon, exact for M q_ddot = Q in the constraint's tangent space). Kept unchanged when the
        applied commands were not the ones the prediction assumed (``consistent`` False)."""
        old = st.q_model_error
        if not self.correct or not consistent or d <= 0:
            return old
        nq = self.nq
        ws = ws if ws is not None else self.workspace()
        for target, qd_hat, q_used in st.pending:
            if target == step:
                if self._native is not None:
                    th = st.theta_p if st.theta_p is not None else st.law.theta_hat
                    return self._native.model_error(th, x, qd_hat, q_used, d)
                self.set_theta(st.theta_p if st.theta_p is not None else st.law.theta_hat, ws)
                M = ws.asm.mass_matrix(x)
                return q_used + M @ (x[nq:2 * nq] - qd_hat) / (d * self.h)
        return old

    # ------------------------------------------------------------------ delay
    def _delay(self, st: PredictorState, command_age: int) -> tuple:
        """(ages window, round trip d in periods) after one more age sample."""
        ages = st.ages
        if command_age > 0:
            ages = (ages + (int(command_age),))[-self.window:]
        if not ages:
            return ages, 0
        return ages, min(max(0, min(ages) - 1), self.max_periods)

    @staticmethod
    def _one_period_of_last_command(st: PredictorState, step: int, command_age: int) -> bool:
        """Whether the state of ``step`` ends one period over which the plant held the law's last
        command: the law answered ``step - 1`` and the plant reports that command applied
        (``command_age`` 1). No law step yet: True (the estimators start there anyway); an age of 0
        (a plant that reports none): True, the rule cannot be applied."""
        if not st.sent or command_age <= 0:
            return True
        return st.sent[-1][0] == step - 1 and command_age == 1

    @staticmethod
    def _in_force(sent: tuple, k: int, d: int) -> Optional[list]:
        """The commands of periods k .. k+d-1: at period j the newest sent command answering a state
        <= j - d (a state that got no command leaves the previous one in force); None if unknown."""
        out = []
        for j in range(k, k + d):
            u = None
            for s, us in reversed(sent):
                if s <= j - d:
                    u = us
                    break
            if u is None:
                return None
            out.append(u)
        return out

    # ------------------------------------------------------------------ the law
    def step(self, t: float, x: np.ndarray, state: PredictorState, step: int, command_age: int = 0,
             ws: Optional[PredictorWorkspace] = None):
        """One sample from the state of ``step`` (time t) with its ``command_age``: (u, new state, Telemetry).

        The law acts on the prediction of the state at t + d h (d the measured round trip), or on x
        itself when d = 0 or the commands in force are not known yet. ``ws``: the caller's workspace
        (``self.workspace()``); None makes one for this call."""
        ws = ws if ws is not None else self.workspace()
        ages, d = self._delay(state, command_age)
        x = np.asarray(x, float)
        step = int(step)
        xs, ts = x, t
        cmds = self._in_force(state.sent, step, d) if d > 0 else None
        # the prediction model's estimate: identified while there is a delay to predict over
        theta_p, P = (self.identify(state, x, step, command_age, ws) if self.own_estimate and d > 0
                      else (state.theta_p if self.own_estimate else state.law.theta_hat, state.P))
        if theta_p is not state.theta_p or P is not state.P:   # (unchanged without a delay: no copy per step)
            state = replace(state, theta_p=theta_p, P=P)
        q_err = self.model_error(state, step, x, d, command_age == d + 1, ws)
        pending = state.pending
        if cmds is not None:
            xp = self.predict(x, cmds, theta_p if theta_p is not None else state.law.theta_hat, q_err, ws)
            if xp is not None:
                xs, ts = xp, t + d * self.h
                nq = self.nq
                used = np.zeros(nq) if q_err is None else q_err
                pending = (tuple(p for p in pending if p[0] > step) + ((step + d, xp[nq:2 * nq].copy(), used),))
        else:
            d = 0
        law_state = state.law
        if d == 0 and not self._one_period_of_last_command(state, step, command_age):
            law_state = reseeded(law_state)
        u, law_state, tel = self.law.step(ts, xs, law_state, ws.law)
        sent = (state.sent + ((step, np.array(u, float)),))[-(2 * self.max_periods + 2):]
        return u, replace(state, law=law_state, sent=sent, ages=ages, delay_periods=d,
                          pending=pending, q_model_error=q_err, x_prev=x.copy()), tel
