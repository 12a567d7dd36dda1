"""tlog writer/reader, pymavlink's mavlogdump.py on our logs, and ``mrs inspect`` on a synthetic log."""
from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from interfaces import codec, contract, mavlink_dialect, tlog
from inspection import inspect as mrs_inspect

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_700_000_000_000_000  # us, a multiple of 4


@pytest.fixture(scope="module")
def mod():
    return mavlink_dialect.load()


def env_for_subprocess():
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


# --- writer / reader ---------------------------------------------------------------------------
def _state_frames(mod, n):
    """The PLANT_STATE_A/B frames of n steps (state k filled with k), consecutive sequence numbers."""
    mav = mod.MAVLink(None, 1, 1)
    frames = []
    for k in range(n):
        for m in codec.encode_state(k * 0.005, k, np.full(contract.N_X, float(k))):
            frames.append(m.pack(mav))
            mav.seq = (mav.seq + 1) & 0xFF
    return frames


def test_records_round_trip_with_link_ids(tmp_path, mod):
    frames = _state_frames(mod, 10)
    path = tmp_path / "a.tlog"
    with tlog.TlogWriter(path) as w:
        for i, f in enumerate(frames):
            w.write(f, link_id=i % 4, t_usec=T0 + 1000 * i + 3)  # low bits get replaced by the id
            assert path.stat().st_size == w.bytes_written  # each record is in the file at once
    raw = path.read_bytes()
    assert int.from_bytes(raw[:8], "big") == T0 | 0  # big-endian, id in the two low bits
    assert int.from_bytes(raw[8 + len(frames[0]):16 + len(frames[0])], "big") == (T0 + 1000) | 1
    recs = list(tlog.read_messages(path))
    assert [r.frame for r, _ in recs] == frames
    assert [r.link_id for r, _ in recs] == [i % 4 for i in range(len(frames))]
    assert [r.t_usec for r, _ in recs] == [T0 + 1000 * i for i in range(len(frames))]
    assert [m.get_type() for _, m in recs[:2]] == ["PLANT_STATE_A", "PLANT_STATE_B"]
    assert tlog.link_direction_id(1, "rx") == 3 and tlog.link_direction_id(0, "tx") == 0


def test_batched_records_are_the_same_bytes(tmp_path, mod):
    """write_records (one os.write per batch, the orchestrator's per-period flush) == write per record."""
    frames = _state_frames(mod, 6)
    records = [(f, i % 4, T0 + 1000 * i + 3) for i, f in enumerate(frames)]
    one, batched = tmp_path / "one.tlog", tmp_path / "batched.tlog"
    with tlog.TlogWriter(one) as w:
        for r in records:
            w.write(*r)
    with tlog.TlogWriter(batched) as w:
        w.write_records(records[:5])
        assert batched.stat().st_size == w.bytes_written and w.records_written == 5
        w.write_records([])
        w.write_records(records[5:])
        assert (w.records_written, w.bytes_written) == (len(records), one.stat().st_size)
        with pytest.raises(ValueError, match="link_id"):
            w.write_records([(frames[0], 4, T0)])
    assert batched.read_bytes() == one.read_bytes()


def test_reader_rejects_non_tlogs_and_truncation(tmp_path, mod):
    good = tmp_path / "g.tlog"
    with tlog.TlogWriter(good) as w:
        w.write_message(_packed(mod, codec.encode_heartbeat(2)), 0, T0)
        w.write_message(_packed(mod, codec.encode_heartbeat(2)), 0, T0 + 8)
    data = good.read_bytes()
    (tmp_path / "cut.tlog").write_bytes(data[:-5])
    with pytest.raises(tlog.TlogFormatError, match="truncated record 1"):
        list(tlog.iter_records(tmp_path / "cut.tlog"))
    assert len(list(tlog.iter_records(tmp_path / "cut.tlog", strict=False))) == 1
    (tmp_path / "text.tlog").write_text("this is not a telemetry log at all\n")
    with pytest.raises(tlog.TlogFormatError, match="not a tlog"):
        list(tlog.iter_records(tmp_path / "text.tlog"))


