"""Load the compiled kernels (``kernels.c`` and the fast path) through ctypes.

The libraries are built at install by setuptools (``setup.py``; the table of sources is
:mod:`dynamics.native_build`): ``pip install .`` or ``pip install -e .`` (``make venv``), or
``make native`` after editing a C file. Nothing is compiled at run time. A library is found beside
its package's sources under any of the interpreter's extension suffixes (so also as the plain
``_kernels.so`` that an FMU carries), and it must have been built from the sources beside it
(``mrs_source_hash``), or loading fails with a message saying how to rebuild.
"""
from __future__ import annotations

import ctypes
import importlib.machinery
from pathlib import Path

from . import native_build
from .native_build import NativeLib

MB, MM, MC, MQ, ML = 8, 4, 4, 48, 24


class NativeBuildError(RuntimeError):
    """A native library is not built, was built from other sources, or does not match its ctypes layout."""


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


class InputMapStruct(ctypes.Structure):
    """comm_step.c InputMap: where the plant's inputs sit and what they drive."""
    _fields_ = [
        ("u_f", ctypes.c_int), ("u_tau", ctypes.c_int), ("w_1f", ctypes.c_int), ("w_1tau", ctypes.c_int),
        ("w_2tau", ctypes.c_int), ("arm_joint", ctypes.c_int),
        ("B", ctypes.c_double * 24), ("thrust_min", ctypes.c_double), ("thrust_max", ctypes.c_double),
    ]


class FmuStepStruct(ctypes.Structure):
    """comm_step.c FmuStep: the buffers of one plant's communication step (pointers bound once)."""
    _fields_ = [
        ("imap", ctypes.c_void_p), ("A", ctypes.c_void_p), ("L", ctypes.c_void_p), ("z", ctypes.c_void_p),
        ("n_z", ctypes.c_int),
        ("x", ctypes.c_void_p), ("lam", ctypes.c_void_p), ("r", ctypes.c_void_p), ("r_norm", ctypes.c_void_p),
        ("energy", ctypes.c_void_p), ("x_max", ctypes.c_void_p),
        ("nsat", ctypes.c_int), ("bad", ctypes.c_int), ("path", ctypes.c_int),
        ("L_step", LoadsStruct),
    ]


def library_path(spec: NativeLib = native_build.KERNELS, folder: Path | None = None) -> Path:
    """The built library of ``spec`` in ``folder`` (default: this package's folder, where the kernels
    live); NativeBuildError if absent."""
    folder = Path(folder) if folder is not None else Path(__file__).resolve().parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = folder / f"{spec.stem}{suffix}"
        if path.is_file():
            return path
    raise NativeBuildError(f"the native library {spec.name} is not built in {folder}: it is compiled at install "
                           "(pip install -e . or make venv; needs a C compiler)")


def load_library(spec: NativeLib, folder: Path | None = None) -> ctypes.CDLL:
    """Load ``spec``'s library with ctypes and check that it was built from the sources beside it."""
    path = library_path(spec, folder)
    L = ctypes.CDLL(str(path))
    L.mrs_source_hash.restype = ctypes.c_char_p
    built = L.mrs_source_hash().decode()
    try:
        here = native_build.source_hash(spec, path.parent)
    except FileNotFoundError:
        here = built  # sources not shipped beside the library: nothing to compare
    if built != here:
        raise NativeBuildError(f"{path} was built from other sources than those in {path.parent} "
                               f"(hash {built}, sources {here}): rebuild with make native (or pip install -e .)")
    return L


_LIB = None


def lib() -> ctypes.CDLL:
    """The loaded kernel library."""
    global _LIB
    if _LIB is None:
        L = load_library(native_build.KERNELS)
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
        L.am_set_inputs.argtypes = [ctypes.POINTER(InputMapStruct), dp, ctypes.c_int, lp]
        L.am_fmu_step.argtypes = [ctypes.POINTER(FmuStepStruct), ctypes.c_double, ctypes.c_int, ctypes.c_double]
        L.am_fmu_lambda.argtypes = [ctypes.POINTER(FmuStepStruct)]
        if L.am_sizeof_assembly() != ctypes.sizeof(AssemblyStruct) or L.am_sizeof_loads() != ctypes.sizeof(LoadsStruct) \
                or L.am_sizeof_fmu_step() != ctypes.sizeof(FmuStepStruct) \
                or L.am_sizeof_input_map() != ctypes.sizeof(InputMapStruct):
            raise NativeBuildError("kernel struct layout does not match dynamics/_native.py")
        _LIB = L
    return _LIB


def ptr(a):
    """ctypes double pointer to a C-contiguous float64 numpy array (or None)."""
    if a is None:
        return None
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
