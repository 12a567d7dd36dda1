"""Helpers of tests/test_hil_*.py (and unit tests of the pieces that need no process).

Everything that hosts an FMU runs in a subprocess (``mrs run`` or a small script ending with
``os._exit``): pythonfmu's exit hook can abort a process at exit (toolchain notes), which must not
turn a passing pytest run into a crash. The plant FMU is built once per session through
``tests/fmu_helpers.built_fmu`` (the FMU tests' cache); the external FMU with renamed variables is
built here (:func:`build_external_fmu`).
"""
from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
LISTEN_RE = re.compile(r"listening on udp:([0-9.]+):(\d+)")
STATUS_RE = re.compile(r"^mrs controller: status (\{.*\})\s*$", re.M)


# ------------------------------------------------------------------------------------------ FMUs
def plant_fmu(tmp_path_factory) -> Path:
    """Our plant FMU, built once per session (shared with the FMU tests)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import fmu_helpers

    return fmu_helpers.built_fmu(tmp_path_factory)


EXTERNAL_PREFIX = "ext."

_EXTERNAL_SCRIPT = '''"""A plant FMU whose variables are named differently from the contract (tests only)."""
from fmu_plant.aerial_manipulator_slave import AerialManipulator

PREFIX = {prefix!r}


class ExternalPlant(AerialManipulator):
    """Our plant, but every FMI variable is called PREFIX + contract name in the modelDescription.
    (Value references and units are unchanged; pythonfmu works by value reference at run time.)"""

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        for sv in root.iter("ScalarVariable"):
            sv.set("name", PREFIX + sv.get("name"))
        return root
'''


def build_external_fmu(dest: Path, script_text: str | None = None) -> Path:
    """Build ``dest`` (.fmu): the plant with every variable renamed ``ext.<contract name>`` (or the
    slave script ``script_text``, whose module must be named mrs_test_external_plant)."""
    from dynamics import _native

    stage = dest.parent / "external-stage"
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True)
    script = stage / "mrs_test_external_plant.py"
    script.write_text(_EXTERNAL_SCRIPT.format(prefix=EXTERNAL_PREFIX) if script_text is None else script_text)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.so", ".*")
    for pkg in ("dynamics", "interfaces", "fmu_plant"):
        shutil.copytree(ROOT / pkg, stage / pkg, ignore=ignore)
    shutil.copy2(_native.library_path(), stage / "dynamics" / "_kernels.so")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(dest),
                           str(stage / "dynamics"), str(stage / "interfaces"), str(stage / "fmu_plant")],
                          cwd=stage, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and dest.exists(), proc.stdout + proc.stderr
    return dest


def external_variables_map() -> dict:
    """contract name -> external FMU name for everything the orchestrator uses."""
    from interfaces import contract

    names = [v.name for v in contract.INPUTS] + list(contract.STATE_NAMES) + [
        "constraint_residual_norm", "energy_J", "rotor_saturated"]
    return {n: EXTERNAL_PREFIX + n for n in names}


# ------------------------------------------------------------------------------------------ runs
def mrs(*args, timeout: float = 180.0, env: dict | None = None) -> subprocess.CompletedProcess:
    """``mrs ARGS`` in a subprocess from the project root."""
    e = dict(os.environ)
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "mrs.cli", *map(str, args)], cwd=ROOT, env=e,
                          capture_output=True, text=True, timeout=timeout)


def mrs_run(scenario, out: Path, *sets: str, duration: float = 1.0, fmu: Path | None = None, extra=(),
            timeout: float = 180.0) -> subprocess.CompletedProcess:
    """``mrs run SCENARIO --out OUT --duration D --set output.plots=false --set plant.fmu=FMU --set ...``."""
    args = ["run", scenario, "--out", out, "--duration", duration, "--quiet"]
    if fmu is not None:
        args += ["--set", f"plant.fmu={fmu}"]
    for s in sets:
        args += ["--set", s]
    return mrs(*args, *extra, timeout=timeout)


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """(header names, data) of a timeseries.csv."""
    with open(path) as f:
        header = f.readline().rstrip("\n").split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return header, data


def col(header: list[str], data: np.ndarray, name: str) -> np.ndarray:
    names = [h.split(" [")[0] for h in header]
    return data[:, names.index(name)]


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def run_python(code: str, timeout: float = 180.0) -> dict:
    """Run ``code`` in a fresh Python (project root as cwd); it must print one JSON line last."""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    line = next((ln for ln in reversed(proc.stdout.splitlines()) if ln.startswith("{")), None)
    assert line is not None, f"no report (exit {proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return json.loads(line)


# ------------------------------------------------------------------------------------------ services
class Service:
    """``python -m controller_service.cli serve ...`` as a subprocess; ``port``, ``stop() -> status``."""

    def __init__(self, *args: str, log: Path):
        self.log = Path(log)
        self._f = open(self.log, "wb")
        self.proc = subprocess.Popen([sys.executable, "-m", "controller_service.cli", "serve",
                                      "--listen", "udp:127.0.0.1:0", *args],
                                     cwd=ROOT, stdout=self._f, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while True:
            m = LISTEN_RE.search(self.text())
            if m:
                self.port = int(m.group(2))
                break
            if self.proc.poll() is not None:
                raise AssertionError(f"service exited with {self.proc.returncode}: {self.text()}")
            assert time.monotonic() < deadline, "service did not start"
            time.sleep(0.02)
        self.address = ("127.0.0.1", self.port)
        self.url = f"udp:127.0.0.1:{self.port}"

    def text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def stop(self) -> dict:
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(10)
        self._f.close()
        found = STATUS_RE.findall(self.text())
        assert found, self.text()
        return json.loads(found[-1])

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(10)
        self._f.close()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ------------------------------------------------------------------------------------------ unit tests
def test_scenario_controller_section_maps_onto_controller_params():
    from controller_service.aerial import ControllerParams
    from controller_service.service import params_from_scenario
    from scenarios.schema import load_scenario

    scn = load_scenario(SCENARIOS / "paper_disturbed.yaml", {"controller.reference.a_A": [1.0, 0.25, 0.5],
                                                             "controller.C_R_scale": 2.0, "controller.k.1": 0.75})
    p = params_from_scenario(scn.controller)
    assert isinstance(p, ControllerParams)
    assert p.a_A == (1.0, 0.25, 0.5) and p.omega_c == (0.5, 1.0, 1.5) and p.C_R_scale == 2.0
    assert p.theta_bounds == ((0.0, 5.0), (-0.2, 0.2), (0.0, 1.0), (0.0, 0.01))
    # every schema key of the controller section is used (or deliberately not a law option)
    used = set(ControllerParams.__dataclass_fields__) | {"address", "signing_key", "reference", "law_params"}
    assert set(scn.controller.model_dump()) <= used


def test_parameter_table_ids_values_and_float32_sets():
    from controller_service.aerial import ControllerParams
    from controller_service.service import PARAM_BY_ID, PARAMS, float32_decimal

    ids = [s.id for s in PARAMS]
    assert len(ids) == len(set(ids)) and all(len(i) <= 16 for i in ids)
    p = ControllerParams()
    assert PARAM_BY_ID["C_W"].get(p) == 0.1 and PARAM_BY_ID["K_P"].get(p) == 0.75
    assert PARAM_BY_ID["VARIANT"].get(p) == 0.0 and PARAM_BY_ID["THETA_HI_3"].get(p) == 0.01
    q = PARAM_BY_ID["THETA_HI_3"].with_value(p, 0.02)
    assert q.theta_bounds[3] == (0.0, 0.02) and q.theta_bounds[:3] == p.theta_bounds[:3]
    assert PARAM_BY_ID["LAW"].with_value(p, 1.0).law == "adaptive_pid"
    with pytest.raises(ValueError, match="expected one of"):
        PARAM_BY_ID["LAW"].with_value(p, 7.0)
    # what a ground station sends for 0.3 (a float32) is taken as the decimal it typed
    assert float32_decimal(float(np.float32(0.3))) == 0.3
    assert float32_decimal(float(np.float32(50000.0))) == 50000.0
