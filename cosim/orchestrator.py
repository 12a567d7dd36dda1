"""The HIL orchestrator: the plant FMU stepped at the control period, the controller over MAVLink.

One run, one explicit lifecycle (conventions 7), all in ``try/finally``::

    orch = Orchestrator(scenario, out_dir)    # nothing opened yet
    orch.prepare()                            # read the FMU's modelDescription, map its variables
                                              # (FmuMappingError lists every problem at once)
    result = orch.run()                       # RunResult; never raises for run-time failures

``run`` opens ``telemetry.tlog`` (every frame sent and accepted, both directions), instantiates the
FMU through fmpy (``FMU2Slave``, by value references from the mapping), spawns the controller
service as a subprocess on a free loopback port (``python -m controller_service.cli serve
--listen udp:127.0.0.1:0``; it prints its port) or attaches to ``controller.address``, resets and
arms it with COMMAND_LONG, then steps:

* **lockstep** (deterministic): send the state of step k (PLANT_STATE_A + B in one datagram), wait
  at most ``timing.timeout_s`` for the ACTUATOR_COMMAND of step k, apply it, step the FMU by one
  control period. A missing reply leaves the previous command in force (zero-order hold) and is a
  deadline miss. Nothing ever waits longer than ``timeout_s``.
* **realtime** (paced to the wall clock): period k starts at ``t0 + k h`` (sleep to ~1 ms before,
  then spin); the command of step k must arrive by ``t0 + (k + 1) h - guard`` (the guard leaves
  time for the FMU step); otherwise the newest command received so far stays in force (ZOH) and
  the period counts as a deadline miss.

Disturbances come from ``scenarios.disturbances`` (sampled at the start of each period, as the
in-process loop does); commands map onto the FMU inputs through
``cosim.closed_loop.plant_inputs`` (the same function as in-process, so both paths
compute the same numbers). Link faults (``scenarios.linkfaults``) are applied here: a dropped
state is never sent, a dropped command is discarded on arrival (it is in the tlog: the log records
the wire), delays hold a datagram for whole periods (lockstep) or seconds (realtime), duplicates
send a datagram twice.

The controller is declared lost after ``timing.silence_periods`` consecutive periods without a
delivered command, or at once when the spawned process has exited; the configured failsafe
(``hold``: the last command; ``zero_torque_hover``: every rotor at the true plant's hover thrust,
zero joint torques) is then applied for ``failsafe_tail_s`` (1 s) more of simulated time, so the
logs show the plant's response, and the run ends with exit code 3 and a one-line reason. A
non-finite plant input (from the command or the disturbance) stops the run with a one-line error
naming the input (exit code 1); so does an FMU step the FMU discards.
"""
from __future__ import annotations

import heapq
import math
import signal
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from interfaces import codec, contract, mavlink_dialect
from interfaces.link import LinkError, LinkOptions, MavlinkLink, SigningKeyError
from interfaces.protocol import (CMD_ARM_DISARM, CMD_RESET, CMD_STATUS, CONTROLLER_COMPONENT_ID, CONTROLLER_SYSTEM_ID,
                                 PLANT_COMPONENT_ID, PLANT_SYSTEM_ID)

from .controller_process import ControllerProcess
from .errors import (ControllerLostError, FmuMappingError, PlantInputError, PlantStepError, RunError,
                     UnsupportedScenarioError)
from .fmu_host import FmuBinding, PlantFmu, bind_fmu
from .record import PHASES, RunRecord, RunResult

_U_F, _U_TAU = contract.input_slice("u_f"), contract.input_slice("u_tau")   # of the ACTUATOR_COMMAND's u

#: the record rows of the last 2-3 x this many periods stay resident (RunRecord.release)
RELEASE_EVERY = 1024


