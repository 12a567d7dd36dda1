"""mrs sweep: Dask sweeps complete and aggregate, failures are reported with their reason, --resume.

Short in-process runs (1 s simulated, no per-run plots) on a LocalCluster of two worker processes.
"""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest

from sweeps.files import STATUS_FILE

from sweeps.execute import execute_run

from sweeps.montecarlo import montecarlo_sweep_text

from sweeps.plan import plan_sweep

from sweeps.results import read_results

from sweeps.sweep import run_sweep
from sweeps.schema import load_sweep, parse_sweep

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "scenarios" / "paper_disturbed.yaml"
BAD_K = [0.1, 0.01, 0.05, 0.05, 0.25]  # k_p = 0.01: in range, but the design gives a2 < 0 (below Eq 55)

SWEEP = f"""\
name: t_sweep
base: {BASE}
duration_s: 1
overrides:
  output.plots: false
grid:
  - {{controller.c_w: 0.1}}
  - {{disturbance.harmonic.enabled: false}}
  - {{controller.k: {json.dumps(BAD_K)}}}
  - {{controller.c_w: -1}}
"""


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    path = d / "t_sweep.yaml"
    path.write_text(SWEEP)
    log: list[str] = []
    out = run_sweep(path, d / "out", workers=2, in_process=True, log=log.append)
    return path, d / "out", out, log


def _rows(out_dir: Path) -> dict:
    return {r["run"]: r for r in read_results(out_dir / "results.csv")}


def test_sweep_completes_and_aggregates(swept):
    _, out_dir, outcome, log = swept
    assert outcome.exit_code == 1  # not every run succeeded
    assert outcome.counts == {"ok": 2, "error": 1, "invalid": 1}
    with open(out_dir / "results.csv", newline="") as f:
        header = next(csv.reader(f))
    for col in ("run", "status", "reason", "controller.c_w", "disturbance.harmonic.enabled", "controller.k",
                "rms_paper_position_error_m", "rms_paper_joint_error_rad", "pos_osc", "joint_max_ss", "theta_err_rms_ss"):
        assert col in header, col
    rows = read_results(out_dir / "results.csv")
    assert [r["run"] for r in rows] == [f"t_sweep_{i:02d}" for i in range(4)]  # grid order, not completion order
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) == 2
    for r in ok:
        assert r["sim_s"] == pytest.approx(1.0)
        assert r["rms_paper_position_error_m"] > 0 and r["rms_paper_joint_error_rad"] > 0
        assert 0 <= r["thrust_bound_frac"] <= 1
        assert r["theta_M_true"] == pytest.approx(2.0)
        assert (out_dir / r["run_dir"] / "summary.json").is_file()
        assert (out_dir / r["run_dir"] / "timeseries.csv").is_file()
    assert rows[0]["controller.c_w"] == 0.1 and rows[1]["disturbance.harmonic.enabled"] is False
    manifest = json.loads((out_dir / "sweep.json").read_text())
    assert manifest["sweep"] == "t_sweep" and manifest["path"] == "in-process" and manifest["finished"]
    report = (out_dir / "report.md").read_text()
    assert "# Sweep `t_sweep`" in report and "## Runs that did not succeed" in report
    assert "t_sweep_00" in report and "pos RMS [m]" in report
    assert any(line.startswith("[") and "ok" in line for line in log)


def test_failed_run_reported_with_reason_while_others_finish(swept):
    _, out_dir, outcome, _ = swept
    rows = _rows(out_dir)
    bad = rows["t_sweep_02"]
    assert bad["status"] == "error"
    assert "DesignError" in bad["reason"] and "must be > 0" in bad["reason"]
    st = json.loads((out_dir / "runs" / "t_sweep_02" / STATUS_FILE).read_text())
    assert st["status"] == "error" and "DesignError" in st["reason"]
    invalid = rows["t_sweep_03"]
    assert invalid["status"] == "invalid"
    assert "controller.c_w" in invalid["reason"] and "greater than or equal to 0" in invalid["reason"]
    assert not (out_dir / "runs" / "t_sweep_03").exists()  # an invalid run is never started
    report = (out_dir / "report.md").read_text()
    assert "must be > 0" in report and "greater than or equal to 0" in report
    assert rows["t_sweep_00"]["status"] == rows["t_sweep_01"]["status"] == "ok"


def test_resume_skips_finished_runs(swept, capsys):
    from mrs.cli import main

    path, out_dir, _, _ = swept
    before = {n: json.loads((out_dir / "runs" / n / STATUS_FILE).read_text()) for n in ("t_sweep_00", "t_sweep_01",
                                                                                       "t_sweep_02")}
    mtimes = {n: os.stat(out_dir / "runs" / n / "summary.json").st_mtime_ns for n in ("t_sweep_00", "t_sweep_01")}
    code = main(["sweep", str(path), "--out", str(out_dir), "--in-process", "--resume", "--workers", "1"])
    text = capsys.readouterr()
    assert code == 1
    assert "t_sweep_00] skipped (--resume)" in text.out and "t_sweep_01] skipped (--resume)" in text.out
    assert "1 run(s) to do of 4" in text.out  # only the errored run is retried (the invalid one is never run)
    for n in ("t_sweep_00", "t_sweep_01"):
        after = json.loads((out_dir / "runs" / n / STATUS_FILE).read_text())
        assert after["started"] == before[n]["started"]
        assert os.stat(out_dir / "runs" / n / "summary.json").st_mtime_ns == mtimes[n]
    retried = json.loads((out_dir / "runs" / "t_sweep_02" / STATUS_FILE).read_text())
    assert retried["status"] == "error" and "DesignError" in retried["reason"]
    assert retried["fingerprint"] == before["t_sweep_02"]["fingerprint"]
    rows = _rows(out_dir)
    assert rows["t_sweep_00"]["resumed"] is True and rows["t_sweep_02"]["resumed"] is False
    assert "t_sweep_02: error: DesignError" in text.err


