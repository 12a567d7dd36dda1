"""Input limits (issue 12): alias bombs fail fast, sizes are checked before anything is allocated,
an empty run is refused, an undecodable file is named; `mrs run` exits 2 with one line each."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_disturbed.yaml"

ALIAS_BOMB = """name: bomb
duration_s: 1
a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]
b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]
c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]
d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]
e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]
f: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]
g: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]
"""


def _mrs_run(tmp_path, scenario, *sets, capsys=None):
    from mrs.cli import main

    out = tmp_path / "out"
    code = main(["run", str(scenario), "--out", str(out), "--quiet", *sum((["--set", s] for s in sets), [])])
    return code, out


def test_a_nine_line_alias_bomb_fails_fast_with_a_clear_error(tmp_path, capsys):
    path = tmp_path / "bomb.yaml"
    path.write_text(ALIAS_BOMB)
    assert len(ALIAS_BOMB.splitlines()) == 9
    t0 = time.monotonic()
    code, out = _mrs_run(tmp_path, path)
    assert time.monotonic() - t0 < 5.0
    err = capsys.readouterr().err
    assert code == 2 and f"{path}:4: YAML alias *a is not allowed" in err and not out.exists()


def test_an_alias_in_a_set_value_is_refused(tmp_path, capsys):
    code, _ = _mrs_run(tmp_path, SCENARIO, "controller.k=[&a 0.1, *a, 0.05, 0.05, 0.25]")
    assert code == 2 and "YAML alias *a is not allowed" in capsys.readouterr().err


@pytest.mark.parametrize("sets, needle", [
    (("duration_s=1e9",), "is 200000000000 control periods, more than the 1440000"),
    (("controller.rate_hz=1e12",), "RATE_HZ (rate_hz): 1000000000000.0 is outside [1, 2000] Hz"),
    (("duration_s=1e-9",), "is 0 control periods: a run needs at least one"),
    (("disturbance.harmonic.frequencies_rad_s=" + str([1.0] * 65),), "at most 64 items"),
])
def test_sizes_are_checked_before_anything_runs(tmp_path, capsys, sets, needle):
    code, out = _mrs_run(tmp_path, SCENARIO, *sets)
    err = capsys.readouterr().err
    assert code == 2 and needle in err, err
    assert not out.exists()


def test_a_binary_scenario_file_is_named(tmp_path, capsys):
    path = tmp_path / "model.fmu"
    path.write_bytes(b"PK\x03\x04" + bytes(range(256)) * 4)
    code, _ = _mrs_run(tmp_path, path)
    err = capsys.readouterr().err
    assert code == 2 and f"{path}: not a UTF-8 text file" in err and "Traceback" not in err
    nul = tmp_path / "nul.yaml"
    nul.write_bytes(b"name: x\x00\nduration_s: 1\n")
    code, _ = _mrs_run(tmp_path, nul)
    assert code == 2 and f"{nul}: not a text file (it holds NUL bytes)" in capsys.readouterr().err


def test_a_huge_sweep_grid_is_refused_before_planning(tmp_path):
    from scenarios.schema import ScenarioError
    from sweeps.schema import load_sweep

    path = tmp_path / "big.yaml"
    path.write_text(f"name: big\nbase: {SCENARIO}\ngrid:\n"
                    + "".join(f"  controller.k.{i}: {[0.1 + j / 100 for j in range(20)]}\n" for i in range(5)))
    t0 = time.monotonic()
    with pytest.raises(ScenarioError, match="the grid has 3200000 runs; a sweep may have at most 10000"):
        load_sweep(path)
    assert time.monotonic() - t0 < 5.0
