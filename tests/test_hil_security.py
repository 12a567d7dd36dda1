"""The HIL link under attack (issue 12): no datagram ends the controller service, refused values
change nothing, and a run after (or during) the attack is byte-identical to a clean one."""
from __future__ import annotations

import math

import numpy as np
import pytest

from test_hil_support import SCENARIOS, Service, mrs_run, plant_fmu
from test_params import FUZZ_VALUES

SCENARIO = SCENARIOS / "paper_disturbed.yaml"
DURATION = 0.5
SETS = ("output.plots=false", "timing.timeout_s=5.0")


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return plant_fmu(tmp_path_factory)


@pytest.fixture(scope="module")
def clean(tmp_path_factory, fmu):
    """A clean lockstep run with a spawned controller: the reference timeseries."""
    out = tmp_path_factory.mktemp("clean") / "run"
    p = mrs_run(SCENARIO, out, *SETS, duration=DURATION, fmu=fmu)
    assert p.returncode == 0, p.stderr
    return out


def _gcs(svc):
    from interfaces import link, mavlink_dialect

    return link.MavlinkLink(link.LinkOptions(peer=svc.address, system_id=255, component_id=190)), mavlink_dialect.load()


def _param_list(gcs, mod, n: int) -> dict:
    gcs.send(mod.MAVLink_param_request_list_message(1, 191))
    got = {}
    while len(got) < n:
        m = gcs.recv_match("PARAM_VALUE", timeout=5.0)
        assert m is not None, f"only {len(got)} of {n} parameters"
        got[m.param_id] = m.param_value
    return got


def _fuzz_params(gcs, mod, table, original: dict) -> tuple[int, int]:
    """PARAM_SET every parameter to every fuzz value; a value the service accepts is set back.
    Returns (refused, accepted)."""
    refused = accepted = 0
    for spec in table:
        for v in FUZZ_VALUES:
            gcs.send(mod.MAVLink_param_set_message(1, 191, spec.id.encode(), v, mod.MAV_PARAM_TYPE_REAL32))
            echo = gcs.recv_match("PARAM_VALUE", timeout=5.0)
            assert echo is not None and echo.param_id == spec.id, (spec.id, v)
            if echo.param_value == original[spec.id] or (math.isnan(original[spec.id]) and math.isnan(echo.param_value)):
                refused += 1
                continue
            accepted += 1
            assert math.isfinite(v) and math.isfinite(echo.param_value), (spec.id, v, echo.param_value)
            gcs.send(mod.MAVLink_param_set_message(1, 191, spec.id.encode(), original[spec.id],
                                                   mod.MAV_PARAM_TYPE_REAL32))
            back = gcs.recv_match("PARAM_VALUE", timeout=5.0)
            assert back is not None and back.param_value == original[spec.id], spec.id
    return refused, accepted


def _fuzz_commands(gcs, mod) -> int:
    """Every COMMAND_LONG parameter of every command the service knows (and one it does not) set to
    every fuzz value; each is answered with a COMMAND_ACK. Returns how many."""
    from controller_service.service import CMD_ARM_DISARM, CMD_RESET, CMD_SET_MODE, CMD_STATUS

    n = 0
    for cmd in (CMD_ARM_DISARM, CMD_RESET, CMD_STATUS, CMD_SET_MODE, 12345):
        for pos in range(7):
            for v in FUZZ_VALUES:
                p = [0.0] * 7
                p[pos] = v
                gcs.send(mod.MAVLink_command_long_message(1, 191, cmd, 0, *p))
                ack = gcs.recv_match("COMMAND_ACK", timeout=5.0)
                assert ack is not None and ack.command == cmd, (cmd, pos, v)
                n += 1
    return n


