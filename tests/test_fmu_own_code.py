"""The FMU runs the code it carries (fmu_plant/bundle.py), also inside a process that has already
imported a different ``dynamics``: build the FMU, change a copy of the source tree, run the FMU
in a process that imports that copy first, and require the outputs of the FMU as built."""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fmu_helpers as H  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CHANGE = "\n\ndef true_assembly(p, **kw):  # the changed tree\n    raise RuntimeError('changed source tree')\n"


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return H.built_fmu(tmp_path_factory)


def _changed_tree(dest: Path) -> Path:
    """A copy of the project (with its built libraries) whose true_assembly raises."""
    for pkg in ("dynamics", "interfaces", "fmu_plant"):
        shutil.copytree(ROOT / pkg, dest / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    am = dest / "dynamics" / "aerial_manipulator.py"
    am.write_text(am.read_text() + CHANGE)
    return dest


def test_fmu_behaves_as_built_beside_a_changed_source_tree(fmu, tmp_path):
    tree = _changed_tree(tmp_path / "tree")
    steps, dt = 40, 0.005
    changed = H.run_worker("changed_tree_run", tree=tree, fmu=str(fmu), steps=steps, dt=dt)
    clean = H.run_worker("fmpy_run", fmu=str(fmu), steps=steps, dt=dt)
    # the worker really holds the changed tree ...
    assert changed["host_tree_changed"] is True
    assert os.path.realpath(changed["host_dynamics"]).startswith(os.path.realpath(tree) + os.sep)
    # ... and the FMU ran its own dynamics from its resources, not the host's
    (name, path), = changed["fmu_dynamics"].items()
    assert "resources" in Path(path).parts and not os.path.realpath(path).startswith(os.path.realpath(tree))
    assert all(changed["ok"]) and all(clean["ok"])
    np.testing.assert_array_equal(np.array(changed["y"]), np.array(clean["y"]))
    assert np.max(np.abs(np.array(clean["y"])[:, :3])) > 1e-4, "the run must move the plant"
