"""A HIL run inside the (warm) Dask worker process: the start-up of a Python process is paid once per worker.

The cold path (``execute._run_hil_subprocess``) starts ``mrs run`` for every run: interpreter,
imports (numpy, pydantic, fmpy, the dialect), the scenario schema, then the run. Here the worker
calls :func:`cosim.runner.run_scenario` itself, so after its first run the imports are done and a
run costs its own work only: the scenario, a fresh FMU instance, a fresh controller service
process (forked in milliseconds from the worker's server of services, whose imports are done once
per worker: cosim.controller_process.WarmControllers, controller_service.zygote), the handshake,
the loop and the outputs.

Isolation and determinism: nothing of a run survives into the next but the imported modules
(pure code and constants). Each run has its own FMU instance (instantiated, initialised and
freed by the orchestrator), its own controller process (a copy of the server as it was right
after its imports, which never runs a service itself; reset and armed by the handshake) and its
own output folder; disturbances and link faults are counter-based functions of the seed and
the step. So a warm run writes the same ``timeseries.csv``, byte for byte, as a cold ``mrs run``
(tests/test_sweep_warm.py).
"""
from __future__ import annotations

from pathlib import Path

from .execute import progress_watch


def _absolute_fmu(task: dict) -> dict:
    """The task's overrides, with a relative ``plant.fmu`` made absolute against the task's cwd
    (the cold path runs ``mrs run`` there; the worker may sit elsewhere)."""
    over = dict(task["overrides"])
    cwd = task.get("cwd")
    if not cwd or Path(cwd).resolve() == Path.cwd().resolve():
        return over
    from scenarios.schema import load_scenario

    fmu = Path(over.get("plant.fmu") or load_scenario(task["base"], over).plant.fmu)
    if not fmu.is_absolute():
        over["plant.fmu"] = str(Path(cwd) / fmu)
    return over


def run_hil_warm(task: dict, run_dir: Path) -> tuple[int, str]:
    """One HIL run of ``task`` in this process (as ``mrs run`` would do it); (exit code, reason)."""
    from cosim.controller_process import use_warm_controllers
    from cosim.orchestrator import OrchestratorOptions
    from cosim.runner import run_scenario

    use_warm_controllers()      # the server of controller services: started by the first run, then reused

    progress = progress_watch(task, run_dir)

    try:
        outcome = run_scenario(task["base"], run_dir, overrides=_absolute_fmu(task),
                               options=OrchestratorOptions(progress=progress))
    finally:
        (run_dir / "progress.json").unlink(missing_ok=True)
    return outcome.exit_code, outcome.reason


__all__ = ["run_hil_warm"]
