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
  state older than the last answered step is dropped (``stale_states``), except step 0 while
  disarmed, which starts a new run (the controller state is reset, STATUSTEXT says so). A state
  more than STEP_WINDOW_S of periods after the last one is rejected (``jumped_states``).
* **Sessions.** The peer that armed the service owns the run: reset, arm/disarm and PARAM_SET
  from any other peer are refused ("busy") until it disarms or is silent for SESSION_TTL_S; the
  first state half after arming fixes the plant's address, and halves from elsewhere are dropped.
* **No input ends it.** :meth:`ControllerService.handle` is the message boundary: any exception
  is caught, counted (``handler_errors``) and reported; PARAM_SET values are checked against the
  one parameter table (``interfaces/params.py``) and the law is rebuilt atomically or not at all.
* **Robust.** Non-finite states and law exceptions are answered with the failsafe command (the
  last command, else hover with zero joint torques from the nominal mass plus ``theta_hat[0]``)
  and the FAILSAFE (+ NONFINITE_INPUT) status bits. Garbage is dropped and counted by
  :class:`interfaces.link.MavlinkLink`; frames from systems outside ``accept_systems`` too.
* **Standard messages.** HEARTBEAT at ``heartbeat_hz`` (wall clock) to every peer heard from in
  the last 10 s (``MAV_TYPE_ONBOARD_CONTROLLER``, armed bit, ``custom_mode`` = variant index);
  the PARAM protocol over :data:`PARAMS` (a set is checked, then rebuilds the law; the next
  command uses it; structural parameters are refused while armed);
  COMMAND_LONG -> COMMAND_ACK for arm/disarm (``MAV_CMD_COMPONENT_ARM_DISARM``), reset
  (``MAV_CMD_USER_1``), status report (``MAV_CMD_USER_2``: STATUSTEXT + one NAMED_VALUE_INT per
  counter) and variant switch (``MAV_CMD_DO_SET_MODE``, ``param2`` = 0 underactuated,
  1 fully actuated), AUTOPILOT_VERSION on ``MAV_CMD_REQUEST_MESSAGE``; TIMESYNC requests are
  answered. Ground stations also see an autopilot face, component 1 (:mod:`.ground_station`).

The mapping from a scenario's ``controller`` section onto :class:`ControllerParams` is
:func:`params_from_scenario` (the one place that knows the two sets of names).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict
from typing import Any, Callable, Optional

import numpy as np

from dynamics.modules import PlantParams
from interfaces import codec, codec_values, mavlink_dialect
from interfaces.link import LinkOptions, MavlinkLink
from interfaces.params import ParamError, ParamSpec, float32_decimal, options_problems  # noqa: F401

from . import ground_station
from interfaces.controller_params import (PARAMS, ControllerParams, params_from_scenario,  # noqa: F401
                                          params_to_jsonable, write_params_file)
from .laws import RD2_FAMILY, LawError, bound_step, load_law_class, make_law
from .laws.mavlink_params import law_param_table
from .aerial import AerialManipulatorLaw
from .predictor import BoundPredictor, DelayCompensatedLaw, PredictorState
from .protocol_handlers import ProtocolHandlers, ServiceError  # noqa: F401 (the service's API)
from .service_setup import (DEFAULT_ACCEPT_SYSTEMS, ServiceCounters, ServiceOptions,  # noqa: F401
                            aerial_nominal_mass, load_params_file, parse_listen)
from .service_commands import STEP_WINDOW_S, StateAnswering, status_bits  # noqa: F401 (the service's API)

from interfaces.protocol import (CMD_ARM_DISARM, CMD_RESET, CMD_SET_MODE, CMD_STATUS,  # noqa: F401 (the service's API)
                                 CONTROLLER_COMPONENT_ID, CONTROLLER_SYSTEM_ID, GCS_SYSTEM_ID, PLANT_SYSTEM_ID, VARIANTS)

_PEER_TTL_S = 10.0
#: A session (the peer that armed the service) lapses when its owner has been silent this long.
SESSION_TTL_S = 10.0
#: ``serve`` looks at ``should_stop()`` at least this often while idle: a SIGTERM (the orchestrator
#: at the end of its run) ends an idle service within this, not within a 0.1 s select.
STOP_POLL_S = 0.02


# ------------------------------------------------------------------------------------------------
# parameter table (PARAM protocol): interfaces.params owns it
# ------------------------------------------------------------------------------------------------
#: Every parameter, in PARAM_VALUE index order (interfaces.controller_params.PARAMS).
PARAM_BY_ID: dict[str, ParamSpec] = {s.id: s for s in PARAMS}
PARAM_INDEX: dict[str, int] = {s.id: i for i, s in enumerate(PARAMS)}
assert len(PARAM_BY_ID) == len(PARAMS) and all(len(i) <= 16 for i in PARAM_BY_ID)


