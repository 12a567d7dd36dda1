"""Scenario files: the typed schema, the YAML loader with line numbers, dotted overrides.

A scenario is one YAML file (``scenarios/*.yaml``) that fixes everything a run needs: the plant
(FMU and true physical parameters, spec 2.1-2.4), the controller (RD2 gains, spec 3 / paper
Table 2), timing, the disturbance (spec 2.5), link faults, the failsafe, metrics and output.
Every key, its default, its unit and whether the value is the paper's or a project choice is
documented in ``docs/scenarios.md``; the JSON Schema is exported to ``docs/scenario.schema.json``.

Errors are collected, then raised once (conventions 8-9): :func:`load_scenario` raises
:class:`ScenarioError` whose message lists every problem, one per line, as
``FILE:LINE: key.path: message``. Every model forbids unknown keys, so a misspelt key is an error.
Validation is strict: ``"0.1"`` (a string) is not a number and ``1`` is not a boolean.

Public API::

    load_scenario(path, overrides=None) -> Scenario
    parse_scenario(text, filename="<string>", overrides=None) -> Scenario
    parse_override("controller.c_w=0.2") -> ("controller.c_w", 0.2)
    export_json_schema(path) / json_schema_text() -> str
    Scenario.warnings() -> list[str]
    ScenarioError(ValueError).problems -> list[Problem]
"""
from __future__ import annotations

import copy
import difflib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Iterable, Literal, Optional, Union, get_args, get_origin

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

from interfaces import params as _params
from interfaces.contract import (
    BY_NAME,
    DISTURBANCE_NAMES,
    PARAMETERS,
    PHYSICAL_PARAMETER_NAMES,
    STATE_NAMES,
    X0_DEFAULT,
)

__all__ = [
    "Scenario", "PlantConfig", "ControllerConfig", "ReferenceConfig", "TimingConfig",
    "DisturbanceConfig", "HarmonicConfig", "HarmonicAmplitudes", "StepConfig", "NoiseConfig",
    "LinkConfig", "FailsafeConfig", "MetricsConfig", "OutputConfig",
    "Problem", "ScenarioError", "load_scenario", "parse_scenario", "parse_override",
    "apply_overrides", "read_yaml", "validate_with_lines", "json_schema", "json_schema_text",
    "export_json_schema", "DEFAULT_FMU", "SEED_MAX", "MAX_STEPS", "read_text_file",
]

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

# ----------------------------------------------------------------------------------------------
# Names from the contract
# ----------------------------------------------------------------------------------------------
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


# ----------------------------------------------------------------------------------------------
# plant
# ----------------------------------------------------------------------------------------------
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


# ----------------------------------------------------------------------------------------------
# controller
# ----------------------------------------------------------------------------------------------
_ADDRESS_RE = re.compile(r"^(udp|udpin|udpout|tcp):([^:\s]+):(\d+)$")


class ReferenceConfig(_Strict):
    """Reference trajectory coefficients (spec 3.1, paper Sec. 4.1)."""

    a_A: list[float] = _vec(3, "Amplitudes [a1 (m), a2 (m), a3 (rad)] [paper]; a3 drives delta_2,3 [choice].",
                            default=[2.0, 0.5, 1.0])
    omega_c: list[float] = _vec(3, "Rates [w1, w2, w3] (rad/s) [paper].", default=[0.5, 1.0, 1.5])
    blend_s: Annotated[float, Field(ge=0)] = Field(3.0, description=(
        "Smooth start: the controller tracks p0 + sigma((t - t0)/T) (r - p0) from the state p0 latched at "
        "its first sample t0, sigma the C^4 degree-9 blend, exactly r from t0 + T on (s; 0: r from the "
        "first sample) [choice; docs/controller.md]. Metrics are always against r."))