def test_fuzz_every_parameter_and_command_then_run_is_byte_identical(tmp_path, fmu, clean):
    """Every parameter x {NaN, +-inf, +-1e30, 0, -1, 1e-45, huge integers, ...} and every
    COMMAND_LONG parameter, disarmed and armed: the service stays up, no exception reaches its
    message boundary, its parameters end as they began, and a HIL run attached to it afterwards
    gives the clean run's timeseries.csv byte for byte."""
    from controller_service.service import CMD_ARM_DISARM, PARAMS

    svc = Service("--params", str(SCENARIO), log=tmp_path / "controller.log")
    gcs, mod = _gcs(svc)
    try:
        original = _param_list(gcs, mod, len(PARAMS))
        refused, accepted = _fuzz_params(gcs, mod, PARAMS, original)
        assert refused > 5 * accepted and accepted > 0
        gcs.send(mod.MAVLink_command_long_message(1, 191, CMD_ARM_DISARM, 0, 1.0, 0, 0, 0, 0, 0, 0))
        assert gcs.recv_match("COMMAND_ACK", timeout=5.0).result == mod.MAV_RESULT_ACCEPTED
        structural = [s for s in PARAMS if s.structural]
        r_armed, a_armed = _fuzz_params(gcs, mod, structural, original)
        assert a_armed == 0 and r_armed == len(structural) * len(FUZZ_VALUES)
        n_cmd = _fuzz_commands(gcs, mod)
        assert n_cmd == 5 * 7 * len(FUZZ_VALUES)
        assert svc.proc.poll() is None
        assert _param_list(gcs, mod, len(PARAMS)) == original
        out = tmp_path / "after"
        p = mrs_run(SCENARIO, out, *SETS, f"controller.address={svc.url}", duration=DURATION, fmu=fmu)
        assert p.returncode == 0, p.stderr
        assert svc.proc.poll() is None
    finally:
        gcs.close()
        status = svc.stop()
    assert status["handler_errors"] == 0 and status["law_errors"] == 0
    sent = (len(PARAMS) + len(structural)) * len(FUZZ_VALUES) + accepted     # fuzz + set-backs
    assert status["params_rejected"] + status["params_set"] == sent
    assert (out / "timeseries.csv").read_bytes() == (clean / "timeseries.csv").read_bytes()


_ATTACK_RUN = r'''
import json, os, socket, subprocess, sys, threading, time
import numpy as np
from interfaces import codec, contract, link
from cosim.orchestrator import OrchestratorOptions
from cosim.runner import run_scenario

state = {{"forged_cmd": 0, "forged_state": 0}}

def attack(orch_addr, ctrl_addr):
    # another local process: its own socket, the controller's and the plant's ids
    fake_ctrl = link.MavlinkLink(link.LinkOptions(peer=orch_addr, system_id=1, component_id=191))
    fake_plant = link.MavlinkLink(link.LinkOptions(peer=ctrl_addr, system_id=1, component_id=1))
    x = np.array(contract.X0_DEFAULT)
    k0 = state["k"]
    for i in range(60):
        k = k0 + i
        fake_ctrl.send(codec.encode_command(k * 0.005, k, np.array([9.0, 0, 9.0, 0, 5.0, 5.0, 5.0])))
        state["forged_cmd"] += 1
        for step in (2**32 - 1, 0, k + 1):
            fake_plant.send_many(codec.encode_state(step * 0.005, step, x))
            state["forged_state"] += 1
        time.sleep(0.001)
    fake_ctrl.close(); fake_plant.close()

def on_step(k, orch):
    if k == 20 and "thread" not in state:
        state["k"] = k
        state["thread"] = threading.Thread(target=attack, args=(orch.link.address, orch.link.peer))
        state["thread"].start()
    if k == 80 and "thread" in state:
        state["thread"].join(30)
{second}
o = run_scenario({scenario!r}, {out!r}, duration_s={duration}, overrides={overrides!r},
                 options=OrchestratorOptions(on_step=on_step))
s = o.summary
print(json.dumps({{"exit": o.exit_code, "reason": o.reason, "state": {{k: v for k, v in state.items() if k != "thread"}},
                  "orch": s["link_counters"], "ctrl": s["controller_status"], "foreign": s.get("foreign_frames"),
                  "warnings": s["warnings"]}}))
sys.stdout.flush()
os._exit(0)
'''


