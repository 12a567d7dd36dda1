"""The controller's options as one table: id, type, range, unit, enum choices, whether structural.

One table serves three readers: the scenario schema (``scenarios/schema.py`` checks every
``controller`` value against it, so ``--set`` and the YAML are checked alike), the MAVLink
parameter protocol of the controller service (PARAM_VALUE / PARAM_SET, docs/mavlink.md) and
the orchestrator (which compares an attached controller's parameters with the scenario's).

Ranges. A real or integer option has a closed finite range ``[lo, hi]``. The sign side of a
range is the law's design condition (a gain is positive, a rate non-negative, spec 3 and paper
Table 2); the far side is a sanity limit a few orders of magnitude beyond any value the paper
or the studies use, so that a typo or a hostile datagram (1e30, inf) is refused rather than
flying the vehicle into the ground. Strict positivity ("> 0") is written as a small positive
``lo`` (see :data:`TINY`). Values the law's own design rejects (e.g. gains whose design
equations have no solution) are refused by the law when it is built; the table is the first
gate, not the only one.

Wire encoding (PARAM_VALUE, float32): "real" as MAV_PARAM_TYPE_REAL32; "int", "enum" and "bool"
as MAV_PARAM_TYPE_INT32 with the value *cast* to float (ArduPilot style: a ground station shows
2.0, never a bit pattern); an enum travels as its index into ``choices``. An ``optional`` option
(None means "computed at design time" or "off") travels as 0.

Structural options (those that select an algorithm: variant, law, adaptation and the other
enums) are refused while the controller is armed.

Adding a controller option: add the field to ``ControllerParams`` (controller_service/aerial.py)
and to ``ControllerConfig`` (scenarios/schema.py) with its description, and one row to
:data:`RD2_PARAMS` below with its range. tests/test_params.py fails while a ControllerParams
field has no row. Options without a row are still listed over MAVLink but read-only.

Only the standard library: the table is shared by both sides of the link.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, fields, replace
from typing import Any, Iterable, Optional

#: The smallest positive value of a "> 0" option (its lower bound).
TINY = 1e-6
#: Upper bound of a gain-like option (dimensionless or per its unit).
GAIN_MAX = 1e4


class ParamError(ValueError):
    """A parameter value is refused; the message names the parameter, the value and the range."""


@dataclass(frozen=True)
class ParamSpec:
    """One controller option (or one element of a tuple-valued option) as a MAVLink parameter.

    ``id``: MAVLink param id (<= 16 chars); ``field``: the ControllerParams field; ``index``: the
    element of a tuple-valued field; ``kind``: "real" | "int" | "enum" | "bool"; ``lo``/``hi``:
    inclusive finite range (real, int); ``choices``: enum strings; ``structural``: refused while
    armed; ``read_only``: never set over the link; ``optional``: None is allowed (0 on the wire).
    """

    id: str                 # MAVLink param id (<= 16 chars), e.g. "C_W", "K1_0"
    field: str              # option name (ControllerParams field, or a law's option)
    index: Optional[tuple] = None   # element of a tuple-valued option
    kind: str = "real"      # "real" | "int" | "enum" | "bool"
    lo: Optional[float] = None      # inclusive finite range for real/int
    hi: Optional[float] = None
    unit: str = ""
    choices: tuple = ()     # enum strings
    structural: bool = False  # refused while armed (variant, law, adaptation)
    read_only: bool = False
    doc: str = ""
    optional: bool = False  # None allowed ("computed" / "off"), 0 on the wire

    # -------------------------------------------------------------- checking values
    @property
    def name(self) -> str:
        """``field`` or ``field[i]`` / ``field[i][j]`` (for messages)."""
        return self.field + "".join(f"[{i}]" for i in self.index or ())

    def range_text(self) -> str:
        if self.kind == "enum":
            return "one of " + ", ".join(f"{i}={c}" for i, c in enumerate(self.choices))
        if self.kind == "bool":
            return "0 or 1"
        rng = f"[{self.lo:g}, {self.hi:g}]" + (f" {self.unit}" if self.unit else "")
        return rng + (" or null (0 over MAVLink)" if self.optional else "")

    def check(self, value: Any) -> Any:
        """``value`` as the option's Python value (str for an enum, bool, int, float or None);
        raises :class:`ParamError` when it is of the wrong type, non-finite or out of range."""
        if self.kind == "enum":
            if value not in self.choices:
                raise ParamError(f"{self.id} ({self.name}): expected {self.range_text()}, got {value!r}")
            return value
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ParamError(f"{self.id} ({self.name}): expected true or false, got {value!r}")
            return value
        if value is None and self.optional:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{self.id} ({self.name}): expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ParamError(f"{self.id} ({self.name}): {value!r} is not finite")
        if self.kind == "int" and value != int(value):
            raise ParamError(f"{self.id} ({self.name}): expected an integer, got {value!r}")
        if not self.lo <= value <= self.hi:
            raise ParamError(f"{self.id} ({self.name}): {value!r} is outside {self.range_text()}")
        return int(value) if self.kind == "int" else float(value)

    # -------------------------------------------------------------- wire (PARAM_VALUE / PARAM_SET)
    def to_wire(self, value: Any) -> float:
        """The float a PARAM_VALUE carries for the option value ``value``."""
        if self.kind == "enum":
            return float(self.choices.index(value))
        if self.kind == "bool":
            return 1.0 if value else 0.0
        return 0.0 if value is None else float(value)

    def from_wire(self, wire: float) -> Any:
        """The option value of a PARAM_SET's float, checked (raises :class:`ParamError`).

        Reals are read as the shortest decimal of their float32 (:func:`float32_decimal`), so a
        ground station typing 0.2 sets 0.2; an ``optional`` option set to 0 becomes None."""
        if not isinstance(wire, (int, float)) or isinstance(wire, bool) or not math.isfinite(wire):
            raise ParamError(f"{self.id} ({self.name}): {wire!r} is not finite")
        if self.kind == "enum":
            i = int(wire) if wire == int(wire) else -1
            if not 0 <= i < len(self.choices):
                raise ParamError(f"{self.id} ({self.name}): expected {self.range_text()}, got {wire!r}")
            return self.choices[i]
        if self.kind == "bool":
            if wire not in (0.0, 1.0):
                raise ParamError(f"{self.id} ({self.name}): expected 0 or 1, got {wire!r}")
            return wire == 1.0
        if self.optional and wire == 0.0:
            return None
        return self.check(float(wire) if self.kind == "int" else float32_decimal(wire))

    # -------------------------------------------------------------- options objects
    def get(self, options: Any) -> float:
        """The wire value of this parameter in ``options`` (a ControllerParams)."""
        return self.to_wire(self.value(options))

    def value(self, options: Any) -> Any:
        v = getattr(options, self.field)
        for i in self.index or ():
            v = v[i]
        return v

    def with_value(self, options: Any, wire: float) -> Any:
        """A copy of ``options`` (a frozen dataclass) with this parameter set from the wire value
        ``wire`` (checked: raises :class:`ParamError`)."""
        return self.put(options, self.from_wire(wire))

    def put(self, options: Any, value: Any) -> Any:
        """A copy of ``options`` with this parameter's element replaced by ``value`` (unchecked)."""
        if not self.index:
            return replace(options, **{self.field: value})

        def put_in(t, idx):
            t = list(t)
            t[idx[0]] = value if len(idx) == 1 else put_in(t[idx[0]], idx[1:])
            return tuple(t)
        return replace(options, **{self.field: put_in(getattr(options, self.field), self.index)})


