"""Build and load the compiled kernels (``kernels.c``) through ctypes.

The C source ships with the package (and inside the FMU). On first use it is compiled with the
system C compiler into a cache directory keyed by the SHA-256 of the source and the flags, so every
copy of the same source (the installed package, an extracted FMU) shares one library. A library
already sitting beside the source under the hashed name (as ``mrs fmu build`` puts it into the
FMU) is used without compiling.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

_SRC = Path(__file__).with_name("kernels.c")
_EXTRA = [Path(__file__).with_name(n) for n in ("reduced.c", "aba.c", "comm_step.c")]
CFLAGS = ["-O3", "-shared", "-fPIC", "-std=c99", "-fno-fast-math", "-ffp-contract=off"]

MB, MM, MC, MQ, ML = 8, 4, 4, 48, 24


class NativeBuildError(RuntimeError):
    """The C kernels could not be compiled or loaded."""


class ModuleStruct(ctypes.Structure):
    _fields_ = [
        ("floating", ctypes.c_int),
        ("nb", ctypes.c_int),
        ("parent", ctypes.c_int * MB),
        ("Rp", (ctypes.c_double * 9) * MB),
        ("pp", (ctypes.c_double * 3) * MB),
        ("axis", (ctypes.c_double * 3) * MB),
        ("inertia", (ctypes.c_double * 10) * MB),
        ("base_R", ctypes.c_double * 9),
        ("base_p", ctypes.c_double * 3),
    ]


class AssemblyStruct(ctypes.Structure):
    _fields_ = [
        ("nmod", ctypes.c_int),
        ("ncons", ctypes.c_int),
        ("mod", ModuleStruct * MM),
        ("ctype", ctypes.c_int * MC),
        ("ca", ctypes.c_int * MC),
        ("cb", ctypes.c_int * MC),
        ("ct_p", (ctypes.c_double * 3) * MC),
        ("ct_q", (ctypes.c_double * 4) * MC),
        ("gravity", ctypes.c_double * 3),
        ("alpha", ctypes.c_double),
        ("beta", ctypes.c_double),
        ("project", ctypes.c_int),
        ("nq", ctypes.c_int),
        ("nxi", ctypes.c_int),
        ("nlam", ctypes.c_int),
        ("qoff", ctypes.c_int * MM),
        ("nv", ctypes.c_int * MM),
        ("xioff", ctypes.c_int * MM),
    ]


class LoadsStruct(ctypes.Structure):
    _fields_ = [
        ("base_wrench_body", (ctypes.c_double * 6) * MM),
        ("base_force_world", (ctypes.c_double * 3) * MM),
        ("gen_force", ctypes.c_double * MQ),
        ("damping", ctypes.c_double * MQ),
    ]


def source_hash(src: Path = _SRC) -> str:
    """Key of a compiled library: SHA-256 of the C source, the flags and the platform."""
    h = hashlib.sha256(src.read_bytes())
    if src == _SRC:
        for e in _EXTRA + [src.with_name("kernels.h"), src.with_name("spatial.h")]:
            h.update(e.read_bytes())
    h.update(" ".join(CFLAGS).encode())
    h.update(sys.platform.encode())
    return h.hexdigest()[:16]


def library_name() -> str:
    return f"_kernels_{source_hash()}.so"


def _cache_dir() -> Path:
    env = os.environ.get("MRS_COSIM_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "mrs-cosim"


def compile_to(directory: Path) -> Path:
    """Compile the kernels into ``directory`` (atomically) and return the library path."""
    return compile_source(_SRC, directory, library_name())


def compile_source(src: Path, directory: Path, name: str) -> Path:
    """Compile the C file ``src`` with CFLAGS into ``directory / name`` (atomically: a partial
    library is never visible under that name) unless it is already there; return its path."""
    directory.mkdir(parents=True, exist_ok=True)
    target = directory / name
    if target.exists():
        return target
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise NativeBuildError(f"no C compiler found (need gcc or cc on PATH) to build {src.name}")
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=directory)
    os.close(fd)
    try:
        proc = subprocess.run([cc, *CFLAGS, "-o", tmp, str(src), *(map(str, _EXTRA) if src == _SRC else ()), "-lm"], capture_output=True, text=True)
        if proc.returncode != 0:
            raise NativeBuildError(f"compiling {src} failed: {proc.stderr.strip()}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def find_or_build(src: Path, name: str) -> Path:
    """The library ``name`` built from ``src``: beside the source if shipped there, else in the
    user cache (or a per-user temporary folder), compiling it on first use."""
    beside = src.with_name(name)
    if beside.exists():
        return beside
    for d in (_cache_dir(), Path(tempfile.gettempdir()) / f"mrs-cosim-{os.getuid()}"):
        try:
            return compile_source(src, d, name)
        except OSError:
            continue
    raise NativeBuildError(f"no writable cache directory for the compiled {src.name} (set MRS_COSIM_CACHE)")


def _find_or_build() -> Path:
    return find_or_build(_SRC, library_name())


_LIB = None


def lib() -> ctypes.CDLL:
    """The loaded kernel library (built on first call)."""
    global _LIB
    if _LIB is None:
        path = _find_or_build()
        L = ctypes.CDLL(str(path))
        dp = ctypes.POINTER(ctypes.c_double)
        ap = ctypes.POINTER(AssemblyStruct)
        lp = ctypes.POINTER(LoadsStruct)
        L.am_layout.argtypes = [ap]
        L.am_terms.argtypes = [ap, dp, dp, dp, dp, dp, dp]
        L.am_element_terms.argtypes = [ap, ctypes.c_int, ctypes.c_int, dp, dp, dp, dp]
        L.am_body_poses.argtypes = [ap, dp, dp]
        L.am_energy.argtypes = [ap, dp]
        L.am_energy.restype = ctypes.c_double
        L.am_accel.argtypes = [ap, lp, dp, dp, dp]
        L.am_deriv.argtypes = [ap, lp, dp, dp, dp]
        vp = ctypes.c_void_p
        L.am_terms_elements.argtypes = [ap, vp, ctypes.c_int, vp, vp, vp, vp, vp, vp, vp, vp, vp, vp]
        L.am_set_crba.argtypes = [ctypes.c_int]
        L.am_step.argtypes = [ap, lp, dp, ctypes.c_double, ctypes.c_int, dp]
        L.am_tree_step.argtypes = [ap, lp, dp, ctypes.c_double, ctypes.c_int, dp]
        L.am_tree_accel.argtypes = [ap, lp, dp, dp, dp]
        L.am_tree_applies.argtypes = [ap, dp]
        L.am_comm_step.argtypes = [ap, lp, dp, ctypes.c_double, ctypes.c_int, ctypes.c_double, dp, dp, dp, dp, dp]
        if L.am_sizeof_assembly() != ctypes.sizeof(AssemblyStruct) or L.am_sizeof_loads() != ctypes.sizeof(LoadsStruct):
            raise NativeBuildError("kernel struct layout does not match dynamics/_native.py")
        _LIB = L
    return _LIB


def ptr(a):
    """ctypes double pointer to a C-contiguous float64 numpy array (or None)."""
    if a is None:
        return None
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
