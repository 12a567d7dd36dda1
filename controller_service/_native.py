"""The compiled RD2 law (``rd2_*.c``) behind :class:`controller_service.aerial.AerialManipulatorLaw`.

The C files are a port of ``AerialManipulatorLaw._step_ua`` / ``_step_fa`` and ``rd2.loop_law``;
the Python law stays the reference (``tests/test_controller_native.py`` checks that both agree).
It is built at install like the dynamics kernels (``setup.py``, ``dynamics/native_build.py``).
:func:`supported` says which option sets it implements; for the others the law runs in Python.
"""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from dynamics import _native as _dyn
from dynamics.native_build import RD2
from interfaces.contract import command_slice
from interfaces.params import ATT_REF_ACCELERATIONS as ACCELERATIONS

_SRC = Path(__file__).with_name("rd2_kernel.c")
NQ, NL, NTH, NMAX = 15, 6, 4, 9
NF, ND = 9, 3            # composite: free velocities, damping groups (composite.py)
NE = NTH + ND
S_EI1, S_EI2, S_TH, S_WD, S_UP, S_HASUP, S_RO, S_HASRO = 0, 9, 16, 20, 23, 30, 31, 39
#: the composite FilterState from S_CP on (rd2_internal.h): (name, size) in order
S_CP = 40
_CP_LAYOUT = (("has", 1), ("A0", NF * NQ), ("Ak", NTH * NF * NQ), ("b0", NF), ("bk", NF * NTH), ("qd", NQ),
              ("C", NF * ND), ("u_held", 9), ("Yf", NF * NE), ("yf", NF), ("Q", NE * NE), ("b_hat", ND), ("wsum", 1), ("r2", 1),
              ("has_b_bar", 1), ("b_bar", ND))
_CP_OFF = {}
_o = 0
for _n, _k in _CP_LAYOUT:
    _CP_OFF[_n] = (S_CP + _o, S_CP + _o + _k)
    _o += _k
#: the disturbance observer's estimate d_hat (NF) after the composite block (rd2_internal.h: S_DOB); its
#: period rows are the composite block's (has .. u_held), kept when composite or the observer is on
S_DOB = S_CP + _o
S_LEN, T_LEN = S_DOB + NF, 24
DOB_MODES = ("off", "on", "matched")   # Config.dob
_U_F = command_slice("underactuated", "u_f")    # the rotor thrusts of ControllerState.u_prev
ERRORS = {1: "the model's mass matrix is not positive definite", 2: "singular matrix in the control law"}

D = ctypes.c_double


class GainsStruct(ctypes.Structure):
    _fields_ = [("ny", ctypes.c_int), ("k", D * 5), ("c1", D), ("K", D * (NMAX * NMAX)), ("KK", D * (NMAX * NMAX)),
                ("KKh", D * (NMAX * NMAX)), ("base_Rinv", D * (NMAX * NMAX)), ("base_over", ctypes.c_int),
                ("Dm", D * (NMAX * NMAX)), ("Grow", D * NMAX)]


class ConfigStruct(ctypes.Structure):
    _fields_ = [
        ("variant", ctypes.c_int), ("law", ctypes.c_int), ("adaptation", ctypes.c_int),
        ("desired_regressor", ctypes.c_int), ("pd_update", ctypes.c_int), ("enforce", ctypes.c_int),
        ("enforce_bound", D), ("h", D), ("c_w", D), ("g1", GainsStruct), ("g2", GainsStruct),
        ("W", D * NQ), ("Gamma_inv", D * NTH), ("lo", D * NTH), ("hi", D * NTH), ("theta0", D * NTH),
        ("leakage_sigma", D), ("deadzone", D), ("leakage_e", D), ("m_nominal", D), ("gravity", D), ("thrust_min", D),
        ("thrust_max", D), ("B", D * 24), ("a_A", D * 3), ("omega_c", D * 3), ("max_tilt", D),
        ("min_lift_fraction", D), ("s_W", D), ("d_ref", D), ("blend_T", D), ("lam_a_max", D),
        ("cp_a_f", D), ("cp_a_m", D), ("cp_gain", D), ("cp_w_inv", D * NF), ("cp_D", D * NTH), ("cp_D_damp", D * ND),
        ("cp_floor", D), ("cp_damp_law", ctypes.c_int), ("cp_n_eff", D),
        ("tau_max", D), ("att_acc", ctypes.c_int),
        ("dob", ctypes.c_int), ("dob_a_d", D),
    ]


