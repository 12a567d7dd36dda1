"""Ground stations find the controller service without target flags (controller_service/ground_station.py).

A ground station locks onto the first HEARTBEAT of a vehicle autopilot (autopilot not
MAV_AUTOPILOT_INVALID, not a GCS), addresses that system and component, asks for
AUTOPILOT_VERSION with MAV_CMD_REQUEST_MESSAGE and keeps the PARAM_VALUEs of that component.
The first test is that ground station in pymavlink; the second runs MAVProxy itself with the
README's command line, when MAVProxy is installed (``pip install MAVProxy``).
"""
from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_hil_support import ROOT, Service


def _autopilot_heartbeat(gcs, mod, timeout=5.0):
    """The first HEARTBEAT a ground station takes for the vehicle's autopilot."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.autopilot != mod.MAV_AUTOPILOT_INVALID and hb.type != mod.MAV_TYPE_GCS:
            return hb
    raise AssertionError("no autopilot heartbeat")


def test_a_ground_station_without_target_flags_finds_version_and_parameters(tmp_path):
    from controller_service.service import PARAMS
    from interfaces import mavlink_dialect

    mavutil = mavlink_dialect.use_with_mavutil()
    mod = mavlink_dialect.load()
    svc = Service(log=tmp_path / "controller.log")
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{svc.port}", source_system=255, source_component=190,
                                     dialect="mrs_cosim")
    try:
        gcs.mav.heartbeat_send(mod.MAV_TYPE_GCS, mod.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = _autopilot_heartbeat(gcs, mod)
        target = (hb.get_srcSystem(), hb.get_srcComponent())
        assert target == (1, mod.MAV_COMP_ID_AUTOPILOT1) and hb.type == mod.MAV_TYPE_QUADROTOR

        gcs.mav.command_long_send(*target, mod.MAV_CMD_REQUEST_MESSAGE, 0, mod.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                  0, 0, 0, 0, 0, 0)
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.command == mod.MAV_CMD_REQUEST_MESSAGE and ack.result == mod.MAV_RESULT_ACCEPTED
        ver = gcs.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=5)
        assert ver is not None and (ver.get_srcSystem(), ver.get_srcComponent()) == target
        assert ver.capabilities & mod.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert ver.capabilities & mod.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST   # integers cast to float

        gcs.mav.param_request_list_send(target[0], 0)          # component 0, as MAVProxy sends it
        sources, ids = set(), set()
        while len(ids) < len(PARAMS):
            m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
            assert m is not None, f"only {len(ids)} of {len(PARAMS)} parameters"
            sources.add((m.get_srcSystem(), m.get_srcComponent()))
            ids.add(m.param_id)
        assert sources == {target}                               # from the component the station keeps

        gcs.mav.param_set_send(*target, b"C_W", 0.15, mod.MAV_PARAM_TYPE_REAL32)
        m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
        assert m is not None and m.param_id == "C_W" and m.param_value == pytest.approx(0.15, rel=1e-7)
        assert (m.get_srcSystem(), m.get_srcComponent()) == target
    finally:
        gcs.close()
        status = svc.stop()
    assert status["params_set"] == 1


_MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent)) or shutil.which("mavproxy.py")


@pytest.mark.skipif(importlib.util.find_spec("MAVProxy") is None or _MAVPROXY is None,
                    reason="MAVProxy is not installed (pip install MAVProxy)")
def test_mavproxy_with_the_readme_command_line(tmp_path):
    """README, "Connect a ground station": the two command lines as written (the port and the state
    folder moved into tmp_path), then `param set C_W 0.15` typed at MAVProxy's prompt."""
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Connect a ground station", 1)[1].split("\n## ", 1)[0]
    serve = next(ln.strip() for ln in section.splitlines() if "mrs controller serve" in ln)
    proxy = next(ln.strip() for ln in section.splitlines() if ln.strip().startswith("mavproxy.py"))
    port = re.search(r"--listen udp:127\.0\.0\.1:(\d+)", serve).group(1)
    assert f"--master=udpout:127.0.0.1:{port}" in proxy
    svc = Service(*serve.split("--listen udp:127.0.0.1:%s" % port, 1)[1].split(), log=tmp_path / "controller.log")
    argv = [_MAVPROXY, *proxy.replace(f"127.0.0.1:{port}", f"127.0.0.1:{svc.port}").split()[1:]]
    argv = [a if not a.startswith("--state-basedir=") else f"--state-basedir={tmp_path / 'mp'}" for a in argv]
    try:
        p = subprocess.Popen(argv, cwd=tmp_path, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
        time.sleep(8.0)                       # heartbeat, target, the parameter list
        for line, wait in (("param set C_W 0.15", 3.0), ("param show C_W", 1.0)):
            p.stdin.write(line + "\n")
            p.stdin.flush()
            time.sleep(wait)                  # the set's PARAM_VALUE echo
        out, _ = p.communicate("exit\n", timeout=30)
    finally:
        status = svc.stop()
    assert "online system 1" in out, out
    assert re.search(r"Received \d+ parameters", out), out
    assert re.search(r"C_W\s+0\.15", out), out
    assert status["params_set"] == 1, out
