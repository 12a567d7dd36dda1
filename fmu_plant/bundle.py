"""What the plant FMU carries, under a package name of its own (so that it runs its own code).

The slave imports the project's ``dynamics`` and ``interfaces``. Copied into the FMU under those
names, a process that already holds the source tree's packages (the orchestrator, a test) would
hand the slave *those* modules from ``sys.modules``, and a stale FMU would run today's dynamics.
So :func:`stage_bundle` puts them into one package ``mrs_plant_<hash>`` (the hash of everything in
it: a different build is a different name, two identical builds share one), writes that name into
``resources/mrs_plant_bundle.txt``, and the slave imports ``<name>.dynamics`` and
``<name>.interfaces.contract`` (``aerial_manipulator_slave._bundle_prefix``). Inside the bundle
every import is relative, so nothing reaches outside it.

The bundle holds the dynamics package with its sources and the library built from them at
install (copied as ``_kernels.so``: a plain C library, not tied to the Python version), and the
one module of ``interfaces`` the slave uses (``contract.py``).
"""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

from dynamics import _native

BUNDLE_MARKER = "mrs_plant_bundle.txt"   # the slave's copy of this name: aerial_manipulator_slave.BUNDLE_MARKER
KERNEL_FILE = "_kernels.so"
ONLY = {"interfaces": ("__init__.py", "contract.py")}   # packages of which the slave needs only these files
_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.so", "*.dll", "*.dylib", ".*")


def _content_hash(folder: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(p for p in folder.rglob("*") if p.is_file()):
        h.update(str(f.relative_to(folder)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def stage_bundle(stage: Path, packages) -> tuple[str, list[Path]]:
    """Copy ``packages`` (folders) and the built kernels into ``stage/<bundle>``; return the bundle
    name and the project files for ``pythonfmu build`` (the bundle folder and the marker file)."""
    tmp = stage / "bundle"
    tmp.mkdir()
    (tmp / "__init__.py").write_text('"""The packages the plant FMU carries (fmu_plant/bundle.py)."""\n')
    for pkg in packages:
        pkg = Path(pkg)
        if pkg.name in ONLY:
            (tmp / pkg.name).mkdir()
            for name in ONLY[pkg.name]:
                shutil.copy2(pkg / name, tmp / pkg.name / name)
        else:
            shutil.copytree(pkg, tmp / pkg.name, ignore=_IGNORE)
    if (tmp / "dynamics").is_dir():
        shutil.copy2(_native.library_path(), tmp / "dynamics" / KERNEL_FILE)
    name = f"mrs_plant_{_content_hash(tmp)}"
    folder = tmp.rename(stage / name)
    marker = stage / BUNDLE_MARKER
    marker.write_text(name + "\n")
    return name, [folder, marker]


def kernel_path(bundle: str) -> str:
    """Path of the compiled kernels inside the FMU."""
    return f"resources/{bundle}/dynamics/{KERNEL_FILE}"
