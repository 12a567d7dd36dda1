"""The controller service as a ground station and a plant see it: PARAM protocol, COMMAND_LONG,
TIMESYNC, repeated / NaN states, reset. The service runs as its own process; the ground station is
pymavlink's mavutil (what MAVProxy and friends use), the plant an ``interfaces.link`` endpoint on
another port of the same service."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from test_hil_support import Service

T = 0.005


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    from interfaces import link, mavlink_dialect

    mavutil = mavlink_dialect.use_with_mavutil()
    svc = Service(log=tmp_path_factory.mktemp("gcs") / "controller.log")
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{svc.port}", source_system=255, source_component=190,
                                     dialect="mrs_cosim")
    plant = link.MavlinkLink(link.LinkOptions(peer=svc.address, system_id=1, component_id=1))
    yield svc, gcs, plant, mavlink_dialect.load()
    plant.close()
    gcs.close()
    if svc.proc.poll() is None:
        svc.stop()


def _state(k: int) -> np.ndarray:
    from interfaces import contract

    x = np.array(contract.X0_DEFAULT)
    x[contract.STATE_INDEX["rho1_x"]] = x[contract.STATE_INDEX["rho2_x"]] = 0.01 * k
    x[contract.STATE_INDEX["delta_2"]] = 0.02 * k
    return x


def _exchange(plant, k: int, x=None, t=None):
    from interfaces import codec

    plant.send_many(codec.encode_state(k * T if t is None else t, k, _state(k) if x is None else x))
    m = plant.recv_match("ACTUATOR_COMMAND", timeout=5.0)
    assert m is not None, f"no command for step {k}"
    return codec.decode_command(m)


def _ack(gcs, mod, command, *params):
    p = list(params) + [0.0] * (7 - len(params))
    gcs.mav.command_long_send(1, 191, command, 0, *p)
    m = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
    assert m is not None and m.command == command
    return m.result


def test_ground_station_lists_sets_and_commands(setup):
    from controller_service.aerial import AerialManipulatorLaw, ControllerParams
    from controller_service.service import CMD_ARM_DISARM, CMD_RESET, CMD_SET_MODE, CMD_STATUS, PARAMS
    from interfaces.codec import StatusFlag

    svc, gcs, plant, mod = setup
    gcs.mav.heartbeat_send(mod.MAV_TYPE_GCS, mod.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
    assert hb is not None and hb.type == mod.MAV_TYPE_ONBOARD_CONTROLLER
    assert not hb.base_mode & mod.MAV_MODE_FLAG_SAFETY_ARMED            # starts disarmed

    # --- list every parameter
    gcs.mav.param_request_list_send(1, 0)      # mavutil ground stations often use component 0
    got = {}
    while len(got) < len(PARAMS):
        m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
        assert m is not None, f"only {len(got)} of {len(PARAMS)} parameters"
        assert m.param_count == len(PARAMS)
        got[m.param_index] = (m.param_id, m.param_value, m.param_type)
    assert [got[i][0] for i in range(len(PARAMS))] == [s.id for s in PARAMS]
    by_id = {v[0]: v for v in got.values()}
    assert by_id["C_W"][1] == pytest.approx(0.1, rel=1e-7) and by_id["C_W"][2] == mod.MAV_PARAM_TYPE_REAL32
    assert by_id["VARIANT"][1] == 0.0 and by_id["VARIANT"][2] == mod.MAV_PARAM_TYPE_INT32
    gcs.mav.param_request_read_send(1, 191, b"K_P", -1)
    m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
    assert m.param_id == "K_P" and m.param_value == 0.75

    # --- arm, then the plant gets the law's commands (bit-identical to the law in-process)
    assert _ack(gcs, mod, CMD_ARM_DISARM, 1.0) == mod.MAV_RESULT_ACCEPTED
    law = AerialManipulatorLaw(ControllerParams())
    st = law.initial_state()
    for k in range(3):
        c = _exchange(plant, k)
        u, st, _ = law.step(k * T, _state(k), st)
        assert c.step == k and np.array_equal(c.u, u) and c.status & StatusFlag.ARMED

    # --- set a gain: the next command uses it (same controller state, new law)
    gcs.mav.param_set_send(1, 191, b"C_W", 0.3, mod.MAV_PARAM_TYPE_REAL32)
    m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
    assert m.param_id == "C_W" and m.param_value == pytest.approx(0.3, rel=1e-7)
    c3 = _exchange(plant, 3)
    law_new = AerialManipulatorLaw(replace(ControllerParams(), c_w=0.3))
    u_new, st_new, _ = law_new.step(3 * T, _state(3), st)
    u_old, _, _ = law.step(3 * T, _state(3), st)
    assert np.array_equal(c3.u, u_new) and not np.allclose(c3.u, u_old, rtol=0, atol=1e-9)
    # --- a repeated state gets the same answer, the law is not stepped twice (checked before the
    # variant switch below, which rebuilds the law and so may answer a repeated step afresh)
    c3b = _exchange(plant, 3)
    assert np.array_equal(c3b.u, c3.u)

    # --- a gain the design rejects, a read-only one, an unknown one: refused, old value echoed
    gcs.mav.param_set_send(1, 191, b"K_P", 1.0, mod.MAV_PARAM_TYPE_REAL32)
    m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
    assert m.param_id == "K_P" and m.param_value == 0.75
    txt = gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=5)
    assert txt is not None and "rejected" in txt.text
    gcs.mav.param_set_send(1, 191, b"RATE_HZ", 400.0, mod.MAV_PARAM_TYPE_REAL32)
    m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
    assert m.param_id == "RATE_HZ" and m.param_value == 200.0

    # --- commands: unknown -> UNSUPPORTED; variant switch as the dialect allows; status report
    assert _ack(gcs, mod, 12345) == mod.MAV_RESULT_UNSUPPORTED
    has_wrench = "wrench" in mod.MAVLink_actuator_command_message.fieldnames
    assert _ack(gcs, mod, CMD_STATUS) == mod.MAV_RESULT_ACCEPTED
    counters = {}
    while "parse_exc" not in counters:
        m = gcs.recv_match(type="NAMED_VALUE_INT", blocking=True, timeout=5)
        assert m is not None
        counters[m.name] = m.value
    assert counters["states"] == 5 and counters["par_set"] == 1 and counters["par_rej"] == 2   # steps 0-3 and the repeat of 3

    # --- TIMESYNC
    gcs.mav.timesync_send(0, 424242)
    m = gcs.recv_match(type="TIMESYNC", blocking=True, timeout=5)
    assert m.ts1 == 424242 and m.tc1 > 0

    # --- a NaN state: failsafe (hold the last command), flagged
    x = _state(4)
    x[5] = np.nan
    c4 = _exchange(plant, 4, x=x)
    assert c4.status & StatusFlag.FAILSAFE and c4.status & StatusFlag.NONFINITE_INPUT
    assert np.array_equal(c4.u, c3.u)
    # --- disarm: idle command, armed bit clear
    assert _ack(gcs, mod, CMD_ARM_DISARM, 0.0) == mod.MAV_RESULT_ACCEPTED
    c5 = _exchange(plant, 5)
    assert not c5.status & StatusFlag.ARMED and np.array_equal(c5.u, np.zeros(7))
    # --- reset + arm: a new run from step 0 equals a fresh law with the current gains
    assert _ack(gcs, mod, CMD_RESET) == mod.MAV_RESULT_ACCEPTED
    assert _ack(gcs, mod, CMD_ARM_DISARM, 1.0) == mod.MAV_RESULT_ACCEPTED
    c0 = _exchange(plant, 0)
    u0, _, _ = law_new.step(0.0, _state(0), law_new.initial_state())
    assert np.array_equal(c0.u, u0)
    # --- variant switch (last: it rebuilds the law, so nothing is held or cached across it):
    # refused while armed (it selects an algorithm), done once disarmed
    assert _ack(gcs, mod, CMD_SET_MODE, 0.0, 1.0) == mod.MAV_RESULT_TEMPORARILY_REJECTED
    assert _ack(gcs, mod, CMD_ARM_DISARM, 0.0) == mod.MAV_RESULT_ACCEPTED
    res = _ack(gcs, mod, CMD_SET_MODE, 0.0, 1.0)
    assert res == (mod.MAV_RESULT_ACCEPTED if has_wrench else mod.MAV_RESULT_UNSUPPORTED)
    if has_wrench:
        assert _ack(gcs, mod, CMD_SET_MODE, 0.0, 0.0) == mod.MAV_RESULT_ACCEPTED

    status = svc.stop()
    assert status["repeated_states"] == 1 and status["nonfinite_states"] == 1 and status["params_set"] == 1
    assert status["law_steps"] == 5 and status["command_long"] == 9 + has_wrench and status["timesync"] == 1


def test_paced_service_answers_the_newest_state_on_its_own_schedule(tmp_path):
    """``--paced``: own 200 Hz ticks; a burst of states gets one answer, for the newest."""
    from interfaces import codec, link

    svc = Service("--paced", "--armed", log=tmp_path / "paced.log")
    plant = link.MavlinkLink(link.LinkOptions(peer=svc.address, system_id=1, component_id=1))
    try:
        for k in range(10):                      # faster than the schedule
            plant.send_many(codec.encode_state(k * T, k, _state(k)))
        first = plant.recv_match("ACTUATOR_COMMAND", timeout=5.0)
        assert first is not None and first.step == 9
        assert plant.recv_match("ACTUATOR_COMMAND", timeout=0.05) is None
        steps, t0 = [], None
        import time

        for k in range(10, 30):                  # one state per period: one answer per state
            plant.send_many(codec.encode_state(k * T, k, _state(k)))
            m = plant.recv_match("ACTUATOR_COMMAND", timeout=1.0)
            assert m is not None
            steps.append(m.step)
            t0 = t0 or time.monotonic()
        assert steps == list(range(10, 30))
        assert time.monotonic() - t0 >= 19 * 0.005 * 0.9   # paced: not faster than the schedule
    finally:
        plant.close()
        status = svc.stop()
    assert status["skipped_states"] == 9 and status["law_steps"] == 21 and status["ticks"] > 20
