"""The one parameter table (interfaces/params.py): every option has a row, the schema, ``--set`` and
the MAVLink parameter protocol refuse the same values, and the service survives every refused one."""
from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np
import pytest

from interfaces.params import RD2_PARAMS, ParamError, cross_problems, float32_decimal, options_problems

#: The values of the fuzz (issue 12): non-finite, huge, zero, negative, the smallest float32, huge integers.
FUZZ_VALUES = (math.nan, math.inf, -math.inf, 1e30, -1e30, 0.0, -1.0, 1e-45, float(2**63), -float(2**63),
               float(2**31), 2.5)


def test_every_controller_option_has_a_row_and_its_default_is_in_range():
    from controller_service.aerial import ControllerParams

    fields = {f.name for f in dataclasses.fields(ControllerParams)}
    from interfaces.params import NOT_RD2_PARAMETERS

    covered = {s.field for s in RD2_PARAMS} | NOT_RD2_PARAMETERS
    assert fields == covered, f"options without a row in interfaces/params.py RD2_PARAMS: {sorted(fields - covered)}"
    assert options_problems(ControllerParams()) == []
    ids = [s.id for s in RD2_PARAMS]
    assert len(ids) == len(set(ids)) and all(len(i) <= 16 for i in ids)
    for s in RD2_PARAMS:
        if s.kind in ("real", "int"):
            assert math.isfinite(s.lo) and math.isfinite(s.hi) and s.lo <= s.hi, s
        if s.kind == "enum":
            assert s.structural, f"{s.id} selects an algorithm: structural"


def test_enum_choices_are_the_schema_literals():
    from scenarios.schema import ControllerConfig

    from controller_service.laws import RD2_FAMILY

    for s in RD2_PARAMS:
        if s.kind == "enum" and s.field in ControllerConfig.model_fields:
            ann = ControllerConfig.model_fields[s.field].annotation
            if s.field == "law":   # the schema takes any registered law; the RD2 table names its own family
                assert set(s.choices) == set(RD2_FAMILY), s.id
                continue
            assert tuple(typing.get_args(ann)) == s.choices, s.id


def test_wire_values_refused_unless_finite_and_in_range():
    """from_wire: every fuzz value is either refused with a message naming the parameter, or gives
    a finite value inside the row's range (enum: a valid index; bool: 0/1)."""
    for s in RD2_PARAMS:
        for v in FUZZ_VALUES:
            try:
                got = s.from_wire(v)
            except ParamError as exc:
                assert s.id in str(exc)
                continue
            assert math.isfinite(v), (s.id, v)
            if s.kind == "enum":
                assert got == s.choices[int(v)]
            elif s.kind == "bool":
                assert got is (v == 1.0)
            elif got is not None:
                assert s.lo <= got <= s.hi, (s.id, v, got)
            else:
                assert s.optional and v == 0.0


def test_float32_decimal_and_round_trip():
    assert float32_decimal(float(np.float32(0.3))) == 0.3
    assert float32_decimal(float(np.float32(50000.0))) == 50000.0
    assert float32_decimal(1e39) == math.inf and float32_decimal(-1e39) == -math.inf
    assert math.isnan(float32_decimal(math.nan))


def test_cross_rules_theta_box_ordered_and_theta_hat0_inside():
    from controller_service.aerial import ControllerParams

    p = ControllerParams()
    lo_above = dataclasses.replace(p, theta_bounds=((6.0, 5.0),) + p.theta_bounds[1:])
    assert any("lower must be below upper" in m for m in cross_problems(lo_above))
    outside = dataclasses.replace(p, theta_hat0=(7.0, 0.0, 0.0, 0.0))
    assert any("outside theta_bounds[0]" in m for m in cross_problems(outside))
    assert cross_problems(dataclasses.replace(outside, adaptation="off")) == []


