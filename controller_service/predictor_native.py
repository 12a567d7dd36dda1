"""The compiled numerics of the delay predictor (``rd2_predictor.c``) behind
:class:`controller_service.predictor.DelayCompensatedLaw`.

``rd2_predictor.c`` ports the predictor's three per-step computations equation by equation: the
identification step (recursive least squares in information form), the model error Q_hat and the
prediction over the round trip (RK4 of the model). The Python methods stay the reference
(``tests/test_predictor_native.py`` checks that both agree to round-off). It is part of the RD2
library (``dynamics/native_build.py``); the model's terms and integration are the dynamics
kernels', passed to the C code as function pointers taken from the loaded kernel library, so both
paths integrate with the same machine code.

:class:`NativePredictor` holds only constants (the predictor's layout and the nominal model's
address); every call allocates its own outputs, so one instance serves concurrent runs.
"""
from __future__ import annotations

import ctypes

import numpy as np

from dynamics import _native as _dyn
from dynamics import aerial_manipulator as am
from interfaces.contract import state_slice

from . import _native

NTH = _native.NTH       # estimated elements (rd2_internal.h NTH, the law's)
N_U = am.N_U
D = ctypes.c_double
VP = ctypes.c_void_p


class PredConfigStruct(ctypes.Structure):
    """rd2_predictor.c PredConfig."""
    _fields_ = [
        ("nth", ctypes.c_int), ("nsub", ctypes.c_int), ("joint_off", ctypes.c_int), ("xi_off", ctypes.c_int),
        ("h", D), ("lam", D), ("lo", D * NTH), ("hi", D * NTH), ("B", D * 24),
        ("thrust_min", D), ("thrust_max", D),
        ("mods", ctypes.c_int * NTH), ("bodies", ctypes.c_int * NTH),
        ("el", D * (NTH * 10)), ("base", D * (NTH * 10)), ("first", ctypes.c_int * NTH),
        ("nominal", VP), ("tree_step", VP), ("terms", VP), ("terms_elements", VP),
    ]


_LIB = None


def lib() -> ctypes.CDLL:
    """The RD2 library with the predictor's entry points typed."""
    global _LIB
    if _LIB is None:
        L = _native.lib()
        L.rd2_pred_predict.argtypes = [VP, VP, ctypes.c_int, ctypes.c_int]
        L.rd2_pred_model_error.argtypes = [VP, VP, ctypes.c_int]
        L.rd2_pred_identify.argtypes = [VP, VP]
        for f in (L.rd2_pred_predict, L.rd2_pred_model_error, L.rd2_pred_identify):
            f.restype = ctypes.c_int
        if L.rd2_pred_sizeof_config() != ctypes.sizeof(PredConfigStruct):
            raise _dyn.NativeBuildError("the layout of rd2_predictor.c does not match controller_service/predictor_native.py")
        _LIB = L
    return _LIB


def supported(pred) -> str:
    """'' when the compiled predictor implements ``pred`` (a DelayCompensatedLaw), else the reason."""
    if pred.law.backend != "native":
        return "the law runs in Python"
    nth = len(pred.law.bounds)
    if nth != NTH or pred.asm.nq != _native.NQ or pred.asm.nlam != _native.NL:
        return "assembly dimensions differ from the aerial manipulator's"
    B = pred.asm.modules[0].rotor_wrench_map()
    if B.shape != (6, 4):
        return "rotor count differs from 4"
    return ""


def _address(fn) -> int:
    return ctypes.cast(fn, ctypes.c_void_p).value


