"""Load and step the plant FMU through fmpy, by contract names (for the orchestrator and tests).

    with PlantFMU("build/AerialManipulator.fmu", parameters={"theta_M": 2.0}) as plant:
        for k in range(n):
            ok = plant.step(k * dt, dt, z)     # z: the 16 inputs in contract.INPUTS order
            if not ok: ...                      # fmi2Discard: plant.messages says why
            y = plant.outputs()                 # the 52 Real outputs in contract.OUTPUTS order

One explicit lifecycle (conventions 7): instantiate, setupExperiment, enterInitializationMode,
parameters, exitInitializationMode, then setReal/doStep/getReal, then terminate and freeInstance
in ``close()`` (also on errors). Log messages of the FMU are collected in ``messages`` (FMI
logging is switched on; pythonfmu forwards nothing otherwise). The input and output buffers are
ctypes arrays made once, so a step costs one fmi2SetReal, one fmi2DoStep and one fmi2GetReal.

pythonfmu's exit hook can abort the hosting process at exit (toolchain notes): a worker process
that hosts the FMU should write its results first and end with ``os._exit``.
"""
from __future__ import annotations

import ctypes
import shutil
from pathlib import Path
from typing import Callable, Iterable, Mapping, Optional, Sequence

import numpy as np

from interfaces import contract


def release_fmu(host) -> None:
    """End an fmpy-hosted FMU held by ``host`` (attributes ``_fmu``, ``_instantiated``,
    ``_unzipdir``): terminate + freeInstance once, then remove the extracted folder. Idempotent."""
    fmu, host._fmu = getattr(host, "_fmu", None), None
    try:
        if fmu is not None and getattr(host, "_instantiated", False):
            try:
                fmu.terminate()
            except Exception:  # noqa: BLE001 - a failed FMU may refuse terminate; free it anyway
                pass
            fmu.freeInstance()
    finally:
        host._instantiated = False
        d, host._unzipdir = getattr(host, "_unzipdir", None), None
        if d:
            shutil.rmtree(d, ignore_errors=True)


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


class PlantFMUError(RuntimeError):
    """An FMI call of the plant failed (error or fatal); the message carries the FMU's log."""


