"""Run a plant FMU once in a Python that cannot see the source tree (a standalone script).

Started by ``fmu_plant.build.run_smoke`` as ``python -I -S smoke.py JOB_JSON`` in a temporary
working directory: no site processing, so the editable install's finder never runs; the job names
the bare site-packages folders to append (for numpy and fmpy) and the folders that must stay
invisible (the source tree). It asserts that ``dynamics`` and ``interfaces`` cannot be imported,
loads the FMU with fmpy, steps it at hover thrust and reports, as one JSON line on stdout, where the
FMU's bundled ``dynamics`` came from (``fmu_plant/bundle.py``), that no top-level ``dynamics`` or
``interfaces`` was imported, and the final outputs. Then ``os._exit`` (pythonfmu's exit hook can
abort a process at exit, toolchain notes). Only the standard library, numpy and fmpy are used.
"""
import json
import os
import sys


def main(job: dict) -> dict:
    forbid = [os.path.realpath(p) for p in job["forbid"]]

    def inside(path, folder):
        path = os.path.realpath(path)
        return path == folder or path.startswith(folder + os.sep)

    sys.path[:] = [p for p in sys.path if p and not any(inside(p, f) for f in forbid)]
    sys.path.extend(job["site"])
    import importlib.util

    for pkg in ("dynamics", "interfaces", "fmu_plant"):
        if importlib.util.find_spec(pkg) is not None:
            return {"ok": False, "error": f"{pkg} is importable before the FMU is loaded: the check is not isolated"}

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    fmu = job["fmu"]
    callbacks = _callbacks(MESSAGES)
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    unzipdir = extract(fmu)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="smoke")
    slave.instantiate(callbacks=callbacks, loggingOn=True)
    try:
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        for name, value in job.get("parameters", {}).items():
            slave.setReal([vr[name]], [value])
        slave.exitInitializationMode()
        # default: about hover thrust for the default masses (spec 2.1-2.4); the values do not matter
        hover = (5.0 + 0.5 + 3 * 0.4 + 2.0 + 0.25) * 9.81 / 4.0
        u = job.get("inputs") or [hover if n.startswith("u_f") else 0.0 for n in inputs]
        dt, t = job.get("dt", 0.005), 0.0
        for _ in range(job["steps"]):
            slave.setReal([vr[n] for n in inputs], u)
            slave.doStep(t, dt)
            t += dt
        y = slave.getReal([vr[n] for n in outputs])
        slave.terminate()
    finally:
        slave.freeInstance()
    with open(os.path.join(unzipdir, "resources", "mrs_plant_bundle.txt")) as f:
        bundle = f.read().strip()
    names = [f"{bundle}.{n}" for n in ("dynamics", "interfaces", "dynamics._native")]
    mods = {name: getattr(sys.modules.get(name), "__file__", None) for name in names}
    host = [n for n in ("dynamics", "interfaces") if n in sys.modules]
    from_fmu = all(f is not None and inside(f, os.path.realpath(unzipdir)) for f in mods.values()) and not host
    native = sys.modules.get(f"{bundle}.dynamics._native")
    lib = getattr(getattr(native, "_LIB", None), "_name", None)
    return {"ok": from_fmu, "error": None if from_fmu else f"modules not loaded from the FMU: {mods}, top-level: {host}",
            "modules": mods, "bundle": bundle, "kernel_library": lib, "unzipdir": unzipdir, "t": t,
            "outputs": dict(zip(outputs, y)), "messages": MESSAGES}


MESSAGES: list = []


def _callbacks(sink: list):
    """fmi2CallbackFunctions whose logger appends (status, message) to ``sink``."""
    from ctypes import byref

    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    from fmpy.logging import addLoggerProxy

    def log(_env, _name, status, _category, message):
        sink.append((int(status), (message or b"").decode("utf-8", "replace")))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(cb))
    _KEEP.append((cb, log))
    return cb


_KEEP: list = []


if __name__ == "__main__":
    try:
        report = main(json.loads(sys.argv[1]))
    except BaseException as exc:  # noqa: BLE001 - report everything, then exit hard
        import traceback

        report = {"ok": False, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                  "messages": MESSAGES}
    sys.stdout.write(json.dumps(report, default=str) + "\n")
    sys.stdout.flush()
    os._exit(0)
