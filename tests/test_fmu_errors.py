"""An FMU that fails says why on the console: its own last ERROR/FATAL log message, not the host's
generic line (cosim/fmu_host.py: PlantFmu.error_text)."""
from __future__ import annotations

import zipfile

import pytest

from test_hil_support import SCENARIOS, build_external_fmu, mrs_run

_REFUSES_INIT = '''from fmu_plant.aerial_manipulator_slave import AerialManipulator


class ExternalPlant(AerialManipulator):
    """Our plant, refusing its initial state in exitInitializationMode (tests only)."""

    def exit_initialization_mode(self):
        raise ValueError("init_arm_base_x must equal init_uav_x (the arm sits on the UAV)")
'''
_SCRIPT = "resources/mrs_test_external_plant.py"


@pytest.fixture(scope="module")
def broken_fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("broken-fmus")
    init = build_external_fmu(d / "init" / "refuses_init.fmu", _REFUSES_INIT)
    # the same FMU whose slave imports a module it does not ship (pythonfmu's build would import
    # it too, so the line goes into the packed script afterwards)
    missing = d / "missing_import.fmu"
    with zipfile.ZipFile(init) as zin, zipfile.ZipFile(missing, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            zout.writestr(item, b"import mrs_no_such_module_xyz  # noqa: F401\n" + data if item.filename == _SCRIPT else data)
    return {"init": init, "import": missing}


@pytest.mark.parametrize("case, expected", [
    ("init", "exitInitializationMode failed with status 4: ValueError('init_arm_base_x must equal init_uav_x"),
    ("import", "fmi2Instantiate failed: ModuleNotFoundError(\"No module named 'mrs_no_such_module_xyz'\")"),
])
def test_the_fmus_own_reason_reaches_the_console(tmp_path, broken_fmus, case, expected):
    p = mrs_run(SCENARIOS / "paper_disturbed.yaml", tmp_path / "out", duration=0.2, fmu=broken_fmus[case])
    assert p.returncode == 1
    lines = [ln for ln in p.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1 and expected in lines[0], p.stderr
    assert "Traceback" not in p.stderr
