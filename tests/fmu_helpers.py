"""Shared helpers of tests/test_fmu_*.py: one FMU build per session, worker processes, inputs.

* :func:`built_fmu` builds the plant FMU once per test session (module-level cache) into a
  pytest temporary folder; each test module wraps it in a session fixture.
* Everything that loads the FMU's binary runs in a worker process (``python tests/fmu_helpers.py
  JOB JSON``) that prints one JSON line and ends with ``os._exit(0)``: pythonfmu's exit hook can
  abort a process at exit (toolchain notes), which must not turn a passed pytest run into a crash.
* :func:`inputs_at` is the non-trivial input profile shared by the workers and the in-process
  reference: rotor thrusts around hover with one rotor driven into saturation, joint torques, and
  the spec 2.5 disturbance.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_BUILT: dict = {}


def built_fmu(tmp_path_factory) -> Path:
    """The plant FMU, built once per session (with the build's own checks and smoke run)."""
    if "plant" not in _BUILT:
        from fmu_plant.build import build_fmu

        out = tmp_path_factory.mktemp("fmu") / "AerialManipulator.fmu"
        _BUILT["plant"] = build_fmu(out)
    return _BUILT["plant"].path


def build_result():
    return _BUILT.get("plant")


# ---------------------------------------------------------------------------------------- inputs
HOVER = (5.0 + 0.5 + 3 * 0.4 + 2.0 + 0.25) * 9.81 / 4.0  # hover_thrust(PlantParams()) (checked in a test)


def inputs_at(t: float) -> list:
    """The 16 inputs (contract order) at time t."""
    s = math.sin(5 * t) + math.sin(7.5 * t) + math.sin(10 * t)  # spec 2.5
    u_f = [HOVER * (1 + 0.05 * math.sin(3 * t + i)) for i in range(4)]
    if 0.3 <= t < 0.35:
        u_f[0] = 45.0          # above thrust_max = 40: clipped, rotor_saturated = 1
    u_tau = [0.02 * math.sin(2 * t + j) for j in range(3)]
    w = [s] * 3 + [0.5 * s] * 3 + [0.05 * s] * 3
    return u_f + u_tau + w


# ---------------------------------------------------------------------------------------- workers
def run_worker(job: str, timeout: float = 300.0, tree: Path | None = None, **kw) -> dict:
    """Run ``job`` in a fresh Python and return its JSON report (asserting it produced one).
    ``tree``: the source tree the worker imports the project from (default: this checkout)."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    if tree is not None:
        env["MRS_TEST_TREE"] = str(tree)
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), job, json.dumps(kw)],
                          cwd=str(ROOT), env=env, capture_output=True, text=True, timeout=timeout)
    line = next((ln for ln in reversed(proc.stdout.splitlines()) if ln.startswith("{")), None)
    assert line is not None, f"worker {job} gave no report (exit {proc.returncode}):\n{proc.stderr[-4000:]}"
    report = json.loads(line)
    assert "worker_error" not in report, f"worker {job} failed:\n{report['worker_error']}"
    return report


def _job_fmpy_run(fmu: str, steps: int, dt: float, parameters: dict | None = None) -> dict:
    from cosim.fmu_host import PlantFmu

    with PlantFmu.open(fmu, parameters=parameters) as plant:
        ys, ok, nsat = [], [], []
        y0 = plant.outputs().tolist()
        for k in range(steps):
            ok.append(plant.step(k * dt, dt, inputs_at(k * dt)))
            ys.append(plant.outputs().tolist())
            nsat.append(int(plant.extra("rotor_saturated")))
        return {"y0": y0, "y": ys, "ok": ok, "rotor_saturated": nsat, "names": list(plant.output_names),
                "messages": plant.messages}


def _job_libcosim_run(fmu: str, steps: int, dt: float) -> dict:
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    from interfaces import contract

    log_output_level(CosimLogLevel.ERROR)
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    in_vr = [vr[v.name] for v in contract.INPUTS]
    names = [v.name for v in contract.OUTPUTS if v.type == "Real"]
    out_vr = [vr[n] for n in names]
    step_ns = round(dt * 1e9)
    ex = CosimExecution.from_step_size(step_size=step_ns)
    idx = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=fmu, instance_name="plant"))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    man = CosimManipulator.create_override()
    ex.add_manipulator(man)
    ys, nsat = [], []
    for k in range(steps):
        man.slave_real_values(idx, in_vr, inputs_at(k * dt))  # the same t as the fmpy run
        assert ex.step(1), f"libcosim step {k} failed"
        ys.append(list(obs.last_real_values(idx, out_vr)))
        nsat.append(obs.last_integer_values(idx, [vr["rotor_saturated"]])[0])
    return {"y": ys, "names": names, "rotor_saturated": nsat}


def _job_fmpy_errors(fmu: str) -> dict:
    from cosim.errors import PlantStepError
    from cosim.fmu_host import PlantFmu

    out = {}
    with PlantFmu.open(fmu) as plant:                  # NaN input
        z = inputs_at(0.0)
        z[8] = float("nan")                            # w_1f_y
        before = plant.outputs().tolist()
        out["nan_ok"] = plant.step(0.0, 0.005, z)
        out["nan_state_kept"] = plant.outputs().tolist() == before
        out["nan_messages"] = [list(m) for m in plant.messages]
        out["after_nan_ok"] = plant.step(0.0, 0.005, inputs_at(0.0))   # the FMU goes on
        n = len(plant.messages)
        out["bad_dt_ok"] = plant.step(0.005, 0.0051, inputs_at(0.005))  # not a multiple of 0.5 ms
        out["bad_dt_messages"] = [list(m) for m in plant.messages[n:]]
        out["get"] = plant.get(["m_uav", "projection", "rotor_saturated"])
    try:                                               # negative mass
        PlantFmu.open(fmu, parameters={"m_uav": -1.0}).close()
        out["neg_mass_error"] = None
    except PlantStepError as exc:
        out["neg_mass_error"] = str(exc)
    try:                                               # a non-unit initial quaternion
        PlantFmu.open(fmu, x0={"xi1_w": 0.5}).close()
        out["x0_error"] = None
    except PlantStepError as exc:
        out["x0_error"] = str(exc)
    with PlantFmu.open(fmu, parameters={"divergence_limit": 2.0}) as plant:    # divergence (spin-up)
        k, ok = 0, True
        while ok and k < 400:
            before = plant.outputs().tolist()
            ok = plant.step(k * 0.005, 0.005, [40.0, 0.0, 40.0, 0.0] + [0.0] * 12)
            k += 1
        out["diverge_ok"], out["diverge_step"] = ok, k
        out["diverge_state_kept"] = plant.outputs().tolist() == before
        out["diverge_messages"] = [list(m) for m in plant.messages]
    return out


def _job_libcosim_sanity(fmu: str) -> dict:
    return _job_libcosim_run(fmu, 2, 0.005)


def _job_changed_tree_run(fmu: str, steps: int, dt: float) -> dict:
    """fmpy_run in a process whose ``dynamics`` is a changed source tree (imported first, as an
    orchestrator would), with where each side's modules came from."""
    import dynamics.aerial_manipulator as host_am

    try:
        host_am.true_assembly(None)
        changed = False
    except RuntimeError:
        changed = True
    out = _job_fmpy_run(fmu, steps, dt)
    out["host_tree_changed"] = changed
    out["host_dynamics"] = host_am.__file__
    out["fmu_dynamics"] = {n: getattr(m, "__file__", None) for n, m in sys.modules.items()
                           if n.startswith("mrs_plant_") and n.endswith(".aerial_manipulator")}
    return out


if __name__ == "__main__":
    sys.path.insert(0, os.environ.get("MRS_TEST_TREE", str(ROOT)))
    try:
        result = globals()[f"_job_{sys.argv[1]}"](**json.loads(sys.argv[2]))
    except BaseException:  # noqa: BLE001 - report, then exit hard
        import traceback

        result = {"worker_error": traceback.format_exc()}
    sys.stdout.write(json.dumps(result) + "\n")
    sys.stdout.flush()
    os._exit(0)
