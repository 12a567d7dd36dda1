"""The orchestrator's answers to the controller's per-period messages: ACTUATOR_COMMAND (the
lockstep key, the incoming link faults, the command queue) and CONTROLLER_TELEMETRY (the record's
telemetry columns), from a message object (``Orchestrator._on_message``) or, during the stepping
loops, straight from the link's compiled path as values (``MavlinkLink.route``,
``interfaces/wire.py``): the same function either way. A mixin of
:class:`cosim.orchestrator.Orchestrator`, whose state these methods use.
"""
from __future__ import annotations

import heapq
import math
import time
from typing import Callable

import numpy as np

from interfaces import contract

_U_TAU = contract.input_slice("u_tau")


class LinkRoutes:
    """Commands and telemetry of the HIL loop (see the module docstring)."""

    def _on_command(self, s: int, time_s: float, cycle_time_us: float, status: int, decode_u: Callable,
                    now: float) -> None:
        """An ACTUATOR_COMMAND answering step ``s``: matched against the state sent (step and time),
        duplicates counted, the incoming fault plan applied, the command queued for delivery.
        ``decode_u()`` gives its plant command (called only for a command that is kept)."""
        c = self._c
        c["commands_received"] += 1
        info = self._sent.get(s) if hasattr(self, "_sent") else None
        if info is None or not 0 <= s < self.result.record.n:
            c["unexpected_commands"] += 1
            return
        if time_s != info[0]:
            c["mismatched_commands"] += 1
            return
        if s in self._replied:
            c["duplicate_replies"] += 1
            return
        self._replied.add(s)
        rec = self.result.record
        rec.cycle_time_us[s] = cycle_time_us
        plan = self.faults.plan(s, "incoming") if self.faults.active else None
        if plan is not None and plan.drop:
            c["dropped_incoming"] += 1
            self._lost_in.add(s)
            rec.lost[s] = True
            return
        u = decode_u()
        copies = 1 if plan is None else plan.copies
        if copies > 1:
            c["duplicated_incoming"] += copies - 1
        delay = 0.0 if plan is None else plan.delay_s
        if delay > 0:
            c["delayed_incoming"] += 1
        due = (self._k + (plan.delay_periods(self.h) if plan else 0)) if self.mode == "lockstep" else now + delay
        heapq.heappush(self._incoming, (due, s, u, status))

    def _on_telemetry(self, s: int, position_error, joint_error, attitude_error, theta_hat, s_w: float,
                      hg_bound: float, flags: int) -> None:
        """CONTROLLER_TELEMETRY of step ``s`` into the record (unless its command was lost)."""
        rec = self.result.record
        if 0 <= s < rec.n and s not in getattr(self, "_lost_in", ()):
            self._c["telemetry_received"] += 1
            rec.tel_position[s] = position_error
            rec.tel_joint[s] = joint_error
            rec.tel_attitude[s] = attitude_error
            rec.tel_theta[s] = theta_hat
            rec.tel_s_w[s] = s_w
            rec.tel_hg[s] = hg_bound
            rec.tel_flags[s] = flags

    def _decode_u(self, msg) -> np.ndarray:
        return self._plant_command(np.array(msg.u, dtype=np.float64),
                                   np.array(getattr(msg, "wrench", [math.nan] * 6), dtype=np.float64))

    def _plant_command(self, u: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        """The command a variant applies: ``u`` (7,), or for the fully actuated variant the virtual
        wrench (6,) then the joint torques ``u[u_tau]``."""
        if self.variant == "fully_actuated":
            return np.concatenate([wrench, u[_U_TAU]])
        return u

    # ------------------------------------------------------------------ the routes
    def _route_replies(self, on: bool = True) -> None:
        """Take ACTUATOR_COMMAND and CONTROLLER_TELEMETRY from the link's compiled path as values
        (``on``; off: back to message objects). Their latency stamp is the one the link hook just
        gave the frame's tlog record (``_hook_stamp``: the hooks see a frame before its route)."""
        link = self.link
        if not on:
            link.route("ACTUATOR_COMMAND", None)
            link.route("CONTROLLER_TELEMETRY", None)
            return
        vals = link.values
        cmd = link.value_layout("ACTUATOR_COMMAND")
        t_at, step_at, cyc_at, st_at = (cmd[f][0] for f in ("time_s", "step", "cycle_time_us", "status"))
        (u_at, n_u), (w_at, n_w) = cmd["u"], cmd["wrench"]
        latency, clock = self._latency, time.monotonic

        def on_command(off, frame, sysid, compid, addr):
            s = int(vals[off + step_at])
            latency.on_command(s, self._hook_stamp)
            self._on_command(s, float(vals[off + t_at]), float(vals[off + cyc_at]), int(vals[off + st_at]),
                             lambda: self._plant_command(vals[off + u_at:off + u_at + n_u].copy(),
                                                         vals[off + w_at:off + w_at + n_w].copy()), clock())

        tel = link.value_layout("CONTROLLER_TELEMETRY")
        at = {f: tel[f] for f in tel}

        def arr(off, name):
            o, n = at[name]
            return vals[off + o:off + o + n]

        def on_telemetry(off, frame, sysid, compid, addr):
            self._on_telemetry(int(vals[off + at["step"][0]]), arr(off, "position_error"), arr(off, "joint_error"),
                               arr(off, "attitude_error"), arr(off, "theta_hat"), float(vals[off + at["s_w"][0]]),
                               float(vals[off + at["hg_bound"][0]]), int(vals[off + at["flags"][0]]))

        link.route("ACTUATOR_COMMAND", on_command)
        link.route("CONTROLLER_TELEMETRY", on_telemetry)
