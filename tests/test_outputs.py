"""Outputs never lie (issue 12): a non-empty --out is refused unless --force, a run marks itself in
progress, summary.json comes last and atomically, temp folders do not outlive their run, and the
Dask dashboard stays on loopback unless asked."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_disturbed.yaml"


def _run(out: Path, *extra: str) -> int:
    from mrs.cli import main

    return main(["run", str(SCENARIO), "--out", str(out), "--in-process", "--quiet", "--duration", "0.1",
                 "--set", "output.plots=false", *extra])


def test_non_empty_out_is_refused_unless_forced(tmp_path, capsys):
    out = tmp_path / "run"
    assert _run(out) == 0
    first = json.loads((out / "summary.json").read_text())
    (out / "notes.txt").write_text("mine")
    (out / "summary.json").write_text('{"steps": 24000}')         # an earlier, longer run's summary
    assert _run(out) == 2
    err = capsys.readouterr().err
    assert "is not empty" in err and "--force" in err and len(err.strip().splitlines()) == 1
    assert json.loads((out / "summary.json").read_text()) == {"steps": 24000}   # untouched
    assert _run(out, "--force") == 0
    assert json.loads((out / "summary.json").read_text())["steps"] == first["steps"] == 20
    assert (out / "notes.txt").read_text() == "mine"                # not ours: kept
    assert not (out / "run.in_progress").exists() and not (out / "summary.json.tmp").exists()


def test_in_progress_marker_while_running_and_no_stale_summary(tmp_path):
    """While the run goes on the folder holds the marker and no summary.json (the old one was
    removed before the run started); at the end the summary is in place and the marker gone."""
    from cosim.outputs import IN_PROGRESS
    from cosim.runner import run_scenario

    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text('{"exit_code": 0, "steps": 24000}')
    (out / "timeseries.csv").write_text("old\n")
    seen = {}

    def progress(k, n):
        if not seen:
            seen["marker"] = json.loads((out / IN_PROGRESS).read_text())
            seen["summary"] = (out / "summary.json").exists()
            seen["csv"] = (out / "timeseries.csv").exists()
    o = run_scenario(SCENARIO, out, duration_s=0.2, in_process=True, overrides={"output.plots": False},
                     progress=progress, force=True)
    assert o.exit_code == 0
    assert seen["marker"]["pid"] == os.getpid() and seen["marker"]["scenario"] == "paper_disturbed"
    assert seen["summary"] is False and seen["csv"] is False
    assert json.loads((out / "summary.json").read_text())["steps"] == 40 and not (out / IN_PROGRESS).exists()


def test_write_atomic_leaves_the_old_file_or_the_new(tmp_path, monkeypatch):
    """A failure while writing (disk full, a kill between write and rename) leaves the old file."""
    from cosim import outputs

    p = tmp_path / "summary.json"
    outputs.write_atomic(p, '{"a": 1}\n')

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(outputs.os, "replace", broken_replace)
    with pytest.raises(OSError):
        outputs.write_atomic(p, '{"a": 2}\n')
    assert p.read_text() == '{"a": 1}\n'


def test_stale_temp_folders_of_dead_runs_are_swept(tmp_path):
    from cosim.tempdirs import sweep_stale

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f"mrs-plant-{dead.pid}-abc"
    (stale / "resources").mkdir(parents=True)
    live = tmp_path / f"mrs-plant-{os.getpid()}-def"
    live.mkdir()
    other_kind = tmp_path / f"mrs-key-{dead.pid}-ghi"
    other_kind.mkdir()
    assert sweep_stale("plant", tmp_path) == [stale]
    assert not stale.exists() and live.exists() and other_kind.exists()


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    from test_hil_support import plant_fmu

    return plant_fmu(tmp_path_factory)


def test_sigterm_removes_the_extracted_fmu(tmp_path, fmu):
    """A HIL run stopped with SIGTERM leaves no extracted FMU folder of its own (exit 130), and its
    summary.json is complete with the marker gone."""
    import glob
    import tempfile

    out = tmp_path / "term"
    proc = subprocess.Popen([sys.executable, "-m", "mrs.cli", "run", str(SCENARIO), "--out", str(out), "--duration",
                             "30", "--quiet", "--set", f"plant.fmu={fmu}", "--set", "output.plots=false"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not glob.glob(f"{tempfile.gettempdir()}/mrs-plant-{proc.pid}-*"):
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    while not ((out / "telemetry.tlog").exists() and (out / "telemetry.tlog").stat().st_size > 20_000):
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(30) == 130
    assert not glob.glob(f"{tempfile.gettempdir()}/mrs-plant-{proc.pid}-*")
    assert (out / "summary.json").exists() and not (out / "run.in_progress").exists()


def test_dask_dashboard_binds_loopback_by_default():
    from sweeps.sweep import _open_client

    client, cluster = _open_client(1, None)
    try:
        addrs = [s.getsockname()[0] for s in cluster.scheduler.http_server._sockets.values()]
        assert addrs and all(a == "127.0.0.1" for a in addrs), addrs
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    finally:
        client.close()
        cluster.close()


def test_a_run_killed_in_a_reused_out_leaves_no_summary(tmp_path, fmu):
    """Issue 12's probe: a run killed (SIGKILL) in a reused --out used to leave the old summary.json
    (exit 0, 24,000 steps) next to the new partial CSV. With --force the old outputs go first; the
    killed run leaves the in-progress marker and no summary.json; its extracted FMU folder is swept
    by the next run."""
    import glob
    import tempfile

    out = tmp_path / "reused"
    out.mkdir()
    (out / "summary.json").write_text('{"exit_code": 0, "steps": 24000}')
    (out / "timeseries.csv").write_text("old\n")
    proc = subprocess.Popen([sys.executable, "-m", "mrs.cli", "run", str(SCENARIO), "--out", str(out), "--force",
                             "--duration", "30", "--quiet", "--set", f"plant.fmu={fmu}", "--set", "output.plots=false"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not ((out / "telemetry.tlog").exists() and (out / "telemetry.tlog").stat().st_size > 20_000):
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    proc.kill()
    proc.wait(10)
    assert not (out / "summary.json").exists() and not (out / "timeseries.csv").exists()
    assert json.loads((out / "run.in_progress").read_text())["pid"] == proc.pid
    assert glob.glob(f"{tempfile.gettempdir()}/mrs-plant-{proc.pid}-*")        # left behind by the kill
    nxt = subprocess.run([sys.executable, "-m", "mrs.cli", "run", str(SCENARIO), "--out", str(tmp_path / "next"),
                          "--duration", "0.05", "--quiet", "--set", f"plant.fmu={fmu}", "--set", "output.plots=false"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert nxt.returncode == 0, nxt.stderr
    assert not glob.glob(f"{tempfile.gettempdir()}/mrs-plant-{proc.pid}-*")     # swept at the next start
