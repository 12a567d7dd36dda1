"""Determinism across processes (issue: a run must be reproducible from its scenario alone).

Two ``mrs run`` of one scenario, each in its own interpreter with a different hash seed (set
iteration order, dict-of-set order and any state left in a process differ), write byte-identical
``timeseries.csv``. The HIL pair is tests/test_hil_run.py::test_two_lockstep_runs_give_identical_timeseries
(also separate processes); this is the in-process path that sweeps use.
"""
from __future__ import annotations

import pytest

from test_hil_support import SCENARIOS, mrs


@pytest.mark.parametrize("scenario", ["paper_disturbed.yaml", "fully_actuated.yaml"])
def test_two_processes_write_identical_timeseries(tmp_path, scenario):
    outs = []
    for seed in ("1", "2"):
        out = tmp_path / f"run{seed}"
        p = mrs("run", SCENARIOS / scenario, "--out", out, "--duration", "1.0", "--in-process", "--quiet",
                "--set", "output.plots=false", env={"PYTHONHASHSEED": seed})
        assert p.returncode == 0, p.stderr
        outs.append((out / "timeseries.csv").read_bytes())
    assert len(outs[0]) > 10_000
    assert outs[0] == outs[1]
