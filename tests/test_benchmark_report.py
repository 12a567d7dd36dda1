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
    kept, old = stress._previous(tmp_path, ["geometric"], opts)
    assert {r["law"] for r in kept} == set(m["laws"]) - {"geometric"} and old["laws"] == m["laws"]
    with pytest.raises(ValueError, match="other options"):
        stress._previous(tmp_path, ["geometric"], stress.StressOptions(duration_s=5.0, window_s=1.0))
