"""The ``controller`` section of a scenario: the law's options, checked against the one parameter table (interfaces/params.py)."""
from __future__ import annotations
import re
from typing import Annotated, Any, Literal, Optional, Union
from pydantic import Field, ValidationError, ValidationInfo, field_validator, model_validator
from interfaces import params as _params

from .fields import BoundPair, Loc, NonNegFloat, PositiveFloat, _Strict, _check, _vec, _with_extra_errors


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
    attitude_reference_acceleration: Literal["thrust", "uav_model"] = Field("thrust", description=(
        "The UAV acceleration in the analytic attitude-reference derivatives (Eq 70, Remark 3.2): "
        "thrust (the last thrust over the total mass m_hat: the whole system's centre of mass) [choice], "
        "uav_model (the UAV's own acceleration from the model's constrained dynamics at theta_hat, the "
        "joints at their reference's accelerations, the UAV's rotation at none). docs/controller.md, 'The position rows'."))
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
    composite_damping: Literal["compensate", "identify"] = Field("compensate", description=(
        "adaptation composite: the prediction's viscous damping estimates b_hat enter the law's model "
        "(compensate: H - C(q_dot) b_hat, adaptive friction compensation) or only the identification "
        "(identify) [choice; docs/controller.md]."))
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
    stabilizable_models: bool = Field(False, description=(
        "true: after each update the estimate is moved toward theta_hat0 until the model is at most "
        "2 / (h g_joint) times heavier, in the joint rows, than the arm without a payload, so the "
        "sampled joint rows stay within the zero-order-hold limit on every physical plant "
        "(docs/controller.md, 'A payload of 0 kg'; it halves the 0 kg joint error, costs ~0.1 ms "
        "per sample) [option]. false: the box projection only."))
    disturbance_observer: Literal["off", "on", "matched"] = Field("off", description=(
        "on: a disturbance observer estimates the lumped disturbance of the reduced equations' 9 free "
        "rows (UAV force, UAV torque, joints) from the measured velocities and the applied command, "
        "through the Q-filter lambda_d / (s + lambda_d), and the law cancels it (its model's H, the "
        "attitude reference's thrust vector; docs/controller.md, 'Disturbance observer') [option; "
        "compiled, controller_service/rd2_dob.c]. matched: the same estimate in the model's H only, the attitude "
        "reference does not tilt for the horizontal force. off: no observer."))
    disturbance_observer_rad_s: PositiveFloat = Field(40.0, description=(
        "disturbance_observer on: the Q-filter bandwidth lambda_d (rad/s), four times the disturbance's "
        "highest frequency, 10 rad/s, and far below the sampled limit pi / h [choice]."))
    stabilizable_gain_margin: Annotated[float, Field(ge=1, le=100)] = Field(1.0, description=(
        "stabilizable_models true: the gain margin the set keeps on the lightest physical plant, for the "
        "sampled joint rows and, with the disturbance observer on, its sampled loop: the model at most "
        "2 / (margin max(h g_joint, a_d)) times heavier than the arm without a payload in the joint rows "
        "(docs/controller.md, 'A payload of 0 kg'). 1: at the zero-order-hold limit; 2: the joint-rate "
        "rule's margin, h g kappa <= 1 and a_d kappa <= 1 [choice]."))
    stabilizable_path: Literal["segment", "information"] = Field("segment", description=(
        "stabilizable_models true: how the estimate is moved into the set. segment: along the straight "
        "line toward theta_hat0. information (adaptation composite): along the ridge path in composite's "
        "least-squares information, which moves the least identified directions first "
        "(docs/controller.md, 'A payload of 0 kg') [option]."))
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