def float32_decimal(value: float) -> float:
    """The double closest to the shortest decimal that rounds to the same float32 as ``value``.

    PARAM_SET carries float32: a ground station setting 0.2 sends 0.2000000029802322; reading
    it back as 0.2 keeps the law's numbers what the operator typed. Non-finite and beyond the
    float32 range: returned as the float32 overflow would give (inf), for the range check.
    """
    try:
        f = struct.unpack("<f", struct.pack("<f", value))[0]
    except OverflowError:
        return math.copysign(math.inf, value)
    if not math.isfinite(f):
        return f
    for digits in range(1, 18):
        d = float(f"{f:.{digits}g}")
        if struct.unpack("<f", struct.pack("<f", d))[0] == f:
            return d
    return f


# ------------------------------------------------------------------------------------------------
# cross-parameter rules (checked after any change)
# ------------------------------------------------------------------------------------------------
def cross_problems(options: Any) -> list[str]:
    """Problems between parameters of one ControllerParams: each theta_bounds pair ordered
    (lo < hi) and, with projection, theta_hat0 inside its box (spec 3.0: the projection keeps the
    model mass matrix positive definite only from inside the box)."""
    out = []
    bounds = getattr(options, "theta_bounds", ())
    for i, (lo, hi) in enumerate(bounds):
        if not lo < hi:
            out.append(f"theta_bounds[{i}] = [{lo:g}, {hi:g}]: lower must be below upper")
    th0 = getattr(options, "theta_hat0", ())
    if getattr(options, "adaptation", None) == "projection":
        for i, (x, (lo, hi)) in enumerate(zip(th0, bounds)):
            if not lo <= x <= hi:
                out.append(f"theta_hat0[{i}] = {x:g} is outside theta_bounds[{i}] = [{lo:g}, {hi:g}]")
    return out


