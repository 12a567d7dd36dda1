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

import math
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

from .controller_process import ControllerProcess, release_early_controller
from .errors import (ControllerLostError, FmuMappingError, PlantInputError, PlantStepError, RunError,
                     UnsupportedScenarioError)
from .fmu_host import FmuBinding, PlantFmu, bind_fmu
from .link_routes import LinkRoutes
from .record import RunRecord, RunResult
from .stepping import SteppingLoops

_U_F = contract.input_slice("u_f")   # of the ACTUATOR_COMMAND's u



@dataclass
class OrchestratorOptions:
    """Knobs of a run that are not part of the scenario.

    spin_s: how long the link may busy-poll while waiting for a command before it sleeps
    (``LinkOptions.spin_s``), in lockstep only (realtime paces itself: ``_sleep_until``), and only
    while no other task wants a CPU: spinning saves the wake-ups on free CPUs and backs off as soon
    as another task competes (``interfaces/spin.py``; docs/hil.md, "Spinning on a free CPU"). failsafe_tail_s: simulated
    time run under the failsafe after the controller is lost. pose_every: send ATTITUDE_QUATERNION + LOCAL_POSITION_NED with every n-th state (0: never).
    realtime_guard_s: realtime: the command deadline is this long before the next period (time for
    the FMU step). on_step(k, orchestrator): called at the start of each period (tests, faults).
    progress(k, n): called every 50 periods. controller_args: extra ``serve`` arguments.
    controller_spin_s: the spawned service's busy-poll (``serve --spin-us``), under the same rule,
    in lockstep only (in realtime it waits most of a period for the next state, longer than any
    useful spin, and gets 0). An attached service keeps its own ``--spin-us``.
    """

    spin_s: float = 1.0e-3
    controller_spin_s: float = 1.0e-3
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
class Orchestrator(SteppingLoops, LinkRoutes):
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
                         signing_key_file=key, signing_link_id=0,
                         spin_s=self.opts.spin_s if self.mode == "lockstep" else 0.0)
        self.link = MavlinkLink(lo)
        from cosim.latency import LockstepLatency, stamp
        from interfaces.tlog import TlogWriter, link_direction_id, now_usec

        latency = LockstepLatency(self.result.record.latency_us)   # the definition mrs inspect uses
        pending = self._tlog_pending if self.opts.write_tlog else None
        if pending is not None:
            self._tlog = TlogWriter(self.out / "telemetry.tlog")
        ids = {"tx": link_direction_id(0, "tx"), "rx": link_direction_id(0, "rx")}

        self._latency = latency

        self._tx_states = []

        def hook(direction: str, frame: bytes, msg: Any) -> None:
            t = stamp(now_usec())
            if msg is not None:
                latency.on_frame(direction, msg, t)
            elif direction == "tx" and self._tx_states:   # a state half sent from values (stepping._transmit)
                latency.on_state_sent(*self._tx_states.pop(0), t)
            self._hook_stamp = t      # (a routed frame: its route takes the stamp, cosim/link_routes.py)
            if pending is not None:
                pending.append((frame, ids[direction], t))   # stamped now, written while waiting

        self.link.add_hook(hook)

    def _spawn_controller(self) -> None:
        """Start the controller service process (unless attaching to one); _start_controller waits for it."""
        from interfaces.controller_params import write_params_file

        if self.scn.controller.address:
            release_early_controller()   # (mrs run started one before it knew; not needed)
            return
        pfile = write_params_file(self.out / "controller_params.json", self.params, self.scn.plant.parameter_values())
        spin_s = self.opts.controller_spin_s if self.mode == "lockstep" else 0.0
        argv = [self.opts.python, "-m", "controller_service.cli", "serve", "--listen", "udp:127.0.0.1:0",
                "--params", str(pfile), "--spin-us", f"{spin_s * 1e6:g}"]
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
            self._on_command(msg.step, msg.time_s, msg.cycle_time_us, int(msg.status),
                             lambda: self._decode_u(msg), now)
        elif t == "CONTROLLER_TELEMETRY":
            self._on_telemetry(msg.step, msg.position_error, msg.joint_error, msg.attitude_error, msg.theta_hat,
                               msg.s_w, msg.hg_bound, msg.flags)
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

    # ------------------------------------------------------------------ shutdown
    def _shutdown(self, res: RunResult) -> None:
        """Disarm/status request (attached), stop the service, close FMU, link and logs. Never raises."""
        try:
            if self.link is not None and self._mod is not None and hasattr(self, "_acks"):
                self.link.drain()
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
            res.link_counters = self.link.counts()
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


__all__ = ["ControllerLostError", "ControllerProcess", "FmuBinding", "FmuMappingError", "Orchestrator",
           "OrchestratorOptions", "PlantFmu", "PlantInputError", "PlantStepError", "RunError", "RunRecord",
           "RunResult", "UnsupportedScenarioError", "bind_fmu"]