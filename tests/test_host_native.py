"""The orchestrator's native helpers (cosim/host_native.py; fmu_call.c, csv_format.c).

* ``mrs_fmu_step`` makes the four FMI calls of a step in order with the buffers it was given, holds
  SIGINT/SIGTERM while they run (docs/hil.md: a KeyboardInterrupt must not be raised inside the
  Python slave) and releases them after, and reports which call failed. Checked with FMI entry
  points written here in Python (ctypes callbacks), which record the calling thread's signal mask.
* ``format_rows`` writes the same bytes as ``np.savetxt`` with the same formats, on random bit
  patterns of every exponent (subnormals, NaNs of both signs, infinities, signed zeros), exact
  ties of the 17th digit, and the integer and timing columns; it declines what it leaves to Python.
"""
from __future__ import annotations

import ctypes
import io
import signal

import numpy as np
import pytest

from cosim.host_native import StepCall, format_rows, lib

HELD = {signal.SIGINT, signal.SIGTERM}
vr_p, d_p, i_p = ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
SET_REAL = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, vr_p, ctypes.c_size_t, d_p)
DO_STEP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
GET_REAL = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, vr_p, ctypes.c_size_t, d_p)
GET_INTEGER = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, vr_p, ctypes.c_size_t, i_p)


def _mask() -> set:
    return set(signal.pthread_sigmask(signal.SIG_BLOCK, []))


class FakeFmu:
    """FMI entry points that record each call (name, arguments, signal mask) and answer ``status``."""

    def __init__(self, status=None):
        self.calls, self.status = [], dict(status or {})
        self.inputs = {}

        def set_real(comp, vr, n, val):
            self.inputs = {vr[i]: val[i] for i in range(n)}
            return self._log("setReal", comp, n)

        def do_step(comp, t, dt, no_prior):
            return self._log("doStep", comp, (t, dt, no_prior))

        def get_real(comp, vr, n, val):
            for i in range(n):
                val[i] = 10.0 * vr[i]
            return self._log("getReal", comp, n)

        def get_integer(comp, vr, n, val):
            for i in range(n):
                val[i] = vr[i] + 1
            return self._log("getInteger", comp, n)

        self.fns = (SET_REAL(set_real), DO_STEP(do_step), GET_REAL(get_real), GET_INTEGER(get_integer))

    def _log(self, name, comp, args):
        self.calls.append((name, comp, args, _mask()))
        return self.status.get(name, 0)

    def call(self, hold=1):
        c = StepCall()
        c.set_real, c.do_step, c.get_real, c.get_integer = (ctypes.cast(f, ctypes.c_void_p).value for f in self.fns)
        c.component = 1234
        self.in_vr, self.in_val = (ctypes.c_uint * 3)(5, 6, 7), (ctypes.c_double * 3)(0.5, -1.5, 2.25)
        self.out_vr, self.out_val = (ctypes.c_uint * 2)(3, 4), (ctypes.c_double * 2)()
        self.int_vr, self.int_val = (ctypes.c_uint * 1)(41), (ctypes.c_int * 1)()
        c.in_vr, c.n_in, c.in_val = ctypes.addressof(self.in_vr), 3, ctypes.addressof(self.in_val)
        c.out_vr, c.n_out, c.out_val = ctypes.addressof(self.out_vr), 2, ctypes.addressof(self.out_val)
        c.int_vr, c.n_int, c.int_val = ctypes.addressof(self.int_vr), 1, ctypes.addressof(self.int_val)
        c.hold_signals = hold
        self.c = c
        return lib().mrs_fmu_step(ctypes.addressof(c), 0.25, 0.005)


def test_a_step_makes_the_four_calls_in_order_with_signals_held():
    before = _mask()
    assert not HELD & before
    fmu = FakeFmu()
    assert fmu.call() == 0
    assert [c[0] for c in fmu.calls] == ["setReal", "doStep", "getReal", "getInteger"]
    assert all(c[1] == 1234 for c in fmu.calls)
    assert fmu.inputs == {5: 0.5, 6: -1.5, 7: 2.25}
    assert fmu.calls[1][2] == (0.25, 0.005, 1)
    assert list(fmu.out_val) == [30.0, 40.0] and fmu.int_val[0] == 42
    for call in fmu.calls:
        assert HELD <= call[3], f"{call[0]} ran with SIGINT/SIGTERM deliverable"
    assert _mask() == before


