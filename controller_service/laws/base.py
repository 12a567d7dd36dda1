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
from typing import Any, Mapping, Optional, Protocol, runtime_checkable

import numpy as np

from dynamics.modules import PlantParams
from interfaces.params import ParamSpec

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


def nominal_plant(p: PlantParams) -> PlantParams:
    """The physical parameters a law may use: ``p`` without the unknown extra mass and payload."""
    return replace(p, theta_M=0.0, payload_mass=0.0, payload_offset=0.0)


def check_measurement(x: np.ndarray) -> np.ndarray:
    """``x`` as 38 finite floats, else ValueError naming the contract."""
    x = np.asarray(x, float)
    if x.shape != (38,) or not np.all(np.isfinite(x)):
        raise ValueError("controller measurement must be 38 finite values (interfaces.contract.STATE_NAMES)")
    return x


def check_option(spec: ParamSpec, value: Any) -> Any:
    """``value`` converted to the spec's kind and checked against its range; ValueError naming the option."""
    name = f"{spec.field} ({spec.id})"
    if spec.kind == "enum":
        if value not in spec.choices:
            raise ValueError(f"{name} = {value!r}: expected one of {', '.join(map(str, spec.choices))}")
        return value
    if spec.kind == "bool":
        if value not in (True, False, 0, 1):
            raise ValueError(f"{name} = {value!r}: expected true or false")
        return bool(value)
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}: expected a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} = {value!r}: not finite")
    if spec.kind == "int":
        if v != int(v):
            raise ValueError(f"{name} = {value!r}: expected an integer")
        v = int(v)
    lo = -math.inf if spec.lo is None else spec.lo
    hi = math.inf if spec.hi is None else spec.hi
    if not lo <= v <= hi:
        unit = f" {spec.unit}" if spec.unit and spec.unit != "1" else ""
        raise ValueError(f"{name} = {value!r}: outside [{spec.lo}, {spec.hi}]{unit}")
    return v


def resolve_options(cls: type, given: Optional[Mapping[str, Any]]) -> dict:
    """The law's DEFAULTS updated with ``given``, each value checked against its ParamSpec.

    Unknown names raise ValueError listing the law's options."""
    params = tuple(getattr(cls, "PARAMS", ()))
    defaults = dict(getattr(cls, "DEFAULTS", {}))
    by_field = {s.field: s for s in params}
    given = dict(given or {})
    bad = [k for k in given if k not in by_field]
    if bad:
        known = ", ".join(sorted(by_field)) or "none"
        raise ValueError(f"law {cls.__name__} has no option(s) {', '.join(sorted(bad))} (options: {known})")
    missing = [f for f in by_field if f not in defaults]
    if missing:
        raise ValueError(f"law {cls.__name__}: DEFAULTS lacks {', '.join(missing)}")
    out = {}
    for f, spec in by_field.items():
        out[f] = check_option(spec, given.get(f, defaults[f]))
    return out