class ControllerConfig(_Strict):
    """The RD2 controller service and its parameters (spec 3, paper Table 2)."""

    address: Optional[str] = Field(None, description=(
        "MAVLink address of a running controller service to attach to, e.g. "
        "'udp:127.0.0.1:14560' (udp|udpin|udpout|tcp). Absent: the orchestrator spawns one."))
    variant: Literal["underactuated", "fully_actuated"] = Field("underactuated", description=(
        "underactuated: multi-loop, u = [u_f (4), u_tau (3)] (paper Sec. 4.1). fully_actuated: "
        "u = [u_vf, u_vtau, u_tau] (paper Fig 8, spec 3.2)."))
    law: str = Field("rd2", description=(
        "rd2: Eq 60-61. adaptive_pid: rd2 with c_w = 0 (paper Fig 6). pd: PD baseline without "
        "adaptation or robust term [choice]. geometric: SE(3) geometric tracking + computed-torque "
        "PD (docs/laws.md). Any law of the entry point group mrs_cosim.laws, or "
        "'package.module:Class' / 'file.py:Class' for a law of your own (docs/laws.md)."))
    law_params: dict[str, Union[float, int, bool, str]] = Field({}, validate_default=True, description=(
        "Options of the law as declared by its PARAMS (docs/laws.md), e.g. {omega_h: 0.2} for "
        "geometric; must be empty for rd2, adaptive_pid and pd (their options are the fields here)."))
    rate_hz: PositiveFloat = Field(200.0, description="Control and parameter-update rate (Hz) [paper: 200].")
    c_w: NonNegFloat = Field(0.1, validate_default=True, description=(
        "Robustness weight c_w (Eq 50) [paper: 0.1]. Must be 0 with law adaptive_pid."))
    c1: NonNegFloat = Field(2.0, description=(
        "c1 of psi_eps = c1 psi_PID (Eq 65/A5) [paper: 2]. Theorem 3.1 asks c1 > 2: values "
        "below 2 are accepted and warned about."))
    k: list[float] = _vec(5, "[k_i, k_p, k_1, k_2, k_3] of Eq 54-57 [paper].",
                          default=[0.1, 0.75, 0.05, 0.05, 0.25])
    K1_diag: list[PositiveFloat] = _vec(6, "Outer loop K1 = diag(K1_diag)**0.5 [paper].", default=[2.0] * 6)
    K2_diag: list[PositiveFloat] = _vec(7, "Inner loop K2 = diag(K2_diag)**0.5 [paper].",
                                        default=[2.0, 2.0, 2.0, 2.0, 3.0, 3.0, 3.0])
    C_R1_scale: PositiveFloat = Field(1.5, description="C_R1 = C_R1_scale * C_R_scale * I6 [paper: 1.5].")
    C_R2_scale: PositiveFloat = Field(1.5, description=(
        "C_R2 = C_R2_scale * C_R_scale * I7 [paper: 1.5]; joint_rate_kappa raises its z and joint entries."))
    C_R_scale: PositiveFloat = Field(1.0, description="Common multiplier on C_R1 and C_R2 (sweeps, Fig 6) [choice].")
    Gamma_diag: list[NonNegFloat] = _vec(4, "Adaptation gain Gamma = diag(Gamma_diag) [paper: 0.5 diag(1e1, 1e2, 1e2, 1e5)].",
                                         default=[5.0, 50.0, 50.0, 50000.0])
    adaptation: Literal["projection", "literal", "off", "composite"] = Field("projection", description=(
        "projection: Eq 61 with projection onto theta_bounds (spec 3.0 rule 3) [choice]. "
        "literal: Eq 61 as printed. off: theta_hat stays theta_hat0. composite: Eq 61 plus the "
        "prediction error of the filtered constraint-free model (Slotine & Li 1989), projection, "
        "no leakage (docs/controller.md)."))
    theta_bounds: list[BoundPair] = _vec(4, (
        "Projection box [[lo, hi]] for [theta_M (kg), theta_m1 (kg), theta_m2 (kg), theta_i (kg m^2)] "
        "(spec 3.0: keeps the model mass matrix positive definite) [choice]."),
        default=[[0.0, 5.0], [-0.2, 0.2], [0.0, 1.0], [0.0, 0.01]])
    theta_hat0: list[float] = _vec(4, "Initial estimate theta_hat(0) [choice: zeros]; inside theta_bounds with projection.",
                                   default=[0.0] * 4, validate_default=True)
    attitude_reference_derivative: Literal["analytic", "filtered", "raw"] = Field("analytic", description=(
        "How the inner loop gets the attitude reference rate/acceleration (spec 3.0 rule 2): "
        "analytic (differentiate the force law) [choice], filtered (differences through a "
        "first-order filter of filter_tau_s), raw (the paper's double differencing)."))
    filter_tau_s: PositiveFloat = Field(0.02, description="Time constant of the 'filtered' option (s) [choice].")
    sampling_bound: Annotated[float, Field(gt=0, lt=2)] = Field(0.5, description=(
        "Target for h * c1 * lambda_max(R_eps^-1 K^T K) when computing s_W and enforced at run time "
        "(spec 3.0 rule 1 with the sampled-design rule of thumb h w_c <= 0.5; the prototype's 0.95 diverged "
        "at c_w = 0.2, docs/controller.md) [choice]; a zero-order-hold loop needs < 2."))
    s_W: Optional[PositiveFloat] = Field(None, description=(
        "Scale of the torque blocks of W. Absent: computed at design time from sampling_bound."))
    time_scale_separation: Optional[PositiveFloat] = Field(5.0, description=(
        "Inner attitude gain at least this many times the outer position gain: K2's attitude "
        "entries are raised to meet it (docs/controller.md) [choice]. null: K2 as printed."))
    joint_rate_kappa: Optional[Annotated[float, Field(ge=1)]] = Field(6.0, description=(
        "Inner loop's z and joint rows: their C_R2 entries raised so that h * (row gain) = 1 / "
        "joint_rate_kappa, a gain margin of 2 for a plant up to kappa times lighter than the model "
        "in those rows (docs/controller.md) [choice]. null: C_R2 as printed."))
    outer_robust_rows: Literal["position", "all"] = Field("position", description=(
        "Output rows of the outer loop that its robust term G (Eq 50) covers: 'position' (the rows "
        "its applied input u_vf acts on; its u_tau is discarded, the inner loop's torques are "
        "applied) [choice], 'all' (both loops as printed; docs/controller.md)."))
    leakage_sigma: Annotated[float, Field(ge=0)] = Field(0.2, description=(
        "sigma-modification rate of the update toward theta_hat0 (1/s); 0 turns it off "
        "(docs/controller.md: without it the estimate drifts under the disturbance) [choice]."))
    leakage_e: Annotated[float, Field(ge=0)] = Field(0.5, description=(
        "e-modification of the update: leakage sigma_e ||K1 eps|| toward theta_hat0; 0 turns it off "
        "(docs/controller.md: without it 3 of 13 time shifts of the disturbance diverged) [choice]."))
    composite_filter_rad_s: PositiveFloat = Field(2.0, description=(
        "adaptation composite: bandwidth of the filter lambda_f / (s + lambda_f) on both sides of "
        "the model, between the reference (<= 1.5 rad/s) and the disturbance (>= 5 rad/s) [choice]."))
    composite_gain: PositiveFloat = Field(2.0, description=(
        "adaptation composite: rate (1/s) at which the least-squares prediction term moves the "
        "estimate in an identified direction; h * gain <= 1 [choice]."))
    composite_memory_s: PositiveFloat = Field(12.566370614359172, description=(
        "adaptation composite: forgetting time of the least-squares information (s); default one "
        "reference period, 4 pi s [choice]."))
    adaptation_normalization: Annotated[float, Field(ge=0)] = Field(0.0, description=(
        "nu of the normalized update: each step divided by 1 + lam_a / lam_a_max with lam_a_max = "
        "nu g_min / h, keeping the sampled adaptation loop inside h^2 lam_a <= nu h g_min "
        "(docs/controller.md; it slows the estimate and raised the joint errors, so 0: off) [study option]."))
    update_error: Literal["eps", "pd"] = Field("eps", description=(
        "Error driving the update: eps (Eq 61) or k_p e_P + e_D (study option)."))
    update_regressor: Literal["predicted", "desired", "measured"] = Field("predicted", description=(
        "Regressor of the update: predicted accelerations (Eq 61), reference only, or the measured "
        "acceleration one period late (study options)."))
    adaptation_deadzone: Annotated[float, Field(ge=0)] = Field(0.0, description=(
        "Continuous dead zone on ||K eps|| for the update (0: off; study option)."))
    max_tilt_rad: Annotated[float, Field(gt=0, lt=1.5)] = Field(0.6, description=(
        "Tilt limit of the attitude reference (rad) [choice]."))
    joint_torque_limit: Optional[PositiveFloat] = Field(2.0, description=(
        "Joint torque actuator limit (N m): each commanded joint torque is clipped to +-this, and the "
        "integrals and the estimate are frozen while one is (anti-windup; docs/controller.md) "
        "[choice: the paper's Fig 5 envelope]. null: no limit."))
    delay_compensation: Literal["auto", "off"] = Field("auto", description=(
        "auto: the controller service predicts the measured state over the link's round-trip delay, "
        "read from PLANT_STATE_B.command_age, with its own model (Smith predictor; docs/controller.md); "
        "no delay, no change. off: the law acts on the delayed state."))
    reference: ReferenceConfig = Field(default_factory=ReferenceConfig, description="Reference trajectory (spec 3.1).")
    signing_key: Optional[Annotated[str, Field(min_length=1)]] = Field(None, description=(
        "Path of a MAVLink 2 signing key file. Absent: unsigned link."))

    @field_validator("address")
    @classmethod
    def _address(cls, v: Optional[str]) -> Optional[str]:
        if v is None:
            return v
        m = _ADDRESS_RE.match(v)
        if not m:
            raise _check("address must look like 'udp:HOST:PORT' (udp, udpin, udpout or tcp), got {v!r}", v=v)
        if not 1 <= int(m.group(3)) <= 65535:
            raise _check("port must be in 1..65535, got {p}", p=int(m.group(3)))
        return v

    @field_validator("law")
    @classmethod
    def _law_is_loadable(cls, v: str) -> str:
        from interfaces.laws import LawError, load_law_class

        try:
            load_law_class(v)
        except LawError as exc:
            raise _check("{msg}", msg=str(exc).replace("controller.law = ", "", 1)) from None
        return v

    @field_validator("law_params")
    @classmethod
    def _law_params_declared(cls, v: dict, info: ValidationInfo) -> dict:
        from interfaces.laws import LawError, load_law_class, resolve_options

        law = info.data.get("law")
        if law is None:
            return v
        try:
            resolve_options(load_law_class(law), v)
        except (LawError, ValueError) as exc:
            raise _check("{msg}", msg=str(exc)) from None
        return v

    @field_validator("c_w")
    @classmethod
    def _adaptive_pid_has_no_robust_term(cls, v: float, info: ValidationInfo) -> float:
        if info.data.get("law") == "adaptive_pid" and v != 0:
            raise _check("law 'adaptive_pid' is the RD2 law with c_w = 0: set c_w: 0 "
                         "(got {v}), or use law 'rd2'", v=v)
        return v

    @field_validator("theta_hat0")
    @classmethod
    def _theta_hat0_in_box(cls, v: list[float], info: ValidationInfo) -> list[float]:
        bounds = info.data.get("theta_bounds")
        if info.data.get("adaptation") in ("projection", "composite") and bounds is not None:
            for i, (x, (lo, hi)) in enumerate(zip(v, bounds)):
                if not lo <= x <= hi:
                    raise _check("theta_hat0[{i}] = {x} is outside theta_bounds[{i}] = [{lo}, {hi}]",
                                 at=(i,), i=i, x=x, lo=lo, hi=hi)
        return v

    @model_validator(mode="wrap")
    @classmethod
    def _parameter_table_ranges(cls, v: Any, handler: Any) -> Any:
        """Every value against its row of the one parameter table (interfaces/params.py: the
        ranges the controller's MAVLink parameters and ``--set`` share), reported together with
        the type errors; a value the type check already refuses is not reported twice."""
        extra = _table_problems(v) if isinstance(v, dict) else []
        try:
            out = handler(v)
        except ValidationError as e:
            typed = {tuple(err["loc"]) for err in e.errors()}
            extra = [(loc, msg) for loc, msg in extra if loc not in typed]
            if not extra:
                raise
            return _with_extra_errors(handler, v, extra, "controller")
        return _with_extra_errors(lambda _: out, v, extra, "controller") if extra else out

    @property
    def period_s(self) -> float:
        """Control period h = 1 / rate_hz (s)."""
        return 1.0 / self.rate_hz

    def C_R1(self) -> float:
        """Scalar of C_R1 = C_R1() * I6."""
        return self.C_R1_scale * self.C_R_scale

    def C_R2(self) -> float:
        """Scalar of C_R2 = C_R2() * I7."""
        return self.C_R2_scale * self.C_R_scale


