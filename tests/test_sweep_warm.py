"""A HIL run in a warm worker process (sweeps.warm) against a cold ``mrs run``: the same bytes.

The warm runs execute in this (pytest) process, which has imported everything and, by the second
run, already hosted an FMU instance and spawned and stopped a controller service: what a Dask
worker looks like after its first run. From the second run on, the controller service is the
process started ahead during the previous run (cosim.controller_process.WarmControllers). Each run's timeseries.csv must equal the cold run's byte
for byte (the lockstep loop is deterministic without deadline misses: a generous reply timeout).
"""
from __future__ import annotations

import json

import pytest

from test_hil_support import SCENARIOS, mrs_run, plant_fmu

from cosim.controller_process import stop_warm_controllers
from sweeps.execute import execute_run

DURATION = 1.0
SCENARIO = SCENARIOS / "paper_disturbed.yaml"
SETS = {"output.plots": False, "timing.timeout_s": 5.0, "duration_s": DURATION}


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return plant_fmu(tmp_path_factory)


def _task(tmp_path, name, fmu, index):
    return {"name": name, "index": index, "label": name, "base": str(SCENARIO),
            "overrides": dict(SETS, **{"plant.fmu": str(fmu)}), "varied": {}, "run_dir": str(tmp_path / name),
            "in_process": False, "warm": True, "fingerprint": None, "timeout_s": 120.0, "cwd": None}


def test_warm_worker_runs_equal_a_cold_mrs_run(tmp_path, fmu):
    cold = tmp_path / "cold"
    p = mrs_run(SCENARIO, cold, *(f"{k}={json.dumps(v)}" for k, v in SETS.items() if k != "duration_s"),
                duration=DURATION, fmu=fmu)
    assert p.returncode == 0, p.stderr
    want = (cold / "timeseries.csv").read_bytes()
    try:
        for i, name in enumerate(("warm1", "warm2", "warm3")):
            st = execute_run(_task(tmp_path, name, fmu, i))
            assert st["status"] == "ok", st["reason"]
            assert (tmp_path / name / "timeseries.csv").read_bytes() == want, f"{name} differs from the cold run"
            s = json.loads((tmp_path / name / "summary.json").read_text())
            assert s["steps"] == round(DURATION * 200) and s["deadline_misses"] == 0
            log = (tmp_path / name / "controller.log").read_text()
            assert "listening on udp:127.0.0.1:" in log and "mrs controller: status {" in log
    finally:
        stop_warm_controllers()
