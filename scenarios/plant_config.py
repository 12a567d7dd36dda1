"""The ``plant`` section of a scenario: the FMU, its variable map and the true physical parameters (docs/model.md §2.1-2.4)."""
from __future__ import annotations
import math
from typing import Annotated, Any, Optional
from pydantic import Field, field_validator
from interfaces.contract import STATE_NAMES, X0_DEFAULT

from .fields import ContractName, DEFAULT_FMU, Loc, PhysicalParameterName, StateName, _PHYS_DEFAULTS, _PHYS_NONNEGATIVE, _PHYS_POSITIVE, _Strict, _check, _with_extra_errors


class PlantConfig(_Strict):
    """The true plant: which FMU, its physical parameters and initial state (spec 2)."""

    fmu: str = Field(DEFAULT_FMU, min_length=1, description=(
        "Path of the plant FMU (FMI 2.0 co-simulation). A relative path is looked up beside the "
        "scenario file first, then in the project root (not the working directory, so a run works "
        "from any folder). Default: the FMU `mrs fmu build` makes."))
    parameters: dict[PhysicalParameterName, float] = Field({}, description=(
        "Overrides of the true plant's physical parameters (interfaces.contract "
        "PHYSICAL_PARAMETER_NAMES, contract units). Absent names keep the values of docs/model.md §2."))
    variables: Optional[dict[ContractName, Annotated[str, Field(min_length=1)]]] = Field(None, description=(
        "For an external FMU: map contract name -> that FMU's variable name. Absent = the FMU "
        "uses the contract names (our FMU)."))
    initial_state: Optional[dict[StateName, float]] = Field(None, description=(
        "Overrides of the initial state x(0) by state name (contract units). Absent entries "
        "keep paper Table 2: zeros and identity quaternions."))

    @field_validator("parameters", mode="wrap")
    @classmethod
    def _parameter_ranges(cls, v: Any, handler: Any) -> dict[str, float]:
        # Wrap, so that range errors are reported together with unknown-name errors.
        extra: list[tuple[Loc, str]] = []
        if isinstance(v, dict):
            num = {k: x for k, x in v.items() if isinstance(x, (int, float)) and not isinstance(x, bool)}
            for name, value in num.items():
                if name in _PHYS_POSITIVE and not value > 0:
                    extra.append(((name,), f"{name} must be > 0, got {value}"))
                elif name in _PHYS_NONNEGATIVE and not value >= 0:
                    extra.append(((name,), f"{name} must be >= 0, got {value}"))
            lo = num.get("thrust_min", _PHYS_DEFAULTS["thrust_min"])
            hi = num.get("thrust_max", _PHYS_DEFAULTS["thrust_max"])
            if not lo < hi:
                key = "thrust_min" if "thrust_min" in num else "thrust_max"
                extra.append(((key,), f"thrust_min ({lo}) must be below thrust_max ({hi})"))
        return _with_extra_errors(handler, v, extra, "parameters")

    @field_validator("variables")
    @classmethod
    def _unique_fmu_names(cls, v: Optional[dict[str, str]]) -> Optional[dict[str, str]]:
        if v:
            seen: dict[str, str] = {}
            for contract_name, fmu_name in v.items():
                if fmu_name in seen:
                    raise _check("FMU variable {fmu!r} is mapped twice ({a} and {b})",
                                 at=(contract_name,), fmu=fmu_name, a=seen[fmu_name], b=contract_name)
                seen[fmu_name] = contract_name
        return v

    @field_validator("initial_state")
    @classmethod
    def _unit_quaternions(cls, v: Optional[dict[str, float]]) -> Optional[dict[str, float]]:
        if v:
            x0 = dict(zip(STATE_NAMES, X0_DEFAULT))
            x0.update(v)
            for q in ("xi1", "xi2"):
                comps = [f"{q}_{c}" for c in "wxyz"]
                if any(c in v for c in comps):
                    norm = math.sqrt(sum(x0[c] ** 2 for c in comps))
                    if abs(norm - 1.0) > 1e-6:
                        first = next(c for c in comps if c in v)
                        raise _check("quaternion {q} must have unit norm, has {norm:.9g}",
                                     at=(first,), q=q, norm=norm)
        return v

    def parameter_values(self) -> dict[str, float]:
        """All physical parameters: the defaults of docs/model.md §2 updated by ``parameters``."""
        out = dict(_PHYS_DEFAULTS)
        out.update(self.parameters)
        return out

    def initial_state_vector(self) -> list[float]:
        """x(0) as 38 floats in STATE_NAMES order."""
        x0 = dict(zip(STATE_NAMES, X0_DEFAULT))
        x0.update(self.initial_state or {})
        return [float(x0[n]) for n in STATE_NAMES]
