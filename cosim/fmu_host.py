"""The plant FMU for the orchestrator: the variable mapping onto the contract and a thin fmpy host.

:func:`bind_fmu` maps the FMU's variables onto the contract by name or through the scenario's
``plant.variables`` (every problem at once); :class:`PlantFmu` steps the FMU by value references
from that binding (one fmi2SetReal, one fmi2DoStep, one fmi2GetReal per period).
"""
from __future__ import annotations

import ctypes
import difflib
import math
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from fmu_plant.host import fmi2_callbacks, release_fmu
from interfaces import contract

from .errors import FmuMappingError, PlantStepError
from .tempdirs import make_tempdir, sweep_stale

#: Optional FMU outputs read when present (our FMU has them).
OPTIONAL_OUTPUTS = ("constraint_residual_norm", "energy_J", "rotor_saturated")
#: Signals held while the plant FMU steps (PlantFmu.step; POSIX only).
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
    step and reads the 38 state outputs and the optional extras; False on fmi2Discard
    (``messages`` says why). ``close`` terminates, frees and deletes the extracted folder
    (idempotent).
    """

    def __init__(self, path: Path, md: Any, binding: FmuBinding, parameter_values: dict,
                 instance_name: str = "plant", log: Optional[Callable[[str], None]] = None):
        from fmpy import extract
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(path)
        self.messages: list[str] = []
        self._errors: list[str] = []       # the messages logged with status fmi2Error or fmi2Fatal
        self._log = log
        self._fmu = None
        self._instantiated = False
        sweep_stale("plant")    # extracted folders of runs killed before they could remove theirs
        self._unzipdir = extract(str(self.path), unzipdir=str(make_tempdir("plant")))
        try:
            self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzipdir,
                                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)
            self._callbacks = self._make_callbacks()
            vr = ctypes.c_uint
            self._in_vr = (vr * 16)(*[v.valueReference for v in binding.inputs])
            self._in_val = (ctypes.c_double * 16)()
            real_out = list(binding.states) + [binding.extras[n] for n in ("constraint_residual_norm", "energy_J")
                                               if n in binding.extras]
            self._extra_names = [n for n in ("constraint_residual_norm", "energy_J") if n in binding.extras]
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

    def _make_callbacks(self):
        def logger(status, _category, text):
            self.messages.append(text)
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

        try:
            return fn(*args)
        except FMICallException as exc:
            raise PlantStepError(f"plant FMU {self.path.name}: {what} failed with status {exc.status}: "
                                 + (self.last_message() or "no message from the FMU")) from None

    def last_message(self) -> str:
        """The FMU's reason for a failure on one line: its last ERROR/FATAL message (else its last message)."""
        return self.error_text() or (_one_line(self.messages[-1]) if self.messages else "")

    def error_text(self) -> str:
        """The last message the FMU logged with status fmi2Error or fmi2Fatal, on one line ("" if none).

        A Python FMU (pythonfmu) logs an exception as a generic first line ("Fatal py exception
        encountered: [exitInitializationMode] PyObject_CallMethod") followed by the exception; the
        exception comes first here, the generic line after it in parentheses."""
        return _one_line(self._errors[-1]) if self._errors else ""

    def _read(self) -> None:
        comp = self._fmu.component
        st = self._c_get_real(comp, self._out_vr, len(self._out_vr), self._out_val)
        if st > 1:
            raise PlantStepError(f"plant FMU {self.path.name}: fmi2GetReal failed with status {st}: "
                                 f"{self.last_message() or 'no message from the FMU'}")
        if self._sat_vr is not None:
            self._c_get_integer(comp, self._sat_vr, 1, self._sat_val)

    def step(self, t: float, dt: float, z: np.ndarray) -> bool:
        comp = self._fmu.component
        self._in_val[:] = z
        # SIGINT/SIGTERM are held while the FMU runs: the slave is Python (pythonfmu), so a
        # KeyboardInterrupt raised by the handler inside it would come back as fmi2Fatal and end the
        # run with exit 1 instead of a clean interrupt (130). Held, it is delivered when the step
        # has returned, a fraction of a millisecond later.
        held = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD_SIGNALS) if _HELD_SIGNALS else None
        try:
            st = self._c_set_real(comp, self._in_vr, 16, self._in_val)
            if st <= 1:
                st = self._c_do_step(comp, t, dt, 1)
            if st == 2:      # fmi2Discard: the FMU logged why, its state stays at t
                return False
            if st > 1:
                raise PlantStepError(f"plant FMU {self.path.name}: step at t = {t:.6g} s failed with status {st}: "
                                     f"{self.last_message() or 'no message from the FMU'}")
            self._read()
            return True
        finally:
            if held is not None:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)

    @property
    def state(self) -> np.ndarray:
        """x (38) after the last step (a view: copy to keep)."""
        return self._out[:contract.N_X]

    def extra(self, name: str) -> float:
        if name == "rotor_saturated":
            return float(self._sat_val[0]) if self._sat_vr is not None else math.nan
        if name in self._extra_names:
            return float(self._out[contract.N_X + self._extra_names.index(name)])
        return math.nan

    def extras(self) -> tuple:
        """:meth:`extra` of each of OPTIONAL_OUTPUTS after the last step (NaN where the FMU lacks one)."""
        return tuple(self.extra(n) for n in OPTIONAL_OUTPUTS)

    def close(self) -> None:
        release_fmu(self)
