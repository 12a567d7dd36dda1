"""FMI 2.0 co-simulation slave of the aerial-manipulator plant (pythonfmu ``Fmi2Slave``).

A thin adapter (conventions 6): it maps the FMI variables of the contract
(``interfaces.contract``: INPUTS, OUTPUTS, PARAMETERS, registered in that order, so value
references are 0..15 inputs, 16..68 outputs, 69.. parameters) onto ``dynamics``:

* ``exit_initialization_mode``: ``PlantParams`` from the parameters (validated), the true assembly
  (``dynamics.aerial_manipulator.true_assembly``), ``x`` from the ``x0_*`` parameters.
* ``do_step(t, dt)``: loads from the inputs (zero-order hold, ``set_plant_loads`` semantics), then
  ``nsub = dt / step_size`` RK4 steps of ``step_size`` (``Assembly.step``: on the constraint
  manifold the fast path on the tree's minimal coordinates, else the reference with projection
  after the last), then the outputs: x, r_lambda, its max-norm, lambda, energy, rotor clips.

Error behaviour (docs/fmu.md): a bad parameter or an exception logs a message (with traceback)
through ``self.log`` and fails the call (fmi2Fatal, pythonfmu's only way). Recoverable trouble in
``do_step`` (non-finite input, ``dt`` not a multiple of ``step_size``, singular or diverging step)
logs and returns False (fmi2Discard); the state stays at the last good communication point.

Speed: pythonfmu calls ``get_real``/``set_real`` with lists of value references; this class keeps
every value in one list indexed by value reference and caches a slice or ``itemgetter`` per
reference list, and binds the kernels' ctypes handles once (``dynamics.comm_step.BoundKernel``);
a doStep is one compiled call (``dynamics/comm_step.c`` am_fmu_step: input check, inputs to loads,
the step, the outputs). The module is copied into the FMU as
``mrs_aerial_manipulator_slave.py`` (a unique module name, see toolchain notes), beside the bundle of
the packages it imports (``fmu_plant/bundle.py``): inside an FMU it imports its own copies.
"""
from __future__ import annotations

import importlib
import math
import traceback
from operator import itemgetter
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Fmi2Slave, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability

BUNDLE_MARKER = "mrs_plant_bundle.txt"  # fmu_plant/bundle.py: names the package the FMU carries


def _bundle_prefix() -> str:
    """``"<bundle>."`` inside a built FMU (the marker file beside this script names the package that
    holds its own dynamics and interfaces), ``""`` in the source tree."""
    marker = Path(__file__).with_name(BUNDLE_MARKER)
    return marker.read_text().strip() + "." if marker.is_file() else ""


_PKG = _bundle_prefix()
BoundKernel = importlib.import_module(_PKG + "dynamics.comm_step").BoundKernel
InputMapStruct = importlib.import_module(_PKG + "dynamics._native").InputMapStruct
true_assembly = importlib.import_module(_PKG + "dynamics.aerial_manipulator").true_assembly
PlantParams = importlib.import_module(_PKG + "dynamics.modules").PlantParams
contract = importlib.import_module(_PKG + "interfaces.contract")

TOOL = "mrs-cosim"  # name of the per-variable <Annotations><Tool> carrying frame and state index
STEP_TOLERANCE = 1e-9  # relative: dt must be nsub * step_size within this
_MAX_CACHED_REFLISTS = 256
# the groups of the input vector z = [u (7), w (9)] (contract.INPUTS), in the order of comm_step.c's
# InputMap, and the velocity rows of the damping, by name
_INPUT_GROUPS = ("u_f", "u_tau", "w_1f", "w_1tau", "w_2tau")
_V_RHO1, _V_OMEGA1 = contract.velocity_slice("rho1_dot"), contract.velocity_slice("omega1")

_CAUSALITY = {"input": Fmi2Causality.input, "output": Fmi2Causality.output, "parameter": Fmi2Causality.parameter}
_VARIABILITY = {v.name: v for v in Fmi2Variability}