def _table_problems(section: dict) -> list[tuple[Loc, str]]:
    """(key path, message) of the ``controller`` values their parameter-table row refuses."""
    out: list[tuple[Loc, str]] = []
    for field in _params.by_field(_params.RD2_PARAMS):
        node: Any = section
        path = _params.scenario_path(field)
        for key in path:
            node = node.get(key, _ABSENT) if isinstance(node, dict) else _ABSENT
        if node is _ABSENT:
            continue
        for index, message in _params.option_problems(field, node):
            out.append((path + index, message))
    return out


_ABSENT = object()


# ----------------------------------------------------------------------------------------------
# timing, disturbance, link, failsafe, metrics, output
# ----------------------------------------------------------------------------------------------
class TimingConfig(_Strict):
    """How the orchestrator paces plant and controller."""

    mode: Literal["lockstep", "realtime"] = Field("lockstep", description=(
        "lockstep: each control period waits for the controller's reply (deterministic). "
        "realtime: the plant advances on the wall clock and late replies are late."))
    timeout_s: PositiveFloat = Field(0.5, description="Lockstep: wall-clock wait for one reply (s).")
    silence_periods: Annotated[int, Field(ge=1)] = Field(10, description=(
        "The controller is declared dead after this many control periods without a reply; "
        "then failsafe.action applies."))