def library_path() -> Path:
    return _dyn.library_path(RD2, _SRC.parent)


_LIB = None


def lib() -> ctypes.CDLL:
    global _LIB
    if _LIB is None:
        L = _dyn.load_library(RD2, _SRC.parent)
        vp = ctypes.c_void_p
        L.rd2_step.argtypes = [vp, D, vp, vp, vp, vp, vp, vp, vp, vp, vp, vp, vp]
        L.rd2_step.restype = ctypes.c_int
        if (L.rd2_sizeof_config() != ctypes.sizeof(ConfigStruct) or L.rd2_state_len() != S_LEN
                or L.rd2_telemetry_len() != T_LEN):
            raise _dyn.NativeBuildError("the layout of rd2_internal.h does not match controller_service/_native.py")
        _LIB = L
    return _LIB


def supported(law) -> str:
    """'' when the compiled law implements ``law``'s configuration, else the reason it does not."""
    p = law.p
    if p.attitude_reference_derivative != "analytic" and p.variant == "underactuated":
        return f"attitude_reference_derivative = {p.attitude_reference_derivative!r}"
    if p.update_regressor not in ("predicted", "desired"):
        return f"update_regressor = {p.update_regressor!r}"
    if law.asm.nq != NQ or law.asm.nlam != NL or len(law.elements) != NTH:
        return "assembly dimensions differ from the aerial manipulator's"
    if np.count_nonzero(law.W - np.diag(np.diag(law.W))):
        return "non-diagonal W"
    B = law.asm.modules[0].rotor_wrench_map()
    if B.shape != (6, 4):
        return "rotor count differs from 4"
    return ""


def _fill_gains(gs: GainsStruct, g, bound: float, h: float) -> None:
    n = g.K.shape[0]
    gs.ny = n
    gs.k[:] = [float(v) for v in g.k]
    gs.c1 = float(g.c1)
    for name, A in (("K", g.K), ("KK", g.KK), ("KKh", g.KKh), ("base_Rinv", g.base_Rinv)):
        buf = np.zeros(NMAX * NMAX)
        buf[: n * n] = np.asarray(A, float).reshape(-1)
        getattr(gs, name)[:] = buf.tolist()
    Dm = g.bound_whitener(bound / (h * g.c1)) if bound > 0 else np.zeros((n, n))
    gs.base_over = int(Dm is None)
    buf = np.zeros(NMAX * NMAX)
    if Dm is not None:
        buf[: n * n] = Dm.reshape(-1)
    gs.Dm[:] = buf.tolist()
    rows = np.zeros(NMAX)
    rows[:n] = 1.0 if g.robust_rows is None else np.asarray(g.robust_rows, float)
    gs.Grow[:] = rows.tolist()


