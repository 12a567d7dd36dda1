"""docs/BENCHMARK.md is what `mrs bench report` writes from the committed data, and the data is
what the stress rules say (sweeps/stress.py, sweeps/benchmark_report.py)."""
from __future__ import annotations

from pathlib import Path

import pytest

from sweeps import stress
from sweeps.benchmark_report import render

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "benchmark" / "data"


def test_committed_report_equals_the_generator_output():
    committed = (ROOT / "docs" / "BENCHMARK.md").read_text()
    assert committed == render(DATA), "run: mrs bench report"


def test_committed_data_follows_the_chain_rule():
    import json

    rows = stress.read_rows(DATA / "runs.csv")
    manifest = json.loads((DATA / "manifest.json").read_text())
    assert set(manifest["laws"]) >= {"rd2", "adaptive_pid", "pd", "geometric"}
    for law in manifest["laws"]:
        for s in manifest["stresses"]:
            chain = [r for r in rows if r["law"] == law and r["stress"] == s["name"]]
            assert chain, (law, s["name"])
            # levels in order from the first, every run but the last passes, the last passes only at the top
            assert [r["level"] for r in chain] == s["levels"][:len(chain)]
            assert all(r["pass"] for r in chain[:-1])
            assert chain[-1]["pass"] == (len(chain) == len(s["levels"]) and chain[-1]["pass"])
            for r in chain:   # the verdict is the rule applied to the recorded metrics
                assert stress.judge(r)[0] == r["pass"], r
        assert {r["level"] for r in rows if r["law"] == law and r["stress"] == "baseline"} == set(manifest["baselines"])


@pytest.mark.parametrize("row, ok", [
    ({"exit_code": 0, "rms_paper_joint_error_rad": 0.49, "rms_paper_position_error_m": 0.19, "max_joint_torque_Nm": 1.9}, True),
    ({"exit_code": 1, "rms_paper_joint_error_rad": 0.1, "rms_paper_position_error_m": 0.01, "max_joint_torque_Nm": 0.5}, False),
    ({"exit_code": 0, "rms_paper_joint_error_rad": 0.51, "rms_paper_position_error_m": 0.01, "max_joint_torque_Nm": 0.5}, False),
    ({"exit_code": 0, "rms_paper_joint_error_rad": 0.1, "rms_paper_position_error_m": 0.21, "max_joint_torque_Nm": 0.5}, False),
    ({"exit_code": 0, "rms_paper_joint_error_rad": 0.1, "rms_paper_position_error_m": 0.01, "max_joint_torque_Nm": 2.01}, False),
    ({"exit_code": 0, "rms_paper_joint_error_rad": float("nan"), "rms_paper_position_error_m": 0.01, "max_joint_torque_Nm": 0.5}, False),
    # with the share recorded (the law clips its torques, so the largest applied one is at most 2 N m):
    # the criterion is the share of the window clamped at the limit, not the largest torque
    ({"exit_code": 0, "rms_paper_joint_error_rad": 0.1, "rms_paper_position_error_m": 0.01, "max_joint_torque_Nm": 2.0,
      "joint_torque_limited_share": 0.0}, True),
    ({"exit_code": 0, "rms_paper_joint_error_rad": 0.1, "rms_paper_position_error_m": 0.01, "max_joint_torque_Nm": 2.0,
      "joint_torque_limited_share": 0.001}, False),
    ({"exit_code": 0, "rms_paper_joint_error_rad": 0.1, "rms_paper_position_error_m": 0.01, "max_joint_torque_Nm": 1.0,
      "joint_torque_limited_share": None}, False),
])
def test_fail_criteria(row, ok):
    assert stress.judge(row)[0] is ok


