"""Control laws as the scenario schema, the controller service and the in-process loops find them.

A law is named in ``controller.law`` by an entry point of the group ``mrs_cosim.laws`` (the
built-ins and any installed package), by ``package.module:Class`` (importable) or by
``path/to/file.py:Class``; its options (``controller.law_params``) are checked against the
ParamSpecs it declares (``PARAMS``, ``DEFAULTS``). The law interface itself is in
controller_service/laws (docs/laws.md).

Only the standard library (the law's module is imported by name at run time).
"""
from __future__ import annotations

import importlib
import importlib.util
import math
import sys
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Mapping, Optional

from .params import ParamSpec

ENTRY_POINT_GROUP = "mrs_cosim.laws"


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


def check_option(spec: ParamSpec, value: Any) -> Any:
    """``value`` converted to the ParamSpec's kind and checked against its range; ValueError naming the option."""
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