# ------------------------------------------------------------------------------------------------
# the RD2 law's table
# ------------------------------------------------------------------------------------------------
def _real(pid: str, field: str, lo: float, hi: float, unit: str = "", doc: str = "", **kw: Any) -> ParamSpec:
    return ParamSpec(pid, field, None, "real", float(lo), float(hi), unit, doc=doc, **kw)


def _vector(prefix: str, field: str, n: int, lo: float, hi: float, unit: str = "", doc: str = "") -> list[ParamSpec]:
    return [ParamSpec(f"{prefix}_{i}", field, (i,), "real", float(lo), float(hi), unit, doc=f"{doc} [{i}]")
            for i in range(n)]


def _enum(pid: str, field: str, choices: tuple, doc: str = "") -> ParamSpec:
    return ParamSpec(pid, field, None, "enum", choices=choices, structural=True, doc=doc)


VARIANTS = ("underactuated", "fully_actuated")
LAWS = ("rd2", "adaptive_pid", "pd")
ADAPTATIONS = ("projection", "literal", "off", "composite")
ATT_REF_DERIVATIVES = ("analytic", "filtered", "raw")
ATT_REF_ACCELERATIONS = ("thrust", "uav_model")  # controller_service/aerial_acceleration.py
THETA_ABS_MAX = 1e3  # |theta| (kg, kg m^2): far beyond any plant of docs/model.md §2


