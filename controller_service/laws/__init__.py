"""Control laws: the Law interface (base.py), the registry (entry point group ``mrs_cosim.laws``
or ``package.module:Class`` / ``path/to/file.py:Class``) and the built-in laws (docs/laws.md).

    law = make_law(ControllerParams(law="geometric"), PlantParams())
    u, state, telemetry = law.step(t, x, law.initial_state())
"""
from __future__ import annotations

from typing import Any

from interfaces.laws import (ENTRY_POINT_GROUP, LawError, check_option, load_law_class, registered_laws,
                             resolve_options)

from .base import Law, LawSetup, LawTelemetry, bound_step, nominal_plant

#: The laws whose options are ControllerParams fields (served by the service's RD2 table).
RD2_FAMILY = ("rd2", "adaptive_pid", "pd")


def law_setup(ctrl, plant) -> LawSetup:
    """The LawSetup of a run from its ControllerParams and PlantParams."""
    from ..reference import PaperReference

    return LawSetup(rate_hz=ctrl.rate_hz, plant=plant, reference=PaperReference(tuple(ctrl.a_A), tuple(ctrl.omega_c)),
                    reference_blend_s=ctrl.reference_blend_s, controller=ctrl)


def law_options(ctrl) -> dict:
    """``controller.law_params`` of a ControllerParams as a dict."""
    return {k: v for k, v in (ctrl.law_options or ())}


def make_law(ctrl, plant) -> Any:
    """The law of ``ctrl.law`` built with its DEFAULTS updated by ``ctrl.law_options``, each checked
    against the law's ParamSpec (LawError says why not; the law's own ValueErrors pass unchanged)."""
    cls = load_law_class(ctrl.law)
    if ctrl.law not in RD2_FAMILY and ctrl.variant != "underactuated":
        raise LawError(f"controller.law = {ctrl.law!r} flies the underactuated variant (7 commands) only, "
                       f"not {ctrl.variant!r}")
    try:
        options = resolve_options(cls, law_options(ctrl))
    except ValueError as exc:
        raise LawError(f"controller.law_params: {exc}") from None
    return cls(options, law_setup(ctrl, plant))     # the law's own errors (DesignError, ...) as they are


def law_param_specs(name: str) -> tuple:
    """The declared parameters (ParamSpec) of a law, () for the RD2 family."""
    return tuple(getattr(load_law_class(name), "PARAMS", ()))


__all__ = ["ENTRY_POINT_GROUP", "Law", "LawError", "LawSetup", "LawTelemetry", "RD2_FAMILY", "bound_step", "check_option",
           "law_options", "law_param_specs", "law_setup", "load_law_class", "make_law", "nominal_plant",
           "registered_laws", "resolve_options"]
