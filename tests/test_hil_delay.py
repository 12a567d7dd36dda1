"""RD2 over a HIL link with one period of delay each way (issue 13 item 3; docs/controller.md).

The orchestrator holds every state and every command for one control period (``link.delay_periods:
1``), so the command computed from the state of step k is applied from period k + 2. With
``controller.delay_compensation: auto`` (the default) the service reads that round trip from
PLANT_STATE_B.command_age and acts on the predicted state. Short horizon here (the smooth start
and the first seconds of the disturbed flight); the 60 s acceptance is ``-m slow`` and
``benchmarks/delay_margin.py``.
"""
from __future__ import annotations

import numpy as np
import pytest

from test_hil_support import SCENARIOS, col, mrs_run, plant_fmu, read_csv, summary

SCENARIO = SCENARIOS / "paper_disturbed.yaml"


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return plant_fmu(tmp_path_factory)


def _run(tmp_path, fmu, name: str, duration: float, *sets: str) -> dict:
    out = tmp_path / name
    p = mrs_run(SCENARIO, out, "timing.timeout_s=5.0", *sets, duration=duration, fmu=fmu, timeout=900.0)
    s = summary(out)
    s["_out"] = out
    s["_rc"] = p.returncode
    return s


def test_one_period_each_way_flies_like_the_undelayed_link(tmp_path, fmu):
    ref = _run(tmp_path, fmu, "undelayed", 6.0)
    d1 = _run(tmp_path, fmu, "delay1", 6.0, "link.delay_periods=1")
    assert ref["_rc"] == 0 and d1["_rc"] == 0, d1.get("reason")
    header, data = read_csv(d1["_out"] / "timeseries.csv")
    k = np.arange(len(data))
    cmd = col(header, data, "cmd_step")
    assert np.array_equal(cmd[2:], k[2:] - 2)          # the link: state k's command applied at k + 2
    # errors over the second half (t >= 3 s, after the smooth start)
    assert d1["rms_paper_joint_error_rad"] <= 1.5 * ref["rms_paper_joint_error_rad"], (d1["rms_paper_joint_error_rad"], ref["rms_paper_joint_error_rad"])
    assert d1["rms_paper_position_error_m"] <= 1.5 * ref["rms_paper_position_error_m"]
    assert d1["max_joint_torque_Nm"] <= 2.0 + 1e-9    # the actuator limit


@pytest.mark.slow
def test_one_period_each_way_60_s_disturbed(tmp_path, fmu):
    """Issue 13's acceptance: 60 s disturbed, exit 0, joint RMS (t >= 30 s) <= 1.5x the undelayed run."""
    ref = _run(tmp_path, fmu, "undelayed", 60.0)
    d1 = _run(tmp_path, fmu, "delay1", 60.0, "link.delay_periods=1")
    assert ref["_rc"] == 0 and d1["_rc"] == 0, d1.get("reason")
    assert d1["rms_paper_joint_error_rad"] <= 1.5 * ref["rms_paper_joint_error_rad"]