def test_resume_does_not_skip_a_changed_configuration(swept):
    from sweeps.sweep import _resumable

    path, out_dir, _, _ = swept
    same = plan_sweep(path, out_dir, in_process=True)
    changed = plan_sweep(path, out_dir, in_process=True, duration_s=0.5)
    hil = plan_sweep(path, out_dir, in_process=False)
    assert _resumable(same.runs[0], rerun_failed=False) is not None
    assert _resumable(changed.runs[0], rerun_failed=False) is None
    assert _resumable(hil.runs[0], rerun_failed=False) is None  # another path: another result


def test_plan_scales_a_fixed_window_with_duration(tmp_path):
    plan = plan_sweep(ROOT / "scenarios" / "fully_actuated.yaml", tmp_path, in_process=True, duration_s=2)
    (run,) = plan.runs
    assert plan.kind == "scenario" and run.name == "fully_actuated"
    assert run.overrides["duration_s"] == 2.0
    assert run.overrides["metrics.steady_state_start_s"] == pytest.approx(1.0)  # 300 of 600 s -> 1 of 2 s
    assert run.problems is None and run.notes


def test_invalid_sweep_runs_nothing(tmp_path, capsys):
    from mrs.cli import main

    p = tmp_path / "bad.yaml"
    p.write_text(f"name: bad\nbase: {tmp_path / 'missing.yaml'}\ngrid:\n  controller.c_w: [0]\n")
    assert main(["sweep", str(p), "--out", str(tmp_path / "o"), "--in-process"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("case", ["gird", "grid key", "missing"])
def test_sweep_file_mistakes_are_one_clear_problem_at_the_sweep_line(tmp_path, capsys, case):
    """A `gird:` typo is an unknown key of the sweep file (not three scenario errors); a typo in a
    grid key is reported at the sweep file's line, exit 2, nothing run; a missing file is one line."""
    from mrs.cli import main

    p = tmp_path / "s.yaml"
    body = {"gird": f"name: s\nbase: {BASE}\ngird:\n  controller.c_w: [0, 0.1]\n",
            "grid key": f"name: s\nbase: {BASE}\ngrid:\n  controller.c_ww: [0, 0.1]\n", "missing": None}[case]
    if body is not None:
        p.write_text(body)
    assert main(["sweep", str(p), "--out", str(tmp_path / "o"), "--in-process"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert not (tmp_path / "o").exists()
    if case == "gird":
        assert f"{p}:3: gird: unknown key (did you mean 'grid'?)" in err and len(err) == 3   # + grid missing
    elif case == "grid key":
        assert err[1:] == [f"{p}:4: grid.controller.c_ww: controller.c_ww: unknown key (did you mean 'c_w'?)"]
    else:
        assert err == [f"mrs sweep: error: {p}: no such file"]


def _task(tmp_path: Path, **kw) -> dict:
    task = {"name": "one", "index": 0, "label": "", "base": str(BASE),
            "overrides": {"duration_s": 0.5, "output.plots": False, "name": "one"},
            "run_dir": str(tmp_path / "runs" / "one"), "in_process": True, "fingerprint": "x", "timeout_s": None,
            "cwd": str(ROOT)}
    task.update(kw)
    return task


def test_timeout_is_a_reported_failure(tmp_path):
    st = execute_run(_task(tmp_path, timeout_s=0.0))
    assert st["status"] == "error" and st["reason"].startswith("timeout")
    assert json.loads((tmp_path / "runs" / "one" / STATUS_FILE).read_text())["status"] == "error"


@pytest.mark.skipif(not (ROOT / "build" / "AerialManipulator.fmu").is_file(), reason="FMU not built (mrs fmu build)")
def test_hil_run_in_its_own_process(tmp_path):
    st = execute_run(_task(tmp_path, in_process=False))
    assert st["status"] == "ok", st["reason"]
    d = tmp_path / "runs" / "one"
    summary = json.loads((d / "summary.json").read_text())
    assert summary["path"] == "hil" and summary["controller_address"].startswith("udp:127.0.0.1:")
    assert (d / "telemetry.tlog").is_file() and (d / "run.log").is_file()
    assert st["metrics"]["pos_osc"] is not None


def test_montecarlo_sweep_file_validates(tmp_path):
    p = tmp_path / "montecarlo.yaml"
    p.write_text(montecarlo_sweep_text(4, base=str(BASE), duration_s=5))
    sweep = load_sweep(p)  # validates every run
    runs = sweep.runs()
    assert len(runs) == 12
    laws = [r.overrides["controller.law"] for r in runs]
    assert laws.count("rd2") == laws.count("adaptive_pid") == laws.count("pd") == 4
    from dynamics.modules import PlantParams

    for r in runs:
        pp = PlantParams(payload_mass=r.overrides["plant.parameters.payload_mass"],
                         payload_offset=r.overrides["plant.parameters.payload_offset"])
        theta = pp.theta_true()
        assert -0.2 <= theta[1] <= 0.2 and 0 <= theta[2] <= 1 and 0 <= theta[3] <= 0.01  # inside the projection box
    assert montecarlo_sweep_text(4, base=str(BASE)) == montecarlo_sweep_text(4, base=str(BASE))  # deterministic
    parse_sweep(p.read_text(), str(p), source=p)
