"""What a control law is, for the service, the in-process loop and the sweeps (docs/laws.md).

A law is a class constructed as ``Law(options, setup)`` with

* ``PARAMS``: its declared parameters, a tuple of :class:`interfaces.params.ParamSpec` (MAVLink id,
  option name, kind, inclusive range, unit, doc), and ``DEFAULTS``: option name -> default value;
* ``initial_state()``: what it remembers between samples at the start of a run;
* ``step(t, x, state) -> (u, state, telemetry)``: pure (no sockets, no clocks, no mutation of
  ``self``); ``x`` the 38 measured states (interfaces.contract.STATE_NAMES), ``u`` the 7 commands
  ``[u_f1..u_f4 (N), u_tau1..u_tau3 (N m)]`` (interfaces.contract.ACTUATOR_NAMES), ``telemetry``
  an object with the fields of :class:`LawTelemetry`.

``setup`` (:class:`LawSetup`) is what every law may know: the control rate, the nominal physical
parameters (a law must not read the truth fields ``theta_M`` / ``payload_*``: use
:func:`nominal_plant`), the reference and its smooth start.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np

from dynamics.modules import PlantParams
from interfaces.contract import N_X
from interfaces.laws import check_option, resolve_options  # noqa: F401 (part of the law interface)

from ..reference import PaperReference


@dataclass(frozen=True)
class LawSetup:
    """What a law is built from besides its own options."""

    rate_hz: float
    plant: PlantParams
    reference: PaperReference = field(default_factory=PaperReference)
    reference_blend_s: float = 3.0
    controller: Any = None          # the ControllerParams of the run (RD2-family options)

    @property
    def h(self) -> float:
        return 1.0 / self.rate_hz


@dataclass
class LawTelemetry:
    """What one step reports besides the command (NaN where a law has no such quantity)."""

    position_error: np.ndarray               # rho1 - r_rho (3, m, world)
    joint_error: np.ndarray                  # delta - r_delta (3, rad)
    attitude_error: np.ndarray               # attitude error vector (3, rad)
    theta_hat: np.ndarray = field(default_factory=lambda: np.full(4, math.nan))
    s_W: float = math.nan
    hg: float = math.nan
    flags: int = 0                           # aerial.FLAG_* bits (FLAG_SATURATED when desaturated)
    eps_norm: float = math.nan


@runtime_checkable
class Law(Protocol):
    PARAMS: tuple
    DEFAULTS: Mapping[str, Any]

    def initial_state(self) -> Any: ...

    def step(self, t: float, x: np.ndarray, state: Any) -> tuple: ...


def bound_step(law):
    """``law.step`` as ``step(t, x, state)`` for a caller that steps ``law`` repeatedly: a law with a
    scratch workspace (``workspace()``, the RD2 family: aerial.LawWorkspace) gets one of the caller's
    own bound in, so the law object stays immutable and nothing is allocated per step."""
    make = getattr(law, "workspace", None)
    if make is None:
        return law.step
    ws = make()
    return lambda t, x, state: law.step(t, x, state, ws)


def nominal_plant(p: PlantParams) -> PlantParams:
    """The physical parameters a law may use: ``p`` without the unknown extra mass and payload."""
    return replace(p, theta_M=0.0, payload_mass=0.0, payload_offset=0.0)


def check_measurement(x: np.ndarray) -> np.ndarray:
    """``x`` as 38 finite floats, else ValueError naming the contract."""
    x = np.asarray(x, float)
    if x.shape != (N_X,) or not np.all(np.isfinite(x)):
        raise ValueError(f"controller measurement must be {N_X} finite values (interfaces.contract.STATE_NAMES)")
    return x
