"""The RD2 controller as a MAVLink 2 service: one UDP socket, one pure control law.

``ControllerService`` wraps :class:`controller_service.aerial.AerialManipulatorLaw` (pure, no
sockets, no clocks) in the protocol of docs/hil.md:

* **States in, commands out.** PLANT_STATE_A + PLANT_STATE_B of one step (either order,
  ``codec.StateAssembler``) are answered with one datagram holding ACTUATOR_COMMAND (echoing the
  state's ``time_s`` and ``step``) and CONTROLLER_TELEMETRY, sent back to the address the state
  came from. Event-driven by default (answer at once: lockstep and realtime orchestrators);
  ``paced=True`` runs the service's own schedule at ``rate_hz`` instead and answers the newest
  complete state at each tick (sleep to ~1 ms before the tick, then spin).
* **Idempotent.** A repeated state of the step already answered (a duplicated datagram, a
  retransmission) gets the cached reply again; the law is never stepped twice for one step. A
  state older than the last answered step is dropped (``stale_states``), except step 0, which
  starts a new run (the controller state is reset, STATUSTEXT says so).
* **Robust.** Non-finite states and law exceptions are answered with the failsafe command (the
  last command, else hover with zero joint torques from the nominal mass plus ``theta_hat[0]``)
  and the FAILSAFE (+ NONFINITE_INPUT) status bits. Garbage is dropped and counted by
  :class:`interfaces.link.MavlinkLink`; frames from systems outside ``accept_systems`` too.
* **Standard messages.** HEARTBEAT at ``heartbeat_hz`` (wall clock) to every peer heard from in
  the last 10 s (``MAV_TYPE_ONBOARD_CONTROLLER``, armed bit, ``custom_mode`` = variant index);
  the PARAM protocol over :data:`PARAMS` (a set rebuilds the law; the next command uses it);
  COMMAND_LONG -> COMMAND_ACK for arm/disarm (``MAV_CMD_COMPONENT_ARM_DISARM``), reset
  (``MAV_CMD_USER_1``), status report (``MAV_CMD_USER_2``: STATUSTEXT + one NAMED_VALUE_INT per
  counter) and variant switch (``MAV_CMD_DO_SET_MODE``, ``param2`` = 0 underactuated,
  1 fully actuated); TIMESYNC requests are answered.

The mapping from a scenario's ``controller`` section onto :class:`ControllerParams` is
:func:`params_from_scenario` (the one place that knows the two sets of names).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, Callable, Optional, Union

import numpy as np

from dynamics.modules import PlantParams
from interfaces import codec, contract, mavlink_dialect
from interfaces.link import LinkOptions, MavlinkLink

from . import aerial
from interfaces.controller_params import (ControllerParams, params_from_scenario, params_to_jsonable,  # noqa: F401
                                          write_params_file)
from .laws import RD2_FAMILY, LawError, bound_step, load_law_class, make_law
from .laws.mavlink_params import law_param_table

from interfaces.protocol import (CMD_ARM_DISARM, CMD_RESET, CMD_SET_MODE, CMD_STATUS,  # noqa: F401 (the service's API)
                                 CONTROLLER_COMPONENT_ID, CONTROLLER_SYSTEM_ID, GCS_SYSTEM_ID, PLANT_SYSTEM_ID, VARIANTS)

#: Systems whose frames the service accepts by default: the plant and a ground station.
DEFAULT_ACCEPT_SYSTEMS = frozenset({PLANT_SYSTEM_ID, GCS_SYSTEM_ID})
_PEER_TTL_S = 10.0
# the commands' layout by name (interfaces.contract.COMMAND_NAMES)
_U_F = contract.command_slice("underactuated", "u_f")
_N_ROTORS = _U_F.stop - _U_F.start
_FA_WRENCH = slice(contract.command_slice("fully_actuated", "u_vf").start, contract.command_slice("fully_actuated", "u_vtau").stop)
_FA_TAU = contract.command_slice("fully_actuated", "u_tau")
_FA_VF_Z = contract.COMMAND_NAMES["fully_actuated"].index("u_vf_z")
_STATUSTEXT_LEN = 50


class ServiceError(ValueError):
    """The service cannot start with these options (bad params file, address, variant); says why."""



def load_params_file(path: Union[str, Path]) -> tuple[ControllerParams, PlantParams]:
    """ControllerParams and PlantParams from a scenario YAML or a JSON file.

    JSON: ``{"controller": {ControllerParams names}, "plant": {PlantParams names}}`` (as
    :func:`write_params_file` writes) or a flat mapping of ControllerParams names. YAML: a scenario
    file (its ``controller`` section via :func:`params_from_scenario`, its ``plant.parameters``).
    """
    path = Path(path)
    if path.suffix.lower() in (".yaml", ".yml"):
        from scenarios.schema import load_scenario

        scn = load_scenario(path)
        return params_from_scenario(scn.controller), PlantParams.from_dict(scn.plant.parameter_values())
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ServiceError(f"params file {path}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise ServiceError(f"params file {path}: not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ServiceError(f"params file {path}: expected a JSON object")
    if "controller" in data or "plant" in data:
        ctrl, plant = data.get("controller") or {}, data.get("plant") or {}
    else:
        ctrl, plant = data, {}
    try:
        return ControllerParams.from_dict(ctrl), PlantParams.from_dict(plant)
    except (TypeError, ValueError) as exc:
        raise ServiceError(f"params file {path}: {exc}") from None


# ------------------------------------------------------------------------------------------------
# parameter table (PARAM protocol)
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParamSpec:
    """One MAVLink parameter: ``id`` (<= 16 chars) -> ControllerParams ``field`` [``index``].

    ``kind``: "real" (MAV_PARAM_TYPE_REAL32), "enum" or "bool" (MAV_PARAM_TYPE_INT32 with the
    value *cast* to float, ArduPilot style: a ground station shows 2.0, never a bit pattern),
    ``choices`` the enum's strings. ``read_only``: a PARAM_SET is refused (rate_hz: the period is the plant's).
    For ``s_W``, 0 means "computed at design time" (None).
    """

    id: str
    field: str
    index: Optional[tuple] = None
    kind: str = "real"
    choices: tuple = ()
    read_only: bool = False

    def get(self, p: ControllerParams) -> float:
        v = getattr(p, self.field)
        for i in self.index or ():
            v = v[i]
        if self.kind == "enum":
            return float(self.choices.index(v))
        if self.kind == "bool":
            return 1.0 if v else 0.0
        return 0.0 if v is None else float(v)

    def with_value(self, p: ControllerParams, value: float) -> ControllerParams:
        if self.kind == "enum":
            i = int(round(value))
            if i != value or not 0 <= i < len(self.choices):
                raise ValueError(f"{self.id}: expected one of 0..{len(self.choices) - 1} "
                                 f"({', '.join(f'{j}={c}' for j, c in enumerate(self.choices))}), got {value!r}")
            new: Any = self.choices[i]
        elif self.kind == "bool":
            if value not in (0.0, 1.0):
                raise ValueError(f"{self.id}: expected 0 or 1, got {value!r}")
            new = value == 1.0
        else:
            if not math.isfinite(value):
                raise ValueError(f"{self.id}: {value!r} is not finite")
            new = None if (self.field == "s_W" and value == 0.0) else float(value)
        if not self.index:
            return replace(p, **{self.field: new})
        cur = getattr(p, self.field)

        def put(t, idx):
            t = list(t)
            t[idx[0]] = new if len(idx) == 1 else put(t[idx[0]], idx[1:])
            return tuple(t)
        return replace(p, **{self.field: put(cur, self.index)})


def _param_table() -> tuple[ParamSpec, ...]:
    out: list[ParamSpec] = []
    out.append(ParamSpec("VARIANT", "variant", kind="enum", choices=VARIANTS))
    out.append(ParamSpec("LAW", "law", kind="enum", choices=("rd2", "adaptive_pid", "pd")))
    out.append(ParamSpec("ADAPTATION", "adaptation", kind="enum", choices=("projection", "literal", "off", "composite")))
    out.append(ParamSpec("ATT_REF_DERIV", "attitude_reference_derivative", kind="enum",
                         choices=("analytic", "filtered", "raw")))
    out.append(ParamSpec("RATE_HZ", "rate_hz", read_only=True))
    for pid, name in (("C_W", "c_w"), ("C1", "c1"), ("C_R1_SCALE", "C_R1_scale"), ("C_R2_SCALE", "C_R2_scale"),
                      ("C_R_SCALE", "C_R_scale"), ("FILTER_TAU_S", "filter_tau_s"), ("MAX_TILT_RAD", "max_tilt_rad"),
                      ("MIN_LIFT_FRAC", "min_lift_fraction"), ("SAMPLING_BOUND", "sampling_bound"),
                      ("C_W_DESIGN", "c_w_design"), ("S_W", "s_W")):
        out.append(ParamSpec(pid, name))
    for i, pid in enumerate(("K_I", "K_P", "K_1", "K_2", "K_3")):
        out.append(ParamSpec(pid, "k", (i,)))
    defaults = ControllerParams()
    for prefix, name in (("K1_DIAG", "K1_diag"), ("K2_DIAG", "K2_diag"), ("K_FA_DIAG", "K_fa_diag"),
                         ("GAMMA", "Gamma_diag"), ("THETA_HAT0", "theta_hat0"), ("REF_A", "a_A"), ("REF_OMEGA", "omega_c")):
        for i in range(len(getattr(defaults, name))):
            out.append(ParamSpec(f"{prefix}_{i}", name, (i,)))
    for i in range(len(defaults.theta_bounds)):
        out.append(ParamSpec(f"THETA_LO_{i}", "theta_bounds", (i, 0)))
        out.append(ParamSpec(f"THETA_HI_{i}", "theta_bounds", (i, 1)))
    # options added to ControllerParams later: exposed under their upper-cased names
    covered = {s.field for s in out}
    for f in fields(ControllerParams):
        if f.name in covered:
            continue
        v = getattr(defaults, f.name)
        pid = f.name.upper()[:16]
        if isinstance(v, bool):
            out.append(ParamSpec(pid, f.name, kind="bool"))
        elif isinstance(v, (int, float)):
            out.append(ParamSpec(pid, f.name))
        elif isinstance(v, tuple) and all(isinstance(e, (int, float)) and not isinstance(e, bool) for e in v):
            out.extend(ParamSpec(f"{pid[:13]}_{i}", f.name, (i,)) for i in range(len(v)))
    ids = [s.id for s in out]
    assert len(set(ids)) == len(ids) and all(len(i) <= 16 for i in ids)
    return tuple(out)


#: Every parameter, in PARAM_VALUE index order.
PARAMS: tuple[ParamSpec, ...] = _param_table()
PARAM_BY_ID: dict[str, ParamSpec] = {s.id: s for s in PARAMS}


def float32_decimal(value: float) -> float:
    """The double closest to the shortest decimal that rounds to the same float32 as ``value``.

    PARAM_SET carries float32: a ground station setting 0.2 sends 0.2000000029802322; reading
    it back as 0.2 keeps the law's numbers what the operator typed.
    """
    f = np.float32(value)
    if not np.isfinite(f):
        return float(f)
    return float(np.format_float_positional(f, unique=True, trim="-"))


def status_bits(flags: int, u: np.ndarray, plant: PlantParams) -> codec.StatusFlag:
    """The MRS_COSIM_STATUS_FLAG bits of one law step (``Telemetry.flags`` and the command ``u``).

    Rotor k is flagged when the law desaturated the thrusts (FLAG_SATURATED) and u_fk sits on a
    thrust limit; FLAG_PROJECTED -> ESTIMATOR_PROJECTION; FLAG_BOUND_EXCEEDED ->
    SAMPLING_BOUND_EXCEEDED. (FLAG_FROZEN and FLAG_TILT_LIMITED have no bit in the dialect.)
    """
    SF = codec.StatusFlag
    s = 0   # plain int bits (IntFlag arithmetic costs ~1 us an operation), one StatusFlag at the end
    if flags & aerial.FLAG_SATURATED and len(u) == 7:
        lo, hi = plant.thrust_min, plant.thrust_max
        for i, f in enumerate(u[_U_F]):
            if f <= lo or f >= hi:
                s |= 1 << i                       # ROTOR1_SATURATED .. ROTOR4_SATURATED
    if flags & aerial.FLAG_PROJECTED:
        s |= _ESTIMATOR_PROJECTION
    if flags & aerial.FLAG_BOUND_EXCEEDED:
        s |= _SAMPLING_BOUND_EXCEEDED
    return SF(s)


_ESTIMATOR_PROJECTION = int(codec.StatusFlag.ESTIMATOR_PROJECTION)
_SAMPLING_BOUND_EXCEEDED = int(codec.StatusFlag.SAMPLING_BOUND_EXCEEDED)
_FAILSAFE = int(codec.StatusFlag.FAILSAFE)
_NONFINITE_INPUT = int(codec.StatusFlag.NONFINITE_INPUT)
_ARMED = int(codec.StatusFlag.ARMED)
assert [int(codec.StatusFlag(1 << i)) for i in range(4)] == [int(codec.StatusFlag.ROTOR1_SATURATED) << i for i in range(4)]


# ------------------------------------------------------------------------------------------------
# link adapter: remember where each message came from
# ------------------------------------------------------------------------------------------------
class AddressedLink(MavlinkLink):
    """A :class:`MavlinkLink` whose accepted messages carry their sender's address (``msg._mrs_addr``)
    and which can send to a given address (:meth:`send_to`).

    The service answers several peers (the plant, ground stations) on one socket; the plain link
    follows the latest sender, so a ground station's request could redirect the plant's commands.
    (Candidate for interfaces/link.py: a ``source`` on received messages and ``send_many(to=)``.)
    """

    def _handle_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        n = len(self._queue)
        super()._handle_datagram(data, addr)
        for i in range(n, len(self._queue)):
            self._queue[i]._mrs_addr = addr

    def send_to(self, msgs, address: tuple[str, int], coalesce: bool = True) -> bool:
        self._peer = address
        return self.send_many(list(msgs), coalesce=coalesce)


# ------------------------------------------------------------------------------------------------
# the service
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ServiceOptions:
    """How the service listens and behaves.

    listen: (host, port), port 0 picks a free one. allow_remote: permit a non-loopback address.
    signing_key_file: MAVLink 2 signing (unsigned, wrongly signed, replayed frames rejected and
    counted; a key file readable by group/others is refused). paced: own schedule at rate_hz
    instead of answering each state at once. armed: start armed (else an ARM command is needed;
    disarmed, the service answers with thrust_min and zero torques and does not step the law).
    accept_systems: source system ids accepted. spin_s: busy-poll before sleeping in select.
    tlog: write every frame sent and accepted to this .tlog file.
    """

    listen: tuple[str, int] = ("127.0.0.1", 0)
    allow_remote: bool = False
    signing_key_file: Optional[str] = None
    paced: bool = False
    armed: bool = False
    system_id: int = CONTROLLER_SYSTEM_ID
    component_id: int = CONTROLLER_COMPONENT_ID
    accept_systems: Optional[frozenset] = DEFAULT_ACCEPT_SYSTEMS
    heartbeat_hz: float = 1.0
    spin_s: float = 0.001
    tlog: Optional[str] = None


@dataclass
class ServiceCounters:
    """What the service did (the link's own counters are reported beside these)."""

    states: int = 0              # complete states received (both halves)
    commands: int = 0            # ACTUATOR_COMMAND sent (including repeats)
    law_steps: int = 0
    repeated_states: int = 0     # a state of the step already answered: cached reply sent again
    stale_states: int = 0        # older than the last answered step: dropped
    skipped_states: int = 0      # paced: superseded by a newer state before the tick
    new_runs: int = 0            # step 0 after a later step: state reset
    nonfinite_states: int = 0
    law_errors: int = 0
    failsafe_commands: int = 0
    disarmed_commands: int = 0
    params_sent: int = 0
    params_set: int = 0
    params_rejected: int = 0
    command_long: int = 0
    command_unsupported: int = 0
    not_for_us: int = 0          # PARAM / COMMAND_LONG addressed to another system/component
    heartbeats: int = 0
    timesync: int = 0
    ticks: int = 0               # paced: schedule ticks
    late_ticks: int = 0          # paced: a tick started > 1 ms late


_STATUS_NAMES = {  # NAMED_VALUE_INT names (<= 10 chars)
    "states": "states", "commands": "commands", "repeated_states": "rep_states", "stale_states": "stale",
    "nonfinite_states": "nonfinite", "law_errors": "law_err", "params_set": "par_set",
    "params_rejected": "par_rej", "command_long": "cmd_long", "datagrams_received": "rx_dgram",
    "datagrams_dropped": "rx_drop", "frames_received": "rx_frames", "bad_crc": "bad_crc",
    "bad_prefix": "bad_prefix", "truncated": "truncated", "bad_other": "bad_other", "unknown": "unknown",
    "wrong_system": "wrong_sys", "unsigned": "unsigned", "bad_signature": "bad_sig", "replayed": "replayed",
    "parse_errors": "parse_err", "parse_exceptions": "parse_exc",
}


class ControllerService:
    """The controller service on one UDP socket; see the module docstring.

    >>> svc = ControllerService(ControllerParams(), PlantParams(), ServiceOptions())  # doctest: +SKIP
    >>> print(svc.address); svc.serve(should_stop=lambda: False)                       # doctest: +SKIP
    """

    def __init__(self, params: ControllerParams, plant: Optional[PlantParams] = None,
                 options: Optional[ServiceOptions] = None,
                 log: Optional[Callable[[str], None]] = None) -> None:
        self.options = opts = options or ServiceOptions()
        self.plant = plant or PlantParams()
        self.counters = ServiceCounters()
        self._log = log or (lambda s: None)
        self._mod = mavlink_dialect.load()
        self._wrench_field = "wrench" in self._mod.MAVLink_actuator_command_message.fieldnames
        self.params = params
        self.law = self._make_law(params)      # raises ServiceError
        self._set_param_table(params)
        self._step = bound_step(self.law)      # law.step with its scratch (an RD2 law's workspace) bound
        self.state = self.law.initial_state()
        self.armed = bool(opts.armed)
        self._assembler = codec.StateAssembler()
        self._last_key: Optional[tuple[int, float]] = None
        self._last_reply: list = []
        self._last_u: Optional[np.ndarray] = None
        self._pending: Optional[tuple[codec.PlantState, tuple]] = None  # paced: newest complete state
        self._tel_pending = None
        self._peers: dict[tuple[str, int], float] = {}
        self._tlog = None
        lo = LinkOptions(bind=tuple(opts.listen), system_id=opts.system_id, component_id=opts.component_id,
                         accept_systems=opts.accept_systems, signing_key_file=opts.signing_key_file,
                         signing_link_id=1, allow_non_loopback=opts.allow_remote, spin_s=opts.spin_s)
        self.link = AddressedLink(lo)   # raises LinkError / SigningKeyError
        if opts.tlog:
            from interfaces.tlog import TlogWriter

            self._tlog = TlogWriter(opts.tlog)
            self.link.add_hook(self._tlog.link_hook(0))

    # ------------------------------------------------------------------ law
    def _make_law(self, params: ControllerParams):
        if params.variant == "fully_actuated" and not self._wrench_field:
            raise ServiceError(
                "variant fully_actuated: its command has 9 entries [u_vf, u_vtau, u_tau] and the dialect's "
                "ACTUATOR_COMMAND carries 7 (u); the virtual wrench needs an ACTUATOR_COMMAND.wrench[6] "
                "extension (see docs/hil.md); use `mrs run --in-process` for this variant")
        try:
            return make_law(params, self.plant)
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise ServiceError(f"controller parameters rejected: {exc}") from None

    def _set_param_table(self, params: ControllerParams) -> None:
        """The PARAM protocol's table: the RD2 table for the RD2 family, else RATE_HZ and the law's
        declared ParamSpecs (laws.mavlink_params adapter; docs/laws.md)."""
        if params.law in RD2_FAMILY:
            self.param_table = PARAMS
        else:
            try:
                self.param_table = (PARAM_BY_ID["RATE_HZ"],) + law_param_table(load_law_class(params.law))
            except (LawError, ValueError) as exc:
                raise ServiceError(f"controller parameters rejected: {exc}") from None
        self.param_by_id = {spec.id: spec for spec in self.param_table}

    def set_params(self, params: ControllerParams) -> None:
        """Rebuild the law with ``params`` (raises ServiceError, leaving the old law in place).

        The controller state is kept (integrators, theta_hat) unless the variant changes."""
        law = self._make_law(params)
        variant_changed = params.variant != self.params.variant
        if params.law != self.params.law:
            self._set_param_table(params)
        self.law, self.params, self._step = law, params, bound_step(law)
        if variant_changed:
            self.reset()

    def reset(self) -> None:
        """Integrators, theta_hat (to theta_hat0) and the step bookkeeping back to the start."""
        self.state = self.law.initial_state()
        self._assembler.reset()
        self._last_key = None
        self._last_reply = []
        self._last_u = None
        self._pending = None

    # ------------------------------------------------------------------ properties
    @property
    def address(self) -> tuple[str, int]:
        return self.link.address

    @property
    def url(self) -> str:
        h, p = self.address
        return f"udp:{h}:{p}"

    def status(self) -> dict:
        """Service and link counters, flat (for the exit line and the status report)."""
        d = asdict(self.counters)
        d.update({f"link_{k}": v for k, v in self.link.counters.as_dict().items()})
        d["armed"] = self.armed
        d["variant"] = self.params.variant
        return d

    # ------------------------------------------------------------------ main loop
    def serve(self, should_stop: Callable[[], bool] = lambda: False, duration_s: Optional[float] = None) -> None:
        """Run until ``should_stop()`` is true (checked at least every 0.1 s) or ``duration_s`` passed."""
        h = 1.0 / self.params.rate_hz
        start = time.monotonic()
        end = start + duration_s if duration_s is not None else math.inf
        hb_period = 1.0 / self.options.heartbeat_hz if self.options.heartbeat_hz > 0 else math.inf
        next_hb = start
        next_tick = start + h
        paced = self.options.paced
        link = self.link
        while True:
            now = time.monotonic()
            if now >= end or should_stop():
                return
            if now >= next_hb:
                self._heartbeat(now)
                next_hb = now + hb_period
            if paced:
                if now >= next_tick:
                    self.counters.ticks += 1
                    if now - next_tick > 1e-3:
                        self.counters.late_ticks += 1
                    self._tick()
                    h = 1.0 / self.params.rate_hz
                    next_tick += h
                    if next_tick < now:            # fell behind by more than a period: resynchronise
                        next_tick = now + h
                    continue
                remaining = next_tick - now
                if remaining > 1e-3:                # sleep in select until ~1 ms before the tick
                    msg = link.recv(min(remaining - 1e-3, 0.1))
                else:                               # then poll without sleeping
                    msg = link.recv(0.0)
            else:
                msg = link.recv(min(0.1, max(0.0, next_hb - now), max(0.0, end - now)))
            while msg is not None:
                self.handle(msg)
                msg = link.recv(0.0)

    def close(self) -> None:
        self.link.close()
        if self._tlog is not None:
            self._tlog.close()

    # ------------------------------------------------------------------ dispatch
    def handle(self, msg: Any) -> None:
        """Process one accepted message."""
        addr = getattr(msg, "_mrs_addr", None) or self.link.peer
        if addr is not None:
            new_peer = addr not in self._peers
            self._peers[addr] = time.monotonic()
            if new_peer:   # a new peer hears from us at once, then at heartbeat_hz
                self._heartbeat(time.monotonic(), only=addr)
        t = msg.get_type()
        if t in ("PLANT_STATE_A", "PLANT_STATE_B"):
            st = self._assembler.push(msg)
            if st is None:
                return
            self.counters.states += 1
            if self.options.paced:
                if self._pending is not None and self._pending[0].step != st.step:
                    self.counters.skipped_states += 1
                self._pending = (st, addr)
            else:
                self._on_state(st, addr)
        elif t == "PARAM_REQUEST_LIST":
            if self._for_us(msg):
                for i in range(len(self.param_table)):
                    self._send_param(i, addr)
        elif t == "PARAM_REQUEST_READ":
            if self._for_us(msg):
                self._on_param_read(msg, addr)
        elif t == "PARAM_SET":
            if self._for_us(msg):
                self._on_param_set(msg, addr)
        elif t == "COMMAND_LONG":
            if self._for_us(msg):
                self._on_command(msg, addr)
        elif t == "TIMESYNC":
            if msg.tc1 == 0:
                self.counters.timesync += 1
                self.link.send_to([self._mod.MAVLink_timesync_message(time.time_ns(), msg.ts1)], addr)
        # everything else (HEARTBEAT, poses, STATUSTEXT, ...) is accepted and ignored

    def _for_us(self, msg: Any) -> bool:
        ok = msg.target_system in (0, self.options.system_id) and msg.target_component in (0, self.options.component_id)
        if not ok:
            self.counters.not_for_us += 1
        return ok

    # ------------------------------------------------------------------ states -> commands
    def _tick(self) -> None:
        if self._pending is None:
            return
        st, addr = self._pending
        self._pending = None
        self._on_state(st, addr)

    def _on_state(self, st: codec.PlantState, addr) -> None:
        key = (st.step, st.time_s)
        c = self.counters
        if self._last_key is not None:
            if key == self._last_key:
                c.repeated_states += 1
                c.commands += 1
                for m in self._last_reply:
                    self.link.send_to([m], addr)
                return
            if st.step <= self._last_key[0]:
                if st.step != 0:
                    c.stale_states += 1
                    return
                c.new_runs += 1
                self.reset()
                self.statustext("new run (state of step 0): controller state reset", severity=6)
        reply = self._answer(st)
        self._last_key = key
        self._last_reply = reply
        c.commands += 1
        self.link.send_to(reply, addr)
        if self._tel_pending is not None:
            # telemetry encoded after the command left, in a datagram of its own: off the critical path
            tel_msg = self._telemetry(*self._tel_pending)
            self._tel_pending = None
            self._last_reply = reply + [tel_msg]
            self.link.send_to([tel_msg], addr)

    def _answer(self, st: codec.PlantState) -> list:
        """[ACTUATOR_COMMAND] for one state; the CONTROLLER_TELEMETRY is left in ``_tel_pending``
        and encoded after the command has been sent."""
        t0 = time.perf_counter()
        x = st.x
        tel = None
        status = 0   # StatusFlag bits as a plain int
        if not self.armed:
            self.counters.disarmed_commands += 1
            u = self._idle_command()
        elif not math.isfinite(sum(x.tolist())) and not np.isfinite(x).all():
            # (a float sum is finite only if every term is: a cheap screen before the exact check)
            self.counters.nonfinite_states += 1
            self.counters.failsafe_commands += 1
            u = self._failsafe_command()
            status |= _FAILSAFE | _NONFINITE_INPUT
        else:
            try:
                u, new_state, tel = self._step(st.time_s, x, self.state)
            except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
                self.counters.law_errors += 1
                self.counters.failsafe_commands += 1
                if self.counters.law_errors <= 3:
                    self.statustext(f"law failed at step {st.step}: {exc}", severity=3)
                u = self._failsafe_command()
                status |= _FAILSAFE
            else:
                self.counters.law_steps += 1
                self.state = new_state
                u = np.asarray(u, dtype=np.float64)
                status |= int(self._status_bits(tel.flags, u))
                self._last_u = u.copy()
        if self.armed:
            status |= _ARMED
        cycle_us = (time.perf_counter() - t0) * 1e6
        cmd = self._encode_command(st, u, status, cycle_us)
        self._tel_pending = (st, tel, status)
        return [cmd]

    def _telemetry(self, st: codec.PlantState, tel, status: int) -> Any:
        if tel is None:
            th = getattr(self.state, "theta_hat", [math.nan] * 4)
            nan3 = [math.nan] * 3
            return codec.encode_telemetry_values(st.time_s, st.step, nan3, nan3, nan3, np.asarray(th, float),
                                                 getattr(self.law, "s_W", math.nan), math.nan, status)
        return codec.encode_telemetry_values(st.time_s, st.step, tel.position_error, tel.joint_error,
                                             tel.attitude_error, tel.theta_hat, tel.s_W, tel.hg, status)

    def _encode_command(self, st: codec.PlantState, u: np.ndarray, status: int, cycle_us: float):
        if len(u) == 7:
            msg = codec.encode_command(st.time_s, st.step, u, status=status, cycle_time_us=cycle_us)
            if self._wrench_field:
                msg.wrench = [0.0] * 6
            return msg
        # fully actuated: u = [u_vf (3), u_vtau (3), u_tau (3)]; rotors off (plant_inputs)
        msg = codec.encode_command(st.time_s, st.step, np.concatenate([np.zeros(_N_ROTORS), u[_FA_TAU]]),
                                   status=status, cycle_time_us=cycle_us)
        msg.wrench = [float(v) for v in u[_FA_WRENCH]]
        return msg

    def _status_bits(self, flags: int, u: np.ndarray) -> codec.StatusFlag:
        return status_bits(flags, u, self.plant)

    def _n_u(self) -> int:
        return 9 if self.params.variant == "fully_actuated" else 7

    def _idle_command(self) -> np.ndarray:
        u = np.zeros(self._n_u())
        if self._n_u() == 7:
            u[_U_F] = self.plant.thrust_min
        return u

    def _failsafe_command(self) -> np.ndarray:
        """Hold the last command; before any, hover (nominal mass + theta_hat[0]) with zero torques."""
        if self._last_u is not None and len(self._last_u) == self._n_u():
            return self._last_u.copy()
        th = getattr(self.state, "theta_hat", None)
        m = getattr(self.law, "m_nominal", aerial_nominal_mass(self.plant)) + (float(th[0]) if th is not None else 0.0)
        weight = m * self.plant.gravity
        u = np.zeros(self._n_u())
        if self._n_u() == 7:
            u[_U_F] = weight / _N_ROTORS
        else:
            u[_FA_VF_Z] = weight
        return u

    # ------------------------------------------------------------------ heartbeat, statustext
    def _live_peers(self, now: float) -> list:
        for a in [a for a, t in self._peers.items() if now - t > _PEER_TTL_S]:
            del self._peers[a]
        return list(self._peers)

    def _heartbeat(self, now: float, only: Optional[tuple] = None) -> None:
        mod = self._mod
        status = mod.MAV_STATE_ACTIVE if self.armed else mod.MAV_STATE_STANDBY
        hb = codec.encode_heartbeat(mod.MAV_TYPE_ONBOARD_CONTROLLER, armed=self.armed, system_status=status,
                                    custom_mode=VARIANTS.index(self.params.variant))
        for addr in ([only] if only else self._live_peers(now)):
            self.link.send_to([hb], addr)
            self.counters.heartbeats += 1

    def statustext(self, text: str, severity: int = 6, to: Optional[tuple] = None) -> None:
        """STATUSTEXT to ``to`` (default: every live peer), split in 50-character chunks (MAVLink 2 id/chunk_seq)."""
        mod = self._mod
        self._log(text)
        chunks = [text[i:i + _STATUSTEXT_LEN] for i in range(0, max(len(text), 1), _STATUSTEXT_LEN)] or [""]
        ident = (hash(text) & 0xFFFF) or 1 if len(chunks) > 1 else 0
        msgs = [mod.MAVLink_statustext_message(severity, c.encode("utf-8", "replace")[:_STATUSTEXT_LEN], ident, i)
                for i, c in enumerate(chunks)]
        for addr in ([to] if to else self._live_peers(time.monotonic())):
            self.link.send_to(msgs, addr, coalesce=False)

    def report_status(self, to: tuple) -> None:
        """STATUSTEXT summary and one NAMED_VALUE_INT per counter to ``to``."""
        st = self.status()
        mod = self._mod
        ms = int(time.monotonic() * 1000) & 0xFFFFFFFF
        values = []
        for key, name in _STATUS_NAMES.items():
            v = st.get(key, st.get(f"link_{key}"))
            if v is not None:
                values.append(mod.MAVLink_named_value_int_message(ms, name.encode(), int(min(v, 2**31 - 1))))
        self.link.send_to(values, to, coalesce=False)
        self.statustext(f"states {st['states']} commands {st['commands']} dropped {self.link.counters.frames_rejected}",
                        to=to)

    # ------------------------------------------------------------------ parameters
    def _send_param(self, index: int, addr) -> None:
        spec = self.param_table[index]
        mod = self._mod
        ptype = mod.MAV_PARAM_TYPE_REAL32 if spec.kind == "real" else mod.MAV_PARAM_TYPE_INT32
        msg = mod.MAVLink_param_value_message(spec.id.encode(), float(np.float32(spec.get(self.params))), ptype,
                                              len(self.param_table), index)
        self.counters.params_sent += 1
        self.link.send_to([msg], addr)

    @staticmethod
    def _param_id(raw: Any) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", "replace")
        return str(raw).split("\x00", 1)[0]

    def _on_param_read(self, msg, addr) -> None:
        if msg.param_index >= 0:
            if msg.param_index < len(self.param_table):
                self._send_param(msg.param_index, addr)
            return
        pid = self._param_id(msg.param_id)
        if pid in self.param_by_id:
            self._send_param(self.param_table.index(self.param_by_id[pid]), addr)

    def _on_param_set(self, msg, addr) -> None:
        pid = self._param_id(msg.param_id)
        spec = self.param_by_id.get(pid)
        if spec is None:
            self.counters.params_rejected += 1
            self.statustext(f"PARAM_SET {pid}: no such parameter", severity=4, to=addr)
            return
        index = self.param_table.index(spec)
        value = float(msg.param_value) if spec.kind != "real" else float32_decimal(msg.param_value)
        problem = None
        try:
            if spec.read_only:
                raise ValueError(f"{pid} is read-only")
            new = spec.with_value(self.params, value)
            if new != self.params:
                self.set_params(new)
        except (ValueError, ServiceError) as exc:
            self.counters.params_rejected += 1
            problem = f"PARAM_SET {pid}={value:g} rejected: {exc}"
        else:
            self.counters.params_set += 1
        self._send_param(index, addr)   # the value now in force (unchanged when rejected)
        if problem:
            self.statustext(problem, severity=4, to=addr)

    # ------------------------------------------------------------------ commands
    def _on_command(self, msg, addr) -> None:
        mod = self._mod
        self.counters.command_long += 1
        cmd = msg.command
        result = mod.MAV_RESULT_ACCEPTED
        after = None
        if cmd == CMD_ARM_DISARM:
            if msg.param1 in (0.0, 1.0):
                self.armed = msg.param1 == 1.0
            else:
                result = mod.MAV_RESULT_DENIED
        elif cmd == CMD_RESET:
            self.reset()
        elif cmd == CMD_STATUS:
            after = lambda: self.report_status(addr)  # noqa: E731 - after the ACK
        elif cmd == CMD_SET_MODE:
            i = int(msg.param2)
            if i != msg.param2 or not 0 <= i < len(VARIANTS):
                result = mod.MAV_RESULT_DENIED
            else:
                try:
                    self.set_params(replace(self.params, variant=VARIANTS[i]))
                except ServiceError as exc:
                    result = mod.MAV_RESULT_UNSUPPORTED
                    after = lambda e=exc: self.statustext(f"variant {VARIANTS[i]}: {e}", severity=4, to=addr)  # noqa: E731
        else:
            self.counters.command_unsupported += 1
            result = mod.MAV_RESULT_UNSUPPORTED
        ack = mod.MAVLink_command_ack_message(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.link.send_to([ack], addr)
        if after is not None:
            after()


def aerial_nominal_mass(p: PlantParams) -> float:
    """UAV and arm without the unknown mass and payload (kg): the failsafe hover of a law without m_nominal."""
    return p.m_uav + p.m_mount + p.m_link1 + p.m_link2 + p.m_link3


def parse_listen(text: str) -> tuple[str, int]:
    """``udp:HOST:PORT`` / ``udpin:HOST:PORT`` / ``HOST:PORT`` -> (host, port)."""
    s = text.strip()
    for prefix in ("udpin:", "udp:"):
        if s.startswith(prefix):
            s = s[len(prefix):]
            break
    else:
        if s.count(":") != 1:
            raise ServiceError(f"--listen {text!r}: expected udp:HOST:PORT (e.g. udp:127.0.0.1:14560)")
    host, sep, port = s.rpartition(":")
    if not sep or not host:
        raise ServiceError(f"--listen {text!r}: expected udp:HOST:PORT (e.g. udp:127.0.0.1:14560)")
    try:
        p = int(port)
    except ValueError:
        raise ServiceError(f"--listen {text!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise ServiceError(f"--listen {text!r}: port {p} is not in 0..65535")
    return host, p


__all__ = ["AddressedLink", "CMD_ARM_DISARM", "CMD_RESET", "CMD_SET_MODE", "CMD_STATUS", "CONTROLLER_COMPONENT_ID",
           "CONTROLLER_SYSTEM_ID", "ControllerService", "PARAMS", "PARAM_BY_ID", "ParamSpec", "ServiceCounters",
           "ServiceError", "ServiceOptions", "VARIANTS", "float32_decimal", "load_params_file", "params_from_scenario",
           "params_to_jsonable", "parse_listen", "status_bits", "write_params_file"]