class NativePredictor:
    """The compiled identify / model_error / predict of one :class:`DelayCompensatedLaw`."""

    def __init__(self, pred):
        c = PredConfigStruct()
        law, plant, asm = pred.law, pred.plant, pred.asm
        nth = len(law.bounds)
        c.nth, c.nsub, c.h = nth, int(pred.nsub), float(pred.h)
        c.joint_off = asm.qoff[1] + 6                      # as aerial_manipulator.set_plant_loads
        c.xi_off = state_slice("xi1").start               # the UAV quaternion (input_jacobian_T)
        c.lam = 1.0 - pred.h / pred.excitation_period_s
        c.lo[:nth] = law.bounds[:, 0].tolist()
        c.hi[:nth] = law.bounds[:, 1].tolist()
        c.B[:] = np.asarray(asm.modules[0].rotor_wrench_map(), float).reshape(-1).tolist()
        c.thrust_min, c.thrust_max = float(plant.thrust_min), float(plant.thrust_max)
        for module, body, base, els in pred._bodies:
            first = True
            for i, e in els:
                c.mods[i], c.bodies[i] = asm.index(module), asm.modules[asm.index(module)].body_index(body)
                c.el[10 * i:10 * i + 10] = [float(v) for v in e]
                c.base[10 * i:10 * i + 10] = [float(v) for v in base]
                c.first[i] = int(first)
                first = False
        K = _dyn.lib()
        c.nominal = ctypes.addressof(asm._s)
        c.tree_step, c.terms, c.terms_elements = (_address(K.am_tree_step), _address(K.am_terms),
                                                  _address(K.am_terms_elements))
        self._asm = asm                                    # keeps the nominal model's struct alive
        self._cfg = c
        self._cp = ctypes.addressof(c)
        self._lib = lib()
        self.nq, self.nx, self.nth = asm.nq, asm.nx, nth

    def predict(self, x: np.ndarray, commands: list, theta: np.ndarray, q_extra, xp: np.ndarray) -> "np.ndarray | None":
        """The model's state (nx, a copy) after ``commands`` (each u (7) for one period) from x, with the
        generalised force ``q_extra`` (nq or None), or None; the result also in ``xp`` (nx)."""
        n, nth, nq = len(commands), self.nth, self.nq
        buf = np.empty(nth + nq + N_U * n + self.nx)
        buf[:nth] = theta
        if q_extra is not None:
            buf[nth:nth + nq] = q_extra
        o = nth + nq
        for u in commands:
            buf[o:o + N_U] = u
            o += N_U
        buf[o:] = x
        ok = self._lib.rd2_pred_predict(self._cp, buf.ctypes.data, n, int(q_extra is not None))
        xp[:] = buf[o:]
        return buf[o:] if ok else None

    def model_error(self, theta: np.ndarray, x: np.ndarray, qd_hat: np.ndarray, q_used: np.ndarray, d: int) -> np.ndarray:
        """Q_hat (nq) = q_used + M(x) (q_dot - q_dot_hat) / (d h)."""
        nth, nq, nx = self.nth, self.nq, self.nx
        buf = np.empty(nth + nx + 3 * nq)
        buf[:nth] = theta
        buf[nth:nth + nx] = x
        o = nth + nx
        buf[o:o + nq] = qd_hat
        buf[o + nq:o + 2 * nq] = q_used
        self._lib.rd2_pred_model_error(self._cp, buf.ctypes.data, int(d))
        return buf[o + 2 * nq:]

    def identify(self, theta: np.ndarray, P: np.ndarray, x_prev: np.ndarray, x: np.ndarray, u: np.ndarray):
        """(theta+, P+) of one least-squares step (new arrays)."""
        nth, nx = self.nth, self.nx
        buf = np.empty(2 * nx + N_U + nth + nth * nth)
        buf[:nx] = x_prev
        buf[nx:2 * nx] = x
        buf[2 * nx:2 * nx + N_U] = u
        o = 2 * nx + N_U
        buf[o:o + nth] = theta
        buf[o + nth:] = np.asarray(P, float).reshape(-1)
        if self._lib.rd2_pred_identify(self._cp, buf.ctypes.data):
            raise np.linalg.LinAlgError("delay predictor: singular matrix in the identification")
        return buf[o:o + nth], buf[o + nth:].reshape(nth, nth)
