"""The compiled stabilizable model set (``rd2_model_set.c``) behind
:class:`controller_service.model_set.StabilizableModels`.

``rd2_model_set.c`` ports :meth:`StabilizableModels.contains` and :meth:`~StabilizableModels.project`
step by step: the joint inverse inertia by one Cholesky factor of the model's mass matrix (Eq 5, 6),
the plant-to-model ratio by the closed-form largest eigenvalue of a symmetric 3 x 3 matrix, the 12
bisection steps on the segment or the ridge path (clipped to the box). The Python methods stay the
reference (``tests/test_model_set_native.py`` checks that both agree to round-off: the estimate
within 1e-12, the moved flag identical). It is part of the RD2 library (``dynamics/native_build.py``)
and is used when the law is compiled (``MRS_COSIM_PYTHON_LAW=1`` keeps the Python set), as the delay
predictor chooses its own numerics.

:class:`NativeModelSet` holds only constants (the set's, copied into a struct); every call
allocates its own buffer, so one instance serves concurrent runs.
"""
from __future__ import annotations

import ctypes

import numpy as np

from dynamics import _native as _dyn

from . import _native
from .aerial_layout import I_DELTA
from .model_set import StabilizableModels

NTH, NQ, NL = _native.NTH, _native.NQ, _native.NL
NJ = 3                   # rd2_model_set.c MS_NJ: the arm's joints
D = ctypes.c_double
VP = ctypes.c_void_p
#: the io vector of rd2_ms_project (rd2_model_set.c IO_*)
IO_TH, IO_Q = 0, NTH
IO_D = IO_Q + NTH * NTH
IO_FLOOR = IO_D + NTH
IO_OUT = IO_FLOOR + 1
IO_MOVED = IO_OUT + NTH
IO_LEN = IO_MOVED + 1
ERRORS = {1: "the model's mass matrix is not positive definite", 2: "stabilizable model set: singular ridge matrix",
          3: "the model's joint inverse inertia is not positive definite"}


class MsConfigStruct(ctypes.Structure):
    """rd2_model_set.c MsConfig."""
    _fields_ = [
        ("joints", ctypes.c_int * NJ), ("move", ctypes.c_int * NTH), ("has_bounds", ctypes.c_int),
        ("kappa_max", D), ("theta0", D * NTH), ("light", D * NTH), ("lo", D * NTH), ("hi", D * NTH),
    ]


_LIB = None


def lib() -> ctypes.CDLL:
    """The RD2 library with the model set's entry points typed."""
    global _LIB
    if _LIB is None:
        L = _native.lib()
        L.rd2_ms_project.argtypes = [VP, VP, VP, VP, VP, ctypes.c_int]
        L.rd2_ms_contains.argtypes = [VP, VP, VP, VP, VP, ctypes.POINTER(ctypes.c_int)]
        for f in (L.rd2_ms_project, L.rd2_ms_contains):
            f.restype = ctypes.c_int
        if L.rd2_ms_sizeof_config() != ctypes.sizeof(MsConfigStruct) or L.rd2_ms_io_len() != IO_LEN:
            raise _dyn.NativeBuildError("the layout of rd2_model_set.c does not match controller_service/model_set_native.py")
        _LIB = L
    return _LIB


def supported(ms: StabilizableModels, law) -> str:
    """'' when the compiled set implements ``ms`` for ``law`` (an AerialManipulatorLaw), else the reason."""
    if law.backend != "native":
        return "the law runs in Python"
    if len(ms.theta0) != NTH or law.asm.nq != NQ or law.asm.nlam != NL or len(I_DELTA) != NJ:
        return "assembly dimensions differ from the aerial manipulator's"
    return ""


def _checked(a: np.ndarray, shape: tuple, name: str) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    if a.shape != shape:
        raise ValueError(f"stabilizable model set: {name} has shape {a.shape}, expected {shape}")
    return a


class NativeModelSet:
    """The compiled :meth:`contains` and :meth:`project` of one :class:`StabilizableModels` (``reference``,
    whose attributes it also exposes: kappa_max, theta0, move, light, bounds)."""

    def __init__(self, ms: StabilizableModels):
        c = MsConfigStruct()
        c.joints[:] = [int(i) for i in I_DELTA]
        c.move[:] = [int(v) for v in ms.move]
        c.has_bounds = int(ms.bounds is not None)
        c.kappa_max = float(ms.kappa_max)
        c.theta0[:] = ms.theta0.tolist()
        c.light[:] = ms.light.tolist()
        if ms.bounds is not None:
            c.lo[:] = ms.bounds[:, 0].tolist()
            c.hi[:] = ms.bounds[:, 1].tolist()
        self.reference = ms
        self.kappa_max, self.theta0, self.move, self.light, self.bounds = ms.kappa_max, ms.theta0, ms.move, ms.light, ms.bounds
        self._cfg = c
        self._cp = ctypes.addressof(c)
        self._lib = lib()

    def _terms(self, M0, Mk, J):
        return (_checked(M0, (NQ, NQ), "M0"), _checked(Mk, (NTH, NQ, NQ), "Mk"), _checked(J, (NL, NQ), "J"))

    def contains(self, theta, M0, Mk, J) -> bool:
        """As :meth:`StabilizableModels.contains`."""
        M0, Mk, J = self._terms(M0, Mk, J)
        th = _checked(theta, (NTH,), "theta")
        inside = ctypes.c_int(0)
        err = self._lib.rd2_ms_contains(self._cp, M0.ctypes.data, Mk.ctypes.data, J.ctypes.data, th.ctypes.data,
                                        ctypes.byref(inside))
        if err:
            raise np.linalg.LinAlgError(ERRORS.get(err, f"stabilizable model set error {err}"))
        return bool(inside.value)

    def project(self, theta: np.ndarray, M0: np.ndarray, Mk: np.ndarray, J: np.ndarray, info=None):
        """As :meth:`StabilizableModels.project`: (theta in S (a new array), moved?)."""
        M0, Mk, J = self._terms(M0, Mk, J)
        return self._project(theta, M0.ctypes.data, Mk.ctypes.data, J.ctypes.data, info)

    def project_at(self, theta: np.ndarray, scratch, info=None):
        """:meth:`project` at the model terms the compiled law's step evaluated into ``scratch`` (its
        _native.NativeScratch: M0, Mk and J of that sample, at the addresses it holds)."""
        M, _, J, _, Mk = scratch.ptrs[:5]
        return self._project(theta, M, Mk, J, info)

    def _project(self, theta, M0: int, Mk: int, J: int, info):
        io = np.zeros(IO_LEN)
        io[IO_TH:IO_Q] = theta
        if info is not None:
            Q, Dm, floor = info
            io[IO_Q:IO_D] = np.asarray(Q, float).reshape(-1)
            io[IO_D:IO_FLOOR] = Dm
            io[IO_FLOOR] = floor
        err = self._lib.rd2_ms_project(self._cp, M0, Mk, J, io.ctypes.data, int(info is not None))
        if err:
            raise np.linalg.LinAlgError(ERRORS.get(err, f"stabilizable model set error {err}"))
        return io[IO_OUT:IO_MOVED], bool(io[IO_MOVED])


def for_law(ms, law):
    """The compiled set for ``law`` when it implements it (the law is compiled), else ``ms`` itself."""
    if ms is None or supported(ms, law):
        return ms
    return NativeModelSet(ms)
