"""The one host of the plant FMU (fmpy): the variable mapping onto the contract and a thin host.

:func:`bind_fmu` maps the FMU's variables onto the contract by name or through the scenario's
``plant.variables`` (every problem at once); :class:`PlantFmu` steps the FMU by value references
from that binding (one fmi2SetReal, one fmi2DoStep, one fmi2GetReal per period). The orchestrator
builds it from a binding; tests, benchmarks and scripts open an FMU by contract names with
:meth:`PlantFmu.open`::

    with PlantFmu.open("build/AerialManipulator.fmu", parameters={"theta_M": 2.0}) as plant:
        for k in range(n):
            ok = plant.step(k * dt, dt, z)     # z: the 16 inputs in contract.INPUTS order
            if not ok: ...                      # fmi2Discard: plant.messages says why
            y = plant.outputs()                 # the Real outputs read, named by plant.output_names

One explicit lifecycle (conventions 7): instantiate (FMI logging on), setupExperiment,
enterInitializationMode, parameters, exitInitializationMode, then setReal/doStep/getReal, then
terminate and freeInstance in ``close()`` (also on errors). pythonfmu's exit hook can abort the
hosting process at exit (toolchain notes): a worker process that hosts the FMU should write its
results first and end with ``os._exit``.
"""
from __future__ import annotations

import ctypes
import difflib
import math
import shutil
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Optional, Sequence

import numpy as np

from interfaces import contract

from .errors import FmuMappingError, PlantStepError
from .tempdirs import make_tempdir, sweep_stale

#: Optional FMU outputs read when present (our FMU has them).
OPTIONAL_OUTPUTS = ("constraint_residual_norm", "energy_J", "rotor_saturated")
#: Signals held while the plant FMU steps (PlantFmu.step; POSIX only).
FMI2_FATAL = 4   # fmi2Status fmi2Fatal
_HELD_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM}) if hasattr(signal, "pthread_sigmask") else None


@dataclass(frozen=True)
class FmuBinding:
    """FMU variables for the contract: ``inputs`` (16, contract.INPUTS order), ``states`` (38,
    STATE_NAMES order), ``extras`` (optional outputs found: contract name -> variable) and
    ``parameters`` (contract name -> variable, for the parameters the scenario sets)."""

    inputs: tuple
    states: tuple
    extras: dict
    parameters: dict


def bind_fmu(model_description: Any, fmu: str, variables: Optional[dict] = None,
             parameters: tuple = ()) -> FmuBinding:
    """Map the FMU's variables onto the contract by name, or through ``variables`` (contract name ->
    FMU name). Collects every problem (missing, wrong causality, wrong type, unit differing from the
    contract) and raises :class:`FmuMappingError` once. ``parameters``: contract parameter names
    the run must set (plant parameters and ``x0_*`` initial-state entries)."""
    md = model_description
    problems: list[str] = []
    missing: list[str] = []
    mapping = dict(variables or {})
    by_name = {v.name: v for v in md.modelVariables}
    if str(md.fmiVersion) != "2.0":
        problems.append(f"FMI version {md.fmiVersion}: only FMI 2.0 co-simulation FMUs are supported")
    if getattr(md, "coSimulation", None) is None:
        problems.append("the FMU has no co-simulation interface")

    def lookup(cname: str, causality: tuple, vtype: str, required: bool = True):
        cv = contract.BY_NAME[cname]
        fname = mapping.get(cname, cname)
        v = by_name.get(fname)
        if v is None:
            if cname in mapping:
                close = difflib.get_close_matches(fname, list(by_name), n=1, cutoff=0.6)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                problems.append(f"plant.variables maps {cname} to {fname!r}, which the FMU does not have{hint}")
            elif required:
                missing.append(cname)
            return None
        bad = []
        if v.causality not in causality:
            bad.append(f"is {v.causality}, expected {' or '.join(causality)}")
        if v.type != vtype:
            bad.append(f"is {v.type}, expected {vtype}")
        unit = getattr(v, "unit", None)
        if unit is None and getattr(v, "declaredType", None) is not None:
            unit = getattr(v.declaredType, "unit", None)
        if unit not in (None, "") and vtype == "Real" and unit != cv.unit:
            bad.append(f"has unit {unit!r}, the contract's is {cv.unit!r}")
        if bad:
            where = f"{fname!r}" + (f" (modelDescription.xml line {v.sourceline})" if getattr(v, "sourceline", None) else "")
            what = f"{cname} -> {where}" if fname != cname else where
            problems.append(f"{what} {'; '.join(bad)}")
            return None
        return v

    inputs = tuple(lookup(v.name, ("input",), "Real") for v in contract.INPUTS)
    states = tuple(lookup(v.name, ("output",), "Real") for v in contract.STATE)
    extras = {}
    for name in OPTIONAL_OUTPUTS:
        cv = contract.BY_NAME[name]
        v = lookup(name, ("output",), cv.type, required=False)
        if v is not None:
            extras[name] = v
    params = {}
    for name in parameters:
        cv = contract.BY_NAME[name]
        v = lookup(name, ("parameter",), cv.type)
        if v is not None:
            params[name] = v
    if missing:
        problems.insert(0, f"{len(missing)} contract variable(s) not found in the FMU (map them with plant.variables): "
                           + ", ".join(missing))
    if problems:
        raise FmuMappingError(fmu, problems)
    return FmuBinding(inputs, states, extras, params)