class NativeLaw:
    """The compiled step of one :class:`AerialManipulatorLaw` (its constants copied into a struct)."""

    def __init__(self, law):
        p = law.p
        c = ConfigStruct()
        c.variant = 0 if p.variant == "underactuated" else 1
        c.law = {"rd2": 0, "adaptive_pid": 1, "pd": 2}[p.law]
        c.adaptation = {"projection": 0, "literal": 1, "off": 2, "composite": 3}[p.adaptation]
        c.desired_regressor = int(p.update_regressor == "desired")
        c.pd_update = int(p.update_error == "pd")
        c.enforce = int(law.enforce is not None)
        c.enforce_bound = float(law.enforce or 0.0)
        c.h = float(law.h)
        c.c_w = float(law.cw)
        bound = c.enforce_bound if c.enforce else 0.0
        _fill_gains(c.g1, law.g1, bound, c.h)
        if law.g2 is not None:
            _fill_gains(c.g2, law.g2, bound, c.h)
        c.W[:] = np.diag(law.W).tolist()
        c.Gamma_inv[:] = np.diag(law.Gamma_inv).tolist()
        c.lo[:] = law.bounds[:, 0].tolist()
        c.hi[:] = law.bounds[:, 1].tolist()
        c.theta0[:] = law.theta0.tolist()
        c.leakage_sigma = float(p.leakage_sigma)
        c.deadzone = float(p.adaptation_deadzone)
        c.leakage_e = float(p.leakage_e)
        c.m_nominal = float(law.m_nominal)
        c.gravity = float(law.plant.gravity)
        c.thrust_min = float(law.plant.thrust_min)
        c.thrust_max = float(law.plant.thrust_max)
        c.B[:] = np.asarray(law.asm.modules[0].rotor_wrench_map(), float).reshape(-1).tolist()
        c.a_A[:] = [float(v) for v in p.a_A]
        c.omega_c[:] = [float(v) for v in p.omega_c]
        c.max_tilt = float(p.max_tilt_rad)
        c.min_lift_fraction = float(p.min_lift_fraction)
        c.s_W = float(law.s_W)
        c.d_ref = 1e-3   # reference.analytic_attitude_reference's default
        c.blend_T = max(0.0, float(p.reference_blend_s or 0.0))
        c.lam_a_max = float(law.lam_a_max)
        if law.comp is not None:
            k = law.comp
            c.cp_a_f = float(1.0 - np.exp(-k.lam_f * law.h))   # the expressions of composite.py
            c.cp_a_m = float(1.0 - np.exp(-law.h / k.memory_s))
            c.cp_gain = float(k.gain)
            c.cp_w_inv[:] = [float(v) for v in k.w_inv]
            c.cp_D[:] = [float(v) for v in k.D]
            c.cp_D_damp[:] = [float(v) for v in k.D_damp]
            c.cp_floor = float(k.floor)
            c.cp_damp_law = int(p.composite_damping == "compensate")
            c.cp_n_eff = float(k.n_eff)
        self._composite = law.comp is not None
        c.tau_max = float(p.joint_torque_limit) if p.joint_torque_limit is not None else 0.0
        c.att_acc = ACCELERATIONS.index(p.attitude_reference_acceleration)
        c.dob = DOB_MODES.index(p.disturbance_observer)
        if law.dob_lam is not None:
            c.dob_a_d = float(1.0 - np.exp(-law.dob_lam * law.h))   # the expression of disturbance_observer.observe
        self._dob = law.dob_lam is not None
        self._cfg = c
        self._lib = lib()
        self.nu = 7 if c.variant == 0 else 9
        self.n1 = 6 if c.variant == 0 else 9
        self._cp = ctypes.addressof(c)

    def workspace(self, terms) -> "NativeScratch":
        """The in/out buffers of one caller, around its model-term evaluator ``terms``
        (dynamics.assembly.ElementTerms)."""
        return NativeScratch(terms)

    def step(self, t: float, x: np.ndarray, st, ws: "NativeScratch"):
        """(u, e_I1, e_I2, theta_hat, wd_ref, u_prev, ref_origin or None, telemetry vector, composite
        FilterState or None, disturbance_observer.ObserverState or None): copies. ``ws``: the caller's
        :class:`NativeScratch`."""
        s = ws.st
        s[:] = 0.0
        s[S_EI1:S_EI1 + self.n1] = st.e_I1
        s[S_EI2:S_EI2 + 7] = st.e_I2
        s[S_TH:S_TH + NTH] = st.theta_hat
        s[S_WD:S_WD + 3] = st.wd_ref_prev
        if st.u_prev is not None and len(st.u_prev) >= _U_F.stop:
            s[S_UP:S_UP + 4] = st.u_prev[_U_F]
            s[S_HASUP] = 1.0
        if st.ref_origin is not None:
            s[S_RO:S_RO + 8] = st.ref_origin
            s[S_HASRO] = 1.0
        if self._composite and st.composite is not None:
            _pack_filter(st.composite, s)
        if self._dob and st.dob is not None:
            _pack_observer(st.dob, s, rows=not self._composite)
        ws.terms(x)
        M, H, J, Jd, Mk, Hk, sp, so, up, tp = ws.ptrs
        err = self._lib.rd2_step(self._cp, float(t), ws.xp, M, H, J, Jd, Mk, Hk, sp, so, up, tp)
        if err:
            raise np.linalg.LinAlgError(ERRORS.get(err, f"control law error {err}"))
        so = ws.so
        return (ws.u[: self.nu].copy(), so[S_EI1:S_EI1 + self.n1].copy(), so[S_EI2:S_EI2 + 7].copy(),
                so[S_TH:S_TH + NTH].copy(), so[S_WD:S_WD + 3].copy(), so[S_UP:S_UP + 7].copy(),
                so[S_RO:S_RO + 8].copy() if so[S_HASRO] else st.ref_origin, ws.tel.copy(),
                _unpack_filter(so, self.nu) if self._composite else None,
                _unpack_observer(so, self.nu) if self._dob else None)


