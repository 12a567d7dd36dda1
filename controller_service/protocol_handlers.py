"""The service's answers to a ground station and to the orchestrator's commands: STATUSTEXT, the
PARAM protocol (list, read, set: validated by interfaces/params.py, the law rebuilt atomically)
and COMMAND_LONG (arm/disarm, reset, status, variant, REQUEST_MESSAGE). A mixin of
:class:`controller_service.service.ControllerService`, whose state (``params``, ``param_table``,
``link``, ``counters``, the session) these methods use.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any, Optional

import numpy as np

from interfaces.params import ParamError
from interfaces.protocol import CMD_ARM_DISARM, CMD_RESET, CMD_SET_MODE, CMD_STATUS, VARIANTS

from . import ground_station

_STATUSTEXT_LEN = 50
_STATUS_NAMES = {  # NAMED_VALUE_INT names (<= 10 chars)
    "states": "states", "commands": "commands", "repeated_states": "rep_states", "stale_states": "stale",
    "nonfinite_states": "nonfinite", "law_errors": "law_err", "params_set": "par_set",
    "params_rejected": "par_rej", "command_long": "cmd_long", "handler_errors": "hdl_err",
    "commands_denied": "cmd_deny",
    "jumped_states": "jumped", "foreign_states": "foreign_st", "busy_refusals": "busy", "datagrams_received": "rx_dgram",
    "datagrams_dropped": "rx_drop", "frames_received": "rx_frames", "bad_crc": "bad_crc",
    "bad_prefix": "bad_prefix", "truncated": "truncated", "bad_other": "bad_other", "unknown": "unknown",
    "wrong_system": "wrong_sys", "unsigned": "unsigned", "bad_signature": "bad_sig", "replayed": "replayed",
    "spin_episodes": "spin_epis", "spin_contended": "spin_cont", "spin_blocked_receives": "spin_blkd",
    "parse_errors": "parse_err", "parse_exceptions": "parse_exc",   # (parse_exc last: an attached run waits for it)
}


class ServiceError(ValueError):
    """The service cannot start with these options (bad params file, address, variant); says why."""


class ProtocolHandlers:
    """STATUSTEXT, PARAM and COMMAND_LONG handling of the controller service (see the module docstring)."""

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
        """Set one parameter, or refuse it: the PARAM_VALUE echo carries the value in force either
        way (unchanged when refused) and a STATUSTEXT says why. Refused: unknown ids, read-only
        ones, structural ones while armed, non-finite or out-of-range values (interfaces.params),
        options the law's design rejects (the law is rebuilt atomically or not at all)."""
        pid = self._param_id(msg.param_id)
        spec = self.param_by_id.get(pid)
        if spec is None:
            self.counters.params_rejected += 1
            self.statustext(f"PARAM_SET {pid}: no such parameter", severity=4, to=addr)
            return
        raw = msg.param_value
        problem = None
        try:
            if spec.read_only:
                raise ParamError(f"{pid} is read-only")
            if spec.structural and self.armed:
                raise ParamError(f"{pid} selects an algorithm: disarm first")
            busy = self._busy_for(self._who(msg, addr))
            if busy:
                self.counters.busy_refusals += 1
                raise ParamError(busy)
            new = spec.with_value(self.params, raw)     # ParamError: type, non-finite, range
            if new != self.params:
                self.set_params(new)                    # ServiceError: the law's design refuses it
        except (ParamError, ServiceError) as exc:
            self.counters.params_rejected += 1
            problem = f"PARAM_SET {pid}={raw:g} rejected: {exc}"
        else:
            self.counters.params_set += 1
        self._send_param(self.param_table.index(spec), addr)   # the value now in force (unchanged when rejected)
        if problem:
            self.statustext(problem, severity=4, to=addr)

    # ------------------------------------------------------------------ commands
    def _on_command(self, msg, addr) -> None:
        """COMMAND_LONG -> COMMAND_ACK. Every parameter is checked before use (a NaN or inf is
        DENIED, never converted); a refusal is explained in a STATUSTEXT after the ACK."""
        mod = self._mod
        self.counters.command_long += 1
        cmd = msg.command
        result, why, after = mod.MAV_RESULT_ACCEPTED, None, None
        busy = self._busy_for(self._who(msg, addr)) if cmd in (CMD_ARM_DISARM, CMD_RESET) else None
        if busy:
            self.counters.busy_refusals += 1
            result, why = mod.MAV_RESULT_TEMPORARILY_REJECTED, busy
        elif cmd == CMD_ARM_DISARM:
            result, why = self._cmd_arm(msg.param1, addr, msg)
        elif cmd == CMD_RESET:
            result, why = self._cmd_reset(addr, msg)
        elif cmd == CMD_STATUS:
            after = lambda: self.report_status(addr)  # noqa: E731 - after the ACK
        elif cmd == CMD_SET_MODE:
            result, why = self._cmd_set_mode(msg.param2)
        elif cmd in (ground_station.CMD_REQUEST_MESSAGE, ground_station.CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            reply = ground_station.requested_message(mod, msg, self.options.system_id)
            if reply is None:
                self.counters.command_unsupported += 1
                result = mod.MAV_RESULT_UNSUPPORTED
            else:
                after = lambda r=reply: self.link.send_to([r], addr)  # noqa: E731 - after the ACK
        else:
            self.counters.command_unsupported += 1
            result = mod.MAV_RESULT_UNSUPPORTED
        if result != mod.MAV_RESULT_ACCEPTED and cmd in (CMD_ARM_DISARM, CMD_RESET, CMD_SET_MODE):
            self.counters.commands_denied += 1
        ack = mod.MAVLink_command_ack_message(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.link.send_to([ack], addr)
        if why:
            self.statustext(why, severity=4, to=addr)
        if after is not None:
            after()

    def _cmd_arm(self, param1: float, addr, msg) -> tuple[int, Optional[str]]:
        mod = self._mod
        if param1 not in (0.0, 1.0):
            return mod.MAV_RESULT_DENIED, f"arm/disarm: param1 must be 1 (arm) or 0 (disarm), got {param1!r}"
        self.armed = param1 == 1.0
        who = self._who(msg, addr) if self.armed else None
        if who != self._owner:
            self._state_source = None
        self._owner = who
        return mod.MAV_RESULT_ACCEPTED, None

    def _cmd_reset(self, addr, msg) -> tuple[int, Optional[str]]:
        self.reset()
        return self._mod.MAV_RESULT_ACCEPTED, None

    def _cmd_set_mode(self, param2: float) -> tuple[int, Optional[str]]:
        mod = self._mod
        if not (math.isfinite(param2) and param2 == int(param2) and 0 <= int(param2) < len(VARIANTS)):
            return mod.MAV_RESULT_DENIED, (f"set mode: param2 must be a variant index "
                                           f"({', '.join(f'{i}={v}' for i, v in enumerate(VARIANTS))}), got {param2!r}")
        variant = VARIANTS[int(param2)]
        if variant == self.params.variant:
            return mod.MAV_RESULT_ACCEPTED, None
        if self.armed:
            return mod.MAV_RESULT_TEMPORARILY_REJECTED, f"variant {variant}: switching selects an algorithm: disarm first"
        try:
            self.set_params(replace(self.params, variant=variant))
        except ServiceError as exc:
            return mod.MAV_RESULT_UNSUPPORTED, f"variant {variant}: {exc}"
        return mod.MAV_RESULT_ACCEPTED, None