@pytest.mark.parametrize("override, needle", [
    ("controller.c_w=1e308", "controller.c_w: C_W (c_w): 1e+308 is outside [0, 100]"),
    ("controller.rate_hz=0.001", "controller.rate_hz: RATE_HZ (rate_hz): 0.001 is outside [1, 2000] Hz"),
    ("controller.rate_hz=1e12", "controller.rate_hz: RATE_HZ (rate_hz): 1000000000000.0 is outside"),
    ("controller.k.1=-0.75", "controller.k.1: K_P (k[1]): -0.75 is outside"),
    ("controller.c1=0", "controller.c1: C1 (c1): 0 is outside"),
    ("controller.reference.a_A=[1.0e30, 0.5, 1.0]", "controller.reference.a_A.0: REF_A_0 (a_A[0]): 1e+30 is outside"),
    ("controller.Gamma_diag.3=1e30", "controller.Gamma_diag.3: GAMMA_3 (Gamma_diag[3]): 1e+30 is outside"),
])
def test_schema_and_set_refuse_through_the_table(override, needle):
    from scenarios.schema import ScenarioError, load_scenario, parse_override

    key, value = parse_override(override)
    with pytest.raises(ScenarioError) as e:
        load_scenario("scenarios/paper_disturbed.yaml", {key: value})
    assert needle in str(e.value), str(e.value)
    assert len(e.value.problems) == 1   # not reported twice (type check and table)


def test_set_with_a_bad_gain_exits_2_on_both_paths(tmp_path):
    """`mrs run --set controller.k.1=-1`: exit 2 and one line naming the key, in-process and HIL
    (nothing runs: the schema refuses it before the FMU or the controller start)."""
    from mrs.cli import main

    for extra in ([], ["--in-process"]):
        out = tmp_path / f"run{len(extra)}"
        code = main(["run", "scenarios/paper_disturbed.yaml", "--out", str(out), "--quiet", "--duration", "0.1",
                     "--set", "controller.k.1=-1", "--set", "controller.c_w=1e308", *extra])
        assert code == 2
        assert not (out / "summary.json").exists()


# ------------------------------------------------------------------------------------------ service
@pytest.fixture()
def svc_gcs():
    """An in-process service and a ground-station link; ``pump()`` lets the service handle what
    arrived."""
    from controller_service.aerial import ControllerParams
    from controller_service.service import ControllerService, ServiceOptions
    from interfaces import link, mavlink_dialect

    svc = ControllerService(ControllerParams(), options=ServiceOptions(heartbeat_hz=0.0))
    gcs = link.MavlinkLink(link.LinkOptions(peer=svc.address, system_id=255, component_id=190))
    mod = mavlink_dialect.load()

    def pump(timeout=0.5):
        m = svc.link.recv(timeout)
        while m is not None:
            svc.handle(m)
            m = svc.link.recv(0.0)
    yield svc, gcs, mod, pump
    gcs.close()
    svc.close()


def _text(gcs) -> str:
    """The STATUSTEXT chunks that arrived (joined; a long text comes in 50-character chunks)."""
    parts = []
    m = gcs.recv_match("STATUSTEXT", timeout=1.0)
    while m is not None:
        parts.append(m.text)
        m = gcs.recv_match("STATUSTEXT", timeout=0.05)
    return "".join(parts)


def _set(svc_gcs, pid: str, value: float):
    svc, gcs, mod, pump = svc_gcs
    gcs.send(mod.MAVLink_param_set_message(1, 191, pid.encode(), value, mod.MAV_PARAM_TYPE_REAL32))
    pump()
    echo = gcs.recv_match("PARAM_VALUE", timeout=1.0)
    assert echo is not None and echo.param_id == pid
    return echo


def test_param_set_refused_is_echoed_unchanged_and_explained(svc_gcs):
    svc, gcs, mod, pump = svc_gcs
    before = svc.params
    for pid, value in (("C1", 0.0), ("VARIANT", math.inf), ("LAW", -math.inf), ("ADAPTATION", math.nan),
                       ("ATT_REF_DERIV", math.inf), ("REF_A_0", 1e30), ("C_W", math.nan), ("GAMMA_3", -1.0),
                       ("THETA_LO_0", 6.0), ("K_P", 1e-45), ("RATE_HZ", 100.0)):
        echo = _set(svc_gcs, pid, value)
        spec = next(s for s in RD2_PARAMS if s.id == pid)
        assert echo.param_value == np.float32(spec.get(before)), pid
        text = _text(gcs)
        assert f"PARAM_SET {pid}" in text and "rejected" in text, pid
    assert svc.params == before
    assert svc.counters.params_rejected == 11 and svc.counters.params_set == 0 and svc.counters.handler_errors == 0


