"""Building blocks of the scenario schema: strict models, vectors, physical parameters, error helpers."""
from __future__ import annotations
from pathlib import Path
from typing import Annotated, Any, Literal
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError
from pydantic_core import InitErrorDetails, PydanticCustomError
from interfaces.contract import BY_NAME, DISTURBANCE_NAMES, PARAMETERS, PHYSICAL_PARAMETER_NAMES, STATE_NAMES


Loc = tuple  # a key path: tuple[str | int, ...]

DEFAULT_FMU = "build/AerialManipulator.fmu"
#: The repository's top folder: relative FMU paths fall back to it (scenarios/ lives directly below).
PROJECT_ROOT = Path(__file__).resolve().parents[1]
SEED_MAX = 2**63 - 1
#: Most control periods a run may have: 2 h at 200 Hz, 12 min at 2 kHz (a run keeps a record of
#: RECORD_BYTES_PER_STEP per period: cosim/record.py RunRecord, 763 B with 7 inputs, measured with
#: ``sum(a.nbytes for a in vars(RunRecord(1000, 7)).values() if isinstance(a, np.ndarray)) / 1000``).
MAX_STEPS = 1_440_000
RECORD_BYTES_PER_STEP = 763
_PLANT_STEP_S = 0.5e-3  # default plant integration step (spec 3); only used for a warning


PhysicalParameterName = Literal[PHYSICAL_PARAMETER_NAMES]  # type: ignore[valid-type]
StateName = Literal[STATE_NAMES]  # type: ignore[valid-type]
ContractName = Literal[tuple(BY_NAME)]  # type: ignore[valid-type]
DisturbanceChannel = Literal[DISTURBANCE_NAMES]  # type: ignore[valid-type]

_PHYS_DEFAULTS: dict[str, float] = {v.name: v.start for v in PARAMETERS if v.group == "physical"}
# Sign constraints of the physical parameters (a choice of this schema: physically meaningless
# values are errors here rather than a NaN in the plant).
_PHYS_POSITIVE = {
    "m_uav", "I_uav_xx", "I_uav_yy", "I_uav_zz", "rotor_arm", "thrust_max", "l1", "l2", "l3", "l4",
    "m_mount", "m_link1", "m_link2", "m_link3", "gravity",
}
_PHYS_NONNEGATIVE = {
    "kappa", "thrust_min", "damping_force", "damping_torque", "joint_friction", "theta_M",
    "payload_mass",
}


def _check(message: str, at: tuple = (), **ctx: Any) -> PydanticCustomError:
    """A validation error; ``at`` extends the error's key path below the validated field.

    ``message`` is formatted with ``ctx`` here (str.format), not by pydantic.
    """
    return PydanticCustomError("mrs_check", message.format(**ctx),
                               {"at": tuple(at)})


def _with_extra_errors(handler: Any, value: Any, extra: list[tuple[Loc, str]], title: str) -> Any:
    """Run a wrap validator's ``handler`` and raise its errors together with ``extra``
    ((loc, message) pairs relative to the field), so that none hides another."""
    try:
        out = handler(value)
        errors: list[dict] = []
    except ValidationError as e:
        out, errors = None, e.errors()
    if not errors and not extra:
        return out
    details = [InitErrorDetails(type=PydanticCustomError(e["type"], e["msg"], e.get("ctx") or {}),
                                loc=tuple(e["loc"]), input=e["input"]) for e in errors]
    details += [InitErrorDetails(type=PydanticCustomError("mrs_check", msg, {}), loc=tuple(loc),
                                 input=value) for loc, msg in extra]
    raise ValidationError.from_exception_data(title, details)


# ----------------------------------------------------------------------------------------------
# Small typed building blocks
# ----------------------------------------------------------------------------------------------
class _Strict(BaseModel):
    """Base of every scenario model: unknown keys are errors, no coercion, immutable."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False,
                              validate_default=False)


def _vec(n: int, desc: str, **kw: Any) -> Any:
    return Field(min_length=n, max_length=n, description=desc, **kw)


PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]
Seed = Annotated[int, Field(ge=0, le=SEED_MAX)]


def _ordered_pair(v: list[float]) -> list[float]:
    if not v[0] < v[1]:
        raise _check("bounds must be [lower, upper] with lower < upper, got {v}", v=v)
    return v


BoundPair = Annotated[list[float], Field(min_length=2, max_length=2), AfterValidator(_ordered_pair)]