def _packed(mod, msg, sysid=1):
    msg.pack(mod.MAVLink(None, sysid, 1))
    return msg


_KILL_WRITER = """
import sys, time
from interfaces import codec, tlog, mavlink_dialect
mod = mavlink_dialect.load()
mav = mod.MAVLink(None, 1, 1)
w = tlog.TlogWriter(sys.argv[1])
msgs = codec.encode_state(0.0, 0, [0.5] * 38)
print("ready", flush=True)
k = 0
while True:
    for m in msgs:
        w.write(m.pack(mav))
    k += 1
"""


def test_a_killed_writer_leaves_only_whole_records(tmp_path):
    path = tmp_path / "killed.tlog"
    p = subprocess.Popen([sys.executable, "-c", _KILL_WRITER, str(path)], cwd=ROOT, env=env_for_subprocess(),
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    time.sleep(0.3)
    p.send_signal(signal.SIGKILL)
    p.wait(10)
    recs = list(tlog.iter_records(path))  # strict: raises on half a record
    assert len(recs) > 100


# --- mavlogdump.py -------------------------------------------------------------------------------
def _dump_log(tmp_path, mod):
    rng = np.random.default_rng(11)
    mav = mod.MAVLink(None, 1, 1)
    xs = [rng.standard_normal(contract.N_X) for _ in range(5)]
    path = tmp_path / "dump.tlog"
    with tlog.TlogWriter(path) as w:
        for k, x in enumerate(xs):
            for m in codec.encode_state(k * 0.005, k, x) + [codec.encode_command(k * 0.005, k, x[:7])]:
                w.write(m.pack(mav), t_usec=T0 + 5000 * k)
                mav.seq = (mav.seq + 1) & 0xFF
    return path, xs


def _check_json_dump(out, xs):
    lines = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    types = [d["meta"]["type"] for d in lines]
    assert types.count("PLANT_STATE_A") == 5 and types.count("PLANT_STATE_B") == 5 and types.count("ACTUATOR_COMMAND") == 5
    a = [d["data"] for d in lines if d["meta"]["type"] == "PLANT_STATE_A"]
    b = [d["data"] for d in lines if d["meta"]["type"] == "PLANT_STATE_B"]
    for k, x in enumerate(xs):
        assert a[k]["step"] == k
        np.testing.assert_array_equal(np.array(a[k]["q"] + a[k]["q_dot"] + b[k]["xi"]), x)  # exact
    assert lines[0]["meta"]["timestamp"] == pytest.approx(T0 * 1e-6)


def test_mavlogdump_reads_our_log_through_the_wrapper(tmp_path, mod):
    """The documented command: python -m interfaces.mavlink_dialect mavlogdump --dialect mrs_cosim LOG."""
    path, xs = _dump_log(tmp_path, mod)
    cmd = mavlink_dialect.mavlogdump_command(["--dialect", "mrs_cosim", "--format", "json", str(path)])
    r = subprocess.run(cmd, cwd=ROOT, env=env_for_subprocess(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    _check_json_dump(r.stdout, xs)
    r = subprocess.run(mavlink_dialect.mavlogdump_command(["--dialect", "mrs_cosim", "--show-types", str(path)]),
                       cwd=ROOT, env=env_for_subprocess(), capture_output=True, text=True, timeout=60)
    assert set(r.stdout.split()) == {"PLANT_STATE_A", "PLANT_STATE_B", "ACTUATOR_COMMAND"}


def test_readme_mavlogdump_command_decodes_our_messages(tmp_path, mod):
    """The README's command as written (the dialect is the wrapper's default): no UNKNOWN_* record."""
    path, xs = _dump_log(tmp_path, mod)
    readme = (ROOT / "README.md").read_text()
    line = next(ln for ln in readme.splitlines() if "interfaces.mavlink_dialect mavlogdump" in ln)
    cmd = line[line.index("python -m"):].split("`")[0].split()
    assert cmd[-1] == "runs/demo/telemetry.tlog"
    r = subprocess.run([sys.executable, *cmd[1:-1], str(path)], cwd=ROOT, env=env_for_subprocess(),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "UNKNOWN" not in r.stdout and r.stdout.count("PLANT_STATE_A") == len(xs)


def _pymavlink_overlay(dest: Path) -> Path:
    """A pymavlink whose dialects/v20 and generator folders are private, so that an MDEF run of
    mavutil generates mrs_cosim.py there and not into the shared site-packages."""
    import pymavlink

    real = Path(pymavlink.__file__).parent
    pkg = dest / "pymavlink"
    pkg.mkdir(parents=True)
    for entry in real.iterdir():
        if entry.name not in ("dialects", "generator"):
            (pkg / entry.name).symlink_to(entry)
    import shutil

    shutil.copytree(real / "generator", pkg / "generator", symlinks=True)
    (pkg / "dialects").mkdir()
    for entry in (real / "dialects").iterdir():
        if entry.name != "v20":
            (pkg / "dialects" / entry.name).symlink_to(entry)
    (pkg / "dialects" / "v20").mkdir()
    for entry in (real / "dialects" / "v20").iterdir():
        (pkg / "dialects" / "v20" / entry.name).symlink_to(entry)
    return dest


def test_mavlogdump_script_with_mdef(tmp_path, mod):
    """The plain script: MDEF=DIR mavlogdump.py --dialect mrs_cosim LOG (DIR from write_mdef)."""
    import importlib.util

    path, xs = _dump_log(tmp_path, mod)
    mdef = mavlink_dialect.write_mdef(tmp_path / "mdef")
    overlay = _pymavlink_overlay(tmp_path / "overlay")
    script = Path(importlib.util.find_spec("pymavlink.tools.mavlogdump").origin)  # not imported: it parses argv
    env = dict(os.environ, MDEF=str(mdef), PYTHONPATH=str(overlay))
    r = subprocess.run([sys.executable, str(script), "--dialect", "mrs_cosim", "--format", "json", str(path)],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    _check_json_dump(r.stdout, xs)
    assert (overlay / "pymavlink" / "dialects" / "v20" / "mrs_cosim.py").is_file()  # generated in the overlay


# --- inspect ----------------------------------------------------------------------------------
N_STEPS = 400
PERIOD_US = 5000
MISSING = {17, 100, 250}  # the controller never answered these
DUPLICATED = {50, 51}  # answered twice
LOST_TELEMETRY = {10, 11, 12}  # packed (seq used) but absent from the log
LOST_B = 300  # PLANT_STATE_B of this step packed but absent: incomplete state, its command an orphan


def write_synthetic_log(path, mod, seed=5):
    """A lockstep log with known timestamps; returns what inspect must find, computed independently."""
    rng = np.random.default_rng(seed)
    plant = mod.MAVLink(None, 1, 1)
    ctrl = mod.MAVLink(None, 2, 191)
    records = []  # (t_usec, link_id, frame)

    def put(mav, msg, t, link_id, keep=True):
        frame = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        if keep:
            records.append((t, link_id, frame))

    latencies = []
    for k in range(N_STEPS):
        t_a = T0 + k * PERIOD_US
        t_b = t_a + 20
        x = rng.standard_normal(contract.N_X)
        a, b = codec.encode_state(k * 0.005, k, x)
        put(plant, a, t_a, 0)
        put(plant, b, t_b, 0, keep=(k != LOST_B))
        if k % 200 == 0:
            put(plant, codec.encode_heartbeat(mod.MAV_TYPE_QUADROTOR), t_b + 4, 0)
            put(ctrl, codec.encode_heartbeat(mod.MAV_TYPE_ONBOARD_CONTROLLER), t_a + 8, 1)
        if k in MISSING:
            continue
        lat = 4 * int(rng.integers(10, 600))  # 40 .. 2396 us, multiples of 4
        t_c = t_b + lat
        put(ctrl, codec.encode_command(k * 0.005, k, x[:7]), t_c, 1)
        if k != LOST_B:
            latencies.append(lat)
        if k in DUPLICATED:
            put(ctrl, codec.encode_command(k * 0.005, k, x[:7]), t_c + 40, 1)
        tel = codec.ControllerTelemetry(k * 0.005, k, x[:3], x[3:6], x[6:9], x[9:13], 0.1, 0.2)
        put(ctrl, codec.encode_telemetry(tel), t_c + 80, 1, keep=(k not in LOST_TELEMETRY))
    records.sort(key=lambda r: r[0])
    with tlog.TlogWriter(path) as w:
        for t, link_id, frame in records:
            w.write(frame, link_id, t)
    lat = np.array(latencies, dtype=float)
    n_cmd = N_STEPS - len(MISSING) + len(DUPLICATED)
    return {
        "counts": {"PLANT_STATE_A": N_STEPS, "PLANT_STATE_B": N_STEPS - 1, "ACTUATOR_COMMAND": n_cmd,
                   "CONTROLLER_TELEMETRY": N_STEPS - len(MISSING) - len(LOST_TELEMETRY), "HEARTBEAT": 4},
        "latency": (np.percentile(lat, 50), np.percentile(lat, 99), lat.max(), lat.size),
        "records": len(records),
    }


def test_inspect_counts_gaps_and_latencies(tmp_path, mod):
    path = tmp_path / "run.tlog"
    exp = write_synthetic_log(path, mod)
    r = mrs_inspect.analyze(str(path))
    assert r.records == exp["records"] and r.bad_frames == 0
    assert {t: s.count for t, s in r.types.items()} == exp["counts"]
    assert r.types["PLANT_STATE_A"].log_rate_hz == pytest.approx(1e6 / PERIOD_US)
    assert r.types["PLANT_STATE_A"].sim_rate_hz == pytest.approx(1 / 0.005)   # per simulated second
    assert r.types["HEARTBEAT"].sim_rate_hz == pytest.approx(3 / (200 * 0.005))  # 4 at steps 0 and 200
    seq = {(s.system, s.component): s for s in r.sequences}
    assert seq[(1, 1)].lost == 1 and seq[(1, 1)].duplicates == 0 and seq[(1, 1)].reordered == 0
    assert seq[(2, 191)].lost == len(LOST_TELEMETRY) and seq[(2, 191)].reordered == 0
    assert seq[(1, 1)].link_ids == {0} and seq[(2, 191)].link_ids == {1}
    p50, p99, mx, n = exp["latency"]
    assert r.latency.n == n
    assert r.latency.p50_us == pytest.approx(p50, abs=1e-9)
    assert r.latency.p99_us == pytest.approx(p99, abs=1e-9)
    assert r.latency.max_us == mx
    lk = r.lockstep
    assert lk.states == N_STEPS - 1 and lk.incomplete_states == 1 and lk.state_step_holes == 1
    assert lk.missing == len(MISSING) and set(lk.missing_steps) == MISSING
    assert lk.duplicated == len(DUPLICATED) and set(lk.duplicated_steps) == DUPLICATED
    assert lk.answered == N_STEPS - 1 - len(MISSING)
    assert lk.orphan_commands == 1
    text = mrs_inspect.format_report(r)
    assert "PLANT_STATE_A" in text and "missing steps: 17, 100, 250" in text


@pytest.mark.parametrize("cut", [1, 37, 100])
def test_inspect_reads_a_log_with_a_torn_last_record(tmp_path, mod, capsys, cut):
    """A log whose writer was killed mid-record (issue 12: mavutil read 11,579 of 11,580): every
    whole record is reported, a one-line warning names the torn one, exit 0."""
    path = tmp_path / "run.tlog"
    exp = write_synthetic_log(path, mod)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - cut])
    whole = sum(1 for _ in tlog.iter_records(path, strict=False))
    assert whole < exp["records"]
    assert mrs_inspect.run(_args(path)) == 0
    out, err = capsys.readouterr()
    assert err.startswith("mrs inspect: warning:") and "is torn" in err and len(err.strip().splitlines()) == 1
    assert "PLANT_STATE_A" in out
    r = mrs_inspect.analyze(str(path))
    assert r.records == whole and r.warnings


def test_streamed_report_equals_the_pymavlink_decoded_one(tmp_path, mod):
    """inspection/scan.py (header + CRC + step, no pymavlink objects) against pymavlink's decoder,
    on a log with bad-CRC and unknown-id frames mixed in."""
    path = tmp_path / "run.tlog"
    write_synthetic_log(path, mod)
    good = path.read_bytes()
    recs = list(tlog.iter_records(path))
    bad_crc = bytearray(recs[5].frame)
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(recs[6].frame)
    unknown[7] = 0xEE      # message id 0x..EE: not in the dialect
    with tlog.TlogWriter(path, append=True) as w:
        w.write(bytes(bad_crc), 0, recs[-1].t_usec + 4)
        w.write(bytes(unknown), 1, recs[-1].t_usec + 8)
    assert len(path.read_bytes()) > len(good)
    streamed = mrs_inspect.analyze(str(path))
    decoded = mrs_inspect.analyze(str(path), list(tlog.read_messages(path)))
    assert streamed.bad_frames == decoded.bad_frames == 1
    assert streamed.unknown_frames == decoded.unknown_frames == 1
    for f in ("records", "first_us", "last_us", "latency", "lockstep", "timeline"):
        assert repr(getattr(streamed, f)) == repr(getattr(decoded, f)), f   # repr: NaN == NaN
    assert {k: (v.count, v.first_us, v.last_us) for k, v in streamed.types.items()} == \
        {k: (v.count, v.first_us, v.last_us) for k, v in decoded.types.items()}
    assert [(s.system, s.component, s.frames, s.lost, s.duplicates, s.reordered, s.link_ids) for s in streamed.sequences] \
        == [(s.system, s.component, s.frames, s.lost, s.duplicates, s.reordered, s.link_ids) for s in decoded.sequences]


def _args(log, csv_dir=None, plot=None, link=None):
    return argparse.Namespace(log=str(log), csv=csv_dir and str(csv_dir), plot=plot and str(plot), link=link)


def test_inspect_cli_csv_and_plot(tmp_path, mod, capsys):
    path = tmp_path / "run.tlog"
    exp = write_synthetic_log(path, mod)
    parser = argparse.ArgumentParser(prog="mrs")
    sub = parser.add_subparsers(dest="command")
    mrs_inspect.add_parser(sub)
    args = parser.parse_args(["inspect", str(path), "--csv", str(tmp_path / "csv"), "--plot", str(tmp_path / "p.png")])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "latency state -> command" in out
    for t, n in exp["counts"].items():
        with (tmp_path / "csv" / f"{t}.csv").open() as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == n
        assert float(rows[0]["log_time_s"]) >= 0 and int(rows[0]["log_time_us"]) >= T0
    with (tmp_path / "csv" / "PLANT_STATE_A.csv").open() as fh:
        row = next(csv.DictReader(fh))
    assert set(contract.STATE_NAMES[:30]) <= set(row)  # columns named by the contract
    with (tmp_path / "csv" / "lockstep.csv").open() as fh:
        steps = list(csv.DictReader(fh))
    assert len(steps) == N_STEPS
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a folder gets one image per group; --link 0 keeps only the plant's records
    assert mrs_inspect.run(_args(path, plot=tmp_path / "plots", link=[0])) == 0
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == ["joints.png", "position.png"]  # no telemetry: no errors


@pytest.mark.parametrize("content", ["text", "empty", "missing", "garbage"])
def test_inspect_bad_input_is_one_line(tmp_path, mod, capsys, content):
    path = tmp_path / "bad.tlog"
    if content == "text":
        path.write_text("timestamp,value\n1,2\n3,4\n")
    elif content == "empty":
        path.write_bytes(b"")
    elif content == "garbage":
        path.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    rc = mrs_inspect.run(_args(path))
    err = capsys.readouterr().err
    assert rc != 0
    assert len(err.strip().splitlines()) == 1 and err.startswith("mrs inspect: error:")
    assert "Traceback" not in err


def test_inspect_module_entry_point_has_no_traceback(tmp_path):
    path = tmp_path / "x.tlog"
    path.write_bytes(b"\x00" * 7)
    r = subprocess.run([sys.executable, "-m", "inspection.inspect", str(path)], cwd=ROOT, env=env_for_subprocess(),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.count("\n") == 1
