"""What the command line prints: closed pipes, short-run warnings, result digits."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from test_hil_support import ROOT, SCENARIOS, plant_fmu


def env_for_subprocess() -> dict:
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return plant_fmu(tmp_path_factory)


def test_describe_into_a_closed_pipe_is_quiet(fmu):
    """`mrs fmu describe FMU | head`: the reader has gone before the first write; no traceback."""
    r, w = os.pipe()
    os.close(r)
    try:
        p = subprocess.run([sys.executable, "-m", "mrs.cli", "fmu", "describe", str(fmu)], stdout=w,
                           stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env_for_subprocess(), timeout=120)
    finally:
        os.close(w)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr, p.stderr


def test_short_run_says_where_the_metrics_window_went(tmp_path):
    p = subprocess.run([sys.executable, "-m", "mrs.cli", "run", str(SCENARIOS / "paper_disturbed.yaml"), "--out",
                        str(tmp_path), "--duration", "2", "--in-process", "--set", "output.plots=false"],
                       capture_output=True, text=True, cwd=ROOT, env=env_for_subprocess(), timeout=120)
    assert p.returncode == 0, p.stderr
    assert "warning: --duration 2: the metrics window is the second half of this run (t >= 1 s)" in p.stderr
    assert "inside the 3 s smooth start" in p.stderr
    line = p.stdout.strip().splitlines()[-1]
    err = line.split("rms position error ")[1].split(" m;")[0]
    assert len(err.replace(".", "").lstrip("0")) <= 4, line      # 4 significant digits, not 17


def test_run_from_another_folder_finds_the_fmu_beside_the_scenario(tmp_path, fmu):
    """plant.fmu is relative to the scenario file, not the working directory."""
    import shutil

    (tmp_path / "scn").mkdir()
    (tmp_path / "elsewhere").mkdir()
    shutil.copy(fmu, tmp_path / "scn" / "plant.fmu")
    text = (SCENARIOS / "paper_disturbed.yaml").read_text().replace("fmu: build/AerialManipulator.fmu", "fmu: plant.fmu")
    (tmp_path / "scn" / "s.yaml").write_text(text)
    p = subprocess.run([sys.executable, "-m", "mrs.cli", "run", "../scn/s.yaml", "--out", "out", "--duration", "0.2",
                        "--quiet", "--set", "output.plots=false", "--set", "timing.timeout_s=5.0"],
                       capture_output=True, text=True, cwd=tmp_path / "elsewhere", env=env_for_subprocess(), timeout=180)
    assert p.returncode == 0, p.stderr
    import json

    s = json.loads((tmp_path / "elsewhere" / "out" / "summary.json").read_text())
    assert s["steps"] == 40 and Path(s["fmu"]).resolve() == (tmp_path / "scn" / "plant.fmu").resolve()
