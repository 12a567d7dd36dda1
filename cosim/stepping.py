"""The orchestrator's stepping: one control period at a time, in lockstep or paced to the wall
clock (docs/hil.md), with the link faults, the silence rule, the failsafe tail and the phase
accounting. A mixin of :class:`cosim.orchestrator.Orchestrator`, whose state these methods use.
"""
from __future__ import annotations

import heapq
import math
import signal
import time
from typing import Callable, Optional

import numpy as np

from interfaces import codec, codec_values, contract

from .errors import ControllerLostError, PlantInputError, PlantStepError
from .record import PHASES

_U_F, _U_TAU = contract.input_slice("u_f"), contract.input_slice("u_tau")   # of the ACTUATOR_COMMAND's u
#: the record rows of the last 2-3 x this many periods stay resident (RunRecord.release)
RELEASE_EVERY = 1024


class SteppingLoops:
    """The lockstep and realtime loops of a run and their per-step pieces (see the module docstring)."""

    # ------------------------------------------------------------------ per-step pieces
    def _send_extras(self, k: int, x: np.ndarray) -> None:
        """The standard messages for ground stations and logs, in their own datagram sent once the
        period's command is in (the controller is idle then: off the critical path): the UAV pose in
        NED every ``pose_every`` periods and the plant's HEARTBEAT once per simulated second."""
        parts, layout, n = [], [], 0      # as values, one datagram (MavlinkLink.send_values)
        pe = self.opts.pose_every
        if pe and k % pe == 0:
            parts.append(self._pose_values.encode(k * self.h, x))
            layout += [(self._pose_index[0], 0), (self._pose_index[1], self._pose_values.n_att)]
            n = parts[-1].size
        if k % self._hb_every == 0:
            parts.append(self._hb_values.of(codec.encode_heartbeat(self._mod.MAV_TYPE_QUADROTOR, armed=True)))
            layout.append((self._hb_index, n))
        if parts:
            self.link.send_values(parts[0] if len(parts) == 1 else np.concatenate(parts), layout)

    def _command_age(self, k: int) -> int:
        """PLANT_STATE_B.command_age of the state of step k: k minus the step whose command was applied
        over the previous period (1 without link delay), 0 before any command (docs/hil.md)."""
        return min(k - self._cmd_step, 0xFFFF) if self._cmd_step >= 0 else 0

    def _transmit(self, k: int, values: np.ndarray, copies: int, now: float) -> None:
        """Send the state of step k (``codec_values.StateValues`` values) ``copies`` times; the link hook
        stamps each frame for the latency (``_tx_states``: which half of which step it is)."""
        for _ in range(copies):
            self._tx_states.extend(((0, k), (1, k)))
            self.link.send_values(values, self._state_layout)
            self._tx_states.clear()
            self._c["state_copies_sent"] += 1
        self._c["states_sent"] += 1
        self._sent[k] = (k * self.h, now)
        self._sent_now.append(k)

    def _send_state(self, k: int, msgs: np.ndarray, plan, due, now: float) -> None:
        """The state of step k (its values, ``_transmit``) under its outgoing link fault ``plan``
        (None: none): dropped (counted, the row marked lost), held until ``due`` (not None: a step
        in lockstep, a monotonic time in realtime; :meth:`_release_held` sends it), or sent now with
        the plan's copies."""
        c = self._c
        if plan is not None and plan.drop:
            c["dropped_outgoing"] += 1
            self.result.record.lost[k] = True
        elif due is not None:
            c["delayed_outgoing"] += 1
            self._seq += 1
            heapq.heappush(self._outgoing, (due, self._seq, k, msgs, plan.copies))
        else:
            self._transmit_copies(k, msgs, 1 if plan is None else plan.copies, now)

    def _release_held(self, until, now: Optional[float] = None) -> None:
        """Send the held states whose ``due`` (see :meth:`_send_state`) is at most ``until``, stamped
        ``now`` (None: the time each one leaves)."""
        out = self._outgoing
        while out and out[0][0] <= until:
            _, _, kk, mm, copies = heapq.heappop(out)
            self._transmit_copies(kk, mm, copies, time.monotonic() if now is None else now)

    def _transmit_copies(self, k: int, msgs: np.ndarray, copies: int, now: float) -> None:
        if copies > 1:
            self._c["duplicated_outgoing"] += copies - 1
        self._transmit(k, msgs, copies, now)

    def _deliver_due(self, due_now: float) -> None:
        inc = self._incoming
        while inc and inc[0][0] <= due_now:
            _, s, u, status = heapq.heappop(inc)
            self._c["commands_delivered"] += 1
            self._delivered_this_period = True
            if s > self._cmd_step:
                self._cmd_step, self._u, self._cmd_status = s, u, status

    def _apply(self, k: int, x: np.ndarray, failsafe: bool) -> None:
        """Record row k, map the command onto the FMU inputs, step the FMU by one period."""
        t_in = time.perf_counter()
        w = self._record_state(k, x, failsafe)
        self._phase["record"] += time.perf_counter() - t_in
        self._step_plant(k, w, failsafe)

    def _record_state(self, k: int, x: np.ndarray, failsafe: bool) -> np.ndarray:
        """The part of row k that needs no command (t, x, the disturbance w sampled at t_k, the
        failsafe flag); the lockstep loop does it while the controller computes. Returns w."""
        rec = self.result.record
        t = k * self.h
        w = self.disturbance.at(t, k)
        rec.t[k] = t
        rec.x[k] = x
        rec.w[k] = w
        rec.failsafe[k] = failsafe
        if k % RELEASE_EVERY == 0:   # rows long written: back to the page cache (late telemetry still lands)
            rec.release(k - 3 * RELEASE_EVERY, k - 2 * RELEASE_EVERY)
        return w

    def _step_plant(self, k: int, w: np.ndarray, failsafe: bool) -> None:
        """The command's part of row k (``_record_state`` did the rest), the FMU inputs, the FMU step
        by one period and its outputs. Accounts "inputs", "fmu" and "record"."""
        t_in = time.perf_counter()
        rec = self.result.record
        t = k * self.h
        u = self._u
        act, dist = self._plant_inputs(self.variant, u, w)
        z = np.concatenate((act, dist))
        zl = z.tolist()
        rec.u[k] = u
        rec.cmd_step[k] = self._cmd_step
        rec.cmd_status[k] = self._cmd_status
        rec.act[k] = act
        rec.dist[k] = dist
        rec.m = k + 1
        # a sum of floats is finite only if every term is (NaN and inf propagate): a cheap screen,
        # the exact check only when it fails (an overflowing sum of finite inputs passes it)
        if not math.isfinite(sum(zl)) and not np.isfinite(z).all():
            names = contract.ACTUATOR_NAMES + contract.DISTURBANCE_NAMES
            i = int(np.flatnonzero(~np.isfinite(z))[0])
            from_w = not np.isfinite(w).all() and (i >= 7 and not np.isfinite(w[i - 7]))
            source = "the scenario disturbance" if from_w else (
                "the failsafe command" if failsafe else f"the controller's command of step {self._cmd_step}")
            raise PlantInputError(f"non-finite plant input {names[i]} = {z[i]} at t = {t:.4f} s (step {k}), "
                                  f"from {source}; run stopped")
        tf = time.perf_counter()
        ok = self.fmu.step(t, self.h, zl)
        t_out = time.perf_counter()
        ph = self._phase
        ph["fmu"] += t_out - tf
        ph["inputs"] += tf - t_in
        if not ok:
            raise PlantStepError(f"plant FMU discarded the step at t = {t:.4f} s (step {k}): "
                                 f"{self.fmu.last_message() or 'no message'}; run stopped")
        rec.residual[k], rec.energy[k], rec.rotor_saturated[k] = self.fmu.extras()
        ph["record"] += time.perf_counter() - t_out

    def _phase_totals(self, wall_s: float) -> dict:
        """The phase accounting of the loop: PHASES and "other" (loop wall time not in a phase)."""
        ph = getattr(self, "_phase", None)
        if not ph or self.mode != "lockstep":
            return {}
        out = {name: ph[name] for name in PHASES}
        out["other"] = wall_s - sum(out.values())
        return out

    def _init_loop(self) -> None:
        self._sent: dict = {}
        self._replied: set = set()
        self._lost_in: set = set()
        self._incoming: list = []
        self._outgoing: list = []
        self._seq = 0
        self._u = self.hover_command()
        self._cmd_step = -1
        self._cmd_status = 0
        self._k = 0
        self._silent = 0
        self._silent_from = 0
        self._delivered_this_period = False
        self._sent_now: list = []
        self._hb_every = max(1, int(round(self.scn.controller.rate_hz)))
        # wall time per phase of the lockstep loop (seconds, summed over the run; _phase_totals)
        self._phase = dict.fromkeys(PHASES, 0.0)
        self._route_replies()   # commands and telemetry as values from the link's compiled path
        self._prepare_values()

    def _prepare_values(self) -> None:
        """What the loops send goes out from values (``MavlinkLink.send_values``): the state's
        layout and the pose's and heartbeat's (interfaces/codec_values.py)."""
        link = self.link
        self._state_values = codec_values.StateValues(link.value_layout("PLANT_STATE_A"),
                                                      link.value_layout("PLANT_STATE_B"))
        self._state_layout = ((link.message_index("PLANT_STATE_A"), 0),
                              (link.message_index("PLANT_STATE_B"), self._state_values.n_a))
        self._tx_states: list = []
        self._pose_values = codec_values.PoseValues(link.value_layout("ATTITUDE_QUATERNION"),
                                                    link.value_layout("LOCAL_POSITION_NED"))
        self._pose_index = (link.message_index("ATTITUDE_QUATERNION"), link.message_index("LOCAL_POSITION_NED"))
        self._hb_values = codec_values.MessageValues(link.value_layout("HEARTBEAT"))
        self._hb_index = link.message_index("HEARTBEAT")

    def _drain(self, until: Callable[[], bool], timeout_s: float) -> None:
        """Process incoming messages until ``until()`` or ``timeout_s`` (the last telemetry)."""
        deadline = time.monotonic() + timeout_s
        while not until():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return
            msg = self.link.recv(remaining)   # (None: timed out, or a route took a datagram)
            if msg is not None:
                self._on_message(msg, time.monotonic())

    def _take_waiting(self) -> float:
        """Handle the messages already waiting in the socket, without blocking (the previous
        period's telemetry, in its own datagram); the wall seconds spent handling them."""
        link, pc = self.link, time.perf_counter
        spent = 0.0
        while True:
            routed = link.routed
            msg = link.recv(0.0)
            if msg is None:
                if link.routed == routed:   # nothing was waiting (else a route took it: go on)
                    return spent
                continue
            tm = pc()
            self._on_message(msg, time.monotonic())
            spent += pc() - tm

    def _controller_gone(self) -> Optional[str]:
        if self.controller is not None and not self.controller.alive():
            rc = self.controller.returncode
            sig = ""
            if rc is not None and rc < 0:
                try:
                    sig = f" ({signal.Signals(-rc).name})"
                except ValueError:
                    pass
            return f"controller process exited with status {rc}{sig}"
        return None

    def _check_silence(self, k: int) -> Optional[str]:
        if self._delivered_this_period:
            self._silent = 0
            return None
        if self._silent == 0:
            self._silent_from = k
        self._silent += 1
        gone = self._controller_gone()
        if gone:
            return gone
        if self._silent >= self.scn.timing.silence_periods:
            a = self._silent_from
            return (f"controller silent for {self._silent} control periods (steps {a}-{k}, "
                    f"t = {a * self.h:.3f}-{k * self.h:.3f} s)")
        return None

    def _enter_failsafe(self, k: int, why: str) -> None:
        action = self.scn.failsafe.action
        last = self._cmd_step
        if action == "zero_torque_hover" or last < 0:
            self._u = self.hover_command()
        self.result.failsafe = {"step": k, "t_s": k * self.h, "action": action, "reason": why,
                                "last_command_step": last}
        since = f"last command for step {last} (t = {last * self.h:.3f} s)" if last >= 0 else "no command received"
        self._lost_reason = (f"{why}; {since}; failsafe '{action}' applied from t = {k * self.h:.3f} s "
                             f"for {self.opts.failsafe_tail_s:g} s")

    def _run_tail(self, k0: int, realtime: bool, t0: float) -> None:
        rec = self.result.record
        end = min(rec.n, k0 + int(math.ceil(self.opts.failsafe_tail_s / self.h - 1e-9)))
        for k in range(k0, end):
            if realtime:
                _sleep_until(t0 + k * self.h)
            self._apply(k, self.fmu.state.copy(), failsafe=True)
        self._flush_tlog()
        raise ControllerLostError(self._lost_reason)

    # ------------------------------------------------------------------ lockstep
    def _loop_lockstep(self) -> None:
        self._init_loop()
        n, h = self.n, self.h
        timeout = self.scn.timing.timeout_s
        c = self._c
        faults = self.faults if self.faults.active else None
        link = self.link
        on_step, progress = self.opts.on_step, self.opts.progress
        rec = self.result.record
        replied = self._replied
        slice_s = 0.05 if self.controller is not None else timeout
        pc = time.perf_counter
        ph = self._phase
        for k in range(n):
            self._k = k
            if on_step is not None:
                on_step(k, self)
            t0 = pc()
            x = self.fmu.state.copy()
            # -- critical path: the state of step k out
            self._sent_now.clear()
            msgs = self._state_values.encode(k * h, k, x, self._command_age(k))
            t1 = pc()
            ph["encode"] += t1 - t0
            plan = faults.plan(k, "outgoing") if faults else None
            delay = plan.delay_periods(h) if plan is not None else 0
            self._send_state(k, msgs, plan, k + delay if delay > 0 else None, time.monotonic())
            self._release_held(k)
            t2 = pc()
            ph["send"] += t2 - t1
            # -- while the controller computes: everything that does not need its command (the
            # controller reads the extras' datagram once it has answered; docs/hil.md)
            w = self._record_state(k, x, False)
            t3 = pc()
            ph["record"] += t3 - t2
            self._send_extras(k, x)
            t4 = pc()
            ph["extras"] += t4 - t3
            parse0 = link.parse_time_s
            dec_window = self._take_waiting()   # the previous period's telemetry, already in
            dec_window += link.parse_time_s - parse0
            self._flush_tlog()
            if k % 64 == 0:
                for s in [s for s in self._sent if s < k - 64]:
                    del self._sent[s]
                    replied.discard(s)
            if progress is not None and k % 50 == 0:
                progress(k, n)
            # -- wait for the replies to every state sent in this period
            t5 = pc()
            ph["tlog"] += t5 - t4 - dec_window
            parse0 = link.parse_time_s
            handle = 0.0
            awaiting = [s for s in self._sent_now if s not in replied]
            if awaiting:
                handle = self._await_replies(awaiting, timeout, slice_s)
                for s in awaiting:
                    if s not in replied:
                        c["timeouts"] += 1
                        c["deadline_misses"] += 1
                        rec.late[s] = True
            t6 = pc()
            dec = link.parse_time_s - parse0 + handle
            ph["decode"] += dec_window + dec
            ph["wait"] += t6 - t5 - dec
            self._delivered_this_period = False
            self._deliver_due(k)
            why = self._check_silence(k)
            if why:
                self._enter_failsafe(k, why)
                self._run_tail(k, realtime=False, t0=0.0)
            self._step_plant(k, w, failsafe=False)   # accounts its own "inputs", "fmu" and "record" time
        self._finish(n)

    def _await_replies(self, awaiting: list, timeout: float, slice_s: float) -> float:
        """Handle messages until every state of ``awaiting`` has its reply, ``timeout`` s have passed or
        the controller is gone (checked every ``slice_s`` s); the wall seconds spent handling them."""
        replied, link, pc = self._replied, self.link, time.perf_counter
        handle = 0.0
        deadline = time.monotonic() + timeout
        while True:
            if all(s in replied for s in awaiting):
                break
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            # in slices when we own the process: a dead controller is noticed within 50 ms
            routed = link.routed
            msg = link.recv(min(remaining, slice_s))
            if msg is None:
                if link.routed == routed and self._controller_gone():   # (a routed reply: no need to look)
                    break
                continue
            tm = pc()
            self._on_message(msg, time.monotonic())
            handle += pc() - tm
        return handle

    def _finish(self, n: int) -> None:
        """After the last period: collect the telemetry still in flight (at most 0.2 s)."""
        rec = self.result.record
        last = max((s for s in self._replied if s not in self._lost_in), default=-1)
        if last >= 0:
            self._drain(lambda: rec.tel_flags[last] >= 0, 0.2)
        self._route_replies(on=False)
        self._flush_tlog()

    # ------------------------------------------------------------------ realtime
    def _loop_realtime(self) -> None:
        self._init_loop()
        n, h = self.n, self.h
        c = self._c
        faults = self.faults if self.faults.active else None
        link = self.link
        guard = min(self.opts.realtime_guard_s, 0.5 * h)
        on_step, progress = self.opts.on_step, self.opts.progress
        rec = self.result.record
        t0 = time.monotonic() + 0.01
        for k in range(n):
            self._k = k
            ts = t0 + k * h
            _sleep_until(ts)
            start = time.monotonic()
            rec.period_start_err_us[k] = (start - ts) * 1e6
            if start - ts > h:
                c["overruns"] += 1
            if on_step is not None:
                on_step(k, self)
            x = self.fmu.state.copy()
            self._sent_now.clear()
            msgs = self._state_values.encode(k * h, k, x, self._command_age(k))
            plan = faults.plan(k, "outgoing") if faults else None
            self._send_state(k, msgs, plan, start + plan.delay_s if plan is not None and plan.delay_s > 0 else None,
                             start)
            self._flush_tlog()
            self._delivered_this_period = False
            deadline = ts + h - guard
            while True:
                now = time.monotonic()
                self._release_held(now, now)
                self._deliver_due(now)
                if self._cmd_step >= k or now >= deadline:
                    break
                wake = deadline
                if self._outgoing:
                    wake = min(wake, self._outgoing[0][0])
                if self._incoming:
                    wake = min(wake, self._incoming[0][0])
                msg = link.recv(max(0.0, wake - now))
                while msg is not None:
                    self._on_message(msg, time.monotonic())
                    msg = link.recv(0.0)
            if self._cmd_step < k and not rec.lost[k]:
                c["deadline_misses"] += 1
                rec.late[k] = True
            self._send_extras(k, x)
            if k % 64 == 0:
                for s in [s for s in self._sent if s < k - 64]:
                    del self._sent[s]
                    self._replied.discard(s)
            why = self._check_silence(k)
            if why:
                self._enter_failsafe(k, why)
                self._run_tail(k, realtime=True, t0=t0)
            self._apply(k, x, failsafe=False)
            if progress is not None and k % 50 == 0:
                progress(k, n)
        self._finish(n)



def _sleep_until(t: float, spin_s: float = 1.0e-3) -> None:
    """Sleep until ``spin_s`` before ``t`` (monotonic), then spin (p99 error of a few us)."""
    while True:
        remaining = t - time.monotonic()
        if remaining <= 0:
            return
        if remaining > spin_s:
            time.sleep(remaining - spin_s)
