"""Faults of the HIL path (issue 4, acceptance 5): the controller killed or silent mid-run, 10 %
packet loss, delays and duplicates, garbage datagrams on both ports during a run, signing with
unsigned and wrong-key frames, a scenario with three mistakes, NaN plant inputs."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from test_hil_support import (ROOT, SCENARIOS, Service, col, mrs_run, plant_fmu, read_csv, run_python,
                              summary)

SCENARIO = SCENARIOS / "paper_disturbed.yaml"


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return plant_fmu(tmp_path_factory)


@pytest.fixture(scope="module")
def clean(tmp_path_factory, fmu):
    """A clean lockstep run (2 s, 2 s reply timeout) the disturbed runs must reproduce exactly."""
    out = tmp_path_factory.mktemp("clean") / "run"
    p = mrs_run(SCENARIO, out, "output.plots=false", "timing.timeout_s=2.0", duration=2.0, fmu=fmu)
    assert p.returncode == 0, p.stderr
    return out


def _tlog_ok(path: Path) -> dict:
    """Every record of a tlog decodes (no BAD_DATA); message counts by type."""
    from interfaces import tlog

    counts: dict = {}
    for _, msg in tlog.read_messages(path):
        t = msg.get_type()
        assert t != "BAD_DATA", msg
        counts[t] = counts.get(t, 0) + 1
    return counts


# ------------------------------------------------------------------------------------------ garbage
def make_garbage(n: int, seed: int = 7) -> list[bytes]:
    """``n`` datagrams: random bytes, truncated and bit-flipped valid frames, valid frames from
    system 7, frames with a message id not in the dialect, empty datagrams."""
    from interfaces import codec, contract, mavlink_dialect

    mod = mavlink_dialect.load()
    rng = np.random.default_rng(seed)
    mav1 = mod.MAVLink(None, srcSystem=1, srcComponent=1)
    mav7 = mod.MAVLink(None, srcSystem=7, srcComponent=1)
    x = np.array(contract.X0_DEFAULT)
    valid = [m.pack(mav1) for m in codec.encode_state(0.5, 10**6, x)]
    valid.append(codec.encode_command(0.5, 10**6, np.ones(7)).pack(mav1))
    valid.append(mod.MAVLink_command_long_message(1, 191, 400, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav1))  # a disarm
    foreign = [m.pack(mav7) for m in codec.encode_state(0.5, 3, x)]
    unknown = bytearray(valid[2])
    unknown[7:10] = (42424).to_bytes(3, "little")               # a message id of another dialect
    out: list[bytes] = []
    for i in range(n):
        kind = i % 6
        if kind == 0:
            out.append(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes())
        elif kind == 1:
            f = valid[int(rng.integers(len(valid)))]
            out.append(f[: int(rng.integers(1, len(f)))])
        elif kind == 2:
            f = bytearray(valid[int(rng.integers(len(valid)))])
            for _ in range(int(rng.integers(1, 4))):
                j = int(rng.integers(len(f)))
                f[j] ^= 1 << int(rng.integers(8))
            out.append(bytes(f))
        elif kind == 3:
            out.append(foreign[int(rng.integers(len(foreign)))])
        elif kind == 4:
            out.append(bytes(unknown))
        else:
            out.append(b"" if rng.random() < 0.1 else bytes(valid[int(rng.integers(len(valid)))][::-1]))
    return out


def test_garbage_generator_is_all_rejected_by_the_link():
    """Sanity of the generator itself: nothing in it is an acceptable frame."""
    from interfaces import link

    rx = link.MavlinkLink(link.LinkOptions(accept_systems=frozenset({1, 255})))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for d in make_garbage(600):
            tx.sendto(d, rx.address)
        time.sleep(0.2)
        got = []
        while True:
            m = rx.recv(0.05)
            if m is None:
                break
            got.append(m)
        assert got == [] and rx.counters.datagrams_received == 600 and rx.counters.datagrams_dropped == 600
    finally:
        tx.close()
        rx.close()


_GARBAGE_RUN = r'''
import json, os, socket, sys, threading, time
sys.path.insert(0, "tests")
from test_hil_faults import make_garbage
from cosim.orchestrator import OrchestratorOptions
from cosim.runner import run_scenario

N_CTRL, N_ORCH = {n_ctrl}, {n_orch}
state = {{}}

def blast(ctrl, orch):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    g = make_garbage(N_CTRL + N_ORCH, seed=11)
    sent = [0, 0]
    for i, d in enumerate(g):
        if i % 6 == 5 and sent[1] < N_ORCH:
            s.sendto(d, orch); sent[1] += 1
        elif sent[0] < N_CTRL:
            s.sendto(d, ctrl); sent[0] += 1
        else:
            s.sendto(d, orch); sent[1] += 1
        if i % 50 == 49:
            time.sleep(0.002)
    state["sent"] = sent
    state["done_step"] = state["orch"]._k

def on_step(k, orch):
    if k == 5 and "thread" not in state:
        state["orch"] = orch
        state["thread"] = threading.Thread(target=blast, args=(orch.link.peer, orch.link.address))
        state["thread"].start()
    if k == 300:   # the flood must end inside the run (400 steps can take less than the flood's ~0.5 s)
        state["thread"].join(60)

o = run_scenario({scenario!r}, {out!r}, duration_s=2.0, overrides={{"plant.fmu": {fmu!r}, "output.plots": False,
                 "timing.timeout_s": 2.0, "link.signing": "off"}}, options=OrchestratorOptions(on_step=on_step))
state["thread"].join()
s = o.summary
print(json.dumps({{"exit": o.exit_code, "reason": o.reason, "sent": state["sent"], "done_step": state["done_step"],
                  "ctrl": s["controller_status"], "orch": s["link_counters"], "misses": s["deadline_misses"]}}))
sys.stdout.flush()
os._exit(0)
'''


def test_garbage_on_both_ports_during_a_run_changes_nothing(tmp_path, fmu, clean):
    """10,000 garbage datagrams to the controller and 2,000 to the orchestrator while a lockstep run
    goes on: every one dropped and counted, the run's timeseries identical to the clean run. Unsigned
    (``link.signing: off``), so that the garbage meets the parser's own checks rather than the
    signature check first."""
    out = tmp_path / "garbage"
    r = run_python(_GARBAGE_RUN.format(n_ctrl=10000, n_orch=2000, scenario=str(SCENARIO), out=str(out), fmu=str(fmu)))
    assert r["exit"] == 0, r["reason"]
    assert r["sent"] == [10000, 2000] and r["done_step"] < 400, r   # the flood ended before the run
    ctrl, orch = r["ctrl"], r["orch"]
    # the kernel may discard part of a flood when the socket buffer is full (net.core.rmem_max caps
    # it; seen under load: 9,014 of 10,000 arrived): every datagram that arrived is dropped and counted
    dropped = ctrl["link_datagrams_dropped"]
    assert 5000 <= dropped <= 10000 and ctrl["states"] == 400 and ctrl["law_steps"] == 400
    rejected = sum(ctrl[f"link_{k}"] for k in ("bad_crc", "bad_prefix", "truncated", "empty", "bad_other", "unknown",
                                               "wrong_system", "parse_errors", "parse_exceptions"))
    assert rejected >= dropped and ctrl["link_wrong_system"] > 0 and ctrl["link_unknown"] > 0 and ctrl["link_bad_crc"] > 0
    assert 1000 <= orch["datagrams_dropped"] <= 2000
    assert r["misses"] == 0
    assert (out / "timeseries.csv").read_bytes() == (clean / "timeseries.csv").read_bytes()
    _tlog_ok(out / "telemetry.tlog")


# ------------------------------------------------------------------------------------------ signing
def test_signing_rejects_unsigned_and_wrong_key_frames(tmp_path, fmu, clean):
    from interfaces import codec, contract, link, mavlink_dialect

    mod = mavlink_dialect.load()
    key = tmp_path / "signing.key"
    link.write_signing_key(key)
    wrong = tmp_path / "wrong.key"
    link.write_signing_key(wrong)
    svc = Service("--signing-key", str(key), log=tmp_path / "controller.log")
    sent = {"unsigned": 0, "wrong": 0}
    out = tmp_path / "signed"

    def intruders():
        plain = link.MavlinkLink(link.LinkOptions(peer=svc.address, system_id=1, component_id=1))
        forger = link.MavlinkLink(link.LinkOptions(peer=svc.address, system_id=1, component_id=1,
                                                   signing_key_file=wrong, signing_link_id=0))
        disarm = mod.MAVLink_command_long_message(1, 191, 400, 0, 0, 0, 0, 0, 0, 0, 0)
        x = np.array(contract.X0_DEFAULT)
        try:
            # while the run steps (its tlog has grown past the handshake; the 400 steps take well
            # under a second on a fast HIL path, so no fixed start delay), and all before it ends
            tlog = out / "telemetry.tlog"
            deadline = time.monotonic() + 30
            while not (tlog.exists() and tlog.stat().st_size > 20_000) and time.monotonic() < deadline:
                time.sleep(0.002)
            for i in range(100):
                for lk, name in ((plain, "unsigned"), (forger, "wrong")):
                    msg = disarm if i % 2 else codec.encode_state(0.0, 0, x)[0]
                    lk.send(msg)
                    sent[name] += 1
                time.sleep(0.0005)
        finally:
            plain.close()
            forger.close()

    th = threading.Thread(target=intruders)
    th.start()
    try:
        p = mrs_run(SCENARIO, out, "output.plots=false", "timing.timeout_s=2.0", f"controller.address={svc.url}",
                    f"controller.signing_key={key}", duration=2.0, fmu=fmu)
    finally:
        th.join()
    assert p.returncode == 0, p.stderr
    # an unsigned state (two frames) gets no answer; a correctly signed one does
    probe = link.MavlinkLink(link.LinkOptions(peer=svc.address, system_id=1, component_id=1))
    good = link.MavlinkLink(link.LinkOptions(peer=svc.address, system_id=1, component_id=1, signing_key_file=key))
    try:
        probe.send_many(codec.encode_state(0.0, 0, np.array(contract.X0_DEFAULT)))
        assert probe.recv_match("ACTUATOR_COMMAND", timeout=0.3) is None
        good.send_many(codec.encode_state(0.0, 0, np.array(contract.X0_DEFAULT)))
        assert good.recv_match("ACTUATOR_COMMAND", timeout=3.0) is not None
    finally:
        probe.close()
        good.close()
    status = svc.stop()
    assert sent == {"unsigned": 100, "wrong": 100}
    assert status["link_unsigned"] == 102 and status["link_bad_signature"] == 100
    assert (out / "timeseries.csv").read_bytes() == (clean / "timeseries.csv").read_bytes()  # disarms never landed
    assert summary(out)["controller_status"]["bad_sig"] == 100


def test_signing_key_readable_by_others_is_refused(tmp_path):
    from interfaces import link

    key = tmp_path / "open.key"
    link.write_signing_key(key)
    os.chmod(key, 0o644)
    p = subprocess.run([sys.executable, "-m", "controller_service.cli", "serve", "--signing-key", str(key)],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "chmod 600" in p.stderr and len(p.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------------------------------ dead / silent controller
_KILL_RUN = r'''
import json, os, sys
from cosim.orchestrator import OrchestratorOptions
from cosim.runner import run_scenario

def on_step(k, orch):
    if k == {kill}:
        orch.controller.proc.kill()

o = run_scenario({scenario!r}, {out!r}, duration_s=3.0, overrides={{"plant.fmu": {fmu!r}, "output.plots": False,
                 "timing.mode": {mode!r}}}, options=OrchestratorOptions(on_step=on_step))
print(json.dumps({{"exit": o.exit_code, "reason": o.reason, "failsafe": o.summary["failsafe"],
                  "steps": o.summary["steps"]}}))
sys.stdout.flush()
os._exit(0)
'''


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_controller_killed_mid_run_gives_failsafe_and_exit_3(tmp_path, fmu, mode):
    out = tmp_path / "killed"
    kill = 100 if mode == "lockstep" else 40
    r = run_python(_KILL_RUN.format(kill=kill, scenario=str(SCENARIO), out=str(out), fmu=str(fmu), mode=mode))
    assert r["exit"] == 3, r
    fs = r["failsafe"]
    assert kill <= fs["step"] < kill + 10                     # detected within 10 control periods
    assert "exited with status -9 (SIGKILL)" in r["reason"] and "\n" not in r["reason"]
    assert fs["action"] == "hold"
    if mode == "lockstep":
        assert fs["last_command_step"] == kill - 1
    kill = fs["last_command_step"] + 1                       # realtime: the last command may be late
    # logs complete: the CSV has every period up to the end of the 1 s failsafe tail
    header, data = read_csv(out / "timeseries.csv")
    assert data.shape[0] == r["steps"] == fs["step"] + 200
    failsafe = col(header, data, "failsafe")
    assert failsafe[: fs["step"]].sum() == 0 and failsafe[fs["step"]:].all()
    u = data[:, [header.index(f"u_f{i} [N]") for i in (1, 2, 3, 4)]]
    last = np.flatnonzero(col(header, data, "cmd_step") == fs["last_command_step"])[0]
    assert np.array_equal(u[fs["step"]:], np.repeat(u[last:last + 1], data.shape[0] - fs["step"], axis=0))  # hold
    s = summary(out)
    assert s["exit_code"] == 3 and s["failsafe"]["step"] == fs["step"]
    counts = _tlog_ok(out / "telemetry.tlog")
    assert counts["ACTUATOR_COMMAND"] == fs["last_command_step"] + 1


def test_silent_controller_is_detected_and_run_ends_with_exit_3(tmp_path, fmu):
    """An attached controller stops answering (SIGSTOP): silence for timing.silence_periods
    periods, failsafe zero_torque_hover, exit 3, a one-line reason on stderr."""
    svc = Service(log=tmp_path / "controller.log")
    out = tmp_path / "silent"
    proc = subprocess.Popen([sys.executable, "-m", "mrs.cli", "run", str(SCENARIO), "--out", str(out),
                             "--duration", "20", "--quiet", "--set", f"plant.fmu={fmu}", "--set", "output.plots=false",
                             "--set", f"controller.address={svc.url}", "--set", "timing.timeout_s=0.2",
                             "--set", "failsafe.action=zero_torque_hover"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        tlog = out / "telemetry.tlog"
        deadline = time.monotonic() + 60
        while not (tlog.exists() and tlog.stat().st_size > 80_000):   # ~150 periods in
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.poll() else "slow"
            time.sleep(0.01)
        os.kill(svc.proc.pid, signal.SIGSTOP)
        _, err = proc.communicate(timeout=60)
    finally:
        os.kill(svc.proc.pid, signal.SIGCONT)
        svc.stop()
    assert proc.returncode == 3, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("mrs run: controller lost: controller silent for 10 control periods")
    s = summary(out)
    fs = s["failsafe"]
    assert fs["action"] == "zero_torque_hover"
    header, data = read_csv(out / "timeseries.csv")
    first_silent = fs["last_command_step"] + 1
    assert fs["step"] - first_silent == 9                     # the 10th silent period
    from dynamics.aerial_manipulator import hover_thrust
    from dynamics.modules import PlantParams

    uf = data[fs["step"]:, [header.index(f"u_f{i} [N]") for i in (1, 2, 3, 4)]]
    tau = data[fs["step"]:, [header.index(f"u_tau{i} [N.m]") for i in (1, 2, 3)]]
    assert np.all(uf == hover_thrust(PlantParams())) and np.all(tau == 0.0)
    assert s["deadline_misses"] >= 10                         # (more if a reply was late under load)
    _tlog_ok(out / "telemetry.tlog")


# ------------------------------------------------------------------------------------------ link faults
def test_ten_percent_packet_loss(tmp_path, fmu):
    """Seeded loss in both directions: exactly the drops the fault model plans, no waiting on them
    (no deadline misses), the previous command held for every lost period."""
    from scenarios.linkfaults import LinkFaults
    from scenarios.schema import load_scenario

    out = tmp_path / "loss"
    p = mrs_run(SCENARIO, out, "output.plots=false", "link.loss=0.1", duration=2.0, fmu=fmu)
    assert p.returncode == 0, p.stderr
    scn = load_scenario(SCENARIO, {"link.loss": 0.1, "duration_s": 2.0})
    lf = LinkFaults.from_scenario(scn)
    n = scn.n_steps
    drop_out = np.array([lf.plan(k, "outgoing").drop for k in range(n)])
    drop_in = np.array([lf.plan(k, "incoming").drop for k in range(n)]) & ~drop_out
    s = summary(out)
    assert s["counters"]["dropped_outgoing"] == drop_out.sum() and s["counters"]["dropped_incoming"] == drop_in.sum()
    assert s["lost_packets"] == drop_out.sum() + drop_in.sum()
    assert 0.05 * 2 * n < s["lost_packets"] < 0.15 * 2 * n and s["deadline_misses"] == 0 and s["failsafe"] is None
    header, data = read_csv(out / "timeseries.csv")
    lost = col(header, data, "cmd_lost").astype(bool)
    assert np.array_equal(lost, drop_out | drop_in)
    k, cmd = col(header, data, "step"), col(header, data, "cmd_step")
    assert np.all(cmd[~lost] == k[~lost]) and np.all(cmd[lost] < k[lost])
    assert s["controller_status"]["states"] == n - drop_out.sum()


def test_delay_and_duplication(tmp_path, fmu):
    """One period of delay each way: the command of step k is applied at step k + 2; duplicated
    states are answered again from the controller's cache, duplicated replies ignored. (Two periods
    each way make this closed loop diverge within a second: the law does not model the delay.)"""
    out = tmp_path / "delay"
    p = mrs_run(SCENARIO, out, "output.plots=false", "link.delay_periods=1", "link.duplicate=0.3", duration=1.0,
                fmu=fmu)
    assert p.returncode == 0, p.stderr
    header, data = read_csv(out / "timeseries.csv")
    k, cmd = col(header, data, "step"), col(header, data, "cmd_step")
    assert np.all(cmd[2:] == k[2:] - 2) and np.all(cmd[:2] == -1)     # hover until the first command arrives
    s = summary(out)
    c = s["counters"]
    assert c["duplicated_outgoing"] > 20 and c["duplicate_replies"] >= c["duplicated_outgoing"]
    assert s["controller_status"]["repeated_states"] == c["duplicated_outgoing"]
    assert s["controller_status"]["law_steps"] == 199     # the last state was still in the delay line


# ------------------------------------------------------------------------------------------ bad input
def test_scenario_with_three_mistakes_lists_all_and_runs_nothing(tmp_path, fmu):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: bad\n"
        "duration_s: 1\n"
        "controller:\n"
        "  c_ww: 0.1\n"              # unknown key (typo)
        "  rate_hz: fast\n"          # not a number
        "timing:\n"
        "  silence_periods: 0\n"     # out of range
    )
    out = tmp_path / "never"
    p = mrs_run(bad, out, duration=1.0, fmu=fmu)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith(str(bad))]
    assert len(lines) == 3, p.stderr
    assert lines[0].startswith(f"{bad}:4: controller.c_ww: unknown key")
    assert lines[1].startswith(f"{bad}:5: controller.rate_hz:")
    assert lines[2].startswith(f"{bad}:7: timing.silence_periods:")
    assert not out.exists()


class _FakeController:
    """A controller that acknowledges commands and answers states with hover, and NaN at ``nan_step``."""

    def __init__(self, nan_step: int):
        from interfaces import codec, link, mavlink_dialect

        self.mod = mavlink_dialect.load()
        self.codec = codec
        self.link = link.MavlinkLink(link.LinkOptions(system_id=1, component_id=191))
        self.nan_step = nan_step
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.loop)
        self.thread.start()

    @property
    def url(self) -> str:
        return f"udp:127.0.0.1:{self.link.address[1]}"

    def loop(self) -> None:
        asm = self.codec.StateAssembler()
        while not self.stop.is_set():
            m = self.link.recv(0.05)
            if m is None:
                continue
            t = m.get_type()
            if t == "COMMAND_LONG":
                self.link.send(self.mod.MAVLink_command_ack_message(m.command, 0, 0, 0, 1, 1))
            st = asm.push(m)
            if st is not None:
                u = np.array([23.0] * 4 + [0.0] * 3)
                if st.step == self.nan_step:
                    u[0] = np.nan
                self.link.send(self.codec.encode_command(st.time_s, st.step, u))

    def close(self) -> None:
        self.stop.set()
        self.thread.join()
        self.link.close()


def test_nan_command_stops_the_run_with_one_line(tmp_path, fmu):
    fake = _FakeController(nan_step=20)
    out = tmp_path / "nan"
    try:
        p = mrs_run(SCENARIO, out, "output.plots=false", f"controller.address={fake.url}", duration=1.0, fmu=fmu)
    finally:
        fake.close()
    assert p.returncode == 1
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1
    assert ("non-finite plant input u_f1 = nan at t = 0.1000 s (step 20), from the controller's command of step 20"
            in lines[0])
    header, data = read_csv(out / "timeseries.csv")
    assert data.shape[0] == 21 and np.isnan(col(header, data, "u_f1")[20])
    assert summary(out)["exit_code"] == 1
    _tlog_ok(out / "telemetry.tlog")


_NAN_DISTURBANCE = r'''
import json, os, sys
import numpy as np
from cosim.orchestrator import OrchestratorOptions
from cosim.runner import run_scenario

def on_step(k, orch):
    if k == 10:
        at = orch.disturbance.at
        orch.disturbance.at = lambda t, step=None: (lambda w: (w.__setitem__(4, np.nan), w)[1])(at(t, step))

o = run_scenario({scenario!r}, {out!r}, duration_s=1.0, overrides={{"plant.fmu": {fmu!r}, "output.plots": False}},
                 options=OrchestratorOptions(on_step=on_step))
print(json.dumps({{"exit": o.exit_code, "reason": o.reason}}))
sys.stdout.flush()
os._exit(0)
'''


def test_nan_disturbance_input_is_named(tmp_path, fmu):
    r = run_python(_NAN_DISTURBANCE.format(scenario=str(SCENARIO), out=str(tmp_path / "nan_w"), fmu=str(fmu)))
    assert r["exit"] == 1
    assert r["reason"].startswith("non-finite plant input w_1tau_y = nan at t = 0.0500 s (step 10), "
                                  "from the scenario disturbance")


_NOBODY = r'''
import json, os, sys, time
from cosim.orchestrator import OrchestratorOptions
from cosim.runner import run_scenario

t0 = time.monotonic()
o = run_scenario({scenario!r}, {out!r}, duration_s=1.0, overrides={{"plant.fmu": {fmu!r}, "output.plots": False,
                 "controller.address": "udp:127.0.0.1:{port}"}}, options=OrchestratorOptions(handshake_timeout_s=0.5))
print(json.dumps({{"exit": o.exit_code, "reason": o.reason, "elapsed": time.monotonic() - t0}}))
sys.stdout.flush()
os._exit(0)
'''


def test_attaching_to_nobody_fails_fast_with_exit_3(tmp_path, fmu):
    from test_hil_support import free_port

    r = run_python(_NOBODY.format(scenario=str(SCENARIO), out=str(tmp_path / "nobody"), fmu=str(fmu), port=free_port()))
    assert r["exit"] == 3 and "did not answer the reset command: no COMMAND_ACK within 0.5 s" in r["reason"]
    assert r["elapsed"] < 10


def test_sigterm_stops_a_run_cleanly_with_every_output(tmp_path, fmu):
    """A supervisor (a sweep cancelling a run) sends SIGTERM: the service is stopped, the FMU freed,
    every output written, exit status 130."""
    out = tmp_path / "term"
    proc = subprocess.Popen([sys.executable, "-m", "mrs.cli", "run", str(SCENARIO), "--out", str(out),
                             "--duration", "30", "--quiet", "--set", f"plant.fmu={fmu}", "--set", "output.plots=false"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tlog = out / "telemetry.tlog"
    deadline = time.monotonic() + 60
    while not (tlog.exists() and tlog.stat().st_size > 50_000):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    s = summary(out)
    assert s["exit_code"] == 130 and s["reason"].startswith("interrupted at step")
    # the service was stopped and reported (it may have seen the state of the interrupted period)
    assert s["controller_status"]["states"] in (s["steps"], s["steps"] + 1)
    header, data = read_csv(out / "timeseries.csv")
    assert data.shape[0] == s["steps"]
    _tlog_ok(tlog)