# SI base-unit exponents of the contract's unit strings (FMI 2.0 UnitDefinitions).
UNIT_BASE = {
    "m": {"m": 1}, "rad": {"rad": 1}, "m/s": {"m": 1, "s": -1}, "rad/s": {"rad": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2}, "1": {}, "1/s": {"s": -1}, "s": {"s": 1}, "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2}, "N": {"kg": 1, "m": 1, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2}, "N.s/m": {"kg": 1, "s": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}


def variable_description(v: contract.Variable) -> str:
    """The FMI description of a contract variable: text, then unit, frame and state index."""
    extra = f"unit {v.unit}, frame {v.frame}"
    if v.index is not None:
        extra += f", x[{v.index}]"
    return f"{v.description} ({extra})"


class AerialManipulator(Fmi2Slave):
    author = "mrs-cosim"
    description = ("Constrained aerial manipulator (UAV + 3-DOF arm, fixture constraint Eq 69): "
                   "true plant of the RD2 co-simulation; variables = interfaces/contract.py")
    # 5 ms communication steps (a multiple of the default step_size); stopTime only a default
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.005)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # Everything here also runs at build time: no files, no compiling, no assembly.
        self._v: list = []
        self._is_real: list[bool] = []
        self._settable: list[bool] = []
        self._names: list[str] = []
        for group in (contract.INPUTS, contract.OUTPUTS, contract.PARAMETERS):
            for var in group:
                self._register(var)
        n_in, n_out = len(contract.INPUTS), len(contract.OUTPUTS)
        self._n_in = n_in
        self._out0 = n_in                                   # first output value reference
        self._n_out_real = sum(v.type == "Real" for v in contract.OUTPUTS)
        assert all(v.type == "Real" for v in contract.OUTPUTS[:self._n_out_real])
        self._vr_rotor_saturated = self._vr("rotor_saturated")
        self._par0 = n_in + n_out
        self._in_names = [v.name for v in contract.INPUTS]
        self._get_r: dict = {}   # tuple(value references) -> (getter, reads lambda), per type
        self._lam_vr0 = self._vr("lambda_f_x")
        self._lam_stale = False
        self._get_i: dict = {}
        self._set_r: dict = {}   # tuple(value references) -> (slice, refs, touches a parameter)
        self._set_i: dict = {}
        self._nsub_cache: dict = {}
        self._initialised = False
        self._start_time = 0.0

    # ------------------------------------------------------------------ registration
    def _register(self, var: contract.Variable) -> None:
        vr = len(self.vars)  # what register_variable will assign
        is_real = var.type == "Real"
        cls = Real if is_real else Integer
        kw = dict(causality=_CAUSALITY[var.causality], variability=_VARIABILITY[var.variability],
                  description=variable_description(var),
                  getter=lambda i=vr: self._v[i],
                  setter=None if var.causality == "output" else (lambda x, i=vr: self._set_one(i, x)))
        if var.causality != "output":
            kw["start"] = float(var.start) if is_real else int(var.start)
        self.register_variable(cls(var.name, **kw), nested=False)
        assert self.vars[vr].name == var.name
        self._v.append(float(var.start) if is_real else int(var.start))
        self._is_real.append(is_real)
        self._settable.append(var.causality != "output")
        self._names.append(var.name)

    def _vr(self, name: str) -> int:
        return self._names.index(name)

    def _set_one(self, vr: int, value) -> None:
        (self.set_real if self._is_real[vr] else self.set_integer)([vr], [value])

    # ------------------------------------------------------------------ model description
    def to_xml(self, model_options: dict = dict()) -> Element:  # noqa: B006 - pythonfmu's signature
        """pythonfmu's XML plus units (UnitDefinitions), frame/index annotations and
        ModelStructure/InitialUnknowns (which pythonfmu 0.7 never writes; fmpy validate needs it)."""
        root = super().to_xml(model_options)
        by_name = contract.BY_NAME
        units = sorted({by_name[sv.get("name")].unit for sv in root.iter("ScalarVariable")
                        if sv.get("name") in by_name and by_name[sv.get("name")].type == "Real"})
        udefs = Element("UnitDefinitions")
        for u in units:
            ue = SubElement(udefs, "Unit", name=u)
            SubElement(ue, "BaseUnit", {k: str(e) for k, e in UNIT_BASE.get(u, {}).items()})
        children = list(root)
        at = next(i for i, c in enumerate(children) if c.tag == "CoSimulation") + 1
        root.insert(at, udefs)
        for sv in root.iter("ScalarVariable"):
            var = by_name.get(sv.get("name"))
            if var is None:
                continue
            if var.type == "Real":
                sv.find("Real").set("unit", var.unit)
            ann = SubElement(SubElement(sv, "Annotations"), "Tool", name=TOOL)
            attrs = {"frame": var.frame, "group": var.group}
            if var.index is not None:
                attrs["index"] = str(var.index)
            SubElement(ann, "Variable", attrs)
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        if outputs is not None and structure.find("InitialUnknowns") is None:
            init = SubElement(structure, "InitialUnknowns")
            for u in outputs:
                SubElement(init, "Unknown", index=u.get("index"))
        return root

    # ------------------------------------------------------------------ logging helpers
    def _error(self, msg: str, status: Fmi2Status = Fmi2Status.error) -> None:
        self.log(msg, status)

    def _fail(self, where: str) -> None:
        self.log(f"{where} failed:\n{traceback.format_exc()}", Fmi2Status.fatal)

    # ------------------------------------------------------------------ get / set
    def _checked(self, key: tuple, want_real: bool, setting: bool) -> None:
        n = len(self._v)
        kind = "Real" if want_real else "Integer"
        for vr in key:
            if not (isinstance(vr, int) and 0 <= vr < n):
                raise KeyError(f"no variable with valueReference={vr!r}")
            if self._is_real[vr] != want_real:
                raise TypeError(f"variable {self._names[vr]} (valueReference={vr}) is not of type {kind}")
            if setting and not self._settable[vr]:
                raise TypeError(f"variable {self._names[vr]} (valueReference={vr}) is an output and cannot be set")

    def _getter(self, vrs, want_real: bool):
        """(function list -> list of the values of ``vrs``, whether they include a lambda output),
        checked once, then cached."""
        key = tuple(vrs)
        self._checked(key, want_real, False)
        cache = self._get_r if want_real else self._get_i
        if len(cache) >= _MAX_CACHED_REFLISTS:
            cache.clear()
        lo, n = (key[0], len(key)) if key else (0, 0)
        if key == tuple(range(lo, lo + n)):
            hi = lo + n
            fn = lambda v: v[lo:hi]  # noqa: E731 - a slice copy is the cheapest list
        elif n == 1:
            fn = lambda v: [v[lo]]  # noqa: E731
        else:
            g = itemgetter(*key)
            fn = lambda v: list(g(v))  # noqa: E731
        entry = cache[key] = (fn, want_real and any(self._lam_vr0 <= vr < self._lam_vr0 + 6 for vr in key))
        return entry

    def _setter(self, vrs, want_real: bool):
        """(slice or None, value references, touches a parameter) for ``vrs`` (checked, cached)."""
        key = tuple(vrs)
        self._checked(key, want_real, True)
        cache = self._set_r if want_real else self._set_i
        if len(cache) >= _MAX_CACHED_REFLISTS:
            cache.clear()
        lo, n = (key[0], len(key)) if key else (0, 0)
        sl = slice(lo, lo + n) if key == tuple(range(lo, lo + n)) else None
        spec = (sl, key, any(vr >= self._par0 for vr in key))
        cache[key] = spec
        return spec

    def get_real(self, vrs):
        try:
            fn, reads_lam = self._get_r.get(tuple(vrs)) or self._getter(vrs, True)
            if reads_lam and self._lam_stale:
                self._fresh_lambda()
            return fn(self._v)
        except Exception:
            self._fail("get_real")
            raise

    def get_integer(self, vrs):
        try:
            fn, _ = self._get_i.get(tuple(vrs)) or self._getter(vrs, False)
            return fn(self._v)
        except Exception:
            self._fail("get_integer")
            raise

    def _store(self, vrs, values, want_real: bool) -> None:
        spec = (self._set_r if want_real else self._set_i).get(tuple(vrs)) or self._setter(vrs, want_real)
        sl, key, touches_parameter = spec
        if len(values) != len(key):
            raise ValueError(f"{len(key)} value references but {len(values)} values")
        if touches_parameter and self._initialised:
            bad = next(self._names[vr] for vr in key if vr >= self._par0)
            raise ValueError(f"parameter {bad} is fixed: set it before exitInitializationMode")
        values = list(map(float, values)) if want_real else list(map(int, values))
        if sl is not None:
            self._v[sl] = values
        else:
            v = self._v
            for vr, x in zip(key, values):
                v[vr] = x

    def set_real(self, vrs, values):
        try:
            self._store(vrs, values, True)
        except Exception:
            self._fail("set_real")
            raise

    def set_integer(self, vrs, values):
        try:
            self._store(vrs, values, False)
        except Exception:
            self._fail("set_integer")
            raise

    # ------------------------------------------------------------------ lifecycle
    def setup_experiment(self, start_time=0.0, stop_time=None, tolerance=None):
        self._start_time = float(start_time)

    def exit_initialization_mode(self):
        try:
            self._initialise()
        except _InitError as exc:
            self._error(f"initialisation failed: {exc}", Fmi2Status.error)
            raise
        except Exception:
            self._fail("exit_initialization_mode")
            raise

    def _param(self, name: str):
        return self._v[self._vr(name)]

    def _read_parameters(self) -> tuple:
        """The parameters, checked (an _InitError names the first bad one): (PlantParams, step_size,
        baumgarte_alpha, baumgarte_beta, divergence_limit, projection, x0 with unit quaternions)."""
        if tuple(self._in_names) != contract.ACTUATOR_NAMES + contract.DISTURBANCE_NAMES or len(self._in_names) != 16:
            raise _InitError("the contract's inputs are not [u_f (4), u_tau (3), w (9)]: _apply_inputs needs updating")
        names = contract.PHYSICAL_PARAMETER_NAMES
        try:
            p = PlantParams(**{n: float(self._param(n)) for n in names})
            p.validate()
        except ValueError as exc:
            raise _InitError(str(exc)) from None
        h = float(self._param("step_size"))
        if not (math.isfinite(h) and h > 0):
            raise _InitError(f"parameter step_size = {h} must be finite and > 0")
        alpha, beta = float(self._param("baumgarte_alpha")), float(self._param("baumgarte_beta"))
        for n, val in (("baumgarte_alpha", alpha), ("baumgarte_beta", beta)):
            if not (math.isfinite(val) and val >= 0):
                raise _InitError(f"parameter {n} = {val} must be finite and >= 0")
        lim = float(self._param("divergence_limit"))
        if not (lim > 0):  # also rejects NaN; +inf switches the check off
            raise _InitError(f"parameter divergence_limit = {lim} must be > 0")
        proj = self._param("projection")
        if proj not in (0, 1):
            raise _InitError(f"parameter projection = {proj} must be 0 or 1")
        x0 = np.array([self._param(f"x0_{n}") for n in contract.STATE_NAMES], dtype=float)
        for n, val in zip(contract.STATE_NAMES, x0):
            if not math.isfinite(val):
                raise _InitError(f"parameter x0_{n} = {val} is not finite")
        for q in ("xi1", "xi2"):
            s = contract.state_slice(q)
            nrm = float(np.linalg.norm(x0[s]))
            if abs(nrm - 1.0) > 1e-6:
                raise _InitError(f"parameters x0_{q}_w/x/y/z have norm {nrm}: a unit quaternion is needed (within 1e-6)")
            x0[s] /= nrm
        return p, h, alpha, beta, lim, proj, x0

    def _initialise(self) -> None:
        p, h, alpha, beta, lim, proj, x0 = self._read_parameters()

        self._p = p
        self._h = h
        self._limit = lim
        self._tmin, self._tmax = p.thrust_min, p.thrust_max
        asm = true_assembly(p, alpha=alpha, beta=beta, projection=bool(proj))
        if asm.nx != contract.N_X:
            raise _InitError(f"the assembly has {asm.nx} states, the contract {contract.N_X}")
        self._asm = asm
        loads = asm.loads()
        # set_plant_loads(..., dissipation=True), split: the damping is constant, so set it once
        o = asm.qoff[1] + 6
        loads.damping[_V_RHO1] = p.damping_force
        loads.damping[_V_OMEGA1] = p.damping_torque
        loads.damping[o:o + 3] = p.joint_friction
        self._loads = loads
        # where the inputs sit and what they drive, for the compiled input mapping (comm_step.c)
        imap = InputMapStruct(*(contract.input_slice(g).start for g in _INPUT_GROUPS),
                              o, thrust_min=p.thrust_min, thrust_max=p.thrust_max)
        imap.B[:] = asm.modules[0].rotor_wrench_map().ravel().tolist()   # 6 x 4, the map set_plant_loads uses

        # One output buffer in contract order; x and lambda are views the kernel writes into.
        self._out = np.zeros(self._n_out_real)
        ix = [contract.STATE_INDEX[v.name] for v in contract.STATE]
        assert ix == list(range(contract.N_X))
        n_x = contract.N_X
        names_out = [v.name for v in contract.OUTPUTS]
        r0 = names_out.index("r_lambda_rho_x")
        l0 = names_out.index("lambda_f_x")
        self._i_r = r0
        self._i_norm = names_out.index("constraint_residual_norm")
        self._i_energy = names_out.index("energy_J")
        self._x = self._out[0:n_x]
        self._r = self._out[r0:r0 + 6]
        self._lam = self._out[l0:l0 + 6]
        self._i_lam = l0
        self._lam_stale = False
        self._x[:] = x0
        i_n, i_e = self._i_norm, self._i_energy
        self._k = BoundKernel(asm, loads, self._x, self._lam, self._r, self._out[i_n:i_n + 1], self._out[i_e:i_e + 1])
        self._k.bind_inputs(imap, self._n_in)
        self._nsat = 0
        inputs = self._v[0:self._n_in]
        if all(map(math.isfinite, inputs)):
            self._apply_inputs(inputs)
            self._k.lam_now()
        self._update_outputs()
        r_norm = self._v[self._out0 + self._i_norm]
        if r_norm > 1e-9:
            self.log(f"x0 violates the fixture constraint (max |r_lambda| = {r_norm:.3g}); "
                     "the first step projects it onto the constraint manifold", Fmi2Status.warning)
        self._initialised = True
        self._nsub_cache.clear()

    def _apply_inputs(self, z: list) -> int:
        """The loads of ``set_plant_loads(loads, asm, p, u, w)`` for ``z = [u (7), w (9)]`` (finite),
        compiled (``comm_step.c`` am_set_inputs: the same operations, B u_f summed in column order;
        tests/test_fmu_physics.py compares). Returns the number of clipped rotor commands."""
        self._k.z[:] = z
        return self._k.set_inputs()

    def _update_outputs(self) -> None:
        """Outputs from x and lambda (the kernel wrote them into the buffer) into the value list."""
        k = self._k
        k.residual()
        vals = self._out.tolist()
        r = vals[self._i_r:self._i_r + 6]
        vals[self._i_norm] = max(max(r), -min(r))
        vals[self._i_energy] = k.energy()
        o = self._out0
        self._v[o:o + self._n_out_real] = vals
        self._v[self._vr_rotor_saturated] = self._nsat

    def do_step(self, current_time, step_size):
        try:
            return self._do_step(current_time, step_size)
        except Exception:
            self._fail("do_step")
            raise

    def _do_step(self, t: float, dt: float) -> bool:
        nsub = self._nsub_cache.get(dt)
        if nsub is None:
            nsub = self._substeps(t, dt)
            if nsub is None:
                return False
        k = self._k
        k.z[:] = self._v[0:self._n_in]
        done = k.fmu_step(self._h, nsub, self._limit)  # inputs to loads, step, outputs; self._v still holds t's on failure
        if done != 1:
            return self._step_failed(t, done)
        self._nsat = nsat = k.fmu.nsat
        o = self._out0
        self._v[o:o + self._n_out_real] = self._out.tolist()
        self._v[self._vr_rotor_saturated] = nsat
        self._lam_stale = True      # lambda of this step: computed when read (get_real)
        return True

    def _fresh_lambda(self) -> None:
        """lambda of the last good step into the value list (``BoundKernel.fmu_lambda``; the same
        numbers as computing it in the step), once per step and only if it is read."""
        if not self._k.fmu_lambda():
            raise RuntimeError("the multipliers lambda could not be computed (singular constraint matrix)")
        i = self._out0 + self._i_lam
        self._v[i:i + 6] = self._lam.tolist()
        self._lam_stale = False

    def _step_failed(self, t: float, code: int) -> bool:
        if code == -2:
            i = self._k.fmu.bad
            self._error(f"do_step at t={t}: input {self._in_names[i]} = {self._v[i]} is not finite; step discarded",
                        Fmi2Status.discard)
        elif code == 0:
            self._error(f"do_step at t={t}: integration failed (singular mass or constraint matrix, or a "
                        f"non-finite state); step discarded, state kept at t={t}", Fmi2Status.discard)
        else:
            m = float(self._k.x_max[0])
            self._error(f"do_step at t={t}: state diverged (max |x| = {m:.6g} > divergence_limit = {self._limit:g}); "
                        f"step discarded, state kept at t={t}", Fmi2Status.discard)
        return False

    def _substeps(self, t: float, dt: float):
        if not self._initialised:
            self._error("do_step called before exitInitializationMode")
            return None
        h = self._h
        n = round(dt / h) if math.isfinite(dt) and dt > 0 else 0
        if n < 1 or abs(n * h - dt) > STEP_TOLERANCE * dt:
            self._error(f"do_step at t={t}: the communication step {dt!r} s is not a multiple of the parameter "
                        f"step_size = {h!r} s (within {STEP_TOLERANCE:g} relative); step discarded", Fmi2Status.discard)
            return None
        if len(self._nsub_cache) < 64:
            self._nsub_cache[dt] = n
        return n

    def terminate(self):
        pass


class _InitError(ValueError):
    """A parameter that cannot start the plant; the message names it."""