# ------------------------------------------------------------------------------------------------
# link adapter: remember where each message came from
# ------------------------------------------------------------------------------------------------
class AddressedLink(MavlinkLink):
    """A :class:`MavlinkLink` that can send to a given address (:meth:`send_to`); every accepted
    message carries its sender's address (``msg._mrs_addr``, set by the link).

    The service answers several peers (the plant, ground stations) on one socket; each request is
    answered at the address it came from.
    """

    def send_to(self, msgs, address: tuple[str, int], coalesce: bool = True) -> bool:
        self._peer = address
        return self.send_many(msgs if isinstance(msgs, list) else list(msgs), coalesce=coalesce)

    def send_values_to(self, values, messages, address: tuple[str, int]) -> bool:
        """:meth:`send_values` to ``address``."""
        self._peer = address
        return self.send_values(values, messages)


# ------------------------------------------------------------------------------------------------
# the service
# ------------------------------------------------------------------------------------------------

class ControllerService(ProtocolHandlers, StateAnswering):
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
        self.predictor = self._make_predictor(self.law)
        self.state = (self.predictor or self.law).initial_state()
        self.armed = bool(opts.armed)
        self._assembler = codec.StateAssembler()
        self._last_key: Optional[tuple[int, float]] = None
        self._last_reply: list = []
        self._last_u: Optional[np.ndarray] = None
        self._pending: Optional[tuple[codec.PlantState, tuple]] = None  # paced: newest complete state
        self._tel_pending = None
        self._peers: dict[tuple[str, int], float] = {}
        self._owner: Optional[tuple] = None          # (address, system, component) that armed us
        self._state_source: Optional[tuple] = None   # the address the session's states come from
        self._gcs_peers: set = set()           # peers that are ground stations (ground_station.py)
        self._tlog = None
        lo = LinkOptions(bind=tuple(opts.listen), system_id=opts.system_id, component_id=opts.component_id,
                         accept_systems=opts.accept_systems, signing_key_file=opts.signing_key_file,
                         signing_link_id=1, allow_non_loopback=opts.allow_remote, spin_s=opts.spin_s)
        self.link = AddressedLink(lo)   # raises LinkError / SigningKeyError
        self._route_states()
        # the replies go out from values (codec_values.MessageValues, MavlinkLink.send_values)
        self._cmd_index = self.link.message_index("ACTUATOR_COMMAND")
        self._cmd_values = codec_values.MessageValues(self.link.value_layout("ACTUATOR_COMMAND"))
        self._tel_index = self.link.message_index("CONTROLLER_TELEMETRY")
        self._tel_values = codec_values.MessageValues(self.link.value_layout("CONTROLLER_TELEMETRY"))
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
        rd2_rows = PARAMS if params.law in RD2_FAMILY else tuple(r for r in PARAMS if r.field != "law")
        problems = options_problems(params, rd2_rows)
        if problems:
            raise ServiceError("controller parameters rejected: " + "; ".join(problems))
        try:
            return make_law(params, self.plant)
        except Exception as exc:  # noqa: BLE001 - any failure of the design refuses the options
            raise ServiceError(f"controller parameters rejected: {type(exc).__name__}: {exc}"
                               if not isinstance(exc, ValueError) else f"controller parameters rejected: {exc}") from None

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

    def _make_predictor(self, law: AerialManipulatorLaw) -> Optional[BoundPredictor]:
        """The state predictor over the link's measured delay (controller_service/predictor.py) when
        ``delay_compensation`` is 'auto' (underactuated variant; its command is the plant input),
        with the service's own workspace bound in."""
        if not isinstance(law, AerialManipulatorLaw) or law.p.delay_compensation != "auto" \
                or law.p.variant != "underactuated":
            return None   # plugin laws and the fully actuated variant: no prediction
        return DelayCompensatedLaw(law).bound()

    def set_params(self, params: ControllerParams) -> None:
        """Rebuild the law with ``params`` atomically: the new law is built first, and on any failure
        ServiceError is raised with the old law and options untouched.

        The controller state is kept (integrators, theta_hat) unless the variant changes."""
        law = self._make_law(params)
        try:
            predictor = self._make_predictor(law)
        except Exception as exc:  # noqa: BLE001 - a predictor the options cannot build refuses them
            raise ServiceError(f"controller parameters rejected: the delay predictor: {type(exc).__name__}: {exc}") from None
        variant_changed = params.variant != self.params.variant
        if params.law != self.params.law:
            self._set_param_table(params)
        self.law, self.params, self.predictor, self._step = law, params, predictor, bound_step(law)
        if variant_changed:
            self.reset()
        elif predictor is None and isinstance(self.state, PredictorState):
            self.state = self.state.law
        elif predictor is not None and not isinstance(self.state, PredictorState):
            self.state = predictor.wrap(self.state)

    def reset(self) -> None:
        """Integrators, theta_hat (to theta_hat0) and the step bookkeeping back to the start."""
        self.state = (self.predictor or self.law).initial_state()
        self._assembler.reset()
        self._last_key = None
        self._last_reply = []
        self._last_u = None
        self._pending = None
        self._state_source = None

    # ------------------------------------------------------------------ sessions
    @staticmethod
    def _who(msg: Any, addr) -> tuple:
        return (addr, msg.get_srcSystem(), msg.get_srcComponent())

    def _busy_for(self, who: tuple) -> Optional[str]:
        """Why ``who`` may not start or steer a run now (None: it may). The service is busy while
        armed by another peer that was heard from within SESSION_TTL_S."""
        own = self._owner
        if not self.armed or own is None or own == who:
            return None
        heard = self._peers.get(own[0])
        if heard is None or time.monotonic() - heard > SESSION_TTL_S:
            return None     # the owner went silent: its session lapsed
        (host, port), sysid, comp = own
        return (f"busy: armed by udp:{host}:{port} (system {sysid}, component {comp}) for another run; "
                f"it must disarm first")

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
        d.update({f"link_{k}": v for k, v in self.link.counts().items()})
        d["armed"] = self.armed
        d["variant"] = self.params.variant
        return d

    # ------------------------------------------------------------------ main loop
    def serve(self, should_stop: Callable[[], bool] = lambda: False, duration_s: Optional[float] = None) -> None:
        """Run until ``should_stop()`` is true (checked at least every STOP_POLL_S) or ``duration_s`` passed."""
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
                routed = link.routed
                if remaining > 1e-3:                # sleep in select until ~1 ms before the tick
                    msg = link.recv(min(remaining - 1e-3, STOP_POLL_S))
                else:                               # then poll without sleeping
                    msg = link.recv(0.0)
            else:
                routed = link.routed
                msg = link.recv(min(STOP_POLL_S, max(0.0, next_hb - now), max(0.0, end - now)))
            # everything already waiting, messages and routed state halves alike (_route_states);
            # event-driven, the next turn of this loop reads on (one empty poll per state fewer)
            while msg is not None or (paced and link.routed != routed):
                if msg is not None:
                    self.handle(msg)
                routed = link.routed
                msg = link.recv(0.0)

    def close(self) -> None:
        self.link.close()
        if self._tlog is not None:
            self._tlog.close()

    # ------------------------------------------------------------------ dispatch
    def handle(self, msg: Any) -> None:
        """Process one accepted message. The message boundary: no exception leaves it; each is
        counted (``handler_errors``), logged and reported in a STATUSTEXT to the sender."""
        try:
            self._dispatch(msg)
        except Exception as exc:  # noqa: BLE001 - no input may end the service
            self._internal_error(msg, exc)

    def _internal_error(self, msg: Any, exc: Exception, kind: Optional[str] = None, to=None) -> None:
        """Count and report an exception from handling ``msg`` (or a routed frame of type ``kind``
        from ``to``)."""
        self.counters.handler_errors += 1
        n = self.counters.handler_errors
        if n <= 3 or n & (n - 1) == 0:      # the first three, then at powers of two
            try:
                if kind is None:
                    kind = msg.get_type() if hasattr(msg, "get_type") else type(msg).__name__
                    to = getattr(msg, "_mrs_addr", None)
                self.statustext(f"{kind} ignored: {type(exc).__name__}: {exc} ({n} so far)", severity=3, to=to)
            except Exception:  # noqa: BLE001 - reporting must not fail either
                pass

    def _heard(self, addr, from_ground_station: bool) -> None:
        """Note a message from ``addr`` (a ground station's, when so): a new peer hears from us at
        once, then at heartbeat_hz."""
        if addr is None:
            return
        if from_ground_station:
            self._gcs_peers.add(addr)
        new_peer = addr not in self._peers
        self._peers[addr] = time.monotonic()
        if new_peer:
            self._heartbeat(time.monotonic(), only=addr)

    def _state_source_ok(self, addr) -> bool:
        """Whether a state half from ``addr`` belongs to the session (the first half after arming
        fixes the plant's address; checked per half, before halves are matched)."""
        if self.armed and self._owner is not None:
            if self._state_source is None:
                self._state_source = addr
            elif addr != self._state_source:
                self.counters.foreign_states += 1
                return False
        return True

    def _state_complete(self, st: codec.PlantState, addr) -> None:
        self.counters.states += 1
        if self.options.paced:
            if self._pending is not None and self._pending[0].step != st.step:
                self.counters.skipped_states += 1
            self._pending = (st, addr)
        else:
            self._on_state(st, addr)

    def _route_states(self) -> None:
        """The state halves from the link's compiled path (interfaces/wire.py) as values, without
        message objects: the same steps as :meth:`_dispatch` (peer, session source, assembler),
        inside the same boundary as :meth:`handle`; likewise the pose and heartbeat messages, which
        only note their peer. Halves on the link's generic path still come through :meth:`handle`;
        the assembler pairs either kind."""
        link = self.link
        vals = link.values
        for slot, name, arrays in ((0, "PLANT_STATE_A", ("q", "q_dot")), (1, "PLANT_STATE_B", ("xi",))):
            lay = link.value_layout(name)
            t_at, step_at = lay["time_s"][0], lay["step"][0]
            lo, n = lay[arrays[0]][0], sum(lay[a][1] for a in arrays)
            assert all(lay[a][0] == lo + sum(lay[b][1] for b in arrays[:i]) for i, a in enumerate(arrays))
            age_at = lay["command_age"][0] if slot == 1 else None

            def on_half(off, frame, sysid, compid, addr, slot=slot, t_at=t_at, step_at=step_at, lo=lo, n=n,
                        age_at=age_at, name=name):
                try:
                    self._heard(addr, ground_station.is_ground_station_system(sysid))
                    if not self._state_source_ok(addr):
                        return
                    half = codec.StateHalf(slot, float(vals[off + t_at]), int(vals[off + step_at]),
                                           vals[off + lo:off + lo + n].copy(),
                                           int(vals[off + age_at]) if age_at is not None else 0)
                    st = self._assembler.push_half(half)
                    if st is not None:
                        self._state_complete(st, addr)
                except Exception as exc:  # noqa: BLE001 - the message boundary, as handle()
                    self._internal_error(None, exc, kind=name, to=addr)

            link.route(name, on_half)
        # the plant's pose and heartbeats: accepted and ignored but for the peer (as _dispatch)
        hb_type = link.value_layout("HEARTBEAT")["type"][0]
        for name in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HEARTBEAT"):
            def on_other(off, frame, sysid, compid, addr, name=name):
                try:
                    mav_type = int(vals[off + hb_type]) if name == "HEARTBEAT" else None
                    self._heard(addr, ground_station.is_ground_station_frame(sysid, mav_type, self._mod))
                except Exception as exc:  # noqa: BLE001 - the message boundary, as handle()
                    self._internal_error(None, exc, kind=name, to=addr)

            link.route(name, on_other)

    def _dispatch(self, msg: Any) -> None:
        addr = getattr(msg, "_mrs_addr", None) or self.link.peer
        self._heard(addr, addr is not None and ground_station.is_ground_station(msg, self._mod))
        t = msg.get_type()

        if t in ground_station.REQUESTS:   # answered from the component addressed (ground_station.py)
            comp = ground_station.reply_component(msg, self.options.component_id, addr in self._gcs_peers)
            with ground_station.sending_as(self.link.mav, comp):
                self._on_request(t, msg, addr)
        elif t in ("PLANT_STATE_A", "PLANT_STATE_B"):
            if not self._state_source_ok(addr):
                return
            st = self._assembler.push(msg)
            if st is not None:
                self._state_complete(st, addr)
        elif t == "TIMESYNC":
            if msg.tc1 == 0:
                self.counters.timesync += 1
                self.link.send_to([self._mod.MAVLink_timesync_message(time.time_ns(), msg.ts1)], addr)
        # everything else (HEARTBEAT, poses, STATUSTEXT, ...) is accepted and ignored

    def _on_request(self, t: str, msg: Any, addr) -> None:
        if t == "PARAM_REQUEST_LIST":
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

    def _for_us(self, msg: Any) -> bool:
        ok = ground_station.addressed_to_us(msg, self.options.system_id, self.options.component_id,
                                            getattr(msg, "_mrs_addr", None) in self._gcs_peers)
        if not ok:
            self.counters.not_for_us += 1
        return ok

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
            if addr in self._gcs_peers:   # and the autopilot face a ground station looks for
                face = ground_station.autopilot_heartbeat(mod, armed=self.armed)
                with ground_station.sending_as(self.link.mav, ground_station.MAV_COMP_ID_AUTOPILOT1):
                    self.link.send_to([face], addr)


__all__ = ["AddressedLink", "CMD_ARM_DISARM", "CMD_RESET", "CMD_SET_MODE", "CMD_STATUS", "CONTROLLER_COMPONENT_ID",
           "CONTROLLER_SYSTEM_ID", "ControllerService", "PARAMS", "PARAM_BY_ID", "PARAM_INDEX", "ParamSpec", "ServiceCounters",
           "ServiceError", "ServiceOptions", "VARIANTS", "float32_decimal", "load_params_file", "params_from_scenario",
           "params_to_jsonable", "parse_listen", "status_bits", "write_params_file"]