def _rd2_table() -> tuple[ParamSpec, ...]:
    """Every option of ``ControllerParams`` in PARAM_VALUE index order (kept stable: ground
    stations address parameters by id, tests by index): a new option goes at the end."""
    t: list[ParamSpec] = [
        _enum("VARIANT", "variant", VARIANTS, "multi-loop (Sec. 4.1) or fully actuated (Fig 8)"),
        _enum("LAW", "law", LAWS, "rd2 Eq 60-61, adaptive_pid (c_w = 0), pd baseline"),
        _enum("ADAPTATION", "adaptation", ADAPTATIONS, "Eq 61 with projection, as printed, off, or composite"),
        _enum("ATT_REF_DERIV", "attitude_reference_derivative", ATT_REF_DERIVATIVES, "spec 3.0 rule 2"),
        _real("RATE_HZ", "rate_hz", 1.0, 2000.0, "Hz", "control rate; the plant's period, so read-only over "
              "the link; at most one control period per default plant step (0.5 ms)", read_only=True),
        _real("C_W", "c_w", 0.0, 100.0, "", "robustness weight c_w (Eq 50)"),
        _real("C1", "c1", 1e-3, 100.0, "", "c1 of psi_eps = c1 psi_PID (Eq 65/A5); Theorem 3.1 asks > 2"),
        _real("C_R1_SCALE", "C_R1_scale", TINY, GAIN_MAX, "", "C_R1 = C_R1_scale C_R_scale I6"),
        _real("C_R2_SCALE", "C_R2_scale", TINY, GAIN_MAX, "", "C_R2 = C_R2_scale C_R_scale I7"),
        _real("C_R_SCALE", "C_R_scale", TINY, GAIN_MAX, "", "common multiplier on C_R1, C_R2"),
        _real("FILTER_TAU_S", "filter_tau_s", 1e-4, 10.0, "s", "time constant of the 'filtered' derivative"),
        _real("MAX_TILT_RAD", "max_tilt_rad", 1e-3, 1.5, "rad", "tilt limit of the attitude reference"),
        _real("MIN_LIFT_FRAC", "min_lift_fraction", 0.0, 1.0, "", "f_z >= this * weight"),
        _real("SAMPLING_BOUND", "sampling_bound", 1e-3, 1.999, "", "h c1 lambda_max target; ZOH needs < 2"),
        _real("C_W_DESIGN", "c_w_design", 0.0, 100.0, "", "c_w the design of s_W assumes"),
        _real("S_W", "s_W", TINY, 1e6, "", "scale of W's torque blocks; 0: computed at design", optional=True),
    ]
    t += [ParamSpec(pid, "k", (i,), "real", TINY, 100.0, doc=f"{name} of Eq 54-57 (> 0, Theorem 3.1)") for i, (pid, name) in enumerate((
        ("K_I", "k_i"), ("K_P", "k_p"), ("K_1", "k_1"), ("K_2", "k_2"), ("K_3", "k_3")))]
    t += _vector("K1_DIAG", "K1_diag", 6, TINY, GAIN_MAX, "", "outer loop K1 = diag(.)^0.5")
    t += _vector("K2_DIAG", "K2_diag", 7, TINY, GAIN_MAX, "", "inner loop K2 = diag(.)^0.5")
    t += _vector("K_FA_DIAG", "K_fa_diag", 9, TINY, GAIN_MAX, "", "fully actuated K = diag(.)^0.5")
    t += _vector("GAMMA", "Gamma_diag", 4, 0.0, 1e8, "", "adaptation gain Gamma = diag(.)")
    t += _vector("THETA_HAT0", "theta_hat0", 4, -THETA_ABS_MAX, THETA_ABS_MAX, "kg | kg m^2", "theta_hat(0)")
    t += _vector("REF_A", "a_A", 3, -10.0, 10.0, "m | rad", "reference amplitudes [a1, a2, a3]")
    t += _vector("REF_OMEGA", "omega_c", 3, 0.0, 100.0, "rad/s", "reference rates [w1, w2, w3]")
    for i in range(4):
        t.append(ParamSpec(f"THETA_LO_{i}", "theta_bounds", (i, 0), "real", -THETA_ABS_MAX, THETA_ABS_MAX,
                           "kg | kg m^2", doc=f"projection box, lower [{i}]"))
        t.append(ParamSpec(f"THETA_HI_{i}", "theta_bounds", (i, 1), "real", -THETA_ABS_MAX, THETA_ABS_MAX,
                           "kg | kg m^2", doc=f"projection box, upper [{i}]"))
    t += [
        ParamSpec("ENFORCE_SAMPLING", "enforce_sampling_bound", kind="bool", doc="scale G G^T at run time"),
        _real("ADAPTATION_DEADZ", "adaptation_deadzone", 0.0, 1e3, "", "dead zone on ||K eps|| (0: off)"),
        _real("LEAKAGE_SIGMA", "leakage_sigma", 0.0, 1e3, "1/s", "sigma-modification rate (0: off)"),
        _real("LEAKAGE_E", "leakage_e", 0.0, 1e3, "", "e-modification (0: off)"),
        _real("ADAPTATION_NORMA", "adaptation_normalization", 0.0, 1e3, "", "nu of the normalized update (0: off)"),
        _real("TIME_SCALE_SEPAR", "time_scale_separation", TINY, 1e3, "", "inner/outer gain ratio (0: off)",
              optional=True),
        _real("JOINT_RATE_KAPPA", "joint_rate_kappa", 1.0, 1e3, "", "inner z/joint row margin (0: off)",
              optional=True),
        _real("REFERENCE_BLEND_", "reference_blend_s", 0.0, 3600.0, "s", "smooth start duration (0: off)"),
        _enum("UPDATE_ERROR", "update_error", ("eps", "pd"), "error driving the update"),
        _enum("UPDATE_REGRESSOR", "update_regressor", ("predicted", "desired", "measured"), "regressor of the update"),
        _enum("OUTER_ROBUST_ROW", "outer_robust_rows", ("position", "all"), "rows of the outer loop's G"),
        _real("COMPOSITE_FILTER", "composite_filter_rad_s", TINY, 1e3, "rad/s", "composite: filter bandwidth lambda_f"),
        _real("COMPOSITE_GAIN", "composite_gain", TINY, 1e3, "1/s", "composite: rate of the prediction term"),
        _real("COMPOSITE_MEMORY", "composite_memory_s", TINY, 1e4, "s", "composite: forgetting time of the LS information"),
        _real("JOINT_TORQUE_LIM", "joint_torque_limit", TINY, 100.0, "N.m",
              "actuator limit |u_tau_i| (integrals and update frozen while clamped; 0: off)", optional=True),
        _enum("DELAY_COMP", "delay_compensation", ("auto", "off"),
              "predict the state over the link's measured delay (Smith predictor) or not"),
        ParamSpec("STABILIZABLE_MOD", "stabilizable_models", kind="bool", structural=True,
                  doc="keep the estimate where the sampled joint rows are stable on every physical plant"),
        _enum("COMPOSITE_DAMP", "composite_damping", ("compensate", "identify"),
              "composite: damping estimate in the law's model, or identification only"),
        _enum("DISTURBANCE_OBS", "disturbance_observer", ("off", "on", "matched"),
              "estimate the free rows' lumped disturbance and cancel it (all rows, or not by the tilt)"),
        _real("DOB_FILTER_RAD_S", "disturbance_observer_rad_s", TINY, 1e3, "rad/s",
              "disturbance observer: Q-filter bandwidth lambda_d"),
        _enum("ATT_REF_ACCEL", "attitude_reference_acceleration", ATT_REF_ACCELERATIONS,
              "UAV acceleration in the analytic reference derivatives (Eq 70, Remark 3.2)"),
        _real("STAB_GAIN_MARGIN", "stabilizable_gain_margin", 1.0, 100.0, "",
              "stabilizable_models: gain margin of the sampled joint and observer rows on the lightest plant",
              structural=True),
        _enum("STAB_PATH", "stabilizable_path", ("segment", "information"),
              "stabilizable_models: path toward theta_hat0 (straight, or the ridge path in composite's metric)"),
    ]
    return tuple(t)


