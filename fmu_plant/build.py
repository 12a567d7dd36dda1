"""Build the plant FMU with pythonfmu and check it.

``build_fmu(out)`` stages the slave script (as ``mrs_aerial_manipulator_slave.py``, a module name
no other FMU uses) and the bundle of the packages it runs (``fmu_plant/bundle.py``: ``dynamics``
with the kernels built at install, ``interfaces.contract``, under the package name
``mrs_plant_<hash>``, so the FMU needs no compiler and runs its own code in any process), runs
``pythonfmu build -f SCRIPT -d DEST BUNDLE MARKER`` in a subprocess (so that the build's
imports never leak into the caller's process), then checks the result with :func:`check_fmu`
and, unless ``smoke=False``, runs it once with the source tree off ``sys.path``
(:mod:`fmu_plant.smoke`). The FMU is moved into place only when everything passed.

The slave writes its own complete modelDescription (units, ``InitialUnknowns``; see
``AerialManipulator.to_xml``), so nothing is post-processed here; :func:`check_fmu` verifies it.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree

import dynamics
import interfaces
from .bundle import BUNDLE_MARKER, kernel_path, stage_bundle

HERE = Path(__file__).resolve().parent
SLAVE_SOURCE = HERE / "aerial_manipulator_slave.py"
SLAVE_MODULE = "mrs_aerial_manipulator_slave"
MODEL_IDENTIFIER = "AerialManipulator"
DEFAULT_OUT = Path("build") / f"{MODEL_IDENTIFIER}.fmu"
PACKAGES = (Path(dynamics.__file__).resolve().parent, Path(interfaces.__file__).resolve().parent)


class FmuBuildError(RuntimeError):
    """The FMU could not be built, or the built FMU failed a check; ``problems`` lists every one."""

    def __init__(self, problems: list[str], log: str = ""):
        self.problems = list(problems)
        self.log = log
        text = "; ".join(self.problems)
        super().__init__(f"FMU build failed: {text}" + (f"\n{log}" if log else ""))


@dataclass
class BuildResult:
    path: Path
    kernel: str                       # resources/... path of the compiled kernel inside the FMU
    n_variables: int
    smoke: dict = field(default_factory=dict)  # fmu_plant.smoke's report, if run


def build_fmu(out: Path | str = DEFAULT_OUT, smoke: bool = True, packages=PACKAGES, check: bool = True) -> BuildResult:
    """Build the plant FMU at ``out`` (a ``.fmu`` path; parent folders are created).

    ``packages`` (the project folders copied into the FMU) and ``check=False`` exist for tests
    that build deliberately broken FMUs."""
    out = Path(out)
    if out.suffix != ".fmu":
        raise ValueError(f"--out must name a .fmu file, got {out}")
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="mrs-fmu-build-") as tmp:
        stage = Path(tmp) / "stage"
        stage.mkdir()
        script = stage / f"{SLAVE_MODULE}.py"
        shutil.copy2(SLAVE_SOURCE, script)
        bundle, folders = stage_bundle(stage, packages)
        built = Path(tmp) / f"{MODEL_IDENTIFIER}.fmu"
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP")}
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(built),
               *[str(f) for f in folders]]
        proc = subprocess.run(cmd, cwd=stage, env=env, capture_output=True, text=True)
        if proc.returncode != 0 or not built.exists():
            raise FmuBuildError([f"pythonfmu build exited with {proc.returncode}"],
                                log=(proc.stdout + proc.stderr).strip())
        kernel = kernel_path(bundle)
        problems = check_fmu(built, kernel=kernel) if check else []
        if problems:
            raise FmuBuildError(problems)
        report = run_smoke(built) if smoke else {}
        if smoke and not report.get("ok"):
            raise FmuBuildError([f"smoke run of the built FMU failed: {report.get('error', report)}"])
        tmp_out = out.with_name(out.name + ".part")
        shutil.copyfile(built, tmp_out)
        os.replace(tmp_out, out)
        n = len(_scalar_variables(out))
    return BuildResult(path=out, kernel=kernel, n_variables=n, smoke=report)


def _read_model_description(fmu: Path) -> ElementTree.Element:
    with zipfile.ZipFile(fmu) as z:
        return ElementTree.fromstring(z.read("modelDescription.xml"))


def _scalar_variables(fmu: Path) -> list[ElementTree.Element]:
    root = _read_model_description(fmu)
    mv = root.find("ModelVariables")
    return [] if mv is None else list(mv.findall("ScalarVariable"))


def check_fmu(fmu: Path | str, kernel: str | None = None) -> list[str]:
    """Every problem of a built FMU (empty if none): ``fmpy.validation.validate_fmu``, unique value
    references (fmpy checks that only for FMI 3), InitialUnknowns present, the slave script and
    the bundled packages in resources, and the compiled kernel (``kernel``: its path in the zip;
    default: the bundle's ``dynamics/_kernels.so``)."""
    from fmpy.validation import validate_fmu

    fmu = Path(fmu)
    problems = [f"fmpy validate: {p}" for p in validate_fmu(str(fmu))]
    try:
        svs = _scalar_variables(fmu)
        root = _read_model_description(fmu)
    except (KeyError, zipfile.BadZipFile, ElementTree.ParseError) as exc:
        return problems + [f"cannot read modelDescription.xml: {exc}"]
    seen: dict[str, str] = {}
    for sv in svs:
        vr, name = sv.get("valueReference"), sv.get("name")
        if vr in seen:
            problems.append(f"valueReference {vr} used by both {seen[vr]} and {name}")
        seen[vr] = name
    structure = root.find("ModelStructure")
    if any(sv.get("causality") == "output" for sv in svs) and (structure is None or structure.find("InitialUnknowns") is None):
        problems.append("ModelStructure/InitialUnknowns is missing")
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
    bundle = _bundle_name(fmu)
    if bundle is None:
        return problems + [f"resources/{BUNDLE_MARKER} (the name of the bundled packages) is missing from the FMU"]
    for need in (f"resources/{SLAVE_MODULE}.py", "resources/slavemodule.txt", f"resources/{bundle}/__init__.py",
                 f"resources/{bundle}/dynamics/__init__.py", f"resources/{bundle}/dynamics/kernels.c",
                 f"resources/{bundle}/interfaces/contract.py"):
        if need not in names:
            problems.append(f"{need} is missing from the FMU")
    kernel = kernel or kernel_path(bundle)
    if kernel not in names:
        problems.append(f"compiled kernel {kernel} is missing from the FMU")
    return problems


def _bundle_name(fmu: Path) -> str | None:
    with zipfile.ZipFile(fmu) as z:
        try:
            return z.read(f"resources/{BUNDLE_MARKER}").decode().strip()
        except KeyError:
            return None


def isolated_python_argv() -> list[str]:
    """argv prefix of a Python that cannot see the source tree: ``-I`` (no PYTHON* variables, no
    user site, no script dir) and ``-S`` (no site: the editable install's ``.pth`` finder is never
    run); :mod:`fmu_plant.smoke` then appends the bare site-packages folders (numpy, fmpy)."""
    return [sys.executable, "-I", "-S"]


def site_dirs() -> list[str]:
    """The interpreter's site-packages folders (their .pth files are not processed by the child)."""
    import site

    dirs = list(site.getsitepackages())
    return [d for d in dirs if Path(d).is_dir()]


def run_smoke(fmu: Path | str, steps: int = 20, timeout: float = 120.0, extra: dict | None = None) -> dict:
    """Run :mod:`fmu_plant.smoke` on ``fmu`` in an isolated Python in a fresh temporary working
    directory; returns its JSON report (``ok`` False with ``error`` on failure)."""
    fmu = Path(fmu).resolve()
    job = {"fmu": str(fmu), "steps": steps, "site": site_dirs(), "forbid": [str(p.parent) for p in PACKAGES]}
    job.update(extra or {})
    with tempfile.TemporaryDirectory(prefix="mrs-fmu-smoke-") as cwd:
        env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
        try:
            proc = subprocess.run([*isolated_python_argv(), str(HERE / "smoke.py"), json.dumps(job)],
                                  cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"ok": False, "error": f"smoke run timed out after {timeout} s"}
    line = next((ln for ln in reversed(proc.stdout.splitlines()) if ln.startswith("{")), None)
    if line is None:
        return {"ok": False, "error": f"no report (exit {proc.returncode}): {proc.stderr.strip()[-2000:]}"}
    return json.loads(line)
