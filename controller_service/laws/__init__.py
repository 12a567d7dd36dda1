"""Control laws: the Law interface (base.py), the registry (entry point group ``mrs_cosim.laws``
or ``package.module:Class`` / ``path/to/file.py:Class``) and the built-in laws (docs/laws.md).

    law = make_law(ControllerParams(law="geometric"), PlantParams())
    u, state, telemetry = law.step(t, x, law.initial_state())
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from .base import Law, LawSetup, LawTelemetry, check_option, nominal_plant, resolve_options

ENTRY_POINT_GROUP = "mrs_cosim.laws"
#: The laws whose options are ControllerParams fields (served by the service's RD2 table).
RD2_FAMILY = ("rd2", "adaptive_pid", "pd")


class LawError(ValueError):
    """A law cannot be found, imported or built; the message names the law and why."""


def registered_laws() -> dict[str, Any]:
    """Entry point name -> entry point of every installed law (group ``mrs_cosim.laws``)."""
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def _from_file(path: str, attr: str, spec_text: str):
    p = Path(path).resolve()
    if not p.is_file():
        raise LawError(f"controller.law = {spec_text!r}: no file {p}")
    name = f"mrs_cosim_user_law_{abs(hash(str(p)))}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, p)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        try:
            spec.loader.exec_module(mod)
        except Exception as exc:
            del sys.modules[name]
            raise LawError(f"controller.law = {spec_text!r}: importing {p} failed: {type(exc).__name__}: {exc}") from None
    return sys.modules[name]


def load_law_class(name: str) -> type:
    """The law class named by ``name``: an entry point of ``mrs_cosim.laws`` (e.g. 'geometric'),
    ``package.module:Class`` (importable: on sys.path / PYTHONPATH) or ``file.py:Class``."""
    if not isinstance(name, str) or not name:
        raise LawError(f"controller.law = {name!r}: expected a law name or 'package.module:Class'")
    if ":" in name:
        mod_name, _, attr = name.rpartition(":")
        if mod_name.endswith(".py"):
            mod = _from_file(mod_name, attr, name)
        else:
            try:
                mod = importlib.import_module(mod_name)
            except Exception as exc:
                raise LawError(f"controller.law = {name!r}: cannot import {mod_name}: {type(exc).__name__}: {exc}") from None
        cls = getattr(mod, attr, None)
        if cls is None:
            raise LawError(f"controller.law = {name!r}: {mod_name} has no {attr!r}")
    else:
        eps = registered_laws()
        if name not in eps:
            raise LawError(f"controller.law = {name!r}: no such law (installed: {', '.join(sorted(eps)) or 'none'}; "
                           f"or give 'package.module:Class')")
        try:
            cls = eps[name].load()
        except Exception as exc:
            raise LawError(f"controller.law = {name!r}: loading {eps[name].value} failed: {type(exc).__name__}: {exc}") from None
    for need in ("initial_state", "step"):
        if not callable(getattr(cls, need, None)):
            raise LawError(f"controller.law = {name!r}: {cls!r} has no {need}() (see docs/laws.md)")
    return cls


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
    against the law's ParamSpec (LawError / ValueError say why not)."""
    cls = load_law_class(ctrl.law)
    if ctrl.law not in RD2_FAMILY and ctrl.variant != "underactuated":
        raise LawError(f"controller.law = {ctrl.law!r} flies the underactuated variant (7 commands) only, "
                       f"not {ctrl.variant!r}")
    try:
        return cls(resolve_options(cls, law_options(ctrl)), law_setup(ctrl, plant))
    except LawError:
        raise
    except ValueError as exc:
        raise LawError(f"controller.law = {ctrl.law!r}: {exc}") from None


def law_param_specs(name: str) -> tuple:
    """The declared parameters (ParamSpec) of a law, () for the RD2 family."""
    return tuple(getattr(load_law_class(name), "PARAMS", ()))


__all__ = ["ENTRY_POINT_GROUP", "Law", "LawError", "LawSetup", "LawTelemetry", "RD2_FAMILY", "check_option",
           "law_options", "law_param_specs", "law_setup", "load_law_class", "make_law", "nominal_plant",
           "registered_laws", "resolve_options"]