def fmi2_callbacks(on_log: Callable[[int, str, str], None]):
    """fmi2CallbackFunctions for fmpy's FMU2Slave whose logger calls ``on_log(status, category,
    message)`` (decoded text), with fmpy's allocator. Returns (callbacks, keepalive): hold both
    as long as the FMU instance lives (the C side keeps pointers to them)."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    from fmpy.logging import addLoggerProxy

    def log(_env, _instance, status, category, message):
        on_log(int(status), (category or b"").decode("utf-8", "replace"), (message or b"").decode("utf-8", "replace"))

    cb = fmi2CallbackFunctions()
    keep = fmi2CallbackLoggerTYPE(log)
    cb.logger = keep
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(cb))
    return cb, (keep, log)


def contract_inputs(u: Sequence[float], w: Sequence[float]) -> np.ndarray:
    """The 16 input values from u (7: u_f1..4, u_tau1..3) and w (9), in contract.INPUTS order."""
    u, w = np.asarray(u, float), np.asarray(w, float)
    if u.shape != (7,) or w.shape != (9,):
        raise ValueError(f"u must have shape (7,) and w shape (9,), got {u.shape} and {w.shape}")
    return np.concatenate([u, w])


def _one_line(text: str) -> str:
    """A log message on one line: its last line (a Python exception) first, then its first line."""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    if len(lines) <= 1:
        return lines[0] if lines else ""
    head = "" if lines[0].startswith("Traceback") else f" ({lines[0]})"
    return lines[-1] + head


class PlantFmu:
    """A plant FMU hosted by fmpy's ``FMU2Slave``, driven by value references from a binding.

    ``step(t, dt, z)`` sets the 16 inputs (contract.INPUTS order; a list is cheapest), does one
    step and reads the 38 state outputs and after them ``outputs`` (names: the binding's extras by
    contract name, other FMU variables by their own; default: the optional Real extras found); False on fmi2Discard (``messages``, ``(status, category, text)``
    of every FMU log message, says why). ``close`` terminates, frees and deletes the extracted
    folder (idempotent). Failures raise :class:`PlantStepError` with the FMU's reason.
    """

    def __init__(self, path: Path, md: Any, binding: FmuBinding, parameter_values: dict,
                 instance_name: str = "plant", log: Optional[Callable[[str], None]] = None,
                 outputs: Sequence[str] = ()):
        from fmpy import extract
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(path)
        self.messages: list[tuple[int, str, str]] = []
        self._errors: list[str] = []       # the messages logged with status fmi2Error or fmi2Fatal
        self._log = log
        self._fmu = None
        self._instantiated = False
        self._fatal = False                # an FMI call returned fmi2Fatal: no further call (close)
        sweep_stale("plant")    # extracted folders of runs killed before they could remove theirs
        self._unzipdir = extract(str(self.path), unzipdir=str(make_tempdir("plant")))
        try:
            self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzipdir,
                                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)
            self._callbacks = self._make_callbacks()
            vr = ctypes.c_uint
            self._in_vr = (vr * 16)(*[v.valueReference for v in binding.inputs])
            self._in_val = (ctypes.c_double * 16)()
            self._vars = {v.name: v for v in md.modelVariables}
            after = tuple(outputs) or tuple(n for n in ("constraint_residual_norm", "energy_J") if n in binding.extras)
            real_out = list(binding.states) + [binding.extras.get(n) or self._vars[n] for n in after]
            #: names of the Real outputs read each step, in :meth:`outputs` order (the states by contract name)
            self.output_names = contract.STATE_NAMES + after
            self._extra_at = {n: contract.N_X + i for i, n in enumerate(after) if n in binding.extras}
            self._out_vr = (vr * len(real_out))(*[v.valueReference for v in real_out])
            self._out_val = (ctypes.c_double * len(real_out))()
            self._out = np.ctypeslib.as_array(self._out_val)
            self._sat = binding.extras.get("rotor_saturated")
            self._sat_vr = (vr * 1)(self._sat.valueReference) if self._sat is not None else None
            self._sat_val = (ctypes.c_int * 1)()
            f = self._fmu
            try:
                f.instantiate(callbacks=self._callbacks, loggingOn=True)
            except Exception as exc:  # noqa: BLE001 - fmpy raises a bare Exception("Failed to instantiate model")
                raise PlantStepError(f"plant FMU {self.path.name}: fmi2Instantiate failed: "
                                     f"{self.error_text() or exc}") from None
            # the raw ctypes entry points (fmpy set their argtypes): no Python wrapper per call
            self._c_set_real, self._c_do_step = f.dll.fmi2SetReal, f.dll.fmi2DoStep
            self._c_get_real, self._c_get_integer = f.dll.fmi2GetReal, f.dll.fmi2GetInteger
            self._instantiated = True
            self._bind_step_call()
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
            for cname, value in parameter_values.items():
                v = binding.parameters[cname]
                if v.type == "Integer":
                    f.setInteger([v.valueReference], [int(value)])
                else:
                    f.setReal([v.valueReference], [float(value)])
            self._call("exitInitializationMode", f.exitInitializationMode)
            self._read()
        except BaseException:
            self.close()
            raise

    @classmethod
    def open(cls, path, parameters: Optional[Mapping[str, float]] = None, x0: Optional[Mapping[str, float]] = None,
             instance_name: str = "plant", log: Optional[Callable[[str], None]] = None) -> "PlantFmu":
        """The FMU at ``path`` bound by contract names (tests, benchmarks, scripts), reading every Real
        output of the contract each step. ``parameters``: contract parameter names -> values; ``x0``:
        state names -> initial values (the ``x0_<name>`` parameters)."""
        from fmpy import read_model_description

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no FMU at {path} (build it with `mrs fmu build`)")
        values = dict(parameters or {})
        for name, value in (x0 or {}).items():
            if name not in contract.STATE_INDEX:
                raise ValueError(f"x0: {name!r} is not a state name of the contract")
            values[f"x0_{name}"] = value
        md = read_model_description(str(path))
        binding = bind_fmu(md, str(path), parameters=tuple(values))
        names = {v.name for v in md.modelVariables}
        more = tuple(v.name for v in contract.OUTPUTS if v.type == "Real" and v.name not in contract.STATE_INDEX)
        missing = [n for n in more if n not in names]
        if missing:
            raise FmuMappingError(str(path), [f"contract output(s) not found in the FMU: {', '.join(missing)}"])
        return cls(path, md, binding, values, instance_name, log, outputs=more)

    def _make_callbacks(self):
        def logger(status, category, text):
            self.messages.append((status, category, text))
            if len(self.messages) > 200:
                del self.messages[:100]
            if int(status) >= 3:           # fmi2Error, fmi2Fatal: the FMU's own reason
                self._errors = (self._errors + [text])[-20:]
            if self._log is not None:
                self._log(f"[fmu status {status}] {text}")

        cb, self._logger_fn = fmi2_callbacks(logger)   # keep the ctypes callable alive
        return cb

    def _call(self, what: str, fn, *args):
        from fmpy.fmi1 import FMICallException

        self._errors = []     # error_text() then says what this call logged
        try:
            return fn(*args)
        except FMICallException as exc:
            self._fatal = self._fatal or exc.status >= FMI2_FATAL
            raise PlantStepError(f"plant FMU {self.path.name}: {what} failed with status {exc.status}: "
                                 + (self.last_message() or "no message from the FMU")) from None

    def last_message(self) -> str:
        """The FMU's reason for a failure on one line: its ERROR/FATAL messages (else its last message)."""
        return self.error_text() or (_one_line(self.messages[-1][2]) if self.messages else "")

    def error_text(self) -> str:
        """The last (up to three) messages the FMU logged with status fmi2Error or fmi2Fatal since the
        last FMI call made through ``_call``, each on one line, oldest first, joined by " | " ("" if none).

        A Python FMU (pythonfmu) logs an exception as a generic first line ("Fatal py exception
        encountered: [exitInitializationMode] PyObject_CallMethod") followed by the exception; the
        exception comes first here, the generic line after it in parentheses. Our slave logs its
        reason as an fmi2Error before it raises, and pythonfmu's fatal line that follows may then
        say only "unknown error": so every error message of the call is kept, not just the last."""
        return " | ".join(_one_line(e) for e in self._errors[-3:])

    def _read(self) -> None:
        comp = self._fmu.component
        st = self._c_get_real(comp, self._out_vr, len(self._out_vr), self._out_val)
        if st > 1:
            raise PlantStepError(f"plant FMU {self.path.name}: fmi2GetReal failed with status {st}: "
                                 f"{self.last_message() or 'no message from the FMU'}")
        if self._sat_vr is not None:
            self._c_get_integer(comp, self._sat_vr, 1, self._sat_val)

    def _bind_step_call(self) -> None:
        """The buffers and entry points of one step for ``host_native.StepCall`` (fmu_call.c: the four
        FMI calls of a step in one native call, SIGINT/SIGTERM blocked meanwhile)."""
        from .host_native import StepCall, entry_point, lib

        c = self._step_call = StepCall()
        c.set_real, c.do_step = entry_point(self._c_set_real), entry_point(self._c_do_step)
        c.get_real, c.get_integer = entry_point(self._c_get_real), entry_point(self._c_get_integer)
        c.component = self._fmu.component
        c.in_vr, c.n_in, c.in_val = ctypes.addressof(self._in_vr), 16, ctypes.addressof(self._in_val)
        c.out_vr, c.n_out = ctypes.addressof(self._out_vr), len(self._out_vr)
        c.out_val = ctypes.addressof(self._out_val)
        if self._sat_vr is not None:
            c.int_vr, c.n_int, c.int_val = ctypes.addressof(self._sat_vr), 1, ctypes.addressof(self._sat_val)
        c.hold_signals = 1 if _HELD_SIGNALS else 0
        self._c_step, self._step_call_ptr = lib().mrs_fmu_step, ctypes.addressof(c)

    def step(self, t: float, dt: float, z: np.ndarray) -> bool:
        # One native call (cosim/fmu_call.c): fmi2SetReal, fmi2DoStep, fmi2GetReal, fmi2GetInteger.
        # SIGINT/SIGTERM are held while the FMU runs: the slave is Python (pythonfmu), so a
        # KeyboardInterrupt raised by the handler inside it would come back as fmi2Fatal and end the
        # run with exit 1 instead of a clean interrupt (130). Held, it is delivered when the step
        # has returned, a fraction of a millisecond later.
        self._in_val[:] = z
        st = self._c_step(self._step_call_ptr, t, dt)
        if st <= 1:
            return True
        self._fatal = self._fatal or st >= FMI2_FATAL
        if st == 2 and self._step_call.stage < 2:      # fmi2Discard: the FMU logged why, its state stays at t
            return False
        if self._step_call.stage == 2:
            raise PlantStepError(f"plant FMU {self.path.name}: fmi2GetReal failed with status {st}: "
                                 f"{self.last_message() or 'no message from the FMU'}")
        raise PlantStepError(f"plant FMU {self.path.name}: step at t = {t:.6g} s failed with status {st}: "
                             f"{self.last_message() or 'no message from the FMU'}")

    def outputs(self) -> np.ndarray:
        """The Real outputs read at the last step, in :attr:`output_names` order (a view: copy to keep)."""
        return self._out

    def output(self, name: str) -> float:
        """One Real output read at the last step, by its name in :attr:`output_names`."""
        return float(self._out[self.output_names.index(name)])

    def get(self, names: Iterable[str]) -> list:
        """FMU variables by name, read now (Integer ones as int)."""
        out = []
        for name in names:
            v = self._vars[name]
            getter = self._fmu.getInteger if v.type == "Integer" else self._fmu.getReal
            out.append(self._call(f"get({name})", getter, [v.valueReference])[0])
        return out

    @property
    def state(self) -> np.ndarray:
        """x (38) after the last step (a view: copy to keep)."""
        return self._out[:contract.N_X]

    def extra(self, name: str) -> float:
        if name == "rotor_saturated":
            return float(self._sat_val[0]) if self._sat_vr is not None else math.nan
        i = self._extra_at.get(name)
        if i is not None:
            return float(self._out[i])
        return math.nan

    def extras(self) -> tuple:
        """:meth:`extra` of each of OPTIONAL_OUTPUTS after the last step (NaN where the FMU lacks one)."""
        return tuple(self.extra(n) for n in OPTIONAL_OUTPUTS)

    def close(self) -> None:
        """terminate + freeInstance (once), then remove the extracted FMU. Idempotent.

        After fmi2Fatal no FMI function may be called for any instance (FMI 2.0, section 2.1.3),
        so the instance is then left as it is, not freed: freeing a Python FMU (pythonfmu) after
        a fatal error crashed the process at the garbage collector's next pass
        (tests/test_fmu_physics.py::test_fmpy_error_behaviour)."""
        fmu, self._fmu = self._fmu, None
        try:
            if fmu is not None and self._instantiated and not self._fatal:
                try:
                    fmu.terminate()
                except Exception:  # noqa: BLE001 - a failed FMU may refuse terminate; free it anyway
                    pass
                fmu.freeInstance()
        finally:
            self._instantiated = False
            d, self._unzipdir = getattr(self, "_unzipdir", None), None
            if d:
                shutil.rmtree(d, ignore_errors=True)

    def __enter__(self) -> "PlantFmu":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
