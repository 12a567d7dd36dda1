"""Start-up and shutdown of a HIL run: the controller process started early, let go when unused,
and stopped promptly (docs/hil.md, "Start-up, shutdown and memory")."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from test_hil_support import LISTEN_RE, ROOT, SCENARIOS, STATUS_RE, mrs_run, plant_fmu

SCENARIO = SCENARIOS / "paper_disturbed.yaml"


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return plant_fmu(tmp_path_factory)


def test_mrs_run_with_its_early_controller_equals_a_cold_run(tmp_path, fmu):
    """`mrs run` starts its controller before its own imports (start_controller_early); the run is
    the same as one whose controller is started cold by the orchestrator (run_scenario)."""
    from cosim.runner import run_scenario

    sets = {"output.plots": False, "timing.timeout_s": 5.0}
    p = mrs_run(SCENARIO, tmp_path / "cli", *(f"{k}={json.dumps(v)}" for k, v in sets.items()), duration=0.5, fmu=fmu)
    assert p.returncode == 0, p.stderr
    cold = run_scenario(SCENARIO, tmp_path / "cold", duration_s=0.5, overrides=dict(sets, **{"plant.fmu": str(fmu)}))
    assert cold.exit_code == 0, cold.reason
    assert (tmp_path / "cli" / "timeseries.csv").read_bytes() == (tmp_path / "cold" / "timeseries.csv").read_bytes()
    log = (tmp_path / "cli" / "controller.log").read_text()
    assert "listening on udp:127.0.0.1:" in log and "mrs controller: status {" in log
    s = json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert s["controller_status"]["law_steps"] == 100


def test_an_unused_early_controller_server_is_let_go_at_once():
    """mrs run starts the controller server before it knows whether it needs it; a run that does not
    (an attached controller, a refused scenario) stops it at once, without waiting for its imports."""
    import cosim.controller_process as cp

    if not cp.start_controller_early():
        pytest.skip("warm controllers unavailable here (not Linux) or already on")
    srv = cp._WARM._server
    assert srv is not None and srv.poll() is None
    t0 = time.monotonic()
    cp.release_early_controller()
    assert cp._WARM is None and srv.poll() is not None and time.monotonic() - t0 < 3.0


def test_the_service_stops_promptly_on_sigterm_with_its_status_line(tmp_path):
    """SIGTERM ends an idle service within a fraction of a second (STOP_POLL_S, no interpreter
    teardown), exit 0, after it printed its status line."""
    log = open(tmp_path / "controller.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "controller_service.cli", "serve", "--listen", "udp:127.0.0.1:0"],
                            cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        deadline = time.monotonic() + 60
        while not LISTEN_RE.search((tmp_path / "controller.log").read_text()):
            assert proc.poll() is None and time.monotonic() < deadline, (tmp_path / "controller.log").read_text()
            time.sleep(0.02)
        time.sleep(0.3)            # idle in its receive loop
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(10)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
        log.close()
    text = (tmp_path / "controller.log").read_text()
    assert code == 0 and STATUS_RE.search(text), text
    assert took < 1.0, f"the service took {took:.2f} s to stop after SIGTERM"


def test_a_sweeps_warm_controllers_stay_when_a_run_releases_the_early_one():
    import cosim.controller_process as cp

    warm = cp.use_warm_controllers()
    try:
        assert not cp.start_controller_early()     # already on: nothing started
        cp.release_early_controller()               # what an attached run does
        assert cp._WARM is warm
    finally:
        cp.stop_warm_controllers()
