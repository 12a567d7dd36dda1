"""`mrs run` through the HIL path: outputs, the tlog read by mavlogdump.py, determinism, agreement
with the in-process closed loop, realtime mode."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from test_hil_support import ROOT, SCENARIOS, col, mrs_run, plant_fmu, read_csv, summary

DURATION = 1.5
SCENARIO = SCENARIOS / "paper_disturbed.yaml"


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return plant_fmu(tmp_path_factory)


@pytest.fixture(scope="module")
def runs(tmp_path_factory, fmu):
    """Two lockstep HIL runs (the first with plots) and one in-process run of the same scenario."""
    base = tmp_path_factory.mktemp("hil-runs")
    out = {}
    # lockstep is deterministic only without deadline misses: a generous reply timeout, so a
    # loaded CI machine stalling a process does not turn into a zero-order hold
    for name, sets, extra in (("hil_a", ("timing.timeout_s=5.0",), ()), ("hil_b", ("output.plots=false", "timing.timeout_s=5.0"), ()),
                              ("inproc", ("output.plots=false",), ("--in-process",))):
        p = mrs_run(SCENARIO, base / name, *sets, duration=DURATION, fmu=fmu, extra=extra)
        assert p.returncode == 0, p.stderr
        out[name] = base / name
    return out


def test_lockstep_run_writes_every_output(runs):
    d = runs["hil_a"]
    for f in ("telemetry.tlog", "timeseries.csv", "summary.json", "tracking.png", "tracking_errors.png", "inputs.png",
              "theta_hat.png", "trajectory.png", "disturbance.png", "timing.csv", "controller.log", "fmu.log", "controller_params.json"):
        assert (d / f).is_file() and (d / f).stat().st_size > 0 or f == "fmu.log", f
    s = summary(d)
    from cosim.runner import SUMMARY_KEYS

    for key in SUMMARY_KEYS:
        assert key in s, key
    n = int(round(DURATION * 200))
    assert s["exit_code"] == 0 and s["steps"] == n and s["sim_s"] == pytest.approx(DURATION)
    assert s["deadline_misses"] == 0 and s["lost_packets"] == 0 and s["failsafe"] is None
    assert s["rtf"] > 0 and s["wall_s"] > 0
    assert len(s["theta_hat_final"]) == 4 and s["theta_true"] == pytest.approx([2.0, -0.0625, 0.3125, 7.8125e-4])
    assert 0 <= s["min_rotor_thrust_N"] <= s["max_rotor_thrust_N"] <= 40.0
    assert s["constraint_residual_max"] < 1e-9
    assert s["latency_us"]["n"] == n and s["latency_us"]["p50"] > 0
    header, data = read_csv(d / "timeseries.csv")
    assert header[:3] == ["step [1]", "t [s]", "rho1_x [m]"] and "u_tau1 [N.m]" in header and "w_1f_x [N]" in header
    assert data.shape[0] == n
    assert np.array_equal(col(header, data, "cmd_step"), np.arange(n))   # each step applied its own command
    # the controller process reported its counters when it was stopped
    st = s["controller_status"]
    assert st["states"] == n and st["law_steps"] == n and st["link_bad_crc"] == 0


def test_mavlogdump_reads_the_tlog_with_the_dialect(runs):
    """The documented command (docs/mavlink.md): both directions, every step."""
    tlog = runs["hil_a"] / "telemetry.tlog"
    p = subprocess.run([sys.executable, "-m", "interfaces.mavlink_dialect", "mavlogdump", "--dialect", "mrs_cosim",
                        "--format", "json", str(tlog)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    msgs = [json.loads(line) for line in p.stdout.splitlines() if line.startswith("{")]
    types = [m["meta"]["type"] for m in msgs]
    n = int(round(DURATION * 200))
    for t in ("PLANT_STATE_A", "PLANT_STATE_B", "ACTUATOR_COMMAND", "CONTROLLER_TELEMETRY"):
        assert types.count(t) == n, t
    for t in ("HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "TIMESYNC"):
        assert t in types, t
    cmds = [m["data"] for m in msgs if m["meta"]["type"] == "ACTUATOR_COMMAND"]
    assert [c["step"] for c in cmds] == list(range(n))
    # the log's commands are the ones applied (doubles: exact)
    header, data = read_csv(runs["hil_a"] / "timeseries.csv")
    assert np.array_equal(np.array([c["u"] for c in cmds]), data[:, [header.index(f"u_f{i} [N]") for i in (1, 2, 3, 4)]
                                                                   + [header.index(f"u_tau{i} [N.m]") for i in (1, 2, 3)]])


def test_two_lockstep_runs_give_identical_timeseries(runs):
    a = (runs["hil_a"] / "timeseries.csv").read_bytes()
    b = (runs["hil_b"] / "timeseries.csv").read_bytes()
    assert a == b


def test_hil_and_in_process_agree_to_the_wire_precision(runs):
    """Bound: state, command and plant inputs travel as doubles, so the HIL path must be
    bit-identical to the in-process loop (asserted to 1e-12, measured 0); the telemetry is float32
    on the wire (relative 2**-24 ~ 6e-8 of the in-process double)."""
    ha, a = read_csv(runs["hil_a"] / "timeseries.csv")
    hb, b = read_csv(runs["inproc"] / "timeseries.csv")
    assert ha == hb and a.shape == b.shape
    names = [h.split(" [")[0] for h in ha]
    from interfaces import contract

    exact = ["t"] + list(contract.STATE_NAMES) + list(contract.ACTUATOR_NAMES) + list(contract.DISTURBANCE_NAMES) + [
        "constraint_residual_norm", "cmd_step", "cmd_status"]
    for nm in exact:
        i = names.index(nm)
        assert np.max(np.abs(a[:, i] - b[:, i])) <= 1e-12, nm
    assert np.array_equal(a[:, names.index("rho1_x")], b[:, names.index("rho1_x")])   # in fact bit-identical
    for nm in ("e_track_rho1_x", "e_track_delta_2", "e_track_att_y", "theta_M_hat", "theta_i_hat", "hg", "s_W"):
        i = names.index(nm)
        assert np.allclose(a[:, i], b[:, i], rtol=2.0 ** -23, atol=1e-30), nm
    sa, sb = summary(runs["hil_a"]), summary(runs["inproc"])
    for key in ("rms_paper_position_error_m", "rms_paper_joint_error_rad", "max_paper_joint_error_rad", "max_rotor_thrust_N",
                "min_rotor_thrust_N", "max_joint_torque_Nm", "constraint_residual_max"):
        assert sa[key] == pytest.approx(sb[key], rel=1e-12, abs=1e-15), key
    assert sa["rms_track_attitude_error_rad"] == pytest.approx(sb["rms_track_attitude_error_rad"], rel=1e-6)
    assert sa["theta_hat_final"] == pytest.approx(sb["theta_hat_final"], rel=1e-6)
    assert sb["path"] == "in-process" and not (runs["inproc"] / "telemetry.tlog").exists()


def test_realtime_mode_paces_to_the_wall_clock(tmp_path, fmu):
    out = tmp_path / "rt"
    p = mrs_run(SCENARIO, out, "timing.mode=realtime", "output.plots=false", duration=0.5, fmu=fmu)
    s = summary(out)
    assert p.returncode == 0, p.stderr
    assert s["mode"] == "realtime" and s["steps"] == 100
    assert s["wall_s"] >= 0.495                      # paced: not faster than real time
    assert s["period_jitter_us"]["n"] == 100
    header, data = read_csv(out / "timeseries.csv")
    late = col(header, data, "cmd_late")
    assert late.sum() == s["deadline_misses"]
    # zero-order hold: a late period applies an older command, never a newer one
    k = col(header, data, "step")
    cmd = col(header, data, "cmd_step")
    assert np.all(cmd <= k) and np.all(cmd[late == 0] == k[late == 0])


def test_summary_and_inspect_report_one_latency(runs):
    """One definition (cosim/latency.py): summary.json's latency_us equals mrs inspect's, from the
    same link-hook stamps that the tlog records."""
    from inspection.inspect import analyze

    s = summary(runs["hil_a"])["latency_us"]
    lat = analyze(str(runs["hil_a"] / "telemetry.tlog")).latency
    assert s["n"] == lat.n == int(round(DURATION * 200))
    assert s["p50"] == pytest.approx(lat.p50_us, abs=1e-9) and s["p99"] == pytest.approx(lat.p99_us, abs=1e-9)
    assert s["max"] == lat.max_us and s["p50"] > 0
