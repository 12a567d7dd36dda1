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
