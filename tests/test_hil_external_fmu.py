"""An external plant FMU whose variables are named differently (issue 4, acceptance 5 and 6):
without a map every missing variable is listed at once; with a ``plant.variables`` map it flies
with the controller service unchanged (and exactly like our FMU, being the same physics); a map
with a wrong name or a mistyped target fails naming each problem."""
from __future__ import annotations

import json

import pytest

from test_hil_support import (EXTERNAL_PREFIX, build_external_fmu, external_variables_map, mrs_run, plant_fmu,
                              summary)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    ext = build_external_fmu(tmp_path_factory.mktemp("external") / "ExternalPlant.fmu")
    return plant_fmu(tmp_path_factory), ext


def _scenario(path, fmu, variables=None):
    plant = {"fmu": str(fmu)}
    if variables is not None:
        plant["variables"] = variables
    # a generous reply timeout: lockstep is deterministic only without deadline misses (a loaded CI
    # machine can stall a process for longer than the default 0.5 s)
    path.write_text(json.dumps({"name": "external_plant", "duration_s": 1.0, "seed": 1, "plant": plant,
                                "timing": {"timeout_s": 5.0},
                                "output": {"plots": False}}, indent=1))   # JSON is YAML
    return path


def test_external_fmu_without_a_map_lists_every_missing_variable(tmp_path, fmus):
    from interfaces import contract

    _, ext = fmus
    p = mrs_run(_scenario(tmp_path / "nomap.yaml", ext), tmp_path / "out", duration=0.5)
    assert p.returncode == 2
    assert "54 contract variable(s) not found in the FMU" in p.stderr
    listed = p.stderr.split("not found in the FMU (map them with plant.variables): ", 1)[1].split("\n", 1)[0]
    assert listed.split(", ") == [v.name for v in contract.INPUTS] + list(contract.STATE_NAMES)
    assert not (tmp_path / "out").exists()


def test_external_fmu_with_a_map_flies_like_ours(tmp_path, fmus):
    ours, ext = fmus
    a = tmp_path / "ext"
    b = tmp_path / "ours"
    p = mrs_run(_scenario(tmp_path / "ext.yaml", ext, external_variables_map()), a, duration=1.0)
    assert p.returncode == 0, p.stderr
    q = mrs_run(_scenario(tmp_path / "ours.yaml", ours), b, duration=1.0)
    assert q.returncode == 0, q.stderr
    assert summary(a)["fmu"].endswith("ExternalPlant.fmu")
    assert summary(a)["deadline_misses"] == 0 and summary(b)["deadline_misses"] == 0
    assert (a / "timeseries.csv").read_bytes() == (b / "timeseries.csv").read_bytes()
    # the controller process got the same parameters: the service is unchanged
    assert (a / "controller_params.json").read_text() == (b / "controller_params.json").read_text()


def test_a_wrong_or_mistyped_map_names_each_problem(tmp_path, fmus):
    _, ext = fmus
    m = external_variables_map()
    m["u_f3"] = EXTERNAL_PREFIX + "u_f_3"          # no such variable
    m["u_f1"] = EXTERNAL_PREFIX + "rho1_x"         # an output, not an input
    m["u_tau2"] = EXTERNAL_PREFIX + "projection"   # an Integer parameter
    del m["rho1_y"]                                # and one not mapped at all
    m["rho1_x"] = EXTERNAL_PREFIX + "rho1_xx"
    p = mrs_run(_scenario(tmp_path / "bad.yaml", ext, m), tmp_path / "out", duration=0.5)
    assert p.returncode == 2, p.stderr
    err = p.stderr
    assert "5 problem(s)" in err
    assert "1 contract variable(s) not found in the FMU (map them with plant.variables): rho1_y" in err
    assert "plant.variables maps u_f3 to 'ext.u_f_3', which the FMU does not have (did you mean 'ext.u_f3'?)" in err
    assert "u_f1 -> 'ext.rho1_x'" in err and "is output, expected input" in err
    assert "u_tau2 -> 'ext.projection'" in err and "is parameter, expected input" in err and "is Integer, expected Real" in err
    assert "plant.variables maps rho1_x to 'ext.rho1_xx'" in err
    assert not (tmp_path / "out").exists()