def test_without_hold_the_mask_is_left_alone():
    fmu = FakeFmu()
    assert fmu.call(hold=0) == 0
    assert not any(HELD & c[3] for c in fmu.calls)


def test_a_held_signal_is_delivered_after_the_step():
    got = []
    previous = signal.signal(signal.SIGTERM, lambda *_: got.append(len(fmu.calls)))
    try:
        fmu = FakeFmu()
        fmu.fns = (fmu.fns[0], DO_STEP(lambda *a: (signal.raise_signal(signal.SIGTERM), fmu._log("doStep", a[0], a[1:]))[1]),
                   *fmu.fns[2:])
        assert fmu.call() == 0
        assert len(fmu.calls) == 4        # the step went on: the signal was held
        signal.pthread_sigmask(signal.SIG_BLOCK, [])   # a call into the interpreter runs pending handlers
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert got == [4]


@pytest.mark.parametrize("failing, status, stage, made", [
    ("setReal", 2, 0, 1), ("setReal", 3, 0, 1), ("doStep", 2, 1, 2), ("doStep", 4, 1, 2), ("getReal", 3, 2, 3)])
def test_a_failing_call_ends_the_step_and_says_which(failing, status, stage, made):
    fmu = FakeFmu({failing: status})
    assert fmu.call() == status
    assert fmu.c.stage == stage and len(fmu.calls) == made
    assert not HELD & _mask()


def test_a_warning_is_not_a_failure():
    fmu = FakeFmu({"doStep": 1})
    assert fmu.call() == 1 and len(fmu.calls) == 4


def _savetxt(data, fmt) -> str:
    f = io.StringIO()
    np.savetxt(f, data, fmt=fmt, delimiter=",")
    return f.getvalue()


def test_random_bit_patterns_are_written_as_savetxt_writes_them():
    rng = np.random.default_rng(17)
    bits = rng.integers(0, 2 ** 64, size=(20000, 8), dtype=np.uint64)
    data = bits.view(np.float64).copy()
    data[:50, 0] = np.nan
    data[50:100, 1] = -np.nan
    data[0, 2:6] = [np.inf, -np.inf, 0.0, -0.0]
    data[1, 2:6] = [5e-324, -2.2250738585072014e-308, 1.7976931348623157e308, 1e-5]
    fmt = ["%.17g"] * 8
    assert format_rows(data, fmt) == _savetxt(data, fmt)


def test_plant_like_values_ties_and_integer_columns():
    rng = np.random.default_rng(3)
    data = np.column_stack([np.arange(500.0), rng.standard_normal((500, 4)) * 10.0 ** rng.integers(-12, 12, (500, 4)),
                            np.round(rng.standard_normal(500) * 1e3), rng.integers(-3, 3, 500) * 1.0])
    data[:6, 1] = [1234567890123456.75, 123456789012345.625, 0.5, 2.5, 1e16, 1e17]   # ties of the 17th digit
    data[:4, 6] = [-0.0, 2.9, -2.9, 1e15]
    fmt = ["%d", "%.17g", "%.17g", "%.17g", "%.17g", "%.3f", "%d"]
    assert format_rows(data, fmt) == _savetxt(data, fmt)


def test_values_left_to_python():
    assert format_rows(np.array([[np.nan, 1.0]]), ["%d", "%.17g"]) is None       # savetxt raises here
    assert format_rows(np.array([[1e19]]), ["%d"]) is None
    assert format_rows(np.array([[1.0]]), ["%.5e"]) is None


def test_decimal_looking_values_powers_and_exact_halves():
    """Where the fast path's rounding is closest to undecided: values with short decimal expansions
    (times on a 5 ms grid), integers and half-integers (exact ties after 17 digits beyond 2^53 / 10),
    every power of ten and of two in range."""
    k = np.arange(1, 20001, dtype=float)
    data = np.column_stack([k * 0.005, k, k + 0.5, k / 1024, 10.0 ** ((k % 628) - 323), 2.0 ** ((k % 2098) - 1074),
                            (2.0 ** 53 + k) * 0.1, 1234567890123456.0 + k / 4])
    fmt = ["%.17g"] * data.shape[1]
    assert format_rows(data, fmt) == _savetxt(data, fmt)