@dataclass
class OrchestratorOptions:
    """Knobs of a run that are not part of the scenario.

    spin_s: how long the link busy-polls before sleeping while waiting for a command (the wait is
    mostly the controller's compute time; spinning saves a vCPU wake-up at the price of a busy
    core). failsafe_tail_s: simulated time run under the failsafe after the controller is lost.
    pose_every: send ATTITUDE_QUATERNION + LOCAL_POSITION_NED with every n-th state (0: never).
    realtime_guard_s: realtime: the command deadline is this long before the next period (time for
    the FMU step). on_step(k, orchestrator): called at the start of each period (tests, faults).
    progress(k, n): called every 50 periods. controller_args: extra ``serve`` arguments.
    controller_spin_s: the spawned service's busy-poll after each reply (``serve --spin-us``; an
    attached service keeps its own). 0 by default: on this 2-vCPU machine shared with other work,
    a spinning controller competes for the CPU the lockstep loop needs (80 us law, loaded: 1.2-1.7
    ms per step spinning 1 ms, 0.9-1.0 ms not spinning; quiet: 0.65-0.70 ms either way; docs/hil.md).
    """

    spin_s: float = 0.0
    controller_spin_s: float = 0.0
    startup_timeout_s: float = 30.0
    handshake_timeout_s: float = 10.0
    failsafe_tail_s: float = 1.0
    pose_every: int = 4
    realtime_guard_s: float = 1.0e-3
    write_tlog: bool = True
    on_step: Optional[Callable[[int, "Orchestrator"], None]] = None
    progress: Optional[Callable[[int, int], None]] = None
    controller_args: tuple = ()
    python: str = sys.executable


