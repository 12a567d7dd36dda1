"""States to commands: the service's answer to one complete plant state (docs/hil.md).

Repeated, stale and jumped states (the step window), the law step or the failsafe command, the
status bits of the command (:func:`status_bits`), the telemetry encoded after the command has left.
A mixin of :class:`controller_service.service.ControllerService`, whose state (``law``,
``predictor``, ``state``, ``params``, ``plant``, ``link``, ``counters``, ``armed``, the cached
reply) these methods use.
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from dynamics.modules import PlantParams
from interfaces import codec, contract

from . import aerial
from .service_setup import aerial_nominal_mass

#: States may advance at most this much simulated time past the last one answered (a window of
#: ceil(STEP_WINDOW_S * rate_hz) steps); a state beyond it is rejected, not adopted.
STEP_WINDOW_S = 1.0
# the commands' layout by name (interfaces.contract.COMMAND_NAMES)
_U_F = contract.command_slice("underactuated", "u_f")
_N_ROTORS = _U_F.stop - _U_F.start
_FA_WRENCH = slice(contract.command_slice("fully_actuated", "u_vf").start, contract.command_slice("fully_actuated", "u_vtau").stop)
_FA_TAU = contract.command_slice("fully_actuated", "u_tau")
_FA_VF_Z = contract.COMMAND_NAMES["fully_actuated"].index("u_vf_z")


def status_bits(flags: int, u: np.ndarray, plant: PlantParams) -> codec.StatusFlag:
    """The MRS_COSIM_STATUS_FLAG bits of one law step (``Telemetry.flags`` and the command ``u``).

    Rotor k is flagged when the law desaturated the thrusts (FLAG_SATURATED) and u_fk sits on a
    thrust limit; FLAG_PROJECTED -> ESTIMATOR_PROJECTION; FLAG_BOUND_EXCEEDED ->
    SAMPLING_BOUND_EXCEEDED; FLAG_TORQUE_LIMITED -> JOINT_TORQUE_LIMITED. (FLAG_FROZEN and
    FLAG_TILT_LIMITED have no bit in the dialect.)
    """
    SF = codec.StatusFlag
    s = 0   # plain int bits (IntFlag arithmetic costs ~1 us an operation), one StatusFlag at the end
    if flags & aerial.FLAG_SATURATED and len(u) == 7:
        lo, hi = plant.thrust_min, plant.thrust_max
        for i, f in enumerate(u[_U_F].tolist()):   # (floats: numpy scalars compare ~10x slower)
            if f <= lo or f >= hi:
                s |= 1 << i                       # ROTOR1_SATURATED .. ROTOR4_SATURATED
    if flags & aerial.FLAG_PROJECTED:
        s |= _ESTIMATOR_PROJECTION
    if flags & aerial.FLAG_BOUND_EXCEEDED:
        s |= _SAMPLING_BOUND_EXCEEDED
    if flags & aerial.FLAG_TORQUE_LIMITED:
        s |= _JOINT_TORQUE_LIMITED
    return SF(s)


_ESTIMATOR_PROJECTION = int(codec.StatusFlag.ESTIMATOR_PROJECTION)
_SAMPLING_BOUND_EXCEEDED = int(codec.StatusFlag.SAMPLING_BOUND_EXCEEDED)
_JOINT_TORQUE_LIMITED = int(codec.StatusFlag.JOINT_TORQUE_LIMITED)
_FAILSAFE = int(codec.StatusFlag.FAILSAFE)
_NONFINITE_INPUT = int(codec.StatusFlag.NONFINITE_INPUT)
_ARMED = int(codec.StatusFlag.ARMED)
assert [int(codec.StatusFlag(1 << i)) for i in range(4)] == [int(codec.StatusFlag.ROTOR1_SATURATED) << i for i in range(4)]


class StateAnswering:
    """The states -> commands half of the service (a mixin; see the module docstring)."""

    # ------------------------------------------------------------------ states -> commands
    def _tick(self) -> None:
        if self._pending is None:
            return
        st, addr = self._pending
        self._pending = None
        try:
            self._on_state(st, addr)
        except Exception as exc:  # noqa: BLE001 - the message boundary, as handle()
            self._internal_error(st, exc)

    def _on_state(self, st: codec.PlantState, addr) -> None:
        key = (st.step, st.time_s)
        c = self.counters
        window = max(1, math.ceil(STEP_WINDOW_S * self.params.rate_hz))
        if self._last_key is None:
            if st.step > window:
                self._reject_jump(st, "the first state of a run", window)
                return
        else:
            if key == self._last_key:
                c.repeated_states += 1
                c.commands += 1
                for item in self._last_reply:
                    self._send_reply(item, addr)
                return
            if st.step <= self._last_key[0]:
                if st.step != 0 or self.armed:
                    c.stale_states += 1
                    return
                c.new_runs += 1
                self.reset()
                self.statustext("new run (state of step 0): controller state reset", severity=6)
            elif st.step > self._last_key[0] + window:
                self._reject_jump(st, f"step {self._last_key[0]}", window)
                return
        reply = self._answer(st)
        self._last_key = key
        self._last_reply = reply
        c.commands += 1
        self._send_reply(reply[0], addr)
        if self._tel_pending is not None:
            # telemetry encoded after the command left, in a datagram of its own: off the critical path
            tel = self._telemetry(*self._tel_pending)
            self._tel_pending = None
            self._last_reply = reply + [tel]
            self._send_reply(tel, addr)

    def _reject_jump(self, st: codec.PlantState, after: str, window: int) -> None:
        self.counters.jumped_states += 1
        n = self.counters.jumped_states
        if n <= 3 or n & (n - 1) == 0:
            self.statustext(f"state of step {st.step} rejected: more than {window} steps after {after} "
                            f"({n} so far)", severity=4)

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
                if self.predictor is not None:   # acts on the state predicted over the link's delay
                    u, new_state, tel = self.predictor.step(st.time_s, x, self.state, st.step, st.command_age)
                else:
                    u, new_state, tel = self._step(st.time_s, x, self.state)
            except Exception as exc:  # noqa: BLE001 - any law failure gets the failsafe command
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
            fields = (nan3, nan3, nan3, np.asarray(th, float), getattr(self.law, "s_W", math.nan), math.nan)
        else:
            fields = (tel.position_error, tel.joint_error, tel.attitude_error, tel.theta_hat, tel.s_W, tel.hg)
        fmt = self._tel_values
        v, sl = fmt.new(), fmt.slot
        v[sl["time_s"]], v[sl["step"]], v[sl["flags"]] = st.time_s, st.step, status
        for name, value in zip(("position_error", "joint_error", "attitude_error", "theta_hat", "s_w", "hg_bound"),
                               fields):
            v[sl[name]] = value       # (float32 on the wire: the C conversion, numpy's astype rounding)
        return (self._tel_index, v)

    def _encode_command(self, st: codec.PlantState, u: np.ndarray, status: int, cycle_us: float):
        """The ACTUATOR_COMMAND answering ``st`` as ``(message index, values)`` for the link's
        compiled path (``MavlinkLink.send_values``): ``u`` (7,), or for the fully actuated
        variant [u_vf (3), u_vtau (3), u_tau (3)] as rotors off, the joint torques and the wrench
        extension (plant_inputs)."""
        fmt = self._cmd_values
        v, sl = fmt.new(), fmt.slot
        v[sl["time_s"]], v[sl["step"]], v[sl["status"]], v[sl["cycle_time_us"]] = st.time_s, st.step, status, cycle_us
        if len(u) == 7:
            v[sl["u"]] = u
        else:
            v[sl["u"]] = np.concatenate([np.zeros(_N_ROTORS), u[_FA_TAU]])
            v[sl["wrench"]] = u[_FA_WRENCH]
        return (self._cmd_index, v)

    def _send_reply(self, item: tuple, addr) -> None:
        """One reply of :meth:`_answer` / :meth:`_telemetry` in its own datagram to ``addr``."""
        self.link.send_values_to(item[1], ((item[0], 0),), addr)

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