class PlantFMU:
    """The plant FMU hosted by fmpy's ``FMU2Slave``; see the module docstring."""

    def __init__(self, fmu_path: str | Path, parameters: Optional[Mapping[str, float]] = None,
                 x0: Optional[Mapping[str, float]] = None, instance_name: str = "plant",
                 start_time: float = 0.0, logger: Optional[Callable[[int, str, str], None]] = None,
                 outputs: Optional[Sequence[str]] = None):
        """``parameters``: contract parameter names -> values; ``x0``: state names -> initial
        values (sets the ``x0_<name>`` parameters); ``outputs``: Real outputs to read each step
        (default: all Real outputs of the contract, in contract order); ``logger(status,
        category, message)`` is called for every FMU log message (they are also kept)."""
        from fmpy import extract, read_model_description
        from fmpy.fmi1 import FMICallException
        from fmpy.fmi2 import FMU2Slave

        self._FMICallException = FMICallException
        self.path = Path(fmu_path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no FMU at {self.path} (build it with `mrs fmu build`)")
        self.messages: list[tuple[int, str, str]] = []
        self._logger = logger
        self.model_description = md = read_model_description(str(self.path))
        self._vars = {v.name: v for v in md.modelVariables}
        self.input_names = tuple(v.name for v in contract.INPUTS)
        self.output_names = tuple(outputs) if outputs is not None else tuple(
            v.name for v in contract.OUTPUTS if v.type == "Real")
        missing = [n for n in self.input_names + self.output_names if n not in self._vars]
        if missing:
            raise ValueError(f"{self.path} lacks contract variables: {', '.join(missing)} (see `mrs fmu describe`)")
        self._unzipdir = extract(str(self.path))
        self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzipdir,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)
        self._callbacks = self._make_callbacks()
        self._instantiated = False
        self.time = float(start_time)
        vr_t = ctypes.c_uint
        self._in_vr = (vr_t * len(self.input_names))(*[self._vars[n].valueReference for n in self.input_names])
        self._in_val = (ctypes.c_double * len(self.input_names))()
        self._out_vr = (vr_t * len(self.output_names))(*[self._vars[n].valueReference for n in self.output_names])
        self._out_val = (ctypes.c_double * len(self.output_names))()
        self._out_np = np.ctypeslib.as_array(self._out_val)
        self._sat_vr = (vr_t * 1)(self._vars["rotor_saturated"].valueReference) if "rotor_saturated" in self._vars else None
        self._sat_val = (ctypes.c_int * 1)()
        try:
            self._fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
            self._instantiated = True
            self._fmu.setupExperiment(startTime=self.time)
            self._fmu.enterInitializationMode()
            values = dict(parameters or {})
            for name, value in (x0 or {}).items():
                if name not in contract.STATE_INDEX:
                    raise ValueError(f"x0: {name!r} is not a state name of the contract")
                values[f"x0_{name}"] = value
            self.set(values)
            self._call("exitInitializationMode", self._fmu.exitInitializationMode)
            self._call("getReal", self._fmu.fmi2GetReal, self._fmu.component, self._out_vr, len(self._out_vr), self._out_val)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ plumbing
    def _make_callbacks(self):
        def log(status, category, message):
            entry = (status, category, message)
            self.messages.append(entry)
            if self._logger is not None:
                self._logger(*entry)

        cb, self._log_fn = fmi2_callbacks(log)   # keep the ctypes callable alive
        return cb

    def _call(self, what: str, fn, *args):
        from fmpy.fmi1 import FMICallException

        try:
            return fn(*args)
        except FMICallException as exc:
            raise PlantFMUError(f"{self.path.name}: {what} failed with status {exc.status}: "
                                + " | ".join(m for _, _, m in self.messages[-5:])) from None

    def set(self, values: Mapping[str, float]) -> None:
        """Set variables by name (parameters before initialisation, inputs at any time)."""
        for name, value in values.items():
            v = self._vars.get(name)
            if v is None:
                raise KeyError(f"the FMU has no variable {name!r}")
            if v.type == "Integer":
                self._call(f"setInteger({name})", self._fmu.setInteger, [v.valueReference], [int(value)])
            else:
                self._call(f"setReal({name})", self._fmu.setReal, [v.valueReference], [float(value)])

    # ------------------------------------------------------------------ stepping
    def step(self, t: float, dt: float, inputs: Sequence[float] | np.ndarray) -> bool:
        """Set the 16 inputs (contract order: u_f1..4, u_tau1..3, w_1f xyz, w_1tau xyz, w_2tau 1..3),
        advance from ``t`` by ``dt`` and read the outputs. False on fmi2Discard (the FMU logged
        why, see ``messages``; its state stays at ``t``); raises PlantFMUError on error/fatal."""
        f = self._fmu
        self._in_val[:] = inputs
        f.fmi2SetReal(f.component, self._in_vr, len(self._in_vr), self._in_val)
        try:
            f.fmi2DoStep(f.component, t, dt, 1)
        except self._FMICallException as exc:
            if exc.status != 2:  # fmi2Discard
                raise PlantFMUError(f"{self.path.name}: doStep(t={t}, dt={dt}) failed with status {exc.status}: "
                                    + " | ".join(m for _, _, m in self.messages[-5:])) from None
            f.fmi2GetReal(f.component, self._out_vr, len(self._out_vr), self._out_val)
            return False
        f.fmi2GetReal(f.component, self._out_vr, len(self._out_vr), self._out_val)
        self.time = t + dt
        return True

    def outputs(self) -> np.ndarray:
        """The outputs read at the last step (a view: copy it to keep it)."""
        return self._out_np

    def rotor_saturated(self) -> int:
        """Rotor commands clipped in the last step (the Integer output; one fmi2GetInteger)."""
        f = self._fmu
        f.fmi2GetInteger(f.component, self._sat_vr, 1, self._sat_val)
        return int(self._sat_val[0])

    def output(self, name: str) -> float:
        return float(self._out_np[self.output_names.index(name)])

    def state(self) -> np.ndarray:
        """x (38) in contract order (a copy); needs the state outputs among ``outputs``."""
        idx = [self.output_names.index(n) for n in contract.STATE_NAMES]
        return self._out_np[idx].copy()

    def get(self, names: Iterable[str]) -> list:
        out = []
        for name in names:
            v = self._vars[name]
            getter = self._fmu.getInteger if v.type == "Integer" else self._fmu.getReal
            out.append(self._call(f"get({name})", getter, [v.valueReference])[0])
        return out

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """terminate + freeInstance (once), then remove the extracted FMU."""
        release_fmu(self)

    def __enter__(self) -> "PlantFMU":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def contract_inputs(u: Sequence[float], w: Sequence[float]) -> np.ndarray:
    """The 16 input values from u (7: u_f1..4, u_tau1..3) and w (9), in contract.INPUTS order."""
    u, w = np.asarray(u, float), np.asarray(w, float)
    if u.shape != (7,) or w.shape != (9,):
        raise ValueError(f"u must have shape (7,) and w shape (9,), got {u.shape} and {w.shape}")
    return np.concatenate([u, w])