# ------------------------------------------------------------------------------------------------
# the orchestrator
# ------------------------------------------------------------------------------------------------
class Orchestrator:
    """One HIL run of a validated scenario (see the module docstring)."""

    def __init__(self, scenario, out_dir: Path | str, options: Optional[OrchestratorOptions] = None):
        from interfaces.controller_params import params_from_scenario
        from dynamics.modules import PlantParams
        from scenarios.disturbances import Disturbance
        from scenarios.linkfaults import LinkFaults

        self.scn = scenario
        self.out = Path(out_dir)
        self.opts = options or OrchestratorOptions()
        self.params = params_from_scenario(scenario.controller)
        self.plant_params = PlantParams.from_dict(scenario.plant.parameter_values())
        self.variant = self.params.variant
        self.h = scenario.controller.period_s
        self.n = scenario.n_steps
        self.mode = scenario.timing.mode
        self.disturbance = Disturbance.from_scenario(scenario)
        self.faults = LinkFaults.from_scenario(scenario)
        self.fmu_path = scenario.fmu_path()   # beside the scenario file or in the project root
        self.controller: Optional[ControllerProcess] = None
        self.link: Optional[MavlinkLink] = None
        self.fmu: Optional[PlantFmu] = None
        self._md = None
        self._binding: Optional[FmuBinding] = None
        self._mod = None
        self._tlog = None
        self._tlog_pending: list = []
        self._fmu_log = None
        self._signing = None
        from interfaces.contract import plant_inputs

        self._plant_inputs = plant_inputs   # the in-process loop's mapping (same numbers)

    # ------------------------------------------------------------------ preparation
    def _parameter_values(self) -> dict:
        values = dict(self.scn.plant.parameters)
        for name, v in (self.scn.plant.initial_state or {}).items():
            values[f"x0_{name}"] = v
        return values

    def prepare(self) -> FmuBinding:
        """Read the FMU's modelDescription and map its variables (raises FileNotFoundError,
        FmuMappingError with every problem). Opens nothing."""
        from fmpy import read_model_description

        if self.variant == "fully_actuated" and \
                "wrench" not in mavlink_dialect.load().MAVLink_actuator_command_message.fieldnames:
            raise UnsupportedScenarioError(
                "controller.variant fully_actuated cannot run over MAVLink yet: its command [u_vf, u_vtau, u_tau] "
                "has 9 entries and the dialect's ACTUATOR_COMMAND carries 7 (u); the virtual wrench needs an "
                "ACTUATOR_COMMAND.wrench[6] extension field (docs/hil.md); run this variant with --in-process")
        if not self.fmu_path.is_file():
            hint = " (build it with `mrs fmu build`)" if self.fmu_path.name == "AerialManipulator.fmu" else ""
            raise FileNotFoundError(f"plant FMU {self.fmu_path} does not exist{hint}")
        try:
            self._md = read_model_description(str(self.fmu_path))
        except Exception as exc:  # noqa: BLE001 - fmpy raises many kinds for a broken FMU
            raise FmuMappingError(str(self.fmu_path), [f"cannot read modelDescription.xml: {exc}"]) from None
        self._binding = bind_fmu(self._md, str(self.fmu_path), self.scn.plant.variables,
                                 tuple(self._parameter_values()))
        return self._binding

    # ------------------------------------------------------------------ commands
    def hover_command(self) -> np.ndarray:
        """The zero_torque_hover command of this variant for the true plant."""
        from dynamics import aerial_manipulator as am

        p = self.plant_params
        if self.variant == "fully_actuated":
            m = 4.0 * am.hover_thrust(p, truth=True) / p.gravity
            names = contract.COMMAND_NAMES["fully_actuated"]
            u = np.zeros(len(names))
            u[names.index("u_vf_z")] = m * p.gravity
            return u
        u = np.zeros(len(contract.ACTUATOR_NAMES))
        u[_U_F] = am.hover_thrust(p, truth=True)
        return u

    # ------------------------------------------------------------------ run
    def run(self) -> RunResult:
        """Run the scenario; every failure ends up in the returned RunResult (exit code, reason)."""
        n_tail = int(math.ceil(self.opts.failsafe_tail_s / self.h - 1e-9))
        n_u = 9 if self.variant == "fully_actuated" else 7
        try:   # spooled to an unlinked file in the output folder: memory flat in run length (RunRecord)
            rec, spool_error = RunRecord(self.n + n_tail, n_u, spool=self.out), None
        except OSError as exc:
            rec, spool_error = RunRecord(self.n + n_tail, n_u), f"record kept in memory: cannot spool to {self.out}: {exc}"
        res = RunResult(rec, self.mode, self.variant, fmu_path=str(self.fmu_path))
        if spool_error:
            res.warnings.append(spool_error)
        self.result = res
        self._c = c = dict(states_sent=0, state_copies_sent=0, commands_received=0, commands_delivered=0,
                           duplicate_replies=0, unexpected_commands=0, mismatched_commands=0,
                           dropped_outgoing=0, dropped_incoming=0, duplicated_outgoing=0, duplicated_incoming=0,
                           delayed_outgoing=0, delayed_incoming=0, deadline_misses=0, timeouts=0,
                           telemetry_received=0, heartbeats_received=0, overruns=0)
        res.counters = c
        t_start = time.monotonic()
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            if self._binding is None:
                self.prepare()
            self._mod = mavlink_dialect.load()
            from cosim.session import run_signing

            self._signing = run_signing(self.scn)
            if self._signing.warning:
                res.warnings.append(self._signing.warning)
            self._open_link()
            self._spawn_controller()       # its start-up overlaps the FMU's instantiation
            self._fmu_log = open(self.out / "fmu.log", "w")
            self.fmu = PlantFmu(self.fmu_path, self._md, self._binding, self._parameter_values(),
                                log=lambda s: (self._fmu_log.write(s + "\n"), self._fmu_log.flush()))
            self._start_controller()
            self._handshake()
            res.startup_s = time.monotonic() - t_start
            t0 = time.monotonic()
            try:
                if self.mode == "realtime":
                    self._loop_realtime()
                else:
                    self._loop_lockstep()
            finally:
                res.wall_s = time.monotonic() - t0
                res.phase_s = self._phase_totals(res.wall_s)
        except RunError as exc:
            res.exit_code = exc.exit_code
            res.reason = str(exc)
        except FmuMappingError as exc:
            res.exit_code, res.reason = 2, str(exc)
        except (FileNotFoundError, LinkError, SigningKeyError) as exc:   # bad input: key file, address
            res.exit_code, res.reason = 2, str(exc)
        except Exception as exc:  # noqa: BLE001 - a bug must still close everything and leave logs
            res.exit_code = 1
            res.reason = f"{type(exc).__name__}: {exc}"
            res.error_detail = traceback.format_exc()
        except KeyboardInterrupt:   # Ctrl-C, or SIGTERM turned into it by `mrs run`: stop cleanly, keep the logs
            res.exit_code = 130
            res.reason = f"interrupted at step {getattr(self, '_k', 0)}"
        finally:
            self._shutdown(res)
        if res.exit_code == 0 and res.failsafe is not None:
            res.exit_code = 3
        return res

    # ------------------------------------------------------------------ setup
    def _open_link(self) -> None:
        key = self._signing.key_file if self._signing is not None else None
        lo = LinkOptions(bind=("127.0.0.1", 0), system_id=PLANT_SYSTEM_ID, component_id=PLANT_COMPONENT_ID,
                         signing_key_file=key, signing_link_id=0, spin_s=self.opts.spin_s)
        self.link = MavlinkLink(lo)
        from cosim.latency import LockstepLatency, stamp
        from interfaces.tlog import TlogWriter, link_direction_id, now_usec

        latency = LockstepLatency(self.result.record.latency_us)   # the definition mrs inspect uses
        pending = self._tlog_pending if self.opts.write_tlog else None
        if pending is not None:
            self._tlog = TlogWriter(self.out / "telemetry.tlog")
        ids = {"tx": link_direction_id(0, "tx"), "rx": link_direction_id(0, "rx")}

        def hook(direction: str, frame: bytes, msg: Any) -> None:
            t = stamp(now_usec())
            latency.on_frame(direction, msg, t)
            if pending is not None:
                pending.append((frame, ids[direction], t))   # stamped now, written while waiting

        self.link.add_hook(hook)

    def _spawn_controller(self) -> None:
        """Start the controller service process (unless attaching to one); _start_controller waits for it."""
        from interfaces.controller_params import write_params_file

        if self.scn.controller.address:
            return
        pfile = write_params_file(self.out / "controller_params.json", self.params, self.scn.plant.parameter_values())
        argv = [self.opts.python, "-m", "controller_service.cli", "serve", "--listen", "udp:127.0.0.1:0",
                "--params", str(pfile), "--spin-us", f"{self.opts.controller_spin_s * 1e6:g}"]
        if self._signing is not None and self._signing.key_file is not None:
            argv += ["--signing-key", str(self._signing.key_file)]
        argv += list(self.opts.controller_args)
        self.controller = ControllerProcess(argv, self.out / "controller.log")
        self.controller.spawn()

    def _start_controller(self) -> None:
        addr = self.scn.controller.address
        if addr:
            scheme, host, port = addr.split(":")
            if scheme not in ("udp", "udpout"):
                raise RunError(f"controller.address {addr!r}: only udp:HOST:PORT (the service's listen address) is supported")
            self.link.restrict((host, int(port)), CONTROLLER_SYSTEM_ID, CONTROLLER_COMPONENT_ID)
            self.result.controller_address = f"udp:{host}:{port}"
            return
        if self.controller is None:
            self._spawn_controller()
        host, port = self.controller.wait_ready(self.opts.startup_timeout_s)
        # the session: frames from anyone but this controller are dropped and counted (foreign)
        self.link.restrict((host, port), CONTROLLER_SYSTEM_ID, CONTROLLER_COMPONENT_ID)
        self.result.controller_address = f"udp:{host}:{port}"

    def _command_long(self, command: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        return self._mod.MAVLink_command_long_message(CONTROLLER_SYSTEM_ID, CONTROLLER_COMPONENT_ID, command, 0, *p)

    def _request(self, msg, until: Callable[[], bool], timeout_s: float, retry_s: float = 0.25) -> bool:
        """Send ``msg`` (again every ``retry_s``) until ``until()`` or ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        next_send = 0.0
        while not until():
            now = time.monotonic()
            if now >= deadline:
                return False
            if self.controller is not None and not self.controller.alive():
                return False
            if now >= next_send:
                self.link.send(msg)
                next_send = now + retry_s
            m = self.link.recv(min(0.02, max(0.0, deadline - now)))
            if m is not None:
                self._on_message(m, time.monotonic())
        return True

    def _handshake(self) -> None:
        """Reset and arm the controller (COMMAND_LONG -> COMMAND_ACK); measure one TIMESYNC."""
        mod = self._mod
        self._acks: dict = {}
        self._named: dict = {}
        self._timesync: dict = {}
        self._param_values: dict = {}
        self.link.send(codec.encode_heartbeat(mod.MAV_TYPE_QUADROTOR, armed=True))
        where = self.result.controller_address
        for cmd, params, what in ((CMD_RESET, (), "reset"), (CMD_ARM_DISARM, (1.0,), "arm")):
            self._acks.pop(cmd, None)
            ok = self._request(self._command_long(cmd, *params), lambda: cmd in self._acks, self.opts.handshake_timeout_s)
            if not ok:
                why = (f"exited with status {self.controller.returncode}" if self.controller is not None
                       and not self.controller.alive() else f"no COMMAND_ACK within {self.opts.handshake_timeout_s:g} s")
                raise ControllerLostError(f"controller at {where} did not answer the {what} command: {why}")
            if self._acks[cmd] != mod.MAV_RESULT_ACCEPTED:
                n_text = len(self.result.statustexts)
                self._drain(lambda: False, 0.3)        # the STATUSTEXT saying why follows the ACK
                why = "".join(self.result.statustexts[n_text:])
                raise ControllerLostError(f"controller at {where} refused the {what} command (MAV_RESULT "
                                          f"{self._acks[cmd]})" + (f": {why}" if why else ""))
        ts = time.time_ns()
        t0 = time.monotonic()
        if self._request(mod.MAVLink_timesync_message(0, ts), lambda: ts in self._timesync, 1.0, retry_s=1.0):
            self.result.timesync_rtt_us = (self._timesync[ts] - t0) * 1e6
        if self.scn.controller.address:
            self._compare_params()
        while self.link.recv(0.0) is not None:   # nothing of the handshake may leak into step 0
            pass

    def _compare_params(self) -> None:
        """Attached controller: warn where its parameters differ from the scenario's (float32)."""
        from interfaces.controller_params import PARAMS   # the one parameter table

        req = self._mod.MAVLink_param_request_list_message(CONTROLLER_SYSTEM_ID, CONTROLLER_COMPONENT_ID)
        self._request(req, lambda: len(self._param_values) >= len(PARAMS), 2.0, retry_s=1.0)
        for spec in PARAMS:
            got = self._param_values.get(spec.id)
            want = float(np.float32(spec.get(self.params)))
            if got is not None and got != want:
                self.result.warnings.append(f"attached controller: {spec.id} = {got:g}, the scenario says {want:g}")

    def _flush_tlog(self) -> None:
        """Write the frames sent and received since the last flush (one os.write for all of them)."""
        pending = self._tlog_pending
        if pending and self._tlog is not None:
            self._tlog.write_records(pending)
        pending.clear()

    # ------------------------------------------------------------------ messages
    def _on_message(self, msg, now: float) -> None:
        t = msg.get_type()
        c = self._c
        if t == "ACTUATOR_COMMAND":
            s = msg.step
            c["commands_received"] += 1
            info = self._sent.get(s) if hasattr(self, "_sent") else None
            if info is None or not 0 <= s < self.result.record.n:
                c["unexpected_commands"] += 1
                return
            if msg.time_s != info[0]:
                c["mismatched_commands"] += 1
                return
            if s in self._replied:
                c["duplicate_replies"] += 1
                return
            self._replied.add(s)
            rec = self.result.record
            rec.cycle_time_us[s] = msg.cycle_time_us
            plan = self.faults.plan(s, "incoming") if self.faults.active else None
            if plan is not None and plan.drop:
                c["dropped_incoming"] += 1
                self._lost_in.add(s)
                rec.lost[s] = True
                return
            u = self._decode_u(msg)
            copies = 1 if plan is None else plan.copies
            if copies > 1:
                c["duplicated_incoming"] += copies - 1
            delay = 0.0 if plan is None else plan.delay_s
            if delay > 0:
                c["delayed_incoming"] += 1
            due = (self._k + (plan.delay_periods(self.h) if plan else 0)) if self.mode == "lockstep" else now + delay
            heapq.heappush(self._incoming, (due, s, u, int(msg.status)))
        elif t == "CONTROLLER_TELEMETRY":
            s = msg.step
            rec = self.result.record
            if 0 <= s < rec.n and s not in getattr(self, "_lost_in", ()):
                c["telemetry_received"] += 1
                rec.tel_position[s] = msg.position_error
                rec.tel_joint[s] = msg.joint_error
                rec.tel_attitude[s] = msg.attitude_error
                rec.tel_theta[s] = msg.theta_hat
                rec.tel_s_w[s] = msg.s_w
                rec.tel_hg[s] = msg.hg_bound
                rec.tel_flags[s] = msg.flags
        elif t == "HEARTBEAT":
            c["heartbeats_received"] += 1
        elif t == "COMMAND_ACK":
            self._acks[msg.command] = msg.result
        elif t == "TIMESYNC":
            if msg.tc1 != 0:
                self._timesync[msg.ts1] = now
        elif t == "STATUSTEXT":
            text = msg.text.decode("utf-8", "replace") if isinstance(msg.text, bytes) else str(msg.text)
            self.result.statustexts.append(text.rstrip("\x00"))
        elif t == "NAMED_VALUE_INT":
            name = msg.name.decode() if isinstance(msg.name, bytes) else str(msg.name)
            self._named[name.rstrip("\x00")] = msg.value
        elif t == "PARAM_VALUE":
            pid = msg.param_id.decode() if isinstance(msg.param_id, bytes) else str(msg.param_id)
            self._param_values[pid.rstrip("\x00")] = msg.param_value

    def _decode_u(self, msg) -> np.ndarray:
        u = np.array(msg.u, dtype=np.float64)
        if self.variant == "fully_actuated":
            w = np.array(getattr(msg, "wrench", [math.nan] * 6), dtype=np.float64)
            return np.concatenate([w, u[_U_TAU]])
        return u

    # ------------------------------------------------------------------ per-step pieces
    def _send_extras(self, k: int, x: np.ndarray) -> None:
        """The standard messages for ground stations and logs, in their own datagram sent once the
        period's command is in (the controller is idle then: off the critical path): the UAV pose in
        NED every ``pose_every`` periods and the plant's HEARTBEAT once per simulated second."""
        msgs = []
        pe = self.opts.pose_every
        if pe and k % pe == 0:
            msgs += codec.encode_pose(k * self.h, x)
        if k % self._hb_every == 0:
            msgs.append(codec.encode_heartbeat(self._mod.MAV_TYPE_QUADROTOR, armed=True))
        if msgs:
            self.link.send_many(msgs)

    def _command_age(self, k: int) -> int:
        """PLANT_STATE_B.command_age of the state of step k: k minus the step whose command was applied
        over the previous period (1 without link delay), 0 before any command (docs/hil.md)."""
        return min(k - self._cmd_step, 0xFFFF) if self._cmd_step >= 0 else 0

    def _transmit(self, k: int, msgs: list, copies: int, now: float) -> None:
        for _ in range(copies):
            self.link.send_many(msgs)
            self._c["state_copies_sent"] += 1
        self._c["states_sent"] += 1
        self._sent[k] = (k * self.h, now)
        self._sent_now.append(k)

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
        rec = self.result.record
        t = k * self.h
        w = self.disturbance.at(t, k)
        u = self._u
        act, dist = self._plant_inputs(self.variant, u, w)
        z = np.concatenate((act, dist))
        zl = z.tolist()
        rec.t[k] = t
        rec.x[k] = x
        rec.u[k] = u
        rec.cmd_step[k] = self._cmd_step
        rec.cmd_status[k] = self._cmd_status
        rec.act[k] = act
        rec.dist[k] = dist
        rec.w[k] = w
        rec.failsafe[k] = failsafe
        rec.m = k + 1
        if k % RELEASE_EVERY == 0:   # rows long written: back to the page cache (late telemetry still lands)
            rec.release(k - 3 * RELEASE_EVERY, k - 2 * RELEASE_EVERY)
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
        ph["record"] += tf - t_in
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

    def _drain(self, until: Callable[[], bool], timeout_s: float) -> None:
        """Process incoming messages until ``until()`` or ``timeout_s`` (the last telemetry)."""
        deadline = time.monotonic() + timeout_s
        while not until():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return
            msg = self.link.recv(remaining)
            if msg is None:
                return
            self._on_message(msg, time.monotonic())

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
            msgs = codec.encode_state(k * h, k, x, self._command_age(k))
            t1 = pc()
            ph["encode"] += t1 - t0
            plan = faults.plan(k, "outgoing") if faults else None
            now = time.monotonic()
            if plan is None:
                self._transmit(k, msgs, 1, now)
            elif plan.drop:
                c["dropped_outgoing"] += 1
                rec.lost[k] = True
            elif plan.delay_periods(h) > 0:
                c["delayed_outgoing"] += 1
                heapq.heappush(self._outgoing, (k + plan.delay_periods(h), k, msgs, plan.copies))
            else:
                if plan.copies > 1:
                    c["duplicated_outgoing"] += plan.copies - 1
                self._transmit(k, msgs, plan.copies, now)
            while self._outgoing and self._outgoing[0][0] <= k:
                _, kk, mm, copies = heapq.heappop(self._outgoing)
                if copies > 1:
                    c["duplicated_outgoing"] += copies - 1
                self._transmit(kk, mm, copies, time.monotonic())
            t2 = pc()
            ph["send"] += t2 - t1
            # -- while the controller computes: everything that is not on the critical path
            self._flush_tlog()
            if k % 64 == 0:
                for s in [s for s in self._sent if s < k - 64]:
                    del self._sent[s]
                    replied.discard(s)
            if progress is not None and k % 50 == 0:
                progress(k, n)
            # -- wait for the replies to every state sent in this period
            t3 = pc()
            ph["tlog"] += t3 - t2
            parse0 = link.parse_time_s
            handle = 0.0
            awaiting = [s for s in self._sent_now if s not in replied]
            if awaiting:
                deadline = time.monotonic() + timeout
                while True:
                    if all(s in replied for s in awaiting):
                        break
                    remaining = deadline - time.monotonic()
                    if remaining <= 0:
                        break
                    # in slices when we own the process: a dead controller is noticed within 50 ms
                    msg = link.recv(min(remaining, slice_s))
                    if msg is None:
                        if self._controller_gone():
                            break
                        continue
                    tm = pc()
                    self._on_message(msg, time.monotonic())
                    handle += pc() - tm
                for s in awaiting:
                    if s not in replied:
                        c["timeouts"] += 1
                        c["deadline_misses"] += 1
                        rec.late[s] = True
            t4 = pc()
            dec = link.parse_time_s - parse0 + handle
            ph["decode"] += dec
            ph["wait"] += t4 - t3 - dec
            # the controller has answered and is idle: pose / heartbeat now cost it nothing
            self._send_extras(k, x)
            ph["extras"] += pc() - t4
            self._delivered_this_period = False
            self._deliver_due(k)
            why = self._check_silence(k)
            if why:
                self._enter_failsafe(k, why)
                self._run_tail(k, realtime=False, t0=0.0)
            self._apply(k, x, failsafe=False)   # accounts its own "record" and "fmu" time
        self._finish(n)

    def _finish(self, n: int) -> None:
        """After the last period: collect the telemetry still in flight (at most 0.2 s)."""
        rec = self.result.record
        last = max((s for s in self._replied if s not in self._lost_in), default=-1)
        if last >= 0:
            self._drain(lambda: rec.tel_flags[last] >= 0, 0.2)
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
            msgs = codec.encode_state(k * h, k, x, self._command_age(k))
            plan = faults.plan(k, "outgoing") if faults else None
            if plan is not None and plan.drop:
                c["dropped_outgoing"] += 1
                rec.lost[k] = True
            elif plan is not None and plan.delay_s > 0:
                c["delayed_outgoing"] += 1
                self._seq += 1
                heapq.heappush(self._outgoing, (start + plan.delay_s, self._seq, k, msgs, plan.copies))
            else:
                if plan is not None and plan.copies > 1:
                    c["duplicated_outgoing"] += plan.copies - 1
                self._transmit(k, msgs, 1 if plan is None else plan.copies, start)
            self._flush_tlog()
            self._delivered_this_period = False
            deadline = ts + h - guard
            while True:
                now = time.monotonic()
                while self._outgoing and self._outgoing[0][0] <= now:
                    _, _, kk, mm, copies = heapq.heappop(self._outgoing)
                    if copies > 1:
                        c["duplicated_outgoing"] += copies - 1
                    self._transmit(kk, mm, copies, now)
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

    # ------------------------------------------------------------------ shutdown
    def _shutdown(self, res: RunResult) -> None:
        """Disarm/status request (attached), stop the service, close FMU, link and logs. Never raises."""
        try:
            if self.link is not None and self._mod is not None and hasattr(self, "_acks"):
                while self.link.recv(0.0) is not None:
                    pass
                if self.scn.controller.address:   # attached: ask for its counters, leave it disarmed
                    self._named = {}
                    self._request(self._command_long(CMD_STATUS), lambda: "parse_exc" in self._named, 0.5)
                    self.link.send(self._command_long(CMD_ARM_DISARM, 0.0))
                if self._named:
                    res.controller_status = dict(self._named)
        except Exception:  # noqa: BLE001
            pass
        try:
            if self.controller is not None:
                status = self.controller.stop()
                if status is not None:
                    res.controller_status = status
        except Exception:  # noqa: BLE001
            pass
        try:
            if self.fmu is not None:
                self.fmu.close()
        except Exception as exc:  # noqa: BLE001
            res.warnings.append(f"closing the FMU: {exc}")
        if self.link is not None:
            res.link_counters = self.link.counters.as_dict()
            self.link.close()
        if self._tlog is not None:
            try:
                self._flush_tlog()
            finally:
                self._tlog.close()
        if self._fmu_log is not None:
            self._fmu_log.close()
        if self._signing is not None:
            self._signing.close()
        if getattr(self, "_lost_reason", None) and res.exit_code in (0, 3):
            res.exit_code, res.reason = 3, self._lost_reason
        if res.failsafe is None and res.exit_code == 3 and not res.reason:
            res.reason = "controller lost"


def _sleep_until(t: float, spin_s: float = 1.0e-3) -> None:
    """Sleep until ``spin_s`` before ``t`` (monotonic), then spin (p99 error of a few us)."""
    while True:
        remaining = t - time.monotonic()
        if remaining <= 0:
            return
        if remaining > spin_s:
            time.sleep(remaining - spin_s)


__all__ = ["ControllerLostError", "ControllerProcess", "FmuBinding", "FmuMappingError", "Orchestrator",
           "OrchestratorOptions", "PlantFmu", "PlantInputError", "PlantStepError", "RunError", "RunRecord",
           "RunResult", "UnsupportedScenarioError", "bind_fmu"]