def test_forged_commands_and_states_from_another_process_change_nothing(tmp_path, fmu, clean):
    """Unsigned link (``link.signing: off``): while a lockstep run goes on, another local process
    sends ACTUATOR_COMMANDs for the coming steps to the orchestrator (with the controller's ids)
    and PLANT_STATEs of steps 2^32-1, 0 and k+1 to the controller (with the plant's ids). The
    orchestrator accepts commands only from the controller it handshook with, the controller
    states only from the session's plant: every forged frame is dropped and counted, summary.json
    reports them, the timeseries is byte-identical to the clean run."""
    from test_hil_support import run_python

    out = tmp_path / "attacked"
    over = {"plant.fmu": str(fmu), "output.plots": False, "timing.timeout_s": 5.0, "link.signing": "off"}
    r = run_python(_ATTACK_RUN.format(second="", scenario=str(SCENARIO), out=str(out), duration=DURATION, overrides=over))
    assert r["exit"] == 0, r["reason"]
    assert r["state"]["forged_cmd"] == 60 and r["state"]["forged_state"] == 180
    assert r["orch"]["foreign"] == 60 and r["foreign"] == 60
    assert any("60 frames from other senders" in w for w in r["warnings"])
    assert r["ctrl"]["foreign_states"] == 360    # every forged state half arrived and was dropped
    assert (out / "timeseries.csv").read_bytes() == (clean / "timeseries.csv").read_bytes()


def test_signing_is_on_by_default_and_the_key_never_outlives_the_run(tmp_path, fmu, clean):
    """Default (``link.signing: on``): the spawned controller gets a per-run key; forged unsigned
    frames are rejected as unsigned on both sides; the key file is gone after the run and appears
    in no output; the timeseries is the clean run's."""
    import glob
    import tempfile

    from test_hil_support import run_python

    out = tmp_path / "signed"
    over = {"plant.fmu": str(fmu), "output.plots": False, "timing.timeout_s": 5.0}
    keys_before = set(glob.glob(f"{tempfile.gettempdir()}/mrs-key-*"))   # other runs on this machine may hold theirs
    r = run_python(_ATTACK_RUN.format(second="", scenario=str(SCENARIO), out=str(out), duration=DURATION, overrides=over))
    assert r["exit"] == 0, r["reason"]
    assert r["orch"]["unsigned"] == 60 and r["orch"]["foreign"] == 0
    log = (out / "controller.log").read_text()
    assert "signing on" in log
    assert not set(glob.glob(f"{tempfile.gettempdir()}/mrs-key-*")) - keys_before
    assert not [p.name for p in out.iterdir() if "key" in p.name]
    assert (out / "timeseries.csv").read_bytes() == (clean / "timeseries.csv").read_bytes()


def test_a_second_orchestrator_attaching_to_a_busy_service_is_refused(tmp_path, fmu, clean):
    """Run A attached to a service; at step 30 run B attaches to the same service: B's reset is
    refused with a clear reason (exit 3, 'busy: armed by ...'), A's run is unaffected (its
    timeseries byte-identical to the clean run)."""
    from test_hil_support import run_python

    svc = Service("--params", str(SCENARIO), log=tmp_path / "controller.log")
    try:
        second = (
            "def on_step(k, orch, _first=on_step):\n"
            "    if k == 30 and 'b' not in state:\n"
            f"        p = subprocess.run([sys.executable, '-m', 'mrs.cli', 'run', {str(SCENARIO)!r}, '--out', {str(tmp_path / 'b')!r},\n"
            f"                            '--duration', '0.5', '--quiet', '--set', 'plant.fmu={fmu}', '--set', 'controller.address={svc.url}',\n"
            "                            '--set', 'output.plots=false'], capture_output=True, text=True)\n"
            "        state['b'] = [p.returncode, p.stderr]\n")
        over = {"plant.fmu": str(fmu), "output.plots": False, "timing.timeout_s": 5.0,
                "controller.address": svc.url}
        code = _ATTACK_RUN.replace("    if k == 20 and", "    if False and")
        r = run_python(code.format(second=second, scenario=str(SCENARIO), out=str(tmp_path / "a"), duration=DURATION,
                                   overrides=over))
        assert svc.proc.poll() is None
    finally:
        status = svc.stop()
    assert r["exit"] == 0, r["reason"]
    b_code, b_err = r["state"]["b"]
    assert b_code == 3 and "refused the reset command" in b_err and "busy: armed by udp:127.0.0.1:" in b_err, b_err
    assert status["busy_refusals"] >= 1
    assert (tmp_path / "a" / "timeseries.csv").read_bytes() == (clean / "timeseries.csv").read_bytes()