class HarmonicAmplitudes(_Strict):
    """Per-group amplitudes of the harmonic disturbance (spec 2.5)."""

    w_1f: float = Field(1.0, description="World force at the UAV COM (N) [paper: 1].")
    w_1tau: float = Field(0.5, description="UAV body torque (N m) [paper: 0.5].")
    w_2tau: float = Field(0.05, description="Joint torques (N m) [paper: 0.05].")


class HarmonicConfig(_Strict):
    """w_g(t) = scale * amplitude_g * s(t) * 1_3 with s(t) = sum_i sin(omega_i t) (spec 2.5)."""

    enabled: bool = Field(True, description="Apply the harmonic disturbance [paper: on in the disturbed runs].")
    scale: NonNegFloat = Field(1.0, description="Common multiplier on all amplitudes [choice].")
    amplitudes: HarmonicAmplitudes = Field(default_factory=HarmonicAmplitudes, description="Per-group amplitudes.")
    frequencies_rad_s: list[PositiveFloat] = Field([5.0, 7.5, 10.0], min_length=1, max_length=64, description=(
        "Frequencies omega_i of s(t) (rad/s) [paper: 5, 7.5, 10]."))


class StepConfig(_Strict):
    """A step (or pulse) added to one disturbance channel."""

    channel: DisturbanceChannel = Field(description="A DISTURBANCE_NAMES entry, e.g. w_1f_x.")
    t_s: NonNegFloat = Field(description="Start time (s); the value is added for t >= t_s.")
    value: float = Field(description="Added value (channel unit: N or N m).")
    duration_s: Optional[PositiveFloat] = Field(None, description="If given, the step ends at t_s + duration_s (a pulse).")


class NoiseConfig(_Strict):
    """Zero-mean Gaussian noise on one disturbance channel, held over each control period."""

    channel: DisturbanceChannel = Field(description="A DISTURBANCE_NAMES entry.")
    std: NonNegFloat = Field(description="Standard deviation (channel unit).")
    seed: Optional[Seed] = Field(None, description="Noise seed; absent: the scenario seed.")


class DisturbanceConfig(_Strict):
    """The disturbance w fed to the plant's inputs (DISTURBANCE_NAMES order)."""

    harmonic: HarmonicConfig = Field(default_factory=HarmonicConfig, description="Spec 2.5 harmonic set.")
    steps: list[StepConfig] = Field([], max_length=1000, description="Steps/pulses, summed per channel (at most 1000).")
    noise: list[NoiseConfig] = Field([], max_length=len(DISTURBANCE_NAMES), description=(
        "Gaussian noise, at most one entry per channel."))

    @field_validator("noise")
    @classmethod
    def _one_noise_per_channel(cls, v: list[NoiseConfig]) -> list[NoiseConfig]:
        seen: set[str] = set()
        for i, n in enumerate(v):
            if n.channel in seen:
                raise _check("channel {ch} has more than one noise entry", at=(i, "channel"), ch=n.channel)
            seen.add(n.channel)
        return v


