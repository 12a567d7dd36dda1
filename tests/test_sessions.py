"""Sessions of the controller service (issue 12): only the peer that armed it starts or steers a run,
its states come from one address, and a state whose step jumps outside the window is rejected."""
from __future__ import annotations

import numpy as np
import pytest

T = 0.005


@pytest.fixture()
def rig():
    """An in-process service, an owner (ground station / orchestrator), a plant and an intruder."""
    from controller_service.aerial import ControllerParams
    from controller_service.service import ControllerService, ServiceOptions
    from interfaces import link, mavlink_dialect

    svc = ControllerService(ControllerParams(), options=ServiceOptions(heartbeat_hz=0.0))

    def peer(sysid, comp):
        return link.MavlinkLink(link.LinkOptions(peer=svc.address, system_id=sysid, component_id=comp))
    peers = {"owner": peer(255, 190), "plant": peer(1, 1), "intruder": peer(1, 1), "other_gcs": peer(255, 190)}
    mod = mavlink_dialect.load()

    def pump(timeout=0.3):
        m = svc.link.recv(timeout)
        while m is not None:
            svc.handle(m)
            m = svc.link.recv(0.0)
    yield svc, peers, mod, pump
    for p in peers.values():
        p.close()
    svc.close()


def _state(k: int) -> np.ndarray:
    from interfaces import contract

    x = np.array(contract.X0_DEFAULT)
    x[contract.STATE_INDEX["rho1_x"]] = x[contract.STATE_INDEX["rho2_x"]] = 0.01 * k
    return x


def _command(rig, who, cmd, *params):
    svc, peers, mod, pump = rig
    p = list(params) + [0.0] * (7 - len(params))
    peers[who].send(mod.MAVLink_command_long_message(1, 191, cmd, 0, *p))
    pump()
    ack = peers[who].recv_match("COMMAND_ACK", timeout=1.0)
    assert ack is not None and ack.command == cmd
    return ack.result


def _text(link) -> str:
    parts = []
    m = link.recv_match("STATUSTEXT", timeout=0.3)
    while m is not None:
        parts.append(m.text)
        m = link.recv_match("STATUSTEXT", timeout=0.05)
    return "".join(parts)


def _send_state(rig, who, k, t=None):
    from interfaces import codec

    svc, peers, mod, pump = rig
    peers[who].send_many(codec.encode_state(k * T if t is None else t, k, _state(k)))
    pump()
    m = peers[who].recv_match("ACTUATOR_COMMAND", timeout=0.2)
    return None if m is None else codec.decode_command(m)


def test_a_second_peer_cannot_reset_arm_or_set_a_busy_service(rig):
    from controller_service.service import CMD_ARM_DISARM, CMD_RESET

    svc, peers, mod, pump = rig
    assert _command(rig, "owner", CMD_ARM_DISARM, 1.0) == mod.MAV_RESULT_ACCEPTED
    for cmd, params in ((CMD_RESET, ()), (CMD_ARM_DISARM, (1.0,)), (CMD_ARM_DISARM, (0.0,))):
        assert _command(rig, "other_gcs", cmd, *params) == mod.MAV_RESULT_TEMPORARILY_REJECTED
        text = _text(peers["other_gcs"])
        assert "busy: armed by udp:127.0.0.1:" in text and "system 255, component 190" in text
    peers["other_gcs"].send(mod.MAVLink_param_set_message(1, 191, b"C_W", 0.3, mod.MAV_PARAM_TYPE_REAL32))
    pump()
    assert peers["other_gcs"].recv_match("PARAM_VALUE", timeout=1.0).param_value == np.float32(0.1)
    assert svc.params.c_w == 0.1 and svc.armed and svc.counters.busy_refusals == 4
    # the owner may; once disarmed, anyone may start a run
    assert _command(rig, "owner", CMD_RESET) == mod.MAV_RESULT_ACCEPTED
    assert _command(rig, "owner", CMD_ARM_DISARM, 0.0) == mod.MAV_RESULT_ACCEPTED
    assert _command(rig, "other_gcs", CMD_RESET) == mod.MAV_RESULT_ACCEPTED
    assert _command(rig, "other_gcs", CMD_ARM_DISARM, 1.0) == mod.MAV_RESULT_ACCEPTED


def test_a_lapsed_session_can_be_taken_over(rig, monkeypatch):
    from controller_service import service as service_mod
    from controller_service.service import CMD_RESET, CMD_ARM_DISARM

    svc, peers, mod, pump = rig
    assert _command(rig, "owner", CMD_ARM_DISARM, 1.0) == mod.MAV_RESULT_ACCEPTED
    monkeypatch.setattr(service_mod, "SESSION_TTL_S", 0.0)
    assert _command(rig, "other_gcs", CMD_RESET) == mod.MAV_RESULT_ACCEPTED


def test_states_from_another_address_are_dropped_while_armed(rig):
    """The plant that sends the first state after arming is the session's; a forged state from
    another socket (same ids) is dropped and the law's sequence is the clean one."""
    from controller_service.aerial import AerialManipulatorLaw, ControllerParams
    from controller_service.service import CMD_ARM_DISARM

    svc, peers, mod, pump = rig
    assert _command(rig, "owner", CMD_ARM_DISARM, 1.0) == mod.MAV_RESULT_ACCEPTED
    law = AerialManipulatorLaw(ControllerParams())
    st = law.initial_state()
    for k in range(6):
        if k == 3:
            assert _send_state(rig, "intruder", 3) is None        # forged: no answer, nothing stepped
        c = _send_state(rig, "plant", k)
        u, st, _ = law.step(k * T, _state(k), st)
        assert c is not None and c.step == k and np.array_equal(c.u, u)
    assert svc.counters.foreign_states == 2 and svc.counters.law_steps == 6   # both halves of the forged state


