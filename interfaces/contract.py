"""The variable contract of the aerial-manipulator plant: one table, used by everyone.

Every signal that crosses a process or FMU boundary is named here once, with its causality,
variability, unit, frame and description. The FMU registers its variables from this table, the
orchestrator maps an FMU onto it, the MAVLink codec packs messages from it, and the controller
reads the state through it. Nothing else slices the state vector by hand.

State vector (paper Sec. 2.1 and 4.1, spec section 2): ``x = [q (15), q_dot (15), xi (8)]`` with
``q = [rho1 (3, world), phi1 (3), rho2 (3, world), phi2 (3), delta (3)]`` where ``phi`` are the
integrals of the body rates (quasi-coordinates, carried because the paper's state has them),
``q_dot = [rho1_dot (world), omega1 (body), rho2_dot (world), omega2 (base body), delta_dot]``
and ``xi = [xi1 (4), xi2 (4)]`` scalar-first unit quaternions, body to world.

This module needs only the standard library, so the FMU can carry it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

N_Q = 15
N_XI = 8
N_X = 2 * N_Q + N_XI  # 38


@dataclass(frozen=True)
class Variable:
    """One named signal of the contract.

    ``index`` is the position in the paper's state vector ``x`` (0-based) for state outputs and
    initial-state parameters, else None.
    """

    name: str
    causality: str  # "input" | "output" | "parameter"
    variability: str  # "continuous" | "discrete" | "fixed" | "tunable"
    unit: str
    frame: str
    description: str
    start: float = 0.0
    type: str = "Real"  # "Real" | "Integer" | "Boolean"
    index: Optional[int] = None
    group: str = field(default="", compare=False)


def _xyz(prefix: str) -> list[str]:
    return [f"{prefix}_x", f"{prefix}_y", f"{prefix}_z"]


# (name, unit, frame, description) of each of the 38 state entries, in order.
_STATE_SPEC: list[tuple[str, str, str, str]] = []
for _n in _xyz("rho1"):
    _STATE_SPEC.append((_n, "m", "world", "UAV COM position"))
for _n in _xyz("phi1"):
    _STATE_SPEC.append((_n, "rad", "UAV body", "integral of the UAV body rate (quasi-coordinate)"))
for _n in _xyz("rho2"):
    _STATE_SPEC.append((_n, "m", "world", "arm base (fixture point) position"))
for _n in _xyz("phi2"):
    _STATE_SPEC.append((_n, "rad", "arm base body", "integral of the arm base body rate (quasi-coordinate)"))
for _i in (1, 2, 3):
    _STATE_SPEC.append((f"delta_{_i}", "rad", "joint", f"arm joint {_i} angle"))
for _n in _xyz("rho1_dot"):
    _STATE_SPEC.append((_n, "m/s", "world", "UAV COM velocity"))
for _n in _xyz("omega1"):
    _STATE_SPEC.append((_n, "rad/s", "UAV body", "UAV angular velocity"))
for _n in _xyz("rho2_dot"):
    _STATE_SPEC.append((_n, "m/s", "world", "arm base velocity"))
for _n in _xyz("omega2"):
    _STATE_SPEC.append((_n, "rad/s", "arm base body", "arm base angular velocity"))
for _i in (1, 2, 3):
    _STATE_SPEC.append((f"delta_dot_{_i}", "rad/s", "joint", f"arm joint {_i} rate"))
for _b, _what in (("xi1", "UAV"), ("xi2", "arm base")):
    for _c in ("w", "x", "y", "z"):
        _STATE_SPEC.append((f"{_b}_{_c}", "1", "body to world", f"{_what} attitude quaternion, component {_c}"))

assert len(_STATE_SPEC) == N_X

#: Names of the 38 state entries in the order of the paper's ``x``.
STATE_NAMES: tuple[str, ...] = tuple(s[0] for s in _STATE_SPEC)

#: Initial state of Table 2: zeros and two identity quaternions.
X0_DEFAULT: tuple[float, ...] = tuple([0.0] * 30 + [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])

STATE: tuple[Variable, ...] = tuple(
    Variable(n, "output", "continuous", u, f, d, start=X0_DEFAULT[i], index=i, group="state")
    for i, (n, u, f, d) in enumerate(_STATE_SPEC)
)

#: Actuator commands, in the order of the command vector ``u = [u_f (4), u_tau (3)]``.
ACTUATOR_INPUTS: tuple[Variable, ...] = tuple(
    [Variable(f"u_f{i}", "input", "continuous", "N", "UAV body +z", f"rotor {i} thrust (saturated to the thrust limits)", group="actuator") for i in (1, 2, 3, 4)]
    + [Variable(f"u_tau{i}", "input", "continuous", "N.m", "joint", f"arm joint {i} torque", group="actuator") for i in (1, 2, 3)]
)

#: Disturbance inputs ``w = [w_1f (world force at UAV COM), w_1tau (UAV body torque), w_2tau (joints)]``.
DISTURBANCE_INPUTS: tuple[Variable, ...] = tuple(
    [Variable(n, "input", "continuous", "N", "world", "disturbance force at the UAV COM", group="disturbance") for n in _xyz("w_1f")]
    + [Variable(n, "input", "continuous", "N.m", "UAV body", "disturbance torque on the UAV", group="disturbance") for n in _xyz("w_1tau")]
    + [Variable(f"w_2tau_{i}", "input", "continuous", "N.m", "joint", f"disturbance torque on joint {i}", group="disturbance") for i in (1, 2, 3)]
)

INPUTS: tuple[Variable, ...] = ACTUATOR_INPUTS + DISTURBANCE_INPUTS

_RESIDUALS = [
    ("r_lambda_rho_x", "m"), ("r_lambda_rho_y", "m"), ("r_lambda_rho_z", "m"),
    ("r_lambda_xi_x", "1"), ("r_lambda_xi_y", "1"), ("r_lambda_xi_z", "1"),
]
_LAMBDA = [
    ("lambda_f_x", "N"), ("lambda_f_y", "N"), ("lambda_f_z", "N"),
    ("lambda_t_x", "N.m"), ("lambda_t_y", "N.m"), ("lambda_t_z", "N.m"),
]

OUTPUTS_EXTRA: tuple[Variable, ...] = tuple(
    [Variable(n, "output", "continuous", u, "world / quaternion", "fixture constraint residual r_lambda (Eq 69)", group="residual") for n, u in _RESIDUALS]
    + [Variable("constraint_residual_norm", "output", "continuous", "1", "-", "max-norm of the constraint residual (m and quaternion units)", group="residual")]
    + [Variable(n, "output", "continuous", u, "generalised", "constraint force lambda (Eq 5), multiplier of the fixture rows", group="lambda") for n, u in _LAMBDA]
    + [Variable("energy_J", "output", "continuous", "J", "world", "total mechanical energy (kinetic + gravitational)", group="energy")]
    + [Variable("rotor_saturated", "output", "discrete", "1", "-", "number of rotor commands clipped in the last step", type="Integer", group="status")]
)

OUTPUTS: tuple[Variable, ...] = STATE + OUTPUTS_EXTRA

# Physical parameters of the true plant (spec section 2). Each maps 1:1 onto PlantParams fields.
_PHYS = [
    ("m_uav", 5.0, "kg", "UAV mass [paper]"),
    ("I_uav_xx", 0.10, "kg.m2", "UAV inertia about its COM, x [choice]"),
    ("I_uav_yy", 0.10, "kg.m2", "UAV inertia about its COM, y [choice]"),
    ("I_uav_zz", 0.20, "kg.m2", "UAV inertia about its COM, z [choice]"),
    ("rotor_arm", 0.25, "m", "rotor arm length L [choice]"),
    ("kappa", 0.05, "m", "rotor drag-torque coefficient [paper]"),
    ("thrust_min", 0.0, "N", "lower rotor thrust limit"),
    ("thrust_max", 40.0, "N", "upper rotor thrust limit [paper]"),
    ("damping_force", 0.1, "N.s/m", "air damping of the UAV translation [choice]"),
    ("damping_torque", 0.01, "N.m.s/rad", "air damping of the UAV rotation [choice]"),
    ("joint_friction", 0.005, "N.m.s/rad", "viscous joint friction [choice]"),
    ("l1", 0.15, "m", "mount length [paper]"),
    ("l2", 0.07, "m", "link 1 length [paper]"),
    ("l3", 0.075, "m", "link 2 length [paper]"),
    ("l4", 0.1, "m", "link 3 length [paper]"),
    ("m_mount", 0.5, "kg", "mount mass [choice; arm total 1.7 kg paper]"),
    ("m_link1", 0.4, "kg", "link 1 mass [choice]"),
    ("m_link2", 0.4, "kg", "link 2 mass [choice]"),
    ("m_link3", 0.4, "kg", "link 3 mass [choice]"),
    ("theta_M", 2.0, "kg", "unknown extra point mass at the UAV COM (truth) [paper]"),
    ("payload_mass", 0.25, "kg", "payload point mass on the link-3 axis (truth) [paper table]"),
    ("payload_offset", 0.025, "m", "payload distance beyond the tip of link 3 (truth) [paper]"),
    ("gravity", 9.81, "m/s2", "gravitational acceleration along -z [paper]"),
]

_NUMERICS = [
    ("step_size", 0.5e-3, "s", "fixed RK4 integration step; must divide every communication step"),
    ("baumgarte_alpha", 20.0, "1/s", "Baumgarte damping gain of the constraint stabilisation [choice]"),
    ("baumgarte_beta", 20.0, "1/s", "Baumgarte stiffness gain of the constraint stabilisation [choice]"),
    ("divergence_limit", 1.0e6, "1", "any |state| above this ends the step with fmi2Discard"),
]

PARAMETERS: tuple[Variable, ...] = tuple(
    [Variable(n, "parameter", "fixed", u, "-", d, start=s, group="physical") for n, s, u, d in _PHYS]
    + [Variable(n, "parameter", "fixed", u, "-", d, start=s, group="numerics") for n, s, u, d in _NUMERICS]
    + [Variable("projection", "parameter", "fixed", "1", "-", "1: project position and velocity onto the constraint manifold after each step", start=1, type="Integer", group="numerics")]
    + [Variable(f"x0_{v.name}", "parameter", "fixed", v.unit, v.frame, f"initial value of {v.name}", start=X0_DEFAULT[v.index], index=v.index, group="initial_state") for v in STATE]
)

ALL: tuple[Variable, ...] = INPUTS + OUTPUTS + PARAMETERS

BY_NAME: dict[str, Variable] = {v.name: v for v in ALL}
assert len(BY_NAME) == len(ALL), "duplicate variable name in the contract"

#: Index of each state entry by name, e.g. STATE_INDEX["delta_2"] == 13.
STATE_INDEX: dict[str, int] = {n: i for i, n in enumerate(STATE_NAMES)}

ACTUATOR_NAMES: tuple[str, ...] = tuple(v.name for v in ACTUATOR_INPUTS)
DISTURBANCE_NAMES: tuple[str, ...] = tuple(v.name for v in DISTURBANCE_INPUTS)
PHYSICAL_PARAMETER_NAMES: tuple[str, ...] = tuple(n for n, *_ in _PHYS)


def state_slice(prefix: str) -> slice:
    """Slice of ``x`` holding the consecutive entries whose names start with ``prefix + '_'``.

    ``state_slice("xi1")`` -> slice(30, 34); raises KeyError for an unknown prefix.
    """
    idx = [i for i, n in enumerate(STATE_NAMES) if n.startswith(prefix + "_") and n[len(prefix) + 1:].count("_") <= 0]
    if not idx:
        raise KeyError(f"no state entries named {prefix}_*")
    return slice(idx[0], idx[-1] + 1)


def _group_slice(names: tuple, prefix: str, what: str) -> slice:
    """Slice of the consecutive entries of ``names`` named ``prefix`` plus one component suffix
    (``_x``/``_y``/``_z``/``_w``, ``_1``.. or ``1``..)."""
    import re
    idx = [i for i, n in enumerate(names) if n.startswith(prefix) and re.fullmatch(r"_?[0-9]|_[wxyz]", n[len(prefix):])]
    if not idx or idx != list(range(idx[0], idx[-1] + 1)):
        raise KeyError(f"no consecutive {what} entries named {prefix}*")
    return slice(idx[0], idx[-1] + 1)


def coordinate_slice(prefix: str) -> slice:
    """Slice of ``q`` (the first N_Q entries of ``x``) for a coordinate group: ``coordinate_slice("delta")``
    -> slice(12, 15)."""
    s = _group_slice(STATE_NAMES[:N_Q], prefix, "coordinate")
    return s


def velocity_slice(prefix: str) -> slice:
    """Slice of ``q_dot`` (``x[N_Q:2 N_Q]``) for a velocity group: ``velocity_slice("delta_dot")`` ->
    slice(12, 15), ``velocity_slice("omega1")`` -> slice(3, 6)."""
    return _group_slice(STATE_NAMES[N_Q:2 * N_Q], prefix, "velocity")


#: x = [q, q_dot, xi]: the three blocks of the state vector.
Q_SLICE = slice(0, N_Q)
Q_DOT_SLICE = slice(N_Q, 2 * N_Q)
XI_SLICE = slice(2 * N_Q, N_X)


def input_slice(prefix: str) -> slice:
    """Slice of the plant's input vector ``z = [u (7), w (9)]`` (INPUTS order) for a group:
    ``input_slice("u_f")`` -> slice(0, 4), ``input_slice("w_1f")`` -> slice(7, 10)."""
    return _group_slice(tuple(v.name for v in INPUTS), prefix, "input")


def named_slices(*spec: tuple) -> dict:
    """{name: slice} of a vector stacked from named blocks ``(name, size)`` in order, e.g. a loop's
    output ``named_slices(("rho1", 3), ("delta", 3))`` -> {"rho1": slice(0, 3), "delta": slice(3, 6)}."""
    out, o = {}, 0
    for name, n in spec:
        out[name] = slice(o, o + n)
        o += n
    return out


#: The fully actuated variant's command (paper Sec. 4.2): a virtual force at the UAV COM, a virtual
#: body torque (sharing the input Jacobians of w_1f and w_1tau) and the joint torques; its rotors are off.
FULLY_ACTUATED_COMMAND_NAMES: tuple[str, ...] = tuple(_xyz("u_vf") + _xyz("u_vtau") + [f"u_tau{i}" for i in (1, 2, 3)])
#: The command vector of each controller variant, by name.
COMMAND_NAMES: dict[str, tuple[str, ...]] = {"underactuated": ACTUATOR_NAMES, "fully_actuated": FULLY_ACTUATED_COMMAND_NAMES}

_FA = {n: i for i, n in enumerate(FULLY_ACTUATED_COMMAND_NAMES)}
_FA_WRENCH = slice(_FA["u_vf_x"], _FA["u_vtau_z"] + 1)     # u_vf, u_vtau: onto w_1f, w_1tau
_FA_JOINTS = slice(_FA["u_tau1"], _FA["u_tau3"] + 1)
_N_ROTORS = sum(1 for n in ACTUATOR_NAMES if n.startswith("u_f"))
_N_JOINT_DIST = sum(1 for n in DISTURBANCE_NAMES if n.startswith("w_2tau"))


def command_slice(variant: str, prefix: str) -> slice:
    """Slice of a controller variant's command vector (COMMAND_NAMES) for a group:
    ``command_slice("underactuated", "u_f")`` -> slice(0, 4), ``("fully_actuated", "u_tau")`` -> slice(6, 9)."""
    return _group_slice(COMMAND_NAMES[variant], prefix, f"{variant} command")


def plant_inputs(variant: str, u, w):
    """Map a command onto the plant's contract inputs: (actuators (7, ACTUATOR_NAMES), disturbance
    channels (9, DISTURBANCE_NAMES)).

    The fully actuated variant's virtual force and torque share the input Jacobians of w_1f and
    w_1tau (paper Sec. 4.2), so they are applied through those channels; its rotors are off."""
    import numpy as np

    if variant == "fully_actuated":
        act = np.concatenate([np.zeros(_N_ROTORS), u[_FA_JOINTS]])
        dist = w + np.concatenate([u[_FA_WRENCH], np.zeros(_N_JOINT_DIST)])
        return act, dist
    return np.asarray(u, float), np.asarray(w, float)


def table() -> list[dict]:
    """The contract as a list of plain dicts (for docs, `mrs fmu describe --json`)."""
    return [
        {"name": v.name, "causality": v.causality, "variability": v.variability, "type": v.type,
         "unit": v.unit, "frame": v.frame, "index": v.index, "start": v.start,
         "description": v.description, "group": v.group}
        for v in ALL
    ]
