"""The orchestrator's native helpers (``cosim/_host``: ``fmu_call.c``, ``csv_format.c``), loaded
through ctypes like the kernels (dynamics/_native.py: built at install, checked against the sources
beside it).

* :class:`StepCall`: one FMI 2.0 co-simulation step (fmi2SetReal, fmi2DoStep, fmi2GetReal,
  fmi2GetInteger) in one call, SIGINT/SIGTERM blocked meanwhile (``mrs_fmu_step``);
* :func:`format_rows`: rows of doubles as CSV text, byte for byte as ``np.savetxt`` with the
  formats ``%.17g``, ``%d`` and ``%.3f`` writes them (``mrs_format_rows``).
"""
from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from dynamics import _native as _dyn
from dynamics.native_build import HOST

#: the formats mrs_format_rows writes, by their code in csv_format.c
FORMAT_KINDS = {"%.17g": 0, "%d": 1, "%.3f": 2}

_vp, _sz, _int = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int


class StepCall(ctypes.Structure):
    """The layout of ``StepCall`` in fmu_call.c (the FMU's entry points, the component and the
    value-reference and value buffers of one step; ``stage`` says which call failed)."""
    _fields_ = [("set_real", _vp), ("do_step", _vp), ("get_real", _vp), ("get_integer", _vp),
                ("component", _vp),
                ("in_vr", _vp), ("n_in", _sz), ("in_val", _vp),
                ("out_vr", _vp), ("n_out", _sz), ("out_val", _vp),
                ("int_vr", _vp), ("n_int", _sz), ("int_val", _vp),
                ("hold_signals", _int), ("stage", _int)]


_LIB = None


def lib() -> ctypes.CDLL:
    """The loaded library (argtypes set, layout checked)."""
    global _LIB
    if _LIB is None:
        L = _dyn.load_library(HOST, Path(__file__).resolve().parent)
        L.mrs_fmu_step.argtypes = [_vp, ctypes.c_double, ctypes.c_double]
        L.mrs_fmu_step.restype = _int
        L.mrs_format_rows.argtypes = [_vp, ctypes.c_long, ctypes.c_long, _vp, _vp, ctypes.c_long]
        L.mrs_format_rows.restype = ctypes.c_long
        if L.mrs_sizeof_step_call() != ctypes.sizeof(StepCall):
            raise _dyn.NativeBuildError("fmu_call.c StepCall layout does not match cosim/host_native.py")
        _set_powers_of_ten(L)
        _LIB = L
    return _LIB


#: the powers of ten of csv_format.c's table: 10^k for k in [POW10_MIN, POW10_MIN + POW10_N)
POW10_MIN, POW10_N = -350, 700


def _set_powers_of_ten(L) -> None:
    """csv_format.c's table: 10^k = P 2^q with 2^127 <= P < 2^128, P truncated (floor), computed
    with exact integers; ``exact`` where P 2^q is 10^k itself."""
    u64 = ctypes.c_uint64 * POW10_N
    hi, lo, q, exact = u64(), u64(), (ctypes.c_int * POW10_N)(), (ctypes.c_int * POW10_N)()
    for i in range(POW10_N):
        k = POW10_MIN + i
        if k >= 0:
            p = 10 ** k
            e = p.bit_length() - 128
            P, ok = (p >> e, p % (1 << e) == 0) if e > 0 else (p << -e, True)
        else:
            d = 10 ** -k
            e = -(127 + d.bit_length())
            P, ok = (1 << -e) // d, False
        assert 1 << 127 <= P < 1 << 128
        hi[i], lo[i], q[i], exact[i] = P >> 64, P & ((1 << 64) - 1), e, int(ok)
    L.mrs_format_set_pow10(hi, lo, q, exact)
    L._pow10 = (hi, lo, q, exact)


def entry_point(fn) -> int:
    """The address of a ctypes function (an FMU's fmi2* entry point)."""
    return ctypes.cast(fn, ctypes.c_void_p).value


def format_rows(data: np.ndarray, fmt: Sequence[str]) -> Optional[str]:
    """``data`` (rows x cols) as CSV text (',' between values, '\\n' after each row), each value as
    ``fmt[j] % value`` writes it; None when a format is not one of :data:`FORMAT_KINDS` or a value is
    one the C formatter leaves to Python (an integer beyond int64, a non-finite value under ``%d``):
    the caller then formats the block with ``np.savetxt``."""
    kinds = [FORMAT_KINDS.get(f) for f in fmt]
    if any(k is None for k in kinds):
        return None
    data = np.ascontiguousarray(data, dtype=np.float64)
    rows, cols = data.shape
    if cols != len(kinds):
        raise ValueError(f"{cols} columns but {len(kinds)} formats")
    L = lib()
    cap = max(1, rows * cols * L.mrs_max_value_chars())
    out = ctypes.create_string_buffer(cap)
    k = (ctypes.c_int * cols)(*kinds)
    n = L.mrs_format_rows(data.ctypes.data, rows, cols, ctypes.addressof(k), ctypes.addressof(out), cap)
    if n < 0:
        return None
    return ctypes.string_at(out, n).decode("ascii")


__all__ = ["FORMAT_KINDS", "StepCall", "entry_point", "format_rows", "lib"]
