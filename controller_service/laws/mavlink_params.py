"""A law's declared parameters (ParamSpec) served over the MAVLink PARAM protocol.

Adapter until the service's parameter table (interfaces/params.py) serves plugin laws itself: each
:class:`LawParam` reads and writes one option of ``ControllerParams.law_options`` with the law's
own range check (interfaces.laws.check_option), so a bad PARAM_SET gets the same one-line error as the
scenario file.
"""
from __future__ import annotations

from dataclasses import replace

from interfaces.params import ParamError, ParamSpec

from interfaces.laws import check_option, resolve_options


class LawParam:
    """One declared parameter of a law class, with the service's get / with_value interface."""

    def __init__(self, spec: ParamSpec, cls: type):
        self.spec, self.cls = spec, cls
        self.id, self.field, self.kind = spec.id, spec.field, spec.kind
        self.name = spec.field
        self.read_only, self.structural = spec.read_only, spec.structural

    def _current(self, p) -> dict:
        return resolve_options(self.cls, dict(p.law_options or ()))

    def get(self, p) -> float:
        v = self._current(p)[self.field]
        if self.kind == "enum":
            return float(self.spec.choices.index(v))
        if self.kind == "bool":
            return 1.0 if v else 0.0
        return float(v)

    def with_value(self, p, value: float):
        """``p`` with this option set to ``value`` (a PARAM_SET float); ParamError naming the option."""
        try:
            return self._with_value(p, value)
        except ParamError:
            raise
        except (TypeError, ValueError) as exc:
            raise ParamError(str(exc)) from None

    def _with_value(self, p, value: float):
        if self.kind == "enum":
            i = int(round(value))
            if i != value or not 0 <= i < len(self.spec.choices):
                raise ValueError(f"{self.id}: expected one of 0..{len(self.spec.choices) - 1}, got {value!r}")
            value = self.spec.choices[i]
        elif self.kind == "bool":
            if value not in (0.0, 1.0):
                raise ValueError(f"{self.id}: expected 0 or 1, got {value!r}")
            value = value == 1.0
        opts = dict(p.law_options or ())
        opts[self.field] = check_option(self.spec, value)
        return replace(p, law_options=tuple(sorted(opts.items())))


def law_param_table(cls: type) -> tuple:
    """LawParam of every ParamSpec a law class declares (ids checked: unique, <= 16 characters)."""
    out = tuple(LawParam(s, cls) for s in getattr(cls, "PARAMS", ()))
    ids = [s.id for s in out]
    bad = [i for i in ids if not i or len(i) > 16]
    if bad or len(set(ids)) != len(ids):
        raise ValueError(f"law {cls.__name__}: MAVLink parameter ids must be unique and 1-16 characters "
                         f"(got {', '.join(ids)})")
    return out