class LinkConfig(_Strict):
    """Faults of the MAVLink link between orchestrator and controller (scenarios.linkfaults)."""

    loss: Annotated[float, Field(ge=0, le=1)] = Field(0.0, description="Probability that a message is dropped.")
    delay_s: NonNegFloat = Field(0.0, description="Fixed delay added to every message (s).")
    delay_periods: Annotated[int, Field(ge=0)] = Field(0, description="Fixed delay in whole control periods (added to delay_s).")
    jitter_s: NonNegFloat = Field(0.0, description="Extra delay drawn uniformly from [0, jitter_s) per message (s).")
    duplicate: Annotated[float, Field(ge=0, le=1)] = Field(0.0, description="Probability that a delivered message arrives twice.")
    directions: list[Literal["outgoing", "incoming"]] = Field(["outgoing", "incoming"], min_length=1, description=(
        "Which directions the faults apply to, seen from the orchestrator: outgoing = state to "
        "the controller, incoming = commands from it."))
    seed: Optional[Seed] = Field(None, description="Fault seed; absent: the scenario seed.")
    signing: Literal["on", "off"] = Field("on", description=(
        "MAVLink 2 signing of the link: on (default) signs a spawned controller's link with a fresh "
        "per-run key (or controller.signing_key when given); off: unsigned, for ground-station tooling. "
        "An unsigned loopback link is open to every local process (docs/hil.md)."))

    @field_validator("directions")
    @classmethod
    def _unique_directions(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise _check("directions lists a direction twice: {v}", v=v)
        return v


class FailsafeConfig(_Strict):
    """What the orchestrator feeds the plant once the controller is declared dead."""

    action: Literal["hold", "zero_torque_hover"] = Field("hold", description=(
        "hold: keep applying the last command received. zero_torque_hover: every rotor at "
        "(total mass * gravity / 4) of the true plant, joint torques zero."))


class MetricsConfig(_Strict):
    """Where the steady-state metrics (RMS, max) start."""

    steady_state_start_s: Optional[NonNegFloat] = Field(None, description=(
        "Start of the steady-state window (s); absent: half the duration."))


class OutputConfig(_Strict):
    """What a run writes besides its log."""

    plots: bool = Field(True, description="Write the standard plots.")
    csv_decimation: Annotated[int, Field(ge=1)] = Field(1, description="Write every n-th control period to the CSV.")


# ----------------------------------------------------------------------------------------------
# scenario
# ----------------------------------------------------------------------------------------------
class Scenario(_Strict):
    """One run of the testbed. See docs/scenarios.md."""

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.+=,-]*$", max_length=128, description=(
        "Identifier of the run (used in run directory names)."))
    description: str = Field("", description="Free text.")
    duration_s: PositiveFloat = Field(description="Simulated time (s).")
    seed: Seed = Field(0, description="Master seed: default for the noise and link-fault seeds.")
    plant: PlantConfig = Field(default_factory=PlantConfig, description="The true plant (spec 2).")
    controller: ControllerConfig = Field(default_factory=ControllerConfig, description="The controller (spec 3).")
    timing: TimingConfig = Field(default_factory=TimingConfig, description="Pacing.")
    disturbance: DisturbanceConfig = Field(default_factory=DisturbanceConfig, description="Disturbance inputs (spec 2.5).")
    link: LinkConfig = Field(default_factory=LinkConfig, description="Link faults.")
    failsafe: FailsafeConfig = Field(default_factory=FailsafeConfig, description="Dead-controller behaviour.")
    metrics: MetricsConfig = Field(default_factory=MetricsConfig, description="Steady-state window.")
    output: OutputConfig = Field(default_factory=OutputConfig, description="Outputs.")

    @field_validator("link")
    @classmethod
    def _signing_off_has_no_key(cls, v: LinkConfig, info: ValidationInfo) -> LinkConfig:
        ctrl = info.data.get("controller")
        if v.signing == "off" and ctrl is not None and ctrl.signing_key:
            raise _check("signing is off but controller.signing_key is set: remove one of them", at=("signing",))
        return v

    @field_validator("controller")
    @classmethod
    def _run_length(cls, v: ControllerConfig, info: ValidationInfo) -> ControllerConfig:
        """duration_s x rate_hz: at least one control period, at most MAX_STEPS (checked before
        anything is allocated: a run keeps a record of ~763 B per period)."""
        d = info.data.get("duration_s")
        if d is None:
            return v
        n = math.floor(d * v.rate_hz + 1e-6)
        if n < 1:
            raise _check("duration_s ({d} s) x rate_hz ({r} Hz) is {n} control periods: a run needs at least one "
                         "(duration_s >= {h:g} s)", at=("rate_hz",), d=d, r=v.rate_hz, n=n, h=1.0 / v.rate_hz)
        if n > MAX_STEPS:
            raise _check("duration_s ({d} s) x rate_hz ({r} Hz) is {n} control periods, more than the {m} a run may "
                         "have (about {gb:.1f} GB of run record); shorten the run", at=("rate_hz",), d=d,
                         r=v.rate_hz, n=n, m=MAX_STEPS, gb=MAX_STEPS * RECORD_BYTES_PER_STEP / 1e9)
        return v

    @field_validator("metrics")
    @classmethod
    def _window_inside_run(cls, v: MetricsConfig, info: ValidationInfo) -> MetricsConfig:
        d = info.data.get("duration_s")
        if d is not None and v.steady_state_start_s is not None and not v.steady_state_start_s < d:
            raise _check("steady_state_start_s ({s}) must be below duration_s ({d})",
                         at=("steady_state_start_s",), s=v.steady_state_start_s, d=d)
        return v

    _source_dir: Optional[str] = PrivateAttr(default=None)   # folder of the file it was loaded from

    def fmu_path(self) -> Path:
        """``plant.fmu`` resolved: an absolute path as given; a relative one beside the scenario file
        when a file is there, else in the project root (where ``mrs fmu build`` puts the default)."""
        p = Path(self.plant.fmu).expanduser()
        if p.is_absolute():
            return p
        if self._source_dir is not None and (Path(self._source_dir) / p).is_file():
            return Path(self._source_dir) / p
        return PROJECT_ROOT / p

    @property
    def steady_state_start_s(self) -> float:
        """Resolved start of the metrics window (s)."""
        s = self.metrics.steady_state_start_s
        return 0.5 * self.duration_s if s is None else s

    @property
    def n_steps(self) -> int:
        """Number of control periods in the run."""
        return int(math.floor(self.duration_s * self.controller.rate_hz + 1e-6))

    def noise_seed(self, noise: NoiseConfig) -> int:
        return self.seed if noise.seed is None else noise.seed

    def link_seed(self) -> int:
        return self.seed if self.link.seed is None else self.link.seed

    def warnings(self) -> list[str]:
        """Soft problems: legal but probably not meant (key path: message)."""
        out: list[str] = []
        c = self.controller
        if c.c1 < 2:
            out.append(f"controller.c1: {c.c1} < 2: Theorem 3.1 asks c1 > 2 (Table 2 uses 2)")
        ratio = (1.0 / c.rate_hz) / _PLANT_STEP_S
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            out.append(f"controller.rate_hz: the control period {1.0 / c.rate_hz:g} s is not a whole "
                       f"number of the default plant step {_PLANT_STEP_S:g} s")
        if c.law == "pd" and c.adaptation != "off":
            out.append("controller.adaptation: ignored by law 'pd'")
        for i, st in enumerate(self.disturbance.steps):
            if st.t_s >= self.duration_s:
                out.append(f"disturbance.steps.{i}.t_s: {st.t_s} s is after the end of the run")
        x0 = dict(zip(STATE_NAMES, self.plant.initial_state_vector()))
        if any(abs(x0[f"rho1_{a}"] - x0[f"rho2_{a}"]) > 1e-9 for a in "xyz") or any(
                abs(x0[f"xi1_{a}"] - x0[f"xi2_{a}"]) > 1e-9 for a in "wxyz"):
            out.append("plant.initial_state: x(0) violates the fixture constraint (rho1 = rho2, xi1 = xi2, Eq 69)")
        if self.timing.mode == "lockstep" and (self.link.delay_s or self.link.delay_periods or self.link.jitter_s):
            out.append("link: delays in lockstep mode lengthen each period's wait; check timing.timeout_s")
        return out


