"""Native libraries are built at install (setup.py) and only loaded at run time
(dynamics/_native.load_library): a library built from other sources, or none, is refused with a
message that says how to rebuild, and the loaders never start a compiler."""
from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pytest

from dynamics import _native
from dynamics.native_build import HOST, KERNELS, RD2, source_hash

ROOT = Path(__file__).resolve().parents[1]


def test_installed_libraries_match_their_sources():
    for spec in (KERNELS, RD2, HOST):
        lib = _native.load_library(spec, ROOT / spec.package)
        assert lib.mrs_source_hash().decode() == source_hash(spec, ROOT / spec.package)


def test_a_library_built_from_other_sources_is_refused(tmp_path):
    folder = tmp_path / "dynamics"
    shutil.copytree(ROOT / "dynamics", folder, ignore=shutil.ignore_patterns("__pycache__"))
    src = folder / "kernels.c"
    src.write_text(src.read_text() + "\n/* edited after the build */\n")
    with pytest.raises(_native.NativeBuildError, match="built from other sources.*make native"):
        _native.load_library(KERNELS, folder)


def test_a_missing_library_says_how_to_build_it(tmp_path):
    folder = tmp_path / "dynamics"
    shutil.copytree(ROOT / "dynamics", folder, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    with pytest.raises(_native.NativeBuildError, match=r"not built.*pip install -e \."):
        _native.load_library(KERNELS, folder)


def test_loaders_never_start_a_compiler():
    for path in (ROOT / "dynamics" / "_native.py", ROOT / "controller_service" / "_native.py",
                 ROOT / "dynamics" / "native_build.py"):
        tree = ast.parse(path.read_text())
        names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))
                 for a in n.names} | {n.module.split(".")[0] for n in ast.walk(tree)
                                      if isinstance(n, ast.ImportFrom) and n.module}
        assert not names & {"subprocess", "shutil", "tempfile", "distutils", "setuptools"}, (path, names)
