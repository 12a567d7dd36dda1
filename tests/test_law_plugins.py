"""A user's law from a temporary folder: flown over HIL, its parameters listed and set over
MAVLink, bad values refused with one line; the registry of built-in laws (docs/laws.md)."""
from __future__ import annotations

import math
import re
import sys
import time

import numpy as np
import pytest

from test_hil_support import ROOT, SCENARIOS, Service, col, mrs, plant_fmu, read_csv, summary

LAW = "my_law:CascadedPD"


@pytest.fixture(scope="module")
def law_dir(tmp_path_factory):
    """docs/laws.md's worked example, written into a fresh folder (what a user does)."""
    doc = (ROOT / "docs" / "laws.md").read_text()
    m = re.search(r"<!-- example-law:begin -->\n```python\n(.*?)```\n<!-- example-law:end -->", doc, re.S)
    assert m, "docs/laws.md lost its example law"
    d = tmp_path_factory.mktemp("user_laws")
    (d / "my_law.py").write_text(m.group(1))
    assert 30 <= len(m.group(1).splitlines()) <= 60
    return d


@pytest.fixture
def on_path(law_dir, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", str(law_dir))       # spawned processes (orchestrator, service)
    monkeypatch.syspath_prepend(str(law_dir))             # this process
    return law_dir


def test_built_in_laws_are_registered_entry_points():
    from controller_service.laws import load_law_class, registered_laws
    from controller_service.laws.geometric import GeometricLaw
    from controller_service.laws.rd2 import PDLaw

    eps = registered_laws()
    assert {"rd2", "adaptive_pid", "pd", "geometric"} <= set(eps)
    assert load_law_class("geometric") is GeometricLaw and load_law_class("pd") is PDLaw


def test_user_law_flies_over_hil_in_one_command(tmp_path, on_path, tmp_path_factory):
    fmu = plant_fmu(tmp_path_factory)
    out = tmp_path / "run"
    p = mrs("run", SCENARIOS / "paper_nominal.yaml", "--out", out, "--duration", 2, "--quiet",
            "--set", f"plant.fmu={fmu}", "--set", "output.plots=false", "--set", f"controller.law={LAW}",
            "--set", "controller.law_params.k_j=2.5")
    assert p.returncode == 0, p.stderr
    s = summary(out)
    assert s["path"] == "hil" and s["exit_code"] == 0 and s["steps"] == s["steps_planned"] == 400
    assert json_law(out) == (LAW, [["k_j", 2.5]])
    # the law's own telemetry (errors against the smooth-start reference) came back over MAVLink
    header, data = read_csv(out / "timeseries.csv")
    e = np.column_stack([col(header, data, f"e_track_rho1_{a}") for a in "xyz"])
    assert np.all(np.isfinite(e)) and np.abs(e).max() < 0.5
    # and the same law in-process flies the same trajectory (float32 on the wire aside)
    ref = tmp_path / "in_process"
    p = mrs("run", SCENARIOS / "paper_nominal.yaml", "--out", ref, "--duration", 2, "--quiet", "--in-process",
            "--set", "output.plots=false", "--set", f"controller.law={LAW}", "--set", "controller.law_params.k_j=2.5")
    assert p.returncode == 0, p.stderr
    h2, d2 = read_csv(ref / "timeseries.csv")
    for name in ("rho1_x", "rho1_z", "delta_3"):
        np.testing.assert_allclose(col(header, data, name), col(h2, d2, name), atol=1e-3)


def json_law(out):
    import json

    c = json.loads((out / "controller_params.json").read_text())["controller"]
    return c["law"], c["law_options"]


def test_user_law_in_process_sags_by_the_weight_it_does_not_know(on_path):
    """The example has no integral: its mean height error is -(m_true - m_model) g / (m_model w_x^2)."""
    from interfaces.controller_params import ControllerParams
    from cosim.closed_loop import run_closed_loop
    from dynamics.modules import PlantParams

    p = PlantParams()
    tr = run_closed_loop(ControllerParams(law=LAW), 6.0 + 2 * math.pi, p)
    assert tr.failed is None
    sel = tr.t >= tr.t[-1] - 2 * math.pi
    m = p.m_uav + p.m_mount + p.m_link1 + p.m_link2 + p.m_link3
    expected = -(p.theta_M + p.payload_mass) * p.gravity / (m * 3.0 ** 2)
    assert np.mean(tr.position_error[sel, 2]) == pytest.approx(expected, rel=0.15)


def test_user_law_parameters_over_mavlink(tmp_path, on_path):
    from interfaces.controller_params import ControllerParams
    from controller_service.service import write_params_file
    from interfaces import mavlink_dialect

    pfile = write_params_file(tmp_path / "p.json", ControllerParams(law=LAW, law_options=(("k_j", 2.5),)))
    svc = Service("--params", str(pfile), log=tmp_path / "controller.log")
    mavutil = mavlink_dialect.use_with_mavutil()
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{svc.port}", source_system=255, source_component=190,
                                     dialect="mrs_cosim")
    try:
        gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
        gcs.mav.param_request_list_send(1, 0)
        got = {}
        while len(got) < 5:
            m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
            assert m is not None, f"only {len(got)} parameters"
            got[m.param_index] = (m.param_id, m.param_value, m.param_count)
        assert [got[i][0] for i in range(5)] == ["RATE_HZ", "MY_W_X", "MY_W_R", "MY_K_J", "MY_D_J"]
        assert {v[2] for v in got.values()} == {5}
        assert got[1][1] == pytest.approx(3.0) and got[3][1] == pytest.approx(2.5)
        # a value outside the declared range: refused, the old value comes back, one line says why
        gcs.mav.param_set_send(1, 191, b"MY_K_J", 99.0, 9)
        m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
        assert m.param_id == "MY_K_J" and m.param_value == pytest.approx(2.5)
        text = ""
        while True:                          # STATUSTEXT comes in 50-character chunks (MAVLink 2 id/chunk_seq)
            t = gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=5)
            assert t is not None, text
            text += t.text
            if len(t.text) < 50:
                break
        assert text.startswith("PARAM_SET MY_K_J=99 rejected") and "outside [0.0, 50.0] N.m/rad" in text, text
        # a good value takes effect
        gcs.mav.param_set_send(1, 191, b"MY_K_J", 4.0, 9)
        m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
        assert m.param_id == "MY_K_J" and m.param_value == pytest.approx(4.0)
    finally:
        gcs.close()
        status = svc.stop()
    assert status["params_rejected"] == 1 and status["params_set"] == 1


def test_bad_law_and_bad_law_params_are_one_line_errors(tmp_path, on_path):
    for sets, needle in ((["controller.law=no_such_module:Law"], "cannot import no_such_module"),
                         ([f"controller.law={LAW}", "controller.law_params.k_j=-1"], "outside [0.0, 50.0]"),
                         ([f"controller.law={LAW}", "controller.law_params.kj=1"], "has no option(s) kj")):
        args = ["run", SCENARIOS / "paper_nominal.yaml", "--out", tmp_path / "bad", "--in-process", "--quiet"]
        for s in sets:
            args += ["--set", s]
        p = mrs(*args)
        assert p.returncode == 2, p.stderr
        assert needle in p.stderr and "Traceback" not in p.stderr, p.stderr