# ----------------------------------------------------------------------------------------------
# errors
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Problem:
    """One validation problem: where (file, 1-based line, dotted key path) and what."""

    file: str
    line: Optional[int]
    path: str
    message: str
    override: Optional[str] = None  # the override key that caused it, if any

    def __str__(self) -> str:
        where = self.file if self.line is None else f"{self.file}:{self.line}"
        if self.override is not None:
            where += f": override {self.override}"
        return f"{where}: {self.path}: {self.message}" if self.path else f"{where}: {self.message}"


class ScenarioError(ValueError):
    """A scenario (or sweep) file is invalid. ``problems`` holds every problem found."""

    def __init__(self, problems: Iterable[Problem]):
        self.problems: list[Problem] = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


# ----------------------------------------------------------------------------------------------
# YAML with line numbers
# ----------------------------------------------------------------------------------------------
def _plain(node: Any, path: Loc, lines: dict[Loc, int]) -> Any:
    """Convert a ruamel round-trip tree to plain Python, recording each node's 1-based line."""
    from ruamel.yaml.comments import CommentedMap, CommentedSeq

    if isinstance(node, CommentedMap):
        out = {}
        for k in node:
            try:
                lines[path + (k,)] = node.lc.key(k)[0] + 1
            except (KeyError, TypeError, AttributeError):  # merged keys have no own position
                lines[path + (k,)] = lines.get(path, 1)
            out[_scalar(k)] = _plain(node[k], path + (k,), lines)
        return out
    if isinstance(node, CommentedSeq):
        out_l = []
        for i, item in enumerate(node):
            try:
                lines[path + (i,)] = node.lc.item(i)[0] + 1
            except (KeyError, TypeError, AttributeError):
                lines[path + (i,)] = lines.get(path, 1)
            out_l.append(_plain(item, path + (i,), lines))
        return out_l
    return _scalar(node)


def _scalar(x: Any) -> Any:
    """Plain Python scalar (ruamel's ScalarFloat etc. and numpy scalars unwrapped)."""
    if isinstance(x, bool):
        return bool(x)
    if type(x).__name__ == "ScalarBoolean":
        return bool(x)
    if isinstance(x, int):
        return int(x)
    if isinstance(x, float):
        return float(x)
    if isinstance(x, str):
        return str(x)
    if hasattr(x, "item") and type(x).__module__ == "numpy":
        return x.item()
    return x


def _plain_value(x: Any) -> Any:
    """Plain copy of an override value (tuples become lists, numpy scalars Python scalars)."""
    if isinstance(x, dict):
        return {_scalar(k): _plain_value(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain_value(v) for v in x]
    if hasattr(x, "tolist") and type(x).__module__ == "numpy":
        return _plain_value(x.tolist())
    return copy.deepcopy(_scalar(x))


def read_yaml(text: str, filename: str) -> tuple[Any, dict[Loc, int]]:
    """Parse YAML (ruamel round-trip) into plain data and a {key path: line} map.

    Raises ScenarioError ``FILE:LINE: YAML syntax error: ...`` for malformed YAML (including
    duplicate keys).
    """
    from ruamel.yaml import YAML
    from ruamel.yaml.error import MarkedYAMLError, YAMLError

    _refuse_aliases(text, filename)
    yaml = YAML(typ="rt")
    try:
        tree = yaml.load(text)
    except MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        line = mark.line + 1 if mark is not None else None
        what = " ".join(s for s in (e.context, e.problem) if s)
        raise ScenarioError([Problem(filename, line, "", f"YAML syntax error: {what}")]) from None
    except YAMLError as e:
        raise ScenarioError([Problem(filename, None, "", f"YAML error: {e}")]) from None
    lines: dict[Loc, int] = {}
    root_line = getattr(getattr(tree, "lc", None), "line", None)
    lines[()] = (root_line + 1) if isinstance(root_line, int) else 1
    return _plain(tree, (), lines), lines


#: Largest scenario (or sweep) text read (bytes): a scenario is a page of keys.
MAX_TEXT_BYTES = 1 << 20


def _refuse_aliases(text: str, filename: str) -> None:
    """Refuse YAML aliases (``*name``) before anything is built: a few lines of nested aliases
    (a "billion laughs" file) expand to gigabytes. Scenario files have no use for them. The event
    stream is read without building nodes, so this costs time linear in the text."""
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError
    from ruamel.yaml.events import AliasEvent

    if len(text) > MAX_TEXT_BYTES:
        raise ScenarioError([Problem(filename, None, "", f"the file has {len(text)} characters; a scenario "
                                                           f"file may have at most {MAX_TEXT_BYTES}")])
    try:
        for ev in YAML(typ="rt").parse(text):
            if isinstance(ev, AliasEvent):
                line = ev.start_mark.line + 1 if ev.start_mark is not None else None
                raise ScenarioError([Problem(filename, line, "", f"YAML alias *{ev.anchor} is not allowed in "
                                                                 f"scenario files (write the value out)")])
    except YAMLError:
        return   # a syntax error: the loader reports it with its line


# ----------------------------------------------------------------------------------------------
# overrides
# ----------------------------------------------------------------------------------------------
def _split_key(key: str) -> Optional[Loc]:
    if not isinstance(key, str) or not key or any(p == "" for p in key.split(".")):
        return None
    return tuple(int(p) if p.isdigit() else p for p in key.split("."))


def _default_at(model: Optional[type[BaseModel]], path: Loc) -> Any:
    """The model's default value (plain data) at a key path, or None."""
    value: Any = None
    tp: Any = model
    for seg in path:
        tp = _strip_type(tp)
        if isinstance(value, BaseModel):
            value = value.model_dump()
        if isinstance(tp, type) and issubclass(tp, BaseModel) and isinstance(seg, str) and seg in tp.model_fields:
            f = tp.model_fields[seg]
            value = f.get_default(call_default_factory=True) if value is None else value.get(seg)
            tp = f.annotation
        elif isinstance(value, list) and isinstance(seg, int) and seg < len(value):
            value, tp = value[seg], None
        else:
            return None
    if isinstance(value, BaseModel):
        value = value.model_dump()
    return copy.deepcopy(value) if isinstance(value, (dict, list)) else None


def apply_overrides(data: Any, overrides: Optional[dict[str, Any]],
                    model: Optional[type[BaseModel]] = None) -> tuple[Any, dict[Loc, str], list[tuple[str, str]]]:
    """Apply dotted-key overrides to a (copied) plain data tree.

    Returns (new data, {key path: override key}, [(override key, problem)]) where a problem is a
    key that cannot be applied (malformed, or it walks through a scalar / off a list).
    Missing intermediate nodes are created: a list from ``model``'s default (so
    ``controller.k.1`` edits the default k), anything else as an empty mapping. Integer segments index
    lists (``controller.k.0``).
    """
    data = copy.deepcopy(data)
    applied: dict[Loc, str] = {}
    problems: list[tuple[str, str]] = []
    for key, value in (overrides or {}).items():
        path = _split_key(key)
        if path is None:
            problems.append((str(key), "malformed override key (use dotted keys, e.g. 'controller.c_w')"))
            continue
        if not isinstance(data, dict):
            problems.append((key, "the document is not a mapping"))
            continue
        cur: Any = data
        ok = True
        for i, seg in enumerate(path):
            last = i == len(path) - 1
            where = ".".join(str(s) for s in path[:i]) or "the scenario"
            if isinstance(cur, dict):
                if isinstance(seg, int) and seg not in cur:
                    seg = str(seg)
                if last:
                    cur[seg] = _plain_value(value)
                else:
                    if seg not in cur:
                        default = _default_at(model, path[:i + 1])
                        cur[seg] = default if isinstance(default, list) else {}
                    cur = cur[seg]
            elif isinstance(cur, list) and isinstance(seg, int):
                if seg >= len(cur):
                    problems.append((key, f"index {seg} is out of range: {where} has {len(cur)} items"))
                    ok = False
                    break
                if last:
                    cur[seg] = _plain_value(value)
                else:
                    cur = cur[seg]
            else:
                problems.append((key, f"cannot set this key: {where} is a {type(cur).__name__}, not a mapping"))
                ok = False
                break
        if ok:
            applied[path] = key
    return data, applied, problems


def parse_override(text: str) -> tuple[str, Any]:
    """``"controller.c_w=0.2"`` -> ``("controller.c_w", 0.2)``; the value is parsed as YAML."""
    from ruamel.yaml import YAML

    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"override {text!r} must look like KEY=VALUE, e.g. controller.c_w=0.2")
    try:
        _refuse_aliases(raw, f"override {key.strip()}")
    except ScenarioError as exc:
        raise ValueError(str(exc)) from None
    value = YAML(typ="safe", pure=True).load(raw) if raw.strip() else ""
    return key.strip(), _plain_value(value)


