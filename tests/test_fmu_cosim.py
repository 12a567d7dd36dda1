"""The plant FMU under a second FMI master: libcosim (libcosimpy) against fmpy (conventions 11).

Both masters run in worker processes (pythonfmu can abort a process at exit), with the same
inputs from ``fmu_helpers.inputs_at``, 400 communication steps of 5 ms (2 s).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fmu_helpers as H  # noqa: E402

pytest.importorskip("libcosimpy")


@pytest.fixture(scope="session")
def fmu(tmp_path_factory):
    return H.built_fmu(tmp_path_factory)


def test_libcosim_agrees_with_fmpy(fmu):
    steps, dt = 400, 0.005
    a = H.run_worker("fmpy_run", fmu=str(fmu), steps=steps, dt=dt)
    b = H.run_worker("libcosim_run", fmu=str(fmu), steps=steps, dt=dt)
    assert a["names"] == b["names"]
    ya, yb = np.array(a["y"]), np.array(b["y"])
    assert ya.shape == yb.shape == (steps, len(a["names"]))
    err = np.max(np.abs(ya - yb))
    print(f"libcosim vs fmpy: max |output difference| over 2 s = {err:.3g}")
    assert err <= 1e-9, f"max difference {err} at {a['names'][int(np.argmax(np.max(np.abs(ya - yb), axis=0)))]}"
    assert a["rotor_saturated"] == b["rotor_saturated"]
    assert np.max(np.abs(ya[:, :38])) > 0.01