def test_a_chain_stops_at_the_first_failure(monkeypatch):
    calls = []

    def fake(law, name, level, overrides, hil, opts):
        calls.append(level)
        row = {"law": law, "stress": name, "level": level, "exit_code": 0, "rms_paper_position_error_m": 0.01,
               "rms_paper_joint_error_rad": 0.2 * level, "max_joint_torque_Nm": 1.0}
        row["pass"], row["why"] = stress.judge(row)
        return row

    monkeypatch.setattr(stress, "run_one", fake)
    delay = next(s for s in stress.STRESSES if s.name == "delay_periods")
    rows = stress.run_chain("rd2", delay, stress.StressOptions())
    assert calls == [0, 1, 2, 3] and [r["pass"] for r in rows] == [True, True, True, False]


def test_adding_a_law_keeps_the_others_and_refuses_other_options(tmp_path):
    import json
    import shutil

    for f in ("runs.csv", "manifest.json"):
        shutil.copy(DATA / f, tmp_path / f)
    m = json.loads((tmp_path / "manifest.json").read_text())
    opts = stress.StressOptions(duration_s=m["options"]["duration_s"], window_s=m["options"]["window_s"])
    if m["criteria"] != stress.CRITERIA:
        # data recorded under other criteria (before the torque-limit share): refused, then the
        # mechanism on a copy whose manifest carries the current criteria
        with pytest.raises(ValueError, match="other criteria"):
            stress._previous(tmp_path, ["geometric"], opts)
        m["criteria"] = stress.CRITERIA
        (tmp_path / "manifest.json").write_text(json.dumps(m))
    kept, old = stress._previous(tmp_path, ["geometric"], opts)
    assert {r["law"] for r in kept} == set(m["laws"]) - {"geometric"} and old["laws"] == m["laws"]
    with pytest.raises(ValueError, match="other options"):
        stress._previous(tmp_path, ["geometric"], stress.StressOptions(duration_s=5.0, window_s=1.0))


def test_torque_limited_share_counts_the_clamped_samples_of_the_window(tmp_path):
    """summary.json's joint_torque_limited_share against an independent count: the samples of the
    timeseries in the metrics window whose applied joint torques sit at the 2 N m limit (the clamp
    writes the limit itself). A 0 kg payload's flight reaches it (docs/controller.md)."""
    import csv

    from cosim.runner import run_scenario

    out = tmp_path / "run"
    r = run_scenario(ROOT / stress.BASE_SCENARIO, out, duration_s=3.0, in_process=True,
                     overrides={"plant.parameters.payload_mass": 0.0, "metrics.steady_state_start_s": 1.0,
                                "output.plots": False})
    assert r.exit_code == 0
    share = r.summary["joint_torque_limited_share"]
    with open(out / "timeseries.csv", newline="") as f:
        rows = [row for row in csv.DictReader(f) if float(row["t [s]"]) >= 1.0]
    at = [max(abs(float(row[f"u_tau{i} [N.m]"])) for i in (1, 2, 3)) >= stress.JOINT_TORQUE_LIMIT_NM for row in rows]
    assert 0 < share < 1 and share == pytest.approx(sum(at) / len(at), abs=1e-12)
    ok, why = stress.judge({"exit_code": 0, "rms_paper_joint_error_rad": 0.1, "rms_paper_position_error_m": 0.01,
                            "max_joint_torque_Nm": r.summary["max_joint_torque_Nm"], "joint_torque_limited_share": share})
    assert not ok and "2 N m limit" in why and r.summary["max_joint_torque_Nm"] <= stress.JOINT_TORQUE_LIMIT_NM


def test_a_scratch_stress_benchmark_leaves_the_committed_report_alone(tmp_path):
    from sweeps import bench
    from sweeps.stress import DATA_DIR, ROOT

    assert bench._stress_report_path(DATA_DIR, None) == ROOT / "docs" / "BENCHMARK.md"
    assert bench._stress_report_path(tmp_path / "data", None) == tmp_path / "data" / "BENCHMARK.md"
    assert bench._stress_report_path(tmp_path / "data", tmp_path / "r.md") == tmp_path / "r.md"