# ----------------------------------------------------------------------------------------------
# pydantic errors -> problems
# ----------------------------------------------------------------------------------------------
def _strip_type(tp: Any) -> Any:
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
        elif origin is Union:
            args = [a for a in get_args(tp) if a is not type(None)]
            if len(args) != 1:
                return tp
            tp = args[0]
        else:
            return tp


def _type_at(root: type[BaseModel], loc: Loc) -> Any:
    tp: Any = root
    for seg in loc:
        tp = _strip_type(tp)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            field = tp.model_fields.get(seg) if isinstance(seg, str) else None
            if field is None:
                return None
            tp = field.annotation
        elif get_origin(tp) in (list, tuple):
            tp = get_args(tp)[0]
        elif get_origin(tp) is dict:
            tp = get_args(tp)[1]
        else:
            return None
    return _strip_type(tp)


def _hint(word: Any, options: list[str]) -> str:
    close = difflib.get_close_matches(str(word), options, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _message(err: dict, loc: Loc, root: type[BaseModel]) -> str:
    kind = err["type"]
    inp = err.get("input")
    if kind == "extra_forbidden":
        model = _type_at(root, loc[:-1])
        fields = list(model.model_fields) if isinstance(model, type) and issubclass(model, BaseModel) else []
        hint = _hint(loc[-1], fields)
        return f"unknown key{hint}" if hint else f"unknown key; allowed: {', '.join(fields)}"
    if kind == "missing":
        return "required key is missing"
    if kind == "literal_error":
        options = re.findall(r"'([^']*)'", err.get("ctx", {}).get("expected", ""))
        hint = _hint(inp, options)
        if err["loc"] and err["loc"][-1] == "[key]":
            listing = f"; expected one of: {', '.join(options)}" if len(options) <= 8 else \
                " (see interfaces/contract.py for the valid names)"
            return f"unknown name {inp!r}{hint}{listing if not hint else ''}"
        return f"{err['msg']}, got {inp!r}{hint}"
    msg = err["msg"]
    if kind == "mrs_check":
        return msg
    if not isinstance(inp, (dict, list)) and kind not in ("union_tag_not_found",):
        msg += f", got {inp!r}"
    return msg


def _normalise_loc(err: dict) -> Loc:
    loc = tuple(s for s in err["loc"] if not (isinstance(s, str) and (s == "[key]" or (s.startswith("<") and s.endswith(">")))))
    at = (err.get("ctx") or {}).get("at")
    return loc + tuple(at) if at else loc


def _line_for(loc: Loc, lines: dict[Loc, int]) -> Optional[int]:
    for n in range(len(loc), -1, -1):
        if loc[:n] in lines:
            return lines[loc[:n]]
    return None


def _dotted(loc: Loc) -> str:
    return ".".join(str(s) for s in loc)


def _file_problem_keys(model: type[BaseModel], data: Any, filename: str, lines: dict[Loc, int]) -> set[tuple[str, str]]:
    """(path, message) of the problems the file has without any override."""
    try:
        validate_with_lines(model, data, filename, lines)
    except ScenarioError as e:
        return {(p.path, p.message) for p in e.problems}
    return set()


def validate_with_lines(model: type[BaseModel], data: Any, filename: str, lines: dict[Loc, int],
                        overrides: Optional[dict[str, Any]] = None) -> BaseModel:
    """Apply ``overrides`` to ``data``, validate with ``model`` and raise one ScenarioError
    listing every problem (file line, or the override key that caused it)."""
    if data is None:
        raise ScenarioError([Problem(filename, 1, "", "the file is empty (expected a mapping of keys)")])
    if not isinstance(data, dict):
        raise ScenarioError([Problem(filename, lines.get((), 1), "",
                                     f"the file must be a mapping of keys, not a {type(data).__name__}")])
    original = data
    data, applied, override_problems = apply_overrides(data, overrides, model)
    problems = [Problem(filename, None, key, msg, override=key) for key, msg in override_problems]
    try:
        result = model.model_validate(data)
    except ValidationError as e:
        found: list[tuple[int, int, Problem]] = []
        for order, err in enumerate(e.errors()):
            loc = _normalise_loc(err)
            message = _message(err, loc, model)
            over = None
            for opath, okey in sorted(applied.items(), key=lambda kv: -len(kv[0])):
                # the error is inside the overridden value, or at a node the override created
                if loc[:len(opath)] == opath or (opath[:len(loc)] == loc and loc not in lines):
                    over = okey
                    break
            line = None if over is not None else _line_for(loc, lines)
            found.append((line or 0, order, Problem(filename, line, _dotted(loc), message, override=over)))
        if applied and any(p.override is None for *_, p in found):
            # A cross-field check can fail at a file location because of an override (e.g.
            # law: adaptive_pid overridden while the file sets c_w): blame all the overrides.
            in_file = _file_problem_keys(model, original, filename, lines)
            blame = ", ".join(applied.values())
            found = [(ln, o, p if p.override is not None or (p.path, p.message) in in_file
                      else Problem(p.file, p.line, p.path, p.message, override=blame))
                     for ln, o, p in found]
        found.sort(key=lambda t: (t[2].override is not None, t[0], t[1]))
        problems.extend(p for *_, p in found)
        raise ScenarioError(problems) from None
    if problems:
        raise ScenarioError(problems)
    return result


def parse_scenario(text: str, filename: str = "<string>", overrides: Optional[dict[str, Any]] = None) -> Scenario:
    """Validate scenario YAML text; see :func:`load_scenario`."""
    data, lines = read_yaml(text, filename)
    return validate_with_lines(Scenario, data, filename, lines, overrides)  # type: ignore[return-value]


def read_text_file(path: Union[str, Path]) -> str:
    """The text of a scenario or sweep file, or ScenarioError naming the file: unreadable, larger
    than MAX_TEXT_BYTES, not UTF-8, or binary (NUL bytes)."""
    filename = str(path)
    try:
        size = Path(path).stat().st_size
        if size > MAX_TEXT_BYTES:
            raise ScenarioError([Problem(filename, None, "", f"the file has {size} bytes; a scenario file may have "
                                                               f"at most {MAX_TEXT_BYTES}")])
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as e:
        raise ScenarioError([Problem(filename, None, "", f"cannot read the file: {e.strerror or e}")]) from None
    except UnicodeDecodeError as e:
        raise ScenarioError([Problem(filename, None, "", f"not a UTF-8 text file (byte {e.start}: "
                                                           f"0x{e.object[e.start]:02x}); is it a scenario YAML?")]) from None
    if "\x00" in text:
        raise ScenarioError([Problem(filename, None, "", "not a text file (it holds NUL bytes); is it a scenario YAML?")])
    return text


def load_scenario(path: Union[str, Path], overrides: Optional[dict[str, Any]] = None) -> Scenario:
    """Load and validate a scenario file.

    ``overrides`` maps dotted keys to values, e.g. ``{"controller.c_w": 0.2, "duration_s": 2}``,
    applied before validation (so they are validated exactly like the file; a problem names the
    override key). Raises ScenarioError listing every problem as ``FILE:LINE: key.path: message``.
    """
    filename = str(path)
    text = read_text_file(path)
    scn = parse_scenario(text, filename, overrides)
    scn._source_dir = str(Path(path).resolve().parent)
    return scn


# ----------------------------------------------------------------------------------------------
# JSON Schema
# ----------------------------------------------------------------------------------------------
def json_schema() -> dict:
    """The JSON Schema of a scenario file (draft 2020-12)."""
    schema = Scenario.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": "https://mrs-cosim/docs/scenario.schema.json", **schema}


def json_schema_text() -> str:
    """The exact text :func:`export_json_schema` writes."""
    return json.dumps(json_schema(), indent=2, ensure_ascii=False) + "\n"


def export_json_schema(path: Union[str, Path]) -> Path:
    """Write the scenario JSON Schema to ``path`` (committed as docs/scenario.schema.json)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json_schema_text(), encoding="utf-8")
    return p


def _main(argv: Optional[list[str]] = None) -> int:
    """``python -m scenarios.schema [--export PATH] [FILE ...]``: validate files / export the schema."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m scenarios.schema", description=_main.__doc__)
    ap.add_argument("files", nargs="*", help="scenario files to validate")
    ap.add_argument("--export", metavar="PATH", help="write the JSON Schema to PATH")
    args = ap.parse_args(argv)
    if args.export:
        export_json_schema(args.export)
    status = 0
    for f in args.files:
        try:
            scn = load_scenario(f)
        except ScenarioError as e:
            print(e, file=sys.stderr)
            status = 1
            continue
        for w in scn.warnings():
            print(f"{f}: warning: {w}", file=sys.stderr)
        print(f"{f}: ok ({scn.name})")
    return status


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(_main())