class NativeScratch:
    """What one compiled step writes: the model terms' buffers (``terms``), the packed state in and
    out, the command and the telemetry vector, with their addresses for the C call."""

    __slots__ = ("terms", "st", "so", "u", "tel", "ptrs", "xp")

    def __init__(self, terms):
        self.terms = terms
        self.st = np.zeros(S_LEN)
        self.so = np.zeros(S_LEN)
        self.u = np.zeros(NMAX)
        self.tel = np.zeros(T_LEN)
        t = terms
        self.ptrs = (t.M.ctypes.data, t.H.ctypes.data, t.J.ctypes.data, t.Jd.ctypes.data, t.Mk.ctypes.data,
                     t.Hk_rows.ctypes.data, self.st.ctypes.data, self.so.ctypes.data, self.u.ctypes.data,
                     self.tel.ctypes.data)
        self.xp = t._x.ctypes.data   # the element terms keep a contiguous copy of x: the law reads it there


def _seg(s: np.ndarray, name: str) -> np.ndarray:
    a, b = _CP_OFF[name]
    return s[a:b]


def _pack_rows(r, u_held, s: np.ndarray) -> None:
    """composite.PeriodRows and the held command (or None) -> the composite block's rows."""
    if r is None:
        return
    _seg(s, "has")[0] = 1.0
    for name, v in (("A0", r.A0), ("Ak", r.Ak), ("b0", r.b0), ("bk", r.bk), ("qd", r.qd), ("C", r.C)):
        _seg(s, name)[:] = np.asarray(v).reshape(-1)
    if u_held is not None:
        _seg(s, "u_held")[:len(u_held)] = u_held


def _unpack_rows(s: np.ndarray, nu: int):
    """The composite block's rows -> (composite.PeriodRows or None, the held command or None)."""
    from .composite import PeriodRows
    if _seg(s, "has")[0] == 0.0:
        return None, None
    rows = PeriodRows(_seg(s, "A0").reshape(NF, NQ).copy(), _seg(s, "Ak").reshape(NTH, NF, NQ).copy(),
                      _seg(s, "b0").copy(), _seg(s, "bk").reshape(NF, NTH).copy(), _seg(s, "qd").copy(),
                      _seg(s, "C").reshape(NF, ND).copy())
    return rows, _seg(s, "u_held")[:nu].copy()


def _pack_observer(ob, s: np.ndarray, rows: bool) -> None:
    """disturbance_observer.ObserverState -> d_hat and, when composite does not hold them (``rows``),
    its rows (the same rows composite keeps: sample_rows with the held command)."""
    if rows:
        _pack_rows(ob.rows, ob.u_held, s)
    s[S_DOB:S_DOB + NF] = ob.d_hat


def _unpack_observer(s: np.ndarray, nu: int):
    from .disturbance_observer import ObserverState
    rows, u_held = _unpack_rows(s, nu)
    return ObserverState(rows, u_held, s[S_DOB:S_DOB + NF].copy())


def _pack_filter(fs, s: np.ndarray) -> None:
    """composite.FilterState -> the state vector's composite block (layout of rd2_internal.h)."""
    _pack_rows(fs.rows, fs.u_held, s)
    for name, v in (("Yf", fs.Yf), ("yf", fs.yf), ("Q", fs.Q), ("b_hat", fs.b_hat)):
        _seg(s, name)[:] = np.asarray(v).reshape(-1)
    _seg(s, "wsum")[0] = fs.wsum
    _seg(s, "r2")[0] = fs.r2
    if fs.b_bar is not None:
        _seg(s, "has_b_bar")[0] = 1.0
        _seg(s, "b_bar")[:] = fs.b_bar


def _unpack_filter(s: np.ndarray, nu: int):
    from .composite import FilterState
    rows, u_held = _unpack_rows(s, nu)
    return FilterState(rows, u_held, _seg(s, "Yf").reshape(NF, NE).copy(), _seg(s, "yf").copy(),
                       _seg(s, "Q").reshape(NE, NE).copy(), _seg(s, "b_hat").copy(), float(_seg(s, "wsum")[0]),
                       float(_seg(s, "r2")[0]), _seg(s, "b_bar").copy() if _seg(s, "has_b_bar")[0] else None)