@pytest.mark.parametrize("bad_step", [2**32 - 1, 0, 500])
def test_a_state_outside_the_step_window_is_rejected_not_adopted(rig, bad_step):
    """PLANT_STATE step 2^32-1 (would make every genuine state stale), step 0 mid-run (would reset
    the controller), a jump of 500 steps (window: 200 at 200 Hz): each rejected, the genuine run
    goes on with the clean commands."""
    from controller_service.aerial import AerialManipulatorLaw, ControllerParams
    from controller_service.service import CMD_ARM_DISARM

    svc, peers, mod, pump = rig
    assert _command(rig, "owner", CMD_ARM_DISARM, 1.0) == mod.MAV_RESULT_ACCEPTED
    law = AerialManipulatorLaw(ControllerParams())
    st = law.initial_state()
    for k in range(8):
        if k == 4:
            assert _send_state(rig, "plant", bad_step, t=bad_step * T) is None
        c = _send_state(rig, "plant", k)
        u, st, _ = law.step(k * T, _state(k), st)
        assert c is not None and c.step == k and np.array_equal(c.u, u), k
    assert svc.counters.new_runs == 0 and svc.counters.law_steps == 8
    assert svc.counters.jumped_states + svc.counters.stale_states == 1


def test_the_first_state_of_a_run_must_be_near_step_0(rig):
    from controller_service.service import CMD_ARM_DISARM

    svc, peers, mod, pump = rig
    assert _command(rig, "owner", CMD_ARM_DISARM, 1.0) == mod.MAV_RESULT_ACCEPTED
    assert _send_state(rig, "plant", 2**32 - 1, t=1.0) is None
    assert svc.counters.jumped_states == 1
    assert _send_state(rig, "plant", 0) is not None


def test_step_0_while_disarmed_still_starts_a_new_run(rig):
    svc, peers, mod, pump = rig
    for k in (0, 1, 2, 0):
        assert _send_state(rig, "plant", k) is not None
    assert svc.counters.new_runs == 1


def test_link_restricted_to_its_session_peer_drops_and_counts_the_rest():
    """The orchestrator's side: once restricted to the controller it handshook with, frames from
    another address, or with other system/component ids from the right address, are dropped and
    counted as ``foreign``; a forged datagram never redirects where the link sends."""
    from interfaces import codec, link

    orch = link.MavlinkLink(link.LinkOptions(system_id=1, component_id=1))
    ctrl = link.MavlinkLink(link.LinkOptions(peer=orch.address, system_id=1, component_id=191))
    forger = link.MavlinkLink(link.LinkOptions(peer=orch.address, system_id=1, component_id=191))
    wrong_ids = link.MavlinkLink(link.LinkOptions(peer=orch.address, system_id=1, component_id=1))
    try:
        orch.restrict(ctrl.address, 1, 191)
        u = np.arange(7.0)
        forger.send(codec.encode_command(0.0, 0, u + 100.0))
        assert orch.recv(0.2) is None
        ctrl.send(codec.encode_command(0.0, 0, u))
        m = orch.recv(0.5)
        assert m is not None and np.array_equal(codec.decode_command(m).u, u) and m._mrs_addr == ctrl.address
        assert orch.counters.foreign == 1 and orch.peer == ctrl.address
        # same address, other ids: also foreign (a second endpoint behind the peer's port cannot exist,
        # so exercise it through the ids of a frame from the right socket)
        ctrl.mav.srcComponent = 1
        ctrl.send(codec.encode_command(0.0, 1, u))
        assert orch.recv(0.2) is None and orch.counters.foreign == 2
        wrong_ids.send(codec.encode_command(0.0, 2, u))
        assert orch.recv(0.2) is None and orch.counters.foreign == 3 and orch.peer == ctrl.address
    finally:
        for lk in (orch, ctrl, forger, wrong_ids):
            lk.close()


def test_a_peer_set_by_the_caller_is_not_redirected_by_a_datagram():
    from interfaces import codec, link

    a = link.MavlinkLink(link.LinkOptions())
    b = link.MavlinkLink(link.LinkOptions(peer=a.address))
    c = link.MavlinkLink(link.LinkOptions(peer=a.address))
    try:
        a.peer = b.address
        c.send(codec.encode_heartbeat(6))
        assert a.recv(0.5) is not None and a.peer == b.address
    finally:
        for lk in (a, b, c):
            lk.close()


def test_restrict_by_host_name_accepts_the_numeric_sender():
    from interfaces import codec, link

    a = link.MavlinkLink(link.LinkOptions())
    b = link.MavlinkLink(link.LinkOptions(peer=a.address, system_id=1, component_id=191))
    try:
        a.restrict(("localhost", b.address[1]), 1, 191)
        b.send(codec.encode_heartbeat(18))
        assert a.recv(0.5) is not None and a.counters.foreign == 0 and a.peer == ("127.0.0.1", b.address[1])
    finally:
        a.close()
        b.close()
