"""Assembly of modules with Lagrange-multiplier constraints (paper Eq 3-6, 19, 69).

``Assembly`` is the immutable model of a constrained modular system; its methods are thin wrappers
over the compiled kernels (``kernels.c``) and return numpy arrays in the paper's notation:

* ``terms(x)`` -> ``M`` (nq x nq, block diagonal, Eq 3), ``H`` (nq; Coriolis, centrifugal, gravity,
  with the paper's sign ``M q_ddot = H + J_u^T u + J_lambda^T lambda``), ``J_lambda`` (nlam x nq),
  ``Jdot_lambda q_dot`` (nlam), ``r_lambda`` (nlam).
* ``accel(x, loads)`` -> ``q_ddot, lambda`` solving Eq 5-6 (with Baumgarte terms as ``r_lambda_ddot``).
* ``step(x, loads, h, nsub)`` -> RK4; on the constraint manifold of a tree of fixtures on the
  minimal coordinates (``accel_tree``), else ``step_reference``: RK4 with unit quaternions and
  coordinate projection.
* ``element_terms(k, x)`` -> ``M_k, H_k`` of a unit inertial element (Eq 21-22 regressor columns).

The state is ``x = [q (nq), q_dot (nq), xi (4 per floating module)]``.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from . import _native
from .modules import InertialElement, TreeModule
from .quaternion import qmul, qconj, skew, to_matrix


@dataclass(frozen=True)
class FixtureConstraint:
    """Base of module ``a`` rigidly fixed to the base of module ``b`` (Eq 69):
    ``rho_a - rho_b = 0``, ``[0 I3](xi_a (x) conj(xi_b)) = 0``."""

    a: str
    b: str


@dataclass(frozen=True)
class WorldFixture:
    """Base of module ``a`` fixed to a world pose (a fixed-base robot built from a floating module)."""

    a: str
    position: tuple = (0.0, 0.0, 0.0)
    quaternion: tuple = (1.0, 0.0, 0.0, 0.0)


class Loads:
    """External loads, constant over an integration step (zero-order hold).

    ``base_wrench_body[m]``: [torque, force] on module m's base in its body frame (rotor thrusts,
    body-torque disturbances); ``base_force_world[m]``: world-frame force at the base origin;
    ``gen_force``: generalised forces (joint torques); ``damping``: viscous coefficient per q_dot.
    """

    def __init__(self, assembly: "Assembly"):
        self._s = _native.LoadsStruct()
        self._asm = assembly
        self.base_wrench_body = np.ctypeslib.as_array(self._s.base_wrench_body)
        self.base_force_world = np.ctypeslib.as_array(self._s.base_force_world)
        self.gen_force = np.ctypeslib.as_array(self._s.gen_force)[: assembly.nq]
        self.damping = np.ctypeslib.as_array(self._s.damping)[: assembly.nq]

    def clear(self) -> None:
        self.base_wrench_body[:] = 0.0
        self.base_force_world[:] = 0.0
        self.gen_force[:] = 0.0

    def generalised(self, x: np.ndarray) -> np.ndarray:
        """The generalised force Q(x) these loads exert (for tests and for the controller's model)."""
        A = self._asm
        Q = self.gen_force - self.damping * x[A.nq:2 * A.nq]
        Q = Q.copy()
        for m, mod in enumerate(A.modules):
            if not mod.floating:
                continue
            R = to_matrix(x[A.xi_slice(m)])
            o = A.qoff[m]
            Q[o:o + 3] += R @ self.base_wrench_body[m, 3:6] + self.base_force_world[m]
            Q[o + 3:o + 6] += self.base_wrench_body[m, 0:3]
        return Q


class Assembly:
    """A constrained modular system: modules (block diagonal, Eq 3) coupled by constraints."""

    def __init__(self, modules: Sequence[TreeModule], constraints: Sequence = (), gravity: float = 9.81,
                 baumgarte_alpha: float = 20.0, baumgarte_beta: float = 20.0, projection: bool = True):
        if not 1 <= len(modules) <= _native.MM:
            raise ValueError(f"an assembly holds 1..{_native.MM} modules, got {len(modules)}")
        if len(constraints) > _native.MC:
            raise ValueError(f"an assembly holds at most {_native.MC} constraints, got {len(constraints)}")
        self.modules = tuple(modules)
        self.constraints = tuple(constraints)
        self.gravity = float(gravity)
        self._names = [m.name for m in self.modules]
        if len(set(self._names)) != len(self._names):
            raise ValueError(f"module names must be unique: {self._names}")
        s = _native.AssemblyStruct()
        s.nmod = len(modules)
        s.ncons = len(constraints)
        for i, mod in enumerate(self.modules):
            if len(mod.bodies) > _native.MB:
                raise ValueError(f"module {mod.name!r} has {len(mod.bodies)} bodies; at most {_native.MB}")
            ms = s.mod[i]
            ms.floating = int(mod.floating)
            ms.nb = len(mod.bodies)
            for b, body in enumerate(mod.bodies):
                if b > 0 and not 0 <= body.parent < b:
                    raise ValueError(f"body {body.name!r} of module {mod.name!r}: parent must precede it")
                ms.parent[b] = body.parent
                ax = np.asarray(body.axis, float)
                ax = ax / np.linalg.norm(ax)
                for k in range(9):
                    ms.Rp[b][k] = body.placement_R[k]
                for k in range(3):
                    ms.pp[b][k] = body.placement_p[k]
                    ms.axis[b][k] = ax[k]
                for k in range(10):
                    ms.inertia[b][k] = body.inertia[k]
            for k in range(9):
                ms.base_R[k] = mod.base_R[k]
            for k in range(3):
                ms.base_p[k] = mod.base_p[k]
        for c, con in enumerate(self.constraints):
            if isinstance(con, FixtureConstraint):
                s.ctype[c], s.ca[c], s.cb[c] = 0, self.index(con.a), self.index(con.b)
                if not (self.modules[s.ca[c]].floating and self.modules[s.cb[c]].floating):
                    raise ValueError("a FixtureConstraint joins two floating bases")
            elif isinstance(con, WorldFixture):
                s.ctype[c], s.ca[c], s.cb[c] = 1, self.index(con.a), -1
                if not self.modules[s.ca[c]].floating:
                    raise ValueError("a WorldFixture holds a floating base")
                for k in range(3):
                    s.ct_p[c][k] = con.position[k]
                q = np.asarray(con.quaternion, float)
                q = q / np.linalg.norm(q)
                for k in range(4):
                    s.ct_q[c][k] = q[k]
            else:
                raise TypeError(f"unknown constraint {con!r}")
        s.gravity[0], s.gravity[1], s.gravity[2] = 0.0, 0.0, -self.gravity
        s.alpha, s.beta, s.project = float(baumgarte_alpha), float(baumgarte_beta), int(bool(projection))
        self._lib = _native.lib()
        if not self._lib.am_layout(ctypes.byref(s)):
            raise ValueError("assembly too large for the compiled kernels")
        self._s = s
        self._sp = ctypes.byref(s)
        self.nq = s.nq
        self.nxi = s.nxi
        self.nlam = s.nlam
        self.nx = 2 * self.nq + self.nxi
        self.qoff = tuple(s.qoff[i] for i in range(s.nmod))
        self.nv = tuple(s.nv[i] for i in range(s.nmod))
        self.xioff = tuple(s.xioff[i] for i in range(s.nmod))
        # work arrays
        self._M = np.zeros((self.nq, self.nq))
        self._H = np.zeros(self.nq)
        self._J = np.zeros((max(self.nlam, 1), self.nq))
        self._Jd = np.zeros(max(self.nlam, 1))
        self._r = np.zeros(max(self.nlam, 1))
        self._lam = np.zeros(max(self.nlam, 1))

    # ------------------------------------------------------------------ layout helpers
    def index(self, name: str) -> int:
        try:
            return self._names.index(name)
        except ValueError:
            raise KeyError(f"no module {name!r} in the assembly (modules: {self._names})") from None

    def q_slice(self, m: int) -> slice:
        return slice(self.qoff[m], self.qoff[m] + self.nv[m])

    def xi_slice(self, m: int) -> slice:
        o = 2 * self.nq + self.xioff[m]
        return slice(o, o + 4)

    def initial_state(self) -> np.ndarray:
        """Zero coordinates and velocities, identity quaternions."""
        x = np.zeros(self.nx)
        for m, mod in enumerate(self.modules):
            if mod.floating:
                x[2 * self.nq + self.xioff[m]] = 1.0
        return x

    def _x(self, x) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=float)
        if x.shape != (self.nx,):
            raise ValueError(f"state x must have shape ({self.nx},), got {x.shape}")
        return x

    def set_body_inertia(self, module: str, body: str, params) -> None:
        """Overwrite the 10 inertia parameters (m, m c, inertia about the body origin) of one body in
        place, for a model whose estimated elements change from call to call (the controller's
        delay predictor, controller_service/predictor.py); the layout does not depend on them."""
        m = self.index(module)
        b = self.modules[m].body_index(body)
        el = np.asarray(params, dtype=float)
        if el.shape != (10,) or not np.all(np.isfinite(el)):
            raise ValueError(f"inertia of body {body!r}: expected 10 finite parameters, got {el!r}")
        row = self._s.mod[m].inertia[b]
        for k in range(10):
            row[k] = el[k]

    # ------------------------------------------------------------------ model terms
    def terms(self, x):
        """(M, H, J_lambda, Jdot_lambda q_dot, r_lambda) at x (fresh arrays)."""
        x = self._x(x)
        M = np.zeros((self.nq, self.nq)); H = np.zeros(self.nq)
        J = np.zeros((self.nlam, self.nq)); Jd = np.zeros(self.nlam); r = np.zeros(self.nlam)
        P = _native.ptr
        self._lib.am_terms(self._sp, P(x), P(M), P(H), P(J) if self.nlam else None, P(Jd) if self.nlam else None, P(r) if self.nlam else None)
        return M, H, J, Jd, r

    def element_set(self, elements):
        """A reusable evaluator of the model terms and the M_k, H_k of ``elements`` (a sequence of
        (module name, InertialElement)) in one compiled call; see :class:`ElementTerms`."""
        return ElementTerms(self, elements)

    def mass_matrix(self, x) -> np.ndarray:
        return self.terms(x)[0]

    def bias(self, x) -> np.ndarray:
        """H(q, q_dot, xi) of Eq 1a (paper sign: on the right-hand side)."""
        return self.terms(x)[1]

    def element_terms(self, module: str, element: InertialElement, x):
        """(M_k, H_k) of a unit inertial element: M = M0 + sum theta_k M_k, H = H0 + sum theta_k H_k."""
        x = self._x(x)
        m = self.index(module)
        b = self.modules[m].body_index(element.body)
        el = np.ascontiguousarray(element.params, dtype=float)
        Mk = np.zeros((self.nq, self.nq)); Hk = np.zeros(self.nq)
        P = _native.ptr
        self._lib.am_element_terms(self._sp, m, b, P(el), P(x), P(Mk), P(Hk))
        return Mk, Hk

    def energy(self, x) -> float:
        """Kinetic plus gravitational energy (J)."""
        x = self._x(x)
        return float(self._lib.am_energy(self._sp, _native.ptr(x)))

    def body_poses(self, x) -> list:
        """World pose (R 3x3, p 3) of every body, modules in order."""
        x = self._x(x)
        nb = sum(len(m.bodies) for m in self.modules)
        out = np.zeros(12 * nb)
        self._lib.am_body_poses(self._sp, _native.ptr(x), _native.ptr(out))
        return [(out[12 * k:12 * k + 9].reshape(3, 3), out[12 * k + 9:12 * k + 12]) for k in range(nb)]

    def loads(self) -> Loads:
        return Loads(self)

    def accel(self, x, loads: Loads):
        """(q_ddot, lambda) of the constrained dynamics (Eq 5-6)."""
        x = self._x(x)
        qdd = np.zeros(self.nq); lam = np.zeros(max(self.nlam, 1))
        ok = self._lib.am_accel(self._sp, ctypes.byref(loads._s), _native.ptr(x), _native.ptr(qdd), _native.ptr(lam))
        if not ok:
            raise FloatingPointError("singular mass matrix or constraint decoupling matrix")
        return qdd, lam[: self.nlam]

    def deriv(self, x, loads: Loads) -> np.ndarray:
        x = self._x(x)
        xd = np.zeros(self.nx); lam = np.zeros(max(self.nlam, 1))
        if not self._lib.am_deriv(self._sp, ctypes.byref(loads._s), _native.ptr(x), _native.ptr(xd), _native.ptr(lam)):
            raise FloatingPointError("singular mass matrix or constraint decoupling matrix")
        return xd

    def step(self, x: np.ndarray, loads: Loads, h: float, nsub: int = 1) -> Optional[np.ndarray]:
        """Advance ``x`` in place by ``nsub`` RK4 steps of ``h``; return lambda at the end, or None if
        the step failed (singular or non-finite; ``x`` then holds the last good state).

        Where the assembly is one tree of fixtures and ``x`` is on the constraint manifold, the
        step runs on the tree's minimal coordinates (the fast path, ``reduced.c``); elsewhere it is
        :meth:`step_reference`. Both integrate the same equations (docs/dynamics.md)."""
        return self._step(self._lib.am_tree_step, x, loads, h, nsub)

    def step_reference(self, x: np.ndarray, loads: Loads, h: float, nsub: int = 1) -> Optional[np.ndarray]:
        """:meth:`step` by the Lagrange-multiplier form (Eq 5-6) with Baumgarte terms and projection."""
        return self._step(self._lib.am_step, x, loads, h, nsub)

    def _step(self, fn, x, loads, h, nsub):
        if x.dtype != np.float64 or not x.flags.c_contiguous or x.shape != (self.nx,):
            raise ValueError(f"x must be a C-contiguous float64 array of shape ({self.nx},)")
        ok = fn(self._sp, ctypes.byref(loads._s), _native.ptr(x), float(h), int(nsub), _native.ptr(self._lam))
        return self._lam[: self.nlam].copy() if ok else None

    def tree_applies(self, x) -> bool:
        """True if :meth:`step` takes the fast path at ``x`` (one tree of fixtures, x on the manifold)."""
        return bool(self._lib.am_tree_applies(self._sp, _native.ptr(self._x(x))))

    def accel_tree(self, x, loads: Loads):
        """(q_ddot, lambda) by the fast path (articulated-body algorithm on the minimal coordinates,
        multipliers from the accelerations); the same values as :meth:`accel` on the manifold."""
        x = self._x(x)
        qdd = np.zeros(self.nq); lam = np.zeros(max(self.nlam, 1))
        if not self._lib.am_tree_accel(self._sp, ctypes.byref(loads._s), _native.ptr(x), _native.ptr(qdd), _native.ptr(lam)):
            raise ValueError("the fast path does not apply: not one tree of fixtures, or x off the manifold")
        return qdd, lam[: self.nlam]

    # ------------------------------------------------------------------ paper terms (numpy)
    def Jxi(self, x) -> np.ndarray:
        """J_xi (nxi x nq) of Eq 1b / 67: xi_dot = J_xi q_dot (Omega_xi = 0 here)."""
        x = self._x(x)
        J = np.zeros((self.nxi, self.nq))
        for m, mod in enumerate(self.modules):
            if not mod.floating:
                continue
            w, a, b, c = x[self.xi_slice(m)]
            # 0.5 xi (x) [0, omega] = 0.5 [[-a,-b,-c],[w,-c,b],[c,w,-a],[-b,a,w]] omega
            G = 0.5 * np.array([[-a, -b, -c], [w, -c, b], [c, w, -a], [-b, a, w]])
            J[self.xioff[m]:self.xioff[m] + 4, self.qoff[m] + 3:self.qoff[m] + 6] = G
        return J

    def residual_norm(self, x) -> float:
        """Max-norm of the constraint residual r_lambda."""
        if self.nlam == 0:
            return 0.0
        return float(np.max(np.abs(self.terms(x)[4])))