def test_a_ground_station_fuzzing_mid_run_changes_nothing(tmp_path, fmu, clean):
    """Issue 12's probe: PARAM_SET VARIANT/LAW/ADAPTATION/ATT_REF_DERIV = +-inf, C1 = 0,
    REF_A_0 = 1e30 and MAV_CMD_DO_SET_MODE with param2 inf/NaN, sent to an attached service in
    the middle of a run, used to end the service (exit 3, the vehicle fell). Now every one is
    refused, the service stays up and the run is byte-identical to the clean one."""
    from test_hil_support import run_python

    svc = Service("--params", str(SCENARIO), log=tmp_path / "controller.log")
    try:
        second = (
            "def on_step(k, orch, _first=on_step):\n"
            "    if k == 30 and 'gcs' not in state:\n"
            "        from interfaces import mavlink_dialect\n"
            "        mod = mavlink_dialect.load()\n"
            f"        gcs = link.MavlinkLink(link.LinkOptions(peer=('127.0.0.1', {svc.port}), system_id=255, component_id=190))\n"
            "        inf, nan = float('inf'), float('nan')\n"
            "        for pid, v in (('VARIANT', inf), ('LAW', -inf), ('ADAPTATION', inf), ('ATT_REF_DERIV', -inf),\n"
            "                       ('C1', 0.0), ('REF_A_0', 1e30), ('THETA_LO_0', 6.0), ('C_W', nan)):\n"
            "            gcs.send(mod.MAVLink_param_set_message(1, 191, pid.encode(), v, mod.MAV_PARAM_TYPE_REAL32))\n"
            "        for v in (inf, nan):\n"
            "            gcs.send(mod.MAVLink_command_long_message(1, 191, 176, 0, 0, v, 0, 0, 0, 0, 0))\n"
            "        gcs.send(mod.MAVLink_command_long_message(1, 191, 31010, 0, 0, 0, 0, 0, 0, 0, 0))   # reset\n"
            "        acks = [gcs.recv_match('COMMAND_ACK', timeout=2.0) for _ in range(3)]\n"
            "        state['gcs'] = [a.result if a is not None else None for a in acks]\n"
            "        gcs.close()\n")
        over = {"plant.fmu": str(fmu), "output.plots": False, "timing.timeout_s": 5.0, "controller.address": svc.url}
        code = _ATTACK_RUN.replace("    if k == 20 and", "    if False and")
        r = run_python(code.format(second=second, scenario=str(SCENARIO), out=str(tmp_path / "a"), duration=DURATION,
                                   overrides=over))
        assert svc.proc.poll() is None
    finally:
        status = svc.stop()
    assert r["exit"] == 0, r["reason"]
    # DO_SET_MODE inf / NaN: DENIED (not a variant index); the reset: TEMPORARILY_REJECTED (busy)
    assert r["state"]["gcs"] == [2, 2, 1]
    assert status["params_rejected"] == 8 and status["params_set"] == 0 and status["handler_errors"] == 0
    assert (tmp_path / "a" / "timeseries.csv").read_bytes() == (clean / "timeseries.csv").read_bytes()
