"""The one codec between the contract's named signals and MAVLink messages.

Everything that crosses the plant <-> controller link goes through here, and everything here goes
through the contract (``interfaces/contract.py``): the state ``x`` (38 entries, ``STATE_NAMES``),
the command ``u`` (7 entries, ``ACTUATOR_NAMES``). Messages are the generated pymavlink message
objects of the ``mrs_cosim`` dialect (``interfaces/mavlink_dialect.py``); packing them into frames
(sequence numbers, system ids, signing) is the link's job (``interfaces/link.py``).

Message map (ids and precisions in docs/mavlink.md):

===================== ======================================================================
PLANT_STATE_A (61000)  time_s, step, q = x[Q_SLICE], q_dot = x[QD_SLICE]    doubles, bit-exact
PLANT_STATE_B (61001)  time_s, step, xi = x[XI_SLICE]                        doubles, bit-exact
ACTUATOR_COMMAND       time_s, step (echoed), u (ACTUATOR_NAMES order, doubles), status, cycle
CONTROLLER_TELEMETRY   errors, theta_hat, s_W, h*g: float32, diagnostics only
HEARTBEAT, ATTITUDE_QUATERNION, LOCAL_POSITION_NED    standard, NED/FRD (see model_to_ned)
===================== ======================================================================

Frames: the model's world frame is x North, y West, z Up (NWU) and the body frame is x forward,
y left, z up (FLU); MAVLink wants world North-East-Down and body Forward-Right-Down. Both changes
are the same proper rotation ``T = diag(1, -1, -1)`` (180 degrees about x), so
``R_ned_frd = T @ R_model @ T``, ``p_ned = T @ p``, ``omega_frd = T @ omega`` and, for a
scalar-first quaternion, ``(w, x, y, z) -> (w, x, -y, -z)``. NWU is the one world frame for which
an identity model attitude is an identity NED/FRD attitude with z up; a yaw of +90 degrees about
z-up (nose from North to West) is then a NED yaw of -90 degrees, as a heading of West should be.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, NamedTuple, Optional, Sequence, Union

import numpy as np

from interfaces import contract
from interfaces.codec_core import (_UINT32_MAX, FAST_MESSAGE_NAMES, CodecError, MessageFormat,  # noqa: F401
                                  StatusFlag, _check_type, _f32, _f32_list, _step, _uint16, _vector,
                                  dialect, message_formats)

# --- the contract's partition of x ---------------------------------------------------------------
#: x = [q (N_Q), q_dot (N_Q), xi (N_XI)] (contract module docstring).
Q_SLICE = slice(0, contract.N_Q)
QD_SLICE = slice(contract.N_Q, 2 * contract.N_Q)
XI_SLICE = slice(2 * contract.N_Q, contract.N_X)
assert contract.STATE_NAMES[QD_SLICE][0] == "rho1_dot_x" and contract.STATE_NAMES[XI_SLICE][0] == "xi1_w"
assert XI_SLICE.stop == len(contract.STATE_NAMES)

#: Contract names of the array elements of the dialect's messages (used by ``mrs inspect``).
FIELD_ELEMENT_NAMES: dict[str, dict[str, tuple[str, ...]]] = {
    "PLANT_STATE_A": {"q": contract.STATE_NAMES[Q_SLICE], "q_dot": contract.STATE_NAMES[QD_SLICE]},
    "PLANT_STATE_B": {"xi": contract.STATE_NAMES[XI_SLICE]},
    "ACTUATOR_COMMAND": {"u": contract.ACTUATOR_NAMES},
    "CONTROLLER_TELEMETRY": {
        "position_error": ("e_track_rho1_x", "e_track_rho1_y", "e_track_rho1_z"),
        "joint_error": ("e_track_delta_1", "e_track_delta_2", "e_track_delta_3"),
        "attitude_error": ("e_track_att_x", "e_track_att_y", "e_track_att_z"),
        "theta_hat": ("theta_hat_1", "theta_hat_2", "theta_hat_3", "theta_hat_4"),
    },
}

_RHO1 = contract.state_slice("rho1")
_RHO1_DOT = contract.state_slice("rho1_dot")
_OMEGA1 = contract.state_slice("omega1")
_XI1 = contract.state_slice("xi1")

_N_U = len(contract.ACTUATOR_NAMES)

#: ``T = diag(1, -1, -1)``: NWU -> NED for world vectors and FLU -> FRD for body vectors.
T_MODEL_TO_NED = np.diag([1.0, -1.0, -1.0])
#: its action on a scalar-first quaternion, ``(w, x, y, z) -> (w, x, -y, -z)``, as a factor
_Q_MODEL_TO_NED = np.array([1.0, 1.0, -1.0, -1.0])


# --- plant state ----------------------------------------------------------------------------------
class PlantState(NamedTuple):
    """A complete plant state: ``x`` has shape (38,) in ``STATE_NAMES`` order; ``command_age``:
    step minus the step whose command the plant applied over the previous period (0: unknown)."""

    time_s: float
    step: int
    x: np.ndarray
    command_age: int = 0


def encode_state(time_s: float, step: int, x: np.ndarray, command_age: int = 0) -> list:
    """``[PLANT_STATE_A, PLANT_STATE_B]`` carrying ``x`` (shape (38,), ``STATE_NAMES`` order) bit-exactly,
    and PLANT_STATE_B.command_age (0: unknown; 1: the previous state's command was applied, no delay)."""
    xv = _vector("x", x, contract.N_X).tolist()
    s = _step(step)
    t = float(time_s)
    f = message_formats()
    return [
        f["PLANT_STATE_A"].new(t, s, xv[Q_SLICE], xv[QD_SLICE]),
        f["PLANT_STATE_B"].new(t, s, xv[XI_SLICE], _uint16("command_age", command_age)),
    ]


def decode_state(msg_a: Any, msg_b: Any) -> PlantState:
    """The state carried by a PLANT_STATE_A and a PLANT_STATE_B of the same step and time."""
    _check_type(msg_a, "PLANT_STATE_A")
    _check_type(msg_b, "PLANT_STATE_B")
    if msg_a.step != msg_b.step or not _same_double(msg_a.time_s, msg_b.time_s):
        raise CodecError(
            f"PLANT_STATE_A (step {msg_a.step}, t={msg_a.time_s!r}) and PLANT_STATE_B "
            f"(step {msg_b.step}, t={msg_b.time_s!r}) are not halves of one state"
        )
    x = np.array([*msg_a.q, *msg_a.q_dot, *msg_b.xi], dtype=np.float64)   # one allocation
    if x.shape != (contract.N_X,):   # a half of the wrong size: say which, as the slices would
        x = np.empty(contract.N_X)
        x[Q_SLICE] = msg_a.q
        x[QD_SLICE] = msg_a.q_dot
        x[XI_SLICE] = msg_b.xi
    return PlantState(msg_a.time_s, msg_a.step, x, int(getattr(msg_b, "command_age", 0) or 0))


def _same_double(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


@dataclass
class StateAssembler:
    """Reassembles PLANT_STATE_A + PLANT_STATE_B of one step, in either order.

    ``push(msg)`` returns a :class:`PlantState` exactly when the second half of a step arrives,
    else None (also for messages of other types, which it ignores). Halves are matched on
    ``(step, time_s)``. When a step completes, incomplete older steps are discarded (they can
    never be answered in lockstep); at most ``max_pending`` incomplete steps are kept.
    """

    max_pending: int = 8
    completed: int = 0
    discarded_incomplete: int = 0
    duplicates: int = 0
    _pending: dict = field(default_factory=dict, repr=False)

    def push(self, msg: Any) -> Optional[PlantState]:
        mtype = msg.get_type()
        if mtype == "PLANT_STATE_A":
            slot = 0
        elif mtype == "PLANT_STATE_B":
            slot = 1
        else:
            return None
        return self._push(slot, msg.step, msg.time_s, msg)

    def push_half(self, half: "StateHalf") -> Optional[PlantState]:
        """:meth:`push` of a half given by its values (the link's route of the state messages)."""
        return self._push(half.slot, half.step, half.time_s, half)

    def _push(self, slot: int, step: int, t: float, half: Any) -> Optional[PlantState]:
        key = (step, t if t == t else "nan")
        halves = self._pending.get(key)
        if halves is None:
            halves = [None, None]
            self._pending[key] = halves
            while len(self._pending) > self.max_pending:
                self._pending.pop(next(iter(self._pending)))
                self.discarded_incomplete += 1
        elif halves[slot] is not None:
            self.duplicates += 1
        halves[slot] = half
        if halves[0] is None or halves[1] is None:
            return None
        del self._pending[key]
        for k in [k for k in self._pending if k[0] < step]:
            del self._pending[k]
            self.discarded_incomplete += 1
        self.completed += 1
        a, b = halves
        if not isinstance(a, StateHalf) and not isinstance(b, StateHalf):
            return decode_state(a, b)
        a, b = StateHalf.of(a, 0), StateHalf.of(b, 1)
        x = np.empty(contract.N_X)
        x[Q_SLICE], x[QD_SLICE] = a.values[:contract.N_Q], a.values[contract.N_Q:]
        x[XI_SLICE] = b.values
        return PlantState(a.time_s, a.step, x, b.command_age)

    def reset(self) -> None:
        """Forget all pending halves (e.g. at a new run)."""
        self._pending.clear()


class StateHalf(NamedTuple):
    """One half of a plant state by its values: slot 0 (PLANT_STATE_A: ``values`` = q then q_dot,
    (2 N_Q,)) or 1 (PLANT_STATE_B: ``values`` = xi, (N_XI,), and its command_age)."""

    slot: int
    time_s: float
    step: int
    values: np.ndarray
    command_age: int = 0

    @classmethod
    def of(cls, half: Any, slot: int) -> "StateHalf":
        """``half`` itself, or the StateHalf of a PLANT_STATE_A / _B message."""
        if isinstance(half, StateHalf):
            return half
        if slot == 0:
            _check_type(half, "PLANT_STATE_A")
            return cls(0, half.time_s, half.step, np.array([*half.q, *half.q_dot], dtype=np.float64))
        _check_type(half, "PLANT_STATE_B")
        return cls(1, half.time_s, half.step, np.array(half.xi, dtype=np.float64),
                   int(getattr(half, "command_age", 0) or 0))


# --- actuator command -----------------------------------------------------------------------------
@dataclass(frozen=True)
class ActuatorCommand:
    """A decoded ACTUATOR_COMMAND; ``u`` has shape (7,) in ``ACTUATOR_NAMES`` order."""

    time_s: float
    step: int
    u: np.ndarray
    status: StatusFlag = StatusFlag(0)
    cycle_time_us: float = 0.0

    def as_dict(self) -> dict[str, float]:
        """``{actuator name: value}`` in ``ACTUATOR_NAMES`` order."""
        return dict(zip(contract.ACTUATOR_NAMES, self.u.tolist()))


def command_vector(u: Union[np.ndarray, Sequence[float], Mapping[str, float]]) -> np.ndarray:
    """``u`` as shape (7,) in ``ACTUATOR_NAMES`` order, from an array or a ``{name: value}`` mapping."""
    if type(u) is np.ndarray and u.shape == (_N_U,) and u.dtype == np.float64:
        return u     # the controller's own command (the ABC check of Mapping costs ~1 us)
    if isinstance(u, Mapping):
        names = set(u)
        expected = set(contract.ACTUATOR_NAMES)
        if names != expected:
            raise CodecError(
                f"u: expected exactly the actuator names {list(contract.ACTUATOR_NAMES)}; "
                f"missing {sorted(expected - names)}, unknown {sorted(names - expected)}"
            )
        return np.array([float(u[n]) for n in contract.ACTUATOR_NAMES])
    return _vector("u", u, _N_U)


def encode_command(
    time_s: float,
    step: int,
    u: Union[np.ndarray, Sequence[float], Mapping[str, float]],
    status: int = 0,
    cycle_time_us: float = 0.0,
):
    """ACTUATOR_COMMAND answering the state ``(time_s, step)``; ``u`` per :func:`command_vector`."""
    uv = command_vector(u).tolist()
    return message_formats()["ACTUATOR_COMMAND"].new(
        float(time_s), _step(step), uv, _uint16("status", status), _f32_list([cycle_time_us])[0], (0, 0, 0, 0, 0, 0)
    )


def decode_command(msg: Any) -> ActuatorCommand:
    """The :class:`ActuatorCommand` carried by an ACTUATOR_COMMAND message."""
    _check_type(msg, "ACTUATOR_COMMAND")
    return ActuatorCommand(msg.time_s, msg.step, np.array(msg.u, dtype=np.float64), StatusFlag(msg.status), msg.cycle_time_us)


# --- controller telemetry -------------------------------------------------------------------------
@dataclass(frozen=True)
class ControllerTelemetry:
    """Diagnostics of one controller cycle (carried as float32, see docs/mavlink.md).

    position_error (3,) m world, joint_error (3,) rad, attitude_error (3,) rad body,
    theta_hat (4,), s_w (the composite error norm s_W), hg_bound (h*g, the sampling bound).
    """

    time_s: float
    step: int
    position_error: np.ndarray
    joint_error: np.ndarray
    attitude_error: np.ndarray
    theta_hat: np.ndarray
    s_w: float
    hg_bound: float
    flags: StatusFlag = StatusFlag(0)


def encode_telemetry(t: ControllerTelemetry):
    """CONTROLLER_TELEMETRY for ``t`` (values rounded to float32; overflow becomes +-inf)."""
    return encode_telemetry_values(t.time_s, t.step, t.position_error, t.joint_error, t.attitude_error,
                                   t.theta_hat, t.s_w, t.hg_bound, t.flags)


def encode_telemetry_values(time_s: float, step: int, position_error: Any, joint_error: Any, attitude_error: Any,
                            theta_hat: Any, s_w: float, hg_bound: float, flags: int = 0):
    """:func:`encode_telemetry` from the fields of a :class:`ControllerTelemetry`, without building
    one (the controller service's per-step path)."""
    t, s = float(time_s), _step(step)
    v = _f32_list(_vector("position_error", position_error, 3).tolist()
                  + _vector("joint_error", joint_error, 3).tolist()
                  + _vector("attitude_error", attitude_error, 3).tolist()
                  + _vector("theta_hat", theta_hat, 4).tolist() + [float(s_w), float(hg_bound)])
    return message_formats()["CONTROLLER_TELEMETRY"].new(
        t, s, v[0:3], v[3:6], v[6:9], v[9:13], v[13], v[14], _uint16("flags", flags))


def decode_telemetry(msg: Any) -> ControllerTelemetry:
    """The :class:`ControllerTelemetry` carried by a CONTROLLER_TELEMETRY message."""
    _check_type(msg, "CONTROLLER_TELEMETRY")
    return ControllerTelemetry(
        msg.time_s,
        msg.step,
        np.array(msg.position_error, dtype=np.float64),
        np.array(msg.joint_error, dtype=np.float64),
        np.array(msg.attitude_error, dtype=np.float64),
        np.array(msg.theta_hat, dtype=np.float64),
        msg.s_w,
        msg.hg_bound,
        StatusFlag(msg.flags),
    )


# --- standard messages ----------------------------------------------------------------------------
def encode_heartbeat(mav_type: int, *, armed: bool = False, system_status: Optional[int] = None,
                     autopilot: Optional[int] = None, custom_mode: int = 0):
    """HEARTBEAT. ``mav_type``: e.g. ``MAV_TYPE_QUADROTOR`` (plant) or ``MAV_TYPE_ONBOARD_CONTROLLER``
    (controller); ``autopilot`` defaults to MAV_AUTOPILOT_GENERIC for a vehicle type and
    MAV_AUTOPILOT_INVALID for the onboard controller; ``system_status`` to MAV_STATE_ACTIVE."""
    mod = dialect()
    if autopilot is None:
        autopilot = mod.MAV_AUTOPILOT_INVALID if mav_type == mod.MAV_TYPE_ONBOARD_CONTROLLER else mod.MAV_AUTOPILOT_GENERIC
    base_mode = mod.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mod.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    status = mod.MAV_STATE_ACTIVE if system_status is None else system_status
    return message_formats()["HEARTBEAT"].new(mav_type, autopilot, base_mode, int(custom_mode), status, 3)


@dataclass(frozen=True)
class NedPose:
    """A pose in MAVLink's frames: world NED, body FRD.

    position_ned (3,) m, velocity_ned (3,) m/s, q_ned_frd (4,) scalar-first body(FRD) -> world(NED),
    omega_frd (3,) rad/s body rates (roll, pitch, yaw speed).
    """

    position_ned: np.ndarray
    velocity_ned: np.ndarray
    q_ned_frd: np.ndarray
    omega_frd: np.ndarray


def quat_model_to_ned(q_wb: Sequence[float]) -> np.ndarray:
    """Scalar-first quaternion body(FLU) -> world(NWU) to body(FRD) -> world(NED): ``(w, x, -y, -z)``.

    It is ``q_T * q * q_T^-1`` with ``q_T = (0, 1, 0, 0)``, the quaternion of ``T = diag(1, -1, -1)``;
    the map is its own inverse.
    """
    q = _vector("q", q_wb, 4)
    return q * _Q_MODEL_TO_NED


def model_to_ned(position_w: Sequence[float], velocity_w: Sequence[float], xi_wb: Sequence[float],
                 omega_b: Sequence[float]) -> NedPose:
    """Model (world NWU z-up, body FLU) to MAVLink (world NED, body FRD); see the module docstring.

    All four vectors are multiplied by ``T = diag(1, -1, -1)`` (the quaternion by its conjugation),
    so a point 2 m above ground (z = +2) has down = -2.
    """
    return NedPose(
        T_MODEL_TO_NED @ _vector("position_w", position_w, 3),
        T_MODEL_TO_NED @ _vector("velocity_w", velocity_w, 3),
        quat_model_to_ned(xi_wb),
        T_MODEL_TO_NED @ _vector("omega_b", omega_b, 3),
    )


def ned_to_model(pose: NedPose) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`model_to_ned` (the same map): ``(position_w, velocity_w, xi_wb, omega_b)``."""
    return (T_MODEL_TO_NED @ pose.position_ned, T_MODEL_TO_NED @ pose.velocity_ned,
            quat_model_to_ned(pose.q_ned_frd), T_MODEL_TO_NED @ pose.omega_frd)


def uav_pose_ned(x: np.ndarray) -> NedPose:
    """The UAV's pose (rho1, rho1_dot, xi1, omega1 of the state ``x``, shape (38,)) in NED/FRD."""
    xv = _vector("x", x, contract.N_X)
    return model_to_ned(xv[_RHO1], xv[_RHO1_DOT], xv[_XI1], xv[_OMEGA1])


def _time_boot_ms(time_s: float) -> int:
    return int(max(0.0, float(time_s)) * 1000.0) & _UINT32_MAX


def _pose_fields(time_s: float, x: np.ndarray) -> tuple[int, list]:
    """time_boot_ms and the 13 float32-rounded pose values: q (NED/FRD), omega (FRD), position and
    velocity (NED)."""
    # uav_pose_ned(x) with the same numpy operations (so the same bits), without re-validating
    # each slice or building a NedPose; then one float32 rounding of q, omega, position, velocity
    xv = _vector("x", x, contract.N_X)
    T = T_MODEL_TO_NED
    v = _f32_list(np.concatenate((xv[_XI1] * _Q_MODEL_TO_NED, T @ xv[_OMEGA1], T @ xv[_RHO1],
                                  T @ xv[_RHO1_DOT])).tolist())
    return _time_boot_ms(time_s), v


def encode_pose(time_s: float, x: np.ndarray) -> list:
    """``[ATTITUDE_QUATERNION, LOCAL_POSITION_NED]`` of the UAV for ground stations (float32).

    ``time_boot_ms`` is the simulation time in ms. ``repr_offset_q`` is sent as zeros (not used).
    """
    ms, v = _pose_fields(time_s, x)
    f = message_formats()
    return [
        f["ATTITUDE_QUATERNION"].new(ms, v[0], v[1], v[2], v[3], v[4], v[5], v[6], [0.0] * 4),
        f["LOCAL_POSITION_NED"].new(ms, v[7], v[8], v[9], v[10], v[11], v[12]),
    ]


def decode_pose(attitude: Any, position: Any) -> NedPose:
    """The :class:`NedPose` carried by an ATTITUDE_QUATERNION and a LOCAL_POSITION_NED message."""
    _check_type(attitude, "ATTITUDE_QUATERNION")
    _check_type(position, "LOCAL_POSITION_NED")
    return NedPose(
        np.array([position.x, position.y, position.z]),
        np.array([position.vx, position.vy, position.vz]),
        np.array([attitude.q1, attitude.q2, attitude.q3, attitude.q4]),
        np.array([attitude.rollspeed, attitude.pitchspeed, attitude.yawspeed]),
    )


# --- generic --------------------------------------------------------------------------------------
def payload_size(message_class: Any) -> int:
    """Wire payload size in bytes of a generated message class (before zero truncation)."""
    return message_class.unpacker.size


def dialect_message_classes() -> dict[str, Any]:
    """``{message name: generated class}`` of the four mrs-cosim messages."""
    mod = dialect()
    return {c.msgname: c for c in (mod.MAVLink_plant_state_a_message, mod.MAVLink_plant_state_b_message,
                                   mod.MAVLink_actuator_command_message, mod.MAVLink_controller_telemetry_message)}


def element_names(msg_type: str, field_name: str, length: int) -> tuple[str, ...]:
    """Column names for the elements of an array field: contract names where known, else ``field_i``."""
    names = FIELD_ELEMENT_NAMES.get(msg_type, {}).get(field_name)
    if names is not None and len(names) == length:
        return tuple(names)
    return tuple(f"{field_name}_{i}" for i in range(length))


__all__ = [
    "ActuatorCommand", "CodecError", "ControllerTelemetry", "FAST_MESSAGE_NAMES", "FIELD_ELEMENT_NAMES",
    "MessageFormat", "NedPose", "PlantState", "message_formats",
    "QD_SLICE", "Q_SLICE", "StateAssembler", "StatusFlag", "T_MODEL_TO_NED", "XI_SLICE", "command_vector",
    "decode_command", "decode_pose", "decode_state", "decode_telemetry", "dialect", "dialect_message_classes",
    "element_names", "encode_command", "encode_heartbeat", "encode_pose", "encode_state", "encode_telemetry",
    "encode_telemetry_values",
    "model_to_ned", "ned_to_model", "payload_size", "quat_model_to_ned", "uav_pose_ned",
]