class ElementTerms:
    """Preallocated evaluation of (M, H, J, Jdot q_dot, r, M_k, H_k) at a state: the hot path of the
    controller (one ctypes call; the returned arrays are overwritten by the next call)."""

    def __init__(self, asm: Assembly, elements):
        self.asm = asm
        n = len(elements)
        nq, nl = asm.nq, max(asm.nlam, 1)
        self.mods = np.array([asm.index(m) for m, _ in elements], dtype=np.intc)
        self.bodies = np.array([asm.modules[asm.index(m)].body_index(e.body) for m, e in elements], dtype=np.intc)
        self.el = np.ascontiguousarray(np.array([e.params for _, e in elements], float).reshape(-1))
        self.M = np.zeros((nq, nq)); self.H = np.zeros(nq)
        self.J = np.zeros((nl, nq)); self.Jd = np.zeros(nl); self.r = np.zeros(nl)
        self.Mk = np.zeros((n, nq, nq)); self.Hk_rows = np.zeros((n, nq))
        self._x = np.zeros(asm.nx)
        self._n = n
        a = lambda arr: arr.ctypes.data
        self._ptrs = (a(self.mods), a(self.bodies), a(self.el), a(self.M), a(self.H), a(self.J), a(self.Jd), a(self.r), a(self.Mk), a(self.Hk_rows))
        self._xp = a(self._x)

    def __call__(self, x):
        """(M, H, J, Jd, r, Mk (n x nq x nq), Hk (nq x n)) at x."""
        self._x[:] = x
        A = self.asm
        A._lib.am_terms_elements(A._sp, self._xp, self._n, *self._ptrs)
        nl = A.nlam
        return self.M, self.H, self.J[:nl], self.Jd[:nl], self.r[:nl], self.Mk, self.Hk_rows.T


def constrained_terms(M, J):
    """Lambda_lambda = J M^-1 J^T and Phi_lambda = I - J^T Lambda^-1 J M^-1 (Eq 5, 6), and M^-1."""
    Minv = np.linalg.inv(M)
    Lam = J @ Minv @ J.T
    Phi = np.eye(M.shape[0]) - J.T @ np.linalg.solve(Lam, J @ Minv)
    return Minv, Lam, Phi
