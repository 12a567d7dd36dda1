"""The controller's options: the one description shared by the scenario schema, the controller
service, the orchestrator and the sweeps (the contract between them).

:class:`ControllerParams` holds every option of the RD2 law (defaults: the paper's Table 2 and
docs/model.md section 3); :func:`params_from_scenario` maps a scenario's ``controller`` section
onto it (the one place that knows the two sets of names); :func:`write_params_file` writes what
``mrs controller serve --params FILE`` reads.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Optional, Union

from interfaces.params import RD2_PARAMS, SCENARIO_PATHS, ParamSpec, read_only_rows


@dataclass(frozen=True)
class ControllerParams:
    """All options of the controller (defaults: Table 2 and spec section 3)."""

    variant: str = "underactuated"          # "underactuated" (multi-loop) | "fully_actuated"
    law: str = "rd2"                        # "rd2" | "adaptive_pid" (c_w = 0) | "pd" (Eq 10)
    rate_hz: float = 200.0
    c_w: float = 0.1
    c1: float = 2.0
    k: tuple = (0.1, 0.75, 0.05, 0.05, 0.25)
    K1_diag: tuple = (2.0,) * 6
    K2_diag: tuple = (2.0, 2.0, 2.0, 2.0, 3.0, 3.0, 3.0)
    K_fa_diag: tuple = (2.0, 2.0, 2.0, 3.0, 3.0, 3.0, 2.0, 2.0, 2.0)
    C_R1_scale: float = 1.5
    C_R2_scale: float = 1.5
    C_R_scale: float = 1.0
    Gamma_diag: tuple = (5.0, 50.0, 50.0, 5.0e4)
    theta_hat0: tuple = (0.0, 0.0, 0.0, 0.0)
    adaptation: str = "projection"          # "projection" | "literal" | "off" | "composite" (Eq 61 + prediction term)
    theta_bounds: tuple = ((0.0, 5.0), (-0.2, 0.2), (0.0, 1.0), (0.0, 0.01))
    attitude_reference_derivative: str = "analytic"  # "analytic" | "filtered" | "raw"
    attitude_reference_acceleration: str = "thrust"  # "thrust" (Eq 70, total mass) | "uav_model"
    filter_tau_s: float = 0.02
    max_tilt_rad: float = 0.6                # attitude-reference tilt limit (choice, ~34 deg)
    min_lift_fraction: float = 0.3           # f_z >= this * weight in the attitude reference
    sampling_bound: float = 0.5              # h c1 lambda_max bound (design of s_W and run time; docs/controller.md)
    c_w_design: float = 0.2
    enforce_sampling_bound: bool = True      # scale G G^T down at run time when the bound would break
    update_error: str = "eps"                # "eps": Eq 61; "pd": k_p e_P + e_D (no integral state in the update)
    update_regressor: str = "predicted"      # "predicted": F + L_1(psi_PID) (Eq 61); "desired": F on the reference only
    adaptation_deadzone: float = 0.0         # no update while ||K eps_outer|| < this (0: off)
    leakage_sigma: float = 0.2               # sigma-modification toward theta_hat0 (1/s; 0: off)
    leakage_e: float = 0.5                   # e-modification: leakage sigma_e ||K1 eps|| toward theta_hat0 (0: off)
    adaptation_normalization: float = 0.0    # nu: update step / (1 + lam_a / lam_a_max), lam_a_max = nu g_min / h (0: off)
    time_scale_separation: Optional[float] = 5.0  # inner attitude gain >= this x outer position gain (None: K2 as printed)
    joint_rate_kappa: Optional[float] = 6.0  # inner z and joint rows at h g = 1 / kappa through C_R2 (None: C_R2 as printed)
    outer_robust_rows: str = "position"     # rows of the outer loop's G: "position" (u_vf acts there) | "all" (as printed)
    s_W: Optional[float] = None             # override the computed scale
    a_A: tuple = (2.0, 0.5, 1.0)
    omega_c: tuple = (0.5, 1.0, 1.5)
    reference_blend_s: float = 3.0           # smooth start from x(t0) to the paper's reference over T s (0: off)
    composite_filter_rad_s: float = 2.0      # composite: bandwidth lambda_f of the filter lambda_f / (s + lambda_f) (rad/s)
    composite_gain: float = 2.0              # composite: rate of the prediction term's estimate (1/s)
    composite_memory_s: float = 4 * math.pi  # composite: forgetting time of the least-squares information (s)
    composite_damping: str = "compensate"  # composite: "compensate" (b_hat in the law's H) | "identify" (nuisance only)
    joint_torque_limit: Optional[float] = 2.0  # |u_tau_i| <= this (N m; paper Fig 5 envelope, docs/controller.md); None: off
    delay_compensation: str = "auto"        # "auto": predict over the link's measured delay (predictor.py) | "off"
    stabilizable_models: bool = False        # estimate kept in the stabilizable model set (controller_service/model_set.py)
    disturbance_observer: str = "off"        # "on" / "matched": the free rows' lumped disturbance estimated and cancelled (disturbance_observer.py)
    disturbance_observer_rad_s: float = 40.0  # its Q-filter bandwidth lambda_d (rad/s; docs/controller.md)
    stabilizable_gain_margin: float = 1.0    # stabilizable_models: gain margin of the sampled rows on the lightest plant (model_set.py)
    stabilizable_path: str = "segment"      # stabilizable_models: "segment" toward theta_hat0 | "information" (composite's metric)
    law_options: tuple = ()                  # ((name, value), ...): options of a plugin law (docs/laws.md)

    @property
    def h(self) -> float:
        return 1.0 / self.rate_hz

    def effective_c_w(self) -> float:
        return 0.0 if self.law in ("adaptive_pid", "pd") else self.c_w

    @classmethod
    def from_dict(cls, d: dict) -> "ControllerParams":
        names = set(cls.__dataclass_fields__)
        bad = [k for k in d if k not in names]
        if bad:
            raise ValueError(f"unknown controller option(s): {', '.join(bad)}")
        conv = {}
        for k, v in d.items():
            if isinstance(v, list):
                v = tuple(tuple(e) if isinstance(e, list) else e for e in v)
            conv[k] = v
        return cls(**conv)


#: Every parameter of the controller service, in PARAM_VALUE index order: the RD2 table of
#: interfaces/params.py (ids, types, ranges), then read-only rows for options added to
#: ControllerParams without a row (interfaces/params.py says how to add one).
PARAMS: tuple[ParamSpec, ...] = RD2_PARAMS + tuple(read_only_rows(ControllerParams(), RD2_PARAMS))

#: Scenario ``controller`` keys that are not options of the law.
_NOT_LAW_KEYS = ("address", "signing_key")


def params_from_scenario(controller_config) -> ControllerParams:
    """:class:`ControllerParams` of a scenario's ``controller`` section (``scenarios.schema.ControllerConfig``).

    Names are equal except ``reference.a_A`` / ``reference.omega_c`` / ``reference.blend_s``
    (-> ``a_A`` / ``omega_c`` / ``reference_blend_s``);
    ``address`` and ``signing_key`` configure the link, not the law; ``law_params`` becomes
    ``law_options`` (sorted (name, value) pairs). Options the schema does not expose keep the
    ControllerParams defaults.
    """
    d = controller_config.model_dump()
    for k in _NOT_LAW_KEYS:
        d.pop(k, None)
    nested = {}
    for name, (section, key) in SCENARIO_PATHS.items():
        nested.setdefault(section, d.pop(section, {}) or {})
        d[name] = nested[section][key]
    d["law_options"] = tuple(sorted((d.pop("law_params", None) or {}).items()))
    if ".py:" in d.get("law", ""):       # a law file: absolute, so the spawned service finds it too
        path, _, cls = d["law"].rpartition(":")
        d["law"] = f"{Path(path).resolve()}:{cls}"
    return ControllerParams.from_dict(d)


def params_to_jsonable(p: ControllerParams) -> dict:
    """ControllerParams as plain JSON data (tuples as lists; floats keep every bit through json)."""
    def plain(v):
        if isinstance(v, tuple):
            return [plain(e) for e in v]
        return v
    return {f.name: plain(getattr(p, f.name)) for f in fields(ControllerParams)}


def write_params_file(path: Union[str, Path], params: ControllerParams, plant: Optional[dict] = None) -> Path:
    """Write ``{"controller": ..., "plant": ...}`` for ``mrs controller serve --params FILE``."""
    path = Path(path)
    data = {"controller": params_to_jsonable(params), "plant": dict(plant or {})}
    path.write_text(json.dumps(data, indent=1) + "\n")
    return path
