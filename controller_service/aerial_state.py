"""What the aerial manipulator's RD2 law (controller_service/aerial.py) carries: the state it
remembers between samples (:class:`ControllerState`), the scratch of one step (:class:`LawWorkspace`,
Pinocchio's Data to the law's Model), the model terms at one sample (:class:`ModelTerms`), the
attitude reference of one sample and what one step reports (:class:`Telemetry`).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple, Optional

import numpy as np

from . import composite as _comp
from . import disturbance_observer as _dob

@dataclass(frozen=True)
class ControllerState:
    """What the law remembers between samples."""

    e_I1: np.ndarray
    e_I2: np.ndarray
    theta_hat: np.ndarray
    wd_ref_prev: np.ndarray
    xi_ref_prev: Optional[np.ndarray] = None
    w_ref_prev: Optional[np.ndarray] = None
    w_ref_f: Optional[np.ndarray] = None
    wd_ref_f: Optional[np.ndarray] = None
    u_prev: Optional[np.ndarray] = None
    qd_prev: Optional[np.ndarray] = None
    reg_prev: Optional[tuple] = None
    ref_origin: Optional[np.ndarray] = None  # [t0, rho1 (3), delta (3), yaw] latched at the first sample (smooth start)
    composite: Optional[_comp.FilterState] = None  # adaptation "composite": the prediction term's filters
    dob: Optional[_dob.ObserverState] = None  # disturbance_observer "on": its estimate and rows
    k: int = 0


def reseeded(st: "ControllerState") -> "ControllerState":
    """``st`` with the period rows of composite's filters and of the disturbance observer dropped, so
    that the next sample starts a new period instead of closing one (their first-sample rule): for a
    sample that does not end one period of the law's own last command (a lost state or command;
    docs/controller.md, "Lost messages and the sampled estimators"). The estimates and the filtered
    regressors are kept."""
    comp = st.composite if st.composite is None or st.composite.rows is None else \
        replace(st.composite, rows=None, u_held=None)
    dob = st.dob if st.dob is None or st.dob.rows is None else replace(st.dob, rows=None, u_held=None)
    return st if comp is st.composite and dob is st.dob else replace(st, composite=comp, dob=dob)


class ModelTerms(NamedTuple):
    """The model at one sample (views of a workspace's buffers): M, H at theta_hat (certainty
    equivalence) or nominal (literal), J_lambda, Jdot_lambda q_dot, r_lambda, the nominal M0, H0 and
    the regressor M_k (n_theta x nq x nq), H_k (nq x n_theta)."""

    M: np.ndarray
    H: np.ndarray
    J: np.ndarray
    Jd: np.ndarray
    r: np.ndarray
    M0: np.ndarray
    H0: np.ndarray
    Mk: np.ndarray
    Hk: np.ndarray


class _Attitude(NamedTuple):
    """The attitude reference of one sample (AerialManipulatorLaw._attitude_reference)."""

    xi_r: np.ndarray          # reference quaternion (4)
    w_r: np.ndarray           # its body rate (3) and rate derivative (3)
    wd_r: np.ndarray
    f_cmd: np.ndarray         # the tilt-limited thrust vector (3, world)
    tilt_limited: bool
    new: dict                 # ControllerState fields of the filtered/raw derivative modes


class LawWorkspace:
    """The scratch one :class:`AerialManipulatorLaw` step fills (Pinocchio's Data to the law's
    Model): the model-term evaluator's buffers and, for the compiled law, its in/out buffers.

    The law itself is immutable; a caller that steps it repeatedly owns one workspace
    (``law.workspace()``) and passes it to ``step``; concurrent callers each own theirs."""

    __slots__ = ("terms", "native")

    def __init__(self, law: "AerialManipulatorLaw"):
        self.terms = law.asm.element_set(law.elements)
        nat = getattr(law, "_native", None)     # None while the law designs s_W (its constructor)
        self.native = nat.workspace(self.terms) if nat is not None else None


@dataclass
class Telemetry:
    """What one step reports (besides the command)."""

    position_error: np.ndarray
    joint_error: np.ndarray
    attitude_error: np.ndarray
    theta_hat: np.ndarray
    s_W: float
    hg: float
    flags: int
    xi_ref: np.ndarray
    u_vf: np.ndarray
    eps_norm: float = 0.0   # ||K eps|| of the loop that drives the update