#: The RD2 law's parameters, in PARAM_VALUE index order.
RD2_PARAMS: tuple[ParamSpec, ...] = _rd2_table()


#: ControllerParams fields that are not parameters of the RD2 table: a plugin law's own options,
#: which the service serves from the law's declared ParamSpecs (controller_service/laws/mavlink_params.py).
NOT_RD2_PARAMETERS = frozenset({"law_options"})


def read_only_rows(options: Any, table: Iterable[ParamSpec]) -> list[ParamSpec]:
    """Read-only rows for the fields of ``options`` (a dataclass) that ``table`` does not cover
    (an option added without a row: listed over the link, never set there)."""
    covered = {s.field for s in table} | NOT_RD2_PARAMETERS
    out = []
    for f in fields(options):
        if f.name in covered:
            continue
        v = getattr(options, f.name)
        pid = f.name.upper()[:16]
        if isinstance(v, bool):
            out.append(ParamSpec(pid, f.name, kind="bool", read_only=True))
        elif isinstance(v, (int, float)) or v is None:
            out.append(ParamSpec(pid, f.name, lo=-math.inf, hi=math.inf, read_only=True, optional=True))
        elif isinstance(v, tuple) and all(isinstance(e, (int, float)) and not isinstance(e, bool) for e in v):
            out += [ParamSpec(f"{pid[:13]}_{i}", f.name, (i,), lo=-math.inf, hi=math.inf, read_only=True)
                    for i in range(len(v))]
    return out


