"""The built plant FMU: validation, contents, isolation from the source tree, ``mrs fmu describe``."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fmu_helpers as H  # noqa: E402

from fmu_plant import build as B  # noqa: E402
from fmu_plant.describe import describe, format_text  # noqa: E402
from interfaces import contract  # noqa: E402


@pytest.fixture(scope="session")
def fmu(tmp_path_factory):
    return H.built_fmu(tmp_path_factory)


def _md(fmu) -> ElementTree.Element:
    with zipfile.ZipFile(fmu) as z:
        return ElementTree.fromstring(z.read("modelDescription.xml"))


# ------------------------------------------------------------------------------ validation
def test_fmpy_validate_reports_no_problems(fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu)) == []


def test_fmpy_validate_cli(fmu):
    exe = Path(sys.executable).with_name("fmpy")
    if not exe.exists():
        pytest.skip("fmpy command not installed")
    proc = subprocess.run([str(exe), "validate", str(fmu)], capture_output=True, text=True)
    assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr


def test_value_references_unique_and_check_fmu_clean(fmu):
    vrs = [sv.get("valueReference") for sv in _md(fmu).iter("ScalarVariable")]
    assert len(vrs) == len(set(vrs)) == len(contract.ALL)
    assert B.check_fmu(fmu) == []


def test_model_description_carries_the_contract(fmu):
    root = _md(fmu)
    svs = list(root.iter("ScalarVariable"))
    assert [sv.get("name") for sv in svs] == [v.name for v in contract.ALL]
    for sv, c in zip(svs, contract.ALL):
        t = sv.find(c.type)
        assert t is not None, c.name
        if c.type == "Real":
            assert t.get("unit") == c.unit
        assert sv.get("variability") == c.variability
        ann = sv.find("Annotations/Tool[@name='mrs-cosim']/Variable")
        assert ann.get("frame") == c.frame
        assert (ann.get("index") is None) == (c.index is None)
        if c.index is not None:
            assert int(ann.get("index")) == c.index
    units = {u.get("name") for u in root.iter("Unit")}
    assert {c.unit for c in contract.ALL if c.type == "Real"} <= units
    outs = [u.get("index") for u in root.find("ModelStructure/Outputs")]
    init = [u.get("index") for u in root.find("ModelStructure/InitialUnknowns")]
    assert outs == init and len(outs) == len(contract.OUTPUTS)


def test_fmu_carries_packages_and_compiled_kernel(fmu):
    from dynamics import _native
    from fmu_plant import bundle as BU

    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
        slave = z.read(f"resources/{B.SLAVE_MODULE}.py").decode()
        pkg = z.read(f"resources/{BU.BUNDLE_MARKER}").decode().strip()
        kernel = z.read(BU.kernel_path(pkg))
    assert pkg.startswith("mrs_plant_") and H.build_result().kernel == BU.kernel_path(pkg)
    assert kernel == _native.library_path().read_bytes(), "the FMU carries the library built at install"
    assert f"resources/{pkg}/dynamics/kernels.c" in names and f"resources/{pkg}/interfaces/contract.py" in names
    assert not any(n.startswith(("resources/dynamics/", "resources/interfaces/")) for n in names)
    assert f"resources/{pkg}/interfaces/link.py" not in names  # only the contract of interfaces
    assert not any("__pycache__" in n for n in names)
    assert "\nclass AerialManipulator(Fmi2Slave):" in slave  # pythonfmu finds the class by this line
    assert H.build_result().smoke["ok"] is True


def test_build_rejects_a_non_fmu_path(tmp_path):
    with pytest.raises(ValueError, match=r"\.fmu"):
        B.build_fmu(tmp_path / "plant.zip")


# ------------------------------------------------------------------------------ isolation
def test_runs_from_anywhere_with_the_source_tree_off_sys_path(fmu):
    """The FMU carries its own dynamics/interfaces and compiled kernel: an isolated Python
    (-I -S, no .pth, so no editable finder; cwd a temp dir) that cannot import them runs it."""
    from dynamics.aerial_manipulator import set_plant_loads, true_assembly
    from dynamics.modules import PlantParams

    rep = B.run_smoke(fmu, steps=20)
    assert rep["ok"], rep
    unzip = os.path.realpath(rep["unzipdir"])
    for name, path in rep["modules"].items():
        assert os.path.realpath(path).startswith(unzip + os.sep), (name, path)
    assert os.path.realpath(rep["kernel_library"]).startswith(unzip + os.sep)
    # and it computes what the source tree computes
    p = PlantParams()
    asm = true_assembly(p)
    L = asm.loads()
    x = asm.initial_state()
    z = np.array([H.HOVER] * 4 + [0.0] * 12)
    for _ in range(20):
        set_plant_loads(L, asm, p, z[:7], z[7:])
        asm.step(x, L, 5e-4, 10)
    got = np.array([rep["outputs"][n] for n in contract.STATE_NAMES])
    np.testing.assert_array_equal(got, x)


def test_isolation_check_catches_a_missing_package(tmp_path):
    """Negative control: a bundle without ``dynamics`` cannot even be built. The slave imports its
    bundle's own ``dynamics`` (fmu_plant/bundle.py), never the source tree's, although the build's
    Python could import the source tree."""
    broken = tmp_path / "NoDynamics.fmu"
    with pytest.raises(B.FmuBuildError, match=r"No module named 'mrs_plant_[0-9a-f]+\.dynamics'"):
        B.build_fmu(broken, smoke=False, check=False, packages=(B.PACKAGES[1],))
    assert not broken.exists()


# ------------------------------------------------------------------------------ describe
def _cli(*argv) -> tuple[int, str]:
    import argparse
    import contextlib
    import io

    from fmu_plant import cli

    parser = argparse.ArgumentParser()
    cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(list(argv))
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.run(args)
    return rc, buf.getvalue()


def test_describe_lists_every_contract_variable(fmu):
    d = describe(fmu)
    assert d.ok and d.missing == [] and d.extra == [] and d.problems == []
    assert [r.name for r in d.rows] == [v.name for v in contract.ALL]
    assert all(r.status == "ok" and r.issues == [] for r in d.rows)
    rc, text = _cli("fmu", "describe", str(fmu))
    assert rc == 0
    for v in contract.ALL:
        assert f"\n{v.name} " in text
    line = next(ln for ln in text.splitlines() if ln.startswith("delta_dot_2 "))
    assert line.split()[1:8] == ["44", "output", "continuous", "Real", "rad/s", "joint", "28"]
    line = next(ln for ln in text.splitlines() if ln.startswith("x0_xi2_w "))
    assert "1" in line.split() and "34" in line.split()
    rc, js = _cli("fmu", "describe", str(fmu), "--json")
    data = json.loads(js)
    assert rc == 0 and data["ok"] and len(data["variables"]) == len(contract.ALL)
    row = next(v for v in data["variables"] if v["name"] == "rho2_z")
    assert row["fmu"]["index"] == 8 and row["fmu"]["unit"] == "m" and row["fmu"]["frame"] == "world"


PROBE = textwrap.dedent('''
    from pythonfmu import Fmi2Slave, Real, Integer
    from pythonfmu.enums import Fmi2Causality as C, Fmi2Variability as V


    class Probe(Fmi2Slave):
        """A deliberately different plant: most variables missing, one extra, three mismatches."""

        def __init__(self, **kw):
            super().__init__(**kw)
            self.u_f1 = 0.0
            self.rho1_x = 0.0
            self.bogus_out = 0.0
            self.rotor_saturated = 0.0
            self.m_uav = 5.0
            self.register_variable(Real("u_f1", causality=C.input, variability=V.continuous, start=0.0))
            self.register_variable(Real("rho1_x", causality=C.output, variability=V.continuous))
            self.register_variable(Real("bogus_out", causality=C.output, variability=V.continuous))
            self.register_variable(Real("rotor_saturated", causality=C.output, variability=V.discrete))
            self.register_variable(Real("m_uav", causality=C.input, variability=V.continuous, start=5.0))

        def do_step(self, t, dt):
            return True
''')


@pytest.fixture(scope="module")
def probe_fmu(tmp_path_factory):
    d = tmp_path_factory.mktemp("probe")
    script = d / "mrs_describe_probe_slave.py"
    script.write_text(PROBE)
    out = d / "Probe.fmu"
    proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(out)],
                          cwd=d, capture_output=True, text=True)
    assert proc.returncode == 0 and out.exists(), proc.stderr
    return out


def test_describe_names_missing_extra_and_mismatched(probe_fmu):
    d = describe(probe_fmu)
    assert not d.ok
    expected_missing = [v.name for v in contract.ALL if v.name not in {"u_f1", "rho1_x", "rotor_saturated", "m_uav"}]
    assert d.missing == expected_missing
    assert d.extra == ["bogus_out"]
    assert "rotor_saturated: type Real, contract Integer" in d.problems
    assert "m_uav: causality input, contract parameter" in d.problems
    text = format_text(d)
    assert "u_f2" in text and "MISSING" in text and "bogus_out" in text and "extra" in text
    assert f"missing from the FMU ({len(expected_missing)}): u_f2, u_f3" in text
    rc, _ = _cli("fmu", "describe", str(probe_fmu))
    assert rc == 1


def test_mrs_command_is_wired(fmu, probe_fmu):
    exe = Path(sys.executable).with_name("mrs")
    if not exe.exists():
        pytest.skip("mrs entry point not installed")
    ok = subprocess.run([str(exe), "fmu", "describe", str(fmu), "--json"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["ok"] is True
    bad = subprocess.run([str(exe), "fmu", "describe", str(probe_fmu)], capture_output=True, text=True)
    assert bad.returncode == 1 and "missing from the FMU" in bad.stdout
    nofile = subprocess.run([str(exe), "fmu", "describe", str(fmu) + ".nope"], capture_output=True, text=True)
    assert nofile.returncode == 2 and "no FMU at" in nofile.stderr
