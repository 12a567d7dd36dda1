"""mrs report: the reproduction report from a synthetic results set (no simulation).

The synthetic sweeps are written the way ``mrs sweep`` writes them (sweep.json + runs/NAME/status.json,
then ``aggregate`` builds results.csv and report.md), with numbers chosen so that each claim's
verdict is known.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from sweeps.sweepdata import RULES, find_sweeps

from sweeps.claims import evaluate_claims

from sweeps.reproduction import write_reproduction
from sweeps.metrics import METRIC_KEYS
from sweeps.results import aggregate, read_results

THETA_TRUE = [2.0, -0.0625, 0.3125, 7.8125e-4]


def _summary(**kw) -> dict:
    s = {"rms_paper_position_error_m": 0.02, "rms_paper_joint_error_rad": 0.03, "rms_track_attitude_error_rad": 0.05,
         "max_paper_joint_error_rad": 0.08, "max_rotor_thrust_N": 40.0, "min_rotor_thrust_N": 0.0, "max_joint_torque_Nm": 1.5,
         "sim_s": 60.0, "wall_s": 20.0, "rtf": 3.0, "s_W": 0.1273, "hg_max": 0.9, "steady_state_start_s": 30.0,
         "rate_hz": 200.0, "steps": 12000, "steps_planned": 12000, "path": "in-process"}
    s.update(kw)
    return s


def _metrics(**kw) -> dict:
    m = {k: None for k in METRIC_KEYS}
    m.update(pos_max_ss=0.05, pos_osc=0.02, pos_growth=1.0, pos_periodicity=0.1, joint_max_ss=0.08, joint_max_run=0.3,
             joint_osc=0.02, joint_growth=1.0, joint_rms_1=0.01, joint_rms_2=0.02, joint_rms_3=0.02, att_max_ss=0.1,
             att_osc=0.04, att_growth=1.0, thrust_max_ss=30.0, thrust_min_ss=5.0, thrust_bound_frac=0.01,
             torque_max_ss=1.2, torque_p99_ss=1.0, theta_err_rms_ss=0.3, theta_err_final=0.3, theta_err_trend=0.95,
             period_s=12.566, window_s=30.0)
    for i, n in enumerate(("theta_M", "theta_m1", "theta_m2", "theta_i")):
        m[f"{n}_true"] = THETA_TRUE[i]
        m[f"{n}_mean_ss"] = THETA_TRUE[i] * 1.1
        m[f"{n}_std_ss"] = abs(THETA_TRUE[i]) * 0.1
        m[f"{n}_relerr_mean_ss"] = 0.1
        m[f"{n}_bound_frac_ss"] = 0.0
    m.update(kw)
    return m


def make_sweep(root: Path, folder: str, name: str, varied: list, runs: list, report: bool = False) -> Path:
    """runs: (overrides, status, reason, summary-kw, metrics-kw)."""
    d = root / folder
    (d / "runs").mkdir(parents=True)
    manifest = {"sweep": name, "description": "synthetic", "varied_keys": varied, "path": "in-process",
                "started": "2026-12-01T00:00:00+00:00", "finished": "2026-12-01T00:10:00+00:00",
                "options": {"workers": 2}, "git": {"commit": "0" * 40, "dirty_files": []}, "runs": []}
    for i, (ov, status, reason, skw, mkw) in enumerate(runs):
        rn = f"{name}_{i:02d}"
        fp = f"fp{i}"
        manifest["runs"].append({"index": i, "name": rn, "label": "", "overrides": ov, "varied": ov,
                                 "fingerprint": fp, "problems": None, "notes": []})
        st = {"name": rn, "index": i, "status": status, "reason": reason, "exit_code": 0 if status == "ok" else 1,
              "fingerprint": fp, "overrides": ov, "summary": _summary(**skw), "metrics": _metrics(**mkw), "wall_s": 20}
        (d / "runs" / rn).mkdir()
        (d / "runs" / rn / "status.json").write_text(json.dumps(st))
    (d / "sweep.json").write_text(json.dumps(manifest))
    aggregate(d, report=report)
    return d


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    root = tmp_path_factory.mktemp("report") / "runs"
    s = "disturbance.harmonic.scale"
    make_sweep(root, "fig4", "sweep_fig4", [s], [
        ({s: 0}, "ok", "", {}, {}),
        ({s: 0.5}, "ok", "", {"rms_paper_position_error_m": 0.03}, {"pos_osc": 0.03}),
        ({s: 1}, "ok", "", {"rms_paper_position_error_m": 0.05, "rms_paper_joint_error_rad": 0.2, "rms_track_attitude_error_rad": 0.1,
                            "max_joint_torque_Nm": 2.4},
         {"pos_osc": 0.05, "pos_periodicity": 0.2, "pos_growth": 1.1, "joint_rms_2": 0.15, "theta_err_rms_ss": 0.45}),
    ])
    c = "controller.c_w"
    make_sweep(root, "cw", "sweep_cw", [c], [
        ({c: 0}, "ok", "", {"rms_paper_joint_error_rad": 0.194}, {"joint_max_ss": 0.62}),
        ({c: 0.1}, "ok", "", {"rms_paper_joint_error_rad": 0.187}, {"joint_max_ss": 0.41}),
        ({c: 0.2}, "ok", "", {"rms_paper_joint_error_rad": 0.171}, {"joint_max_ss": 0.36}),
    ])
    r = "controller.C_R_scale"
    make_sweep(root, "cr", "sweep_cr", [r], [
        ({r: 0.5}, "ok", "", {"rms_paper_joint_error_rad": 0.223}, {"pos_osc": 0.03, "att_osc": 0.06}),
        ({r: 1}, "ok", "", {"rms_paper_joint_error_rad": 0.187}, {"pos_osc": 0.025, "att_osc": 0.05}),
        ({r: 2}, "ok", "", {"rms_paper_joint_error_rad": 0.149}, {"pos_osc": 0.02, "att_osc": 0.04}),
    ])
    make_sweep(root, "fig8", "fully_actuated", [], [
        ({}, "failed", "plant diverged at t = 12.000 s; run stopped",
         {"sim_s": 12.0, "steps": 24000, "steps_planned": 1200000, "rate_hz": 2000.0, "steady_state_start_s": 300.0},
         {"failed_at_s": 12.0}),
    ], report=True)
    law = "controller.law"
    mc = []
    for i in range(3):
        for lw in ("rd2", "adaptive_pid", "pd"):
            mc.append(({law: lw, "seed": i, "plant.parameters.payload_mass": 0.1 + 0.1 * i,
                        "plant.parameters.payload_offset": 0.01 + 0.01 * i}, "ok" if (i, lw) != (2, "pd") else "failed",
                       "" if (i, lw) != (2, "pd") else "plant diverged at t = 3.000 s; run stopped",
                       {"rms_paper_joint_error_rad": {"rd2": 0.17, "adaptive_pid": 0.19, "pd": 0.9}[lw] + 0.01 * i}, {}))
    make_sweep(root, "montecarlo", "montecarlo", [law, "seed", "plant.parameters.payload_mass",
                                                  "plant.parameters.payload_offset"], mc, report=True)
    return root


def test_claim_verdicts_follow_the_numbers(synthetic):
    claims = evaluate_claims(find_sweeps(synthetic))
    assert set(claims) == {"fig4", "fig5", "fig6", "fig7", "fig8"}
    assert claims["fig4"]["verdict"] == "agree"
    assert claims["fig5"]["verdict"] == "agree"  # 2.4 N m is a transient outside the window
    assert any("lies before the steady-state window" in r for r in claims["fig5"]["reasons"])
    # c_w = 0 peaks above 0.5 rad (agree), 0.1 -> 0.2 is only 0.91x (disagree), C_R: position and quaternion
    # oscillation decrease (agree, agree)
    assert claims["fig6"]["parts"] == [True, False, True, True] and claims["fig6"]["verdict"] == "partly"
    assert any("s_W = 0.127" in r and "c_w = 0.0255" in r for r in claims["fig6"]["reasons"])
    assert any(r.startswith("Cited") and "Sampling-rate rule" in r for r in claims["fig6"]["reasons"])
    assert [p["ok"] for p in claims["fig6"]["part_rows"]] == claims["fig6"]["parts"]
    assert claims["fig7"]["verdict"] == "agree"
    assert claims["fig8"]["verdict"] == "disagree"
    assert any("plant diverged at t = 12.000 s" in r for r in claims["fig8"]["reasons"])
    assert any("not the paper's 600 s" in r for r in claims["fig8"]["reasons"])


def test_reproduction_document(synthetic, tmp_path):
    out = tmp_path / "docs" / "REPRODUCTION.md"
    write_reproduction(synthetic, out)
    text = out.read_text()
    assert "GENERATED FILE" in text and f"mrs report reproduction --runs {synthetic}" in text
    for fig in ("Fig 4", "Fig 5", "Fig 6", "Fig 7", "Fig 8"):
        assert f"## {fig}: " in text
        assert f"| {fig} |" in text  # in the summary table
    assert "**The paper (model §4):** rotor inputs never exceed 40 N" in text
    assert "## Fig 6: partly" in text and "## Fig 8: disagree" in text
    assert str(RULES["cw_double_reduction"]) in text
    assert "### Monte Carlo over the payload" in text
    assert "| rd2 | 3/3 |" in text and "| pd | 2/3 |" in text
    assert "## Runs used" in text and "sweep_cw" in text


def test_reproduction_without_runs_says_not_measured(tmp_path):
    out = tmp_path / "R.md"
    write_reproduction(tmp_path / "nothing", out)
    text = out.read_text()
    assert "No sweep outputs were found" in text
    assert text.count("**not measured**") == 5


def test_sweep_report_lists_failures(synthetic):
    rows = read_results(synthetic / "fig8" / "results.csv")
    assert rows[0]["status"] == "failed" and "plant diverged" in rows[0]["reason"]
    rep = (synthetic / "fig8" / "report.md").read_text()
    assert "## Runs that did not succeed" in rep and "plant diverged at t = 12.000 s" in rep
    mc = (synthetic / "montecarlo" / "report.md").read_text()
    assert "distribution_by_controller_law.png" in mc and (synthetic / "montecarlo" /
                                                           "distribution_by_controller_law.png").is_file()


def test_report_cli(synthetic, tmp_path, capsys):
    from mrs.cli import main

    out = tmp_path / "R.md"
    assert main(["report", "reproduction", "--runs", str(synthetic), "--out", str(out),
                 "--figures", str(tmp_path / "figs")]) == 0
    assert "Fig 6 partly" in capsys.readouterr().out and out.is_file()
    assert main(["report", "sweep", str(synthetic / "cw")]) == 0
    assert main(["report"]) == 2


def test_reproduction_without_a_source_prints_usage_and_writes_nothing(tmp_path, capsys):
    """`mrs report reproduction` alone, or with an empty --runs folder: usage / one error line, exit
    2, and the tracked docs/REPRODUCTION.md (here: --out) untouched."""
    from mrs.cli import main

    out = tmp_path / "REPRODUCTION.md"
    out.write_text("the committed report\n")
    assert main(["report", "reproduction", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage:") and "--from-data" in err and "--runs" in err
    (tmp_path / "empty").mkdir()
    assert main(["report", "reproduction", "--runs", str(tmp_path / "empty"), "--out", str(out)]) == 2
    assert "no sweep outputs" in capsys.readouterr().err
    assert out.read_text() == "the committed report\n"