def options_problems(options: Any, table: Iterable[ParamSpec] = RD2_PARAMS) -> list[str]:
    """Every problem of a whole options object (a ControllerParams): each row's range, type or
    choice, then :func:`cross_problems`. Empty when the options may be used."""
    out = []
    for s in table:
        try:
            s.check(s.value(options))
        except ParamError as exc:
            out.append(str(exc))
        except (AttributeError, IndexError, KeyError, TypeError):
            out.append(f"{s.id} ({s.name}): missing or of the wrong shape")
    if not out:
        out += cross_problems(options)
    return out


def by_field(table: Iterable[ParamSpec]) -> dict[str, list[ParamSpec]]:
    """field -> its rows (one for a scalar option, one per element of a tuple)."""
    out: dict[str, list[ParamSpec]] = {}
    for s in table:
        out.setdefault(s.field, []).append(s)
    return out


def option_problems(field: str, value: Any, table: Iterable[ParamSpec] = RD2_PARAMS) -> list[tuple[tuple, str]]:
    """(index path, message) of every element of option ``field`` = ``value`` that its rows
    refuse (plain data as in a scenario: lists for tuples). Elements of the wrong shape are left
    to the caller's type check; enums too."""
    out = []
    for s in by_field(table).get(field, ()):
        if s.kind == "enum" or s.read_only and s.lo == -math.inf:
            continue
        v: Any = value
        try:
            for i in s.index or ():
                v = v[i]
        except (IndexError, KeyError, TypeError):
            continue
        if s.kind == "real" and (isinstance(v, bool) or not isinstance(v, (int, float))) and v is not None:
            continue   # a type error, reported by the schema's type check
        try:
            s.check(v)
        except ParamError as exc:
            out.append((tuple(s.index or ()), str(exc)))
    return out


#: Scenario ``controller`` key paths whose ControllerParams field name differs.
SCENARIO_PATHS = {"a_A": ("reference", "a_A"), "omega_c": ("reference", "omega_c"),
                  "reference_blend_s": ("reference", "blend_s")}


def scenario_path(field: str) -> tuple:
    """The key path of option ``field`` in a scenario's ``controller`` section."""
    return SCENARIO_PATHS.get(field, (field,))


def markdown_table(table: Iterable[ParamSpec] = RD2_PARAMS) -> str:
    """The table as Markdown (docs/hil.md holds this text; ``python -m interfaces.params`` prints it)."""
    rows = ["| id | option | type | range / choices | armed | doc |", "|---|---|---|---|---|---|"]
    for s in table:
        kind = s.kind + (", read-only" if s.read_only else "")
        armed = "refused" if s.structural or s.read_only else "settable"
        rows.append(f"| `{s.id}` | `{s.name}` | {kind} | {s.range_text()} | {armed} | {s.doc} |")
    return "\n".join(rows) + "\n"


__all__ = ["ADAPTATIONS", "ATT_REF_DERIVATIVES", "GAIN_MAX", "LAWS", "ParamError", "ParamSpec", "RD2_PARAMS",
           "SCENARIO_PATHS", "TINY", "VARIANTS", "by_field", "cross_problems", "float32_decimal",
           "markdown_table", "option_problems", "options_problems", "read_only_rows", "scenario_path"]


if __name__ == "__main__":  # pragma: no cover
    print(markdown_table(), end="")