def test_structural_parameters_refused_while_armed(svc_gcs):
    svc, gcs, mod, pump = svc_gcs
    svc.armed = True
    echo = _set(svc_gcs, "ADAPTATION", 2.0)
    assert echo.param_value == 0.0 and svc.params.adaptation == "projection"
    assert "disarm first" in _text(gcs)
    svc.armed = False
    assert _set(svc_gcs, "ADAPTATION", 2.0).param_value == 2.0 and svc.params.adaptation == "off"


def test_command_long_with_nonfinite_parameters_is_denied(svc_gcs):
    from controller_service.service import CMD_ARM_DISARM, CMD_SET_MODE

    svc, gcs, mod, pump = svc_gcs
    for cmd, params in ((CMD_SET_MODE, (0.0, math.inf)), (CMD_SET_MODE, (0.0, math.nan)), (CMD_SET_MODE, (0.0, 1e30)),
                        (CMD_SET_MODE, (0.0, -1.0)), (CMD_ARM_DISARM, (math.nan,)), (CMD_ARM_DISARM, (math.inf,))):
        p = list(params) + [0.0] * (7 - len(params))
        gcs.send(mod.MAVLink_command_long_message(1, 191, cmd, 0, *p))
        pump()
        ack = gcs.recv_match("COMMAND_ACK", timeout=1.0)
        assert ack is not None and ack.command == cmd and ack.result == mod.MAV_RESULT_DENIED, (cmd, params)
    assert svc.counters.commands_denied == 6 and not svc.armed and svc.params.variant == "underactuated"


def test_message_boundary_counts_and_reports_an_internal_error(svc_gcs, monkeypatch):
    """An exception anywhere in a handler is caught at the boundary: counted, reported, the service
    goes on answering."""
    svc, gcs, mod, pump = svc_gcs

    def broken(msg, addr):
        raise ZeroDivisionError("float division by zero")
    monkeypatch.setattr(svc, "_on_param_read", broken)
    gcs.send(mod.MAVLink_param_request_read_message(1, 191, b"C_W", -1))
    pump()
    assert "ZeroDivisionError" in _text(gcs)
    assert svc.counters.handler_errors == 1
    assert _set(svc_gcs, "C_W", 0.2).param_value == np.float32(0.2)   # still serving


def test_law_rebuilt_atomically_or_not_at_all(svc_gcs, monkeypatch):
    """A law construction that fails with any exception leaves the old law and options in place."""
    from controller_service import service as service_mod

    svc, gcs, mod, pump = svc_gcs
    law, params = svc.law, svc.params

    def explode(*a, **k):
        raise OverflowError("cannot convert float infinity to integer")
    monkeypatch.setattr(service_mod, "make_law", explode)
    echo = _set(svc_gcs, "C_W", 0.3)
    assert echo.param_value == np.float32(0.1) and svc.law is law and svc.params == params
    assert "OverflowError" in _text(gcs)


def test_docs_hold_the_table_as_the_code_prints_it():
    from pathlib import Path

    from interfaces.params import markdown_table

    text = (Path(__file__).resolve().parents[1] / "docs" / "hil.md").read_text()
    start = text.index("<!-- params table: python -m interfaces.params -->\n") + len(
        "<!-- params table: python -m interfaces.params -->\n")
    assert text[start:text.index("<!-- end params table -->")] == markdown_table()


def test_controller_serve_refuses_a_params_file_outside_the_table(tmp_path):
    """`mrs controller serve --params FILE` with c_w = 1e308: exit 2, one line naming C_W."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    f = tmp_path / "p.json"
    f.write_text(json.dumps({"controller": {"c_w": 1e308}}))
    p = subprocess.run([sys.executable, "-m", "controller_service.cli", "serve", "--params", str(f), "--duration", "1"],
                       cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert "C_W (c_w): 1e+308 is outside [0, 100]" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
