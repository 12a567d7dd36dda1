"""The kernels of one plant on fixed buffers, for a caller that steps it every few microseconds
(the FMU slave): ``Assembly.step``, ``terms(x)[4]``, ``energy``, and the one-call communication
step of ``comm_step.c`` (inputs to loads, step, outputs), with the ctypes pointers made once."""
from __future__ import annotations

import ctypes

import numpy as np

from . import _native


class BoundKernel:
    """``Assembly.step``, ``terms(x)[4]`` and ``energy`` on fixed buffers, with the ctypes
    pointers made once: ``ndarray.ctypes.data_as`` costs ~6 us a call, which the public
    wrappers pay two to five times per call. Same C entry points, same arguments, so the results
    are identical (tests/test_fmu_physics.py checks it against the public API)."""

    def __init__(self, asm, loads, x: np.ndarray, lam: np.ndarray, r: np.ndarray, r_norm: np.ndarray, energy: np.ndarray):
        P = ctypes.POINTER(ctypes.c_double)
        self._lib = _native.lib()
        self._a = asm._sp                    # byref(AssemblyStruct), kept alive by asm
        self._l = ctypes.byref(loads._s)     # kept alive by loads
        self._x = x.ctypes.data_as(P)
        self._lam = lam.ctypes.data_as(P)
        self._r = r.ctypes.data_as(P)
        self._r_norm = r_norm.ctypes.data_as(P)
        self._energy = energy.ctypes.data_as(P)
        self.x_max = np.zeros(1)
        self._x_max = self.x_max.ctypes.data_as(P)
        self._keep = (asm, loads, x, lam, r, r_norm, energy)

    def bind_inputs(self, imap: _native.InputMapStruct, n_z: int) -> None:
        """Where the inputs sit (``imap``, comm_step.c InputMap) and how many: ``self.z`` (a ctypes
        array of ``n_z`` doubles) is then what :meth:`set_inputs` and :meth:`fmu_step` read."""
        self.z = (ctypes.c_double * n_z)()
        self._n_z = n_z
        self._imap = imap
        a = ctypes.addressof
        S = _native.FmuStepStruct(imap=a(imap), A=a(self._keep[0]._s), L=a(self._keep[1]._s), z=a(self.z), n_z=n_z)
        for name, arr in zip(("x", "lam", "r", "r_norm", "energy"), self._keep[2:]):
            setattr(S, name, arr.ctypes.data)
        S.x_max = self.x_max.ctypes.data
        self.fmu = S                     # nsat, bad, path: written by fmu_step
        self._S = ctypes.byref(S)
        self.fmu_step_fn, self.fmu_lambda_fn = self._lib.am_fmu_step, self._lib.am_fmu_lambda

    def set_inputs(self) -> int:
        """The loads from ``self.z`` (``am_set_inputs``): the clipped rotor commands, or -1 - i if
        z[i] is not finite (loads untouched)."""
        return self._lib.am_set_inputs(ctypes.byref(self._imap), self.z, self._n_z, self._l)

    def fmu_step(self, h: float, nsub: int, limit: float) -> int:
        """:meth:`set_inputs`, the step and the residual and energy in one call (``am_fmu_step``):
        1 done (``self.fmu.nsat`` clipped rotor commands), 0 the integration failed, -1 diverged
        (x restored), -2 ``z[self.fmu.bad]`` is not finite (nothing changed). lambda is not
        computed: :meth:`fmu_lambda`."""
        return self.fmu_step_fn(self._S, h, nsub, limit)

    def fmu_lambda(self) -> bool:
        """lambda of the last successful :meth:`fmu_step` into the lambda buffer (``am_fmu_lambda``:
        the numbers :meth:`step` returns)."""
        return bool(self.fmu_lambda_fn(self._S))

    def step(self, h: float, nsub: int) -> bool:
        return bool(self._lib.am_tree_step(self._a, self._l, self._x, h, nsub, self._lam))

    def residual(self) -> None:
        self._lib.am_terms(self._a, self._x, None, None, None, None, self._r)

    def energy(self) -> float:
        return self._lib.am_energy(self._a, self._x)

    def lam_now(self) -> bool:
        """lambda at the current x and loads (one derivative evaluation), into the lambda buffer."""
        xd = np.zeros(len(self._keep[2]))
        return bool(self._lib.am_deriv(self._a, self._l, self._x, _native.ptr(xd), self._lam))
