"""Plant FMU speed: real-time factor through fmpy at hover inputs, where the time goes, and the
ratio to MuJoCo's own C RK4 on the same 9-DOF tree measured in the same run.

    python benchmarks/plant_speed.py [--fmu FMU] [--seconds 60] [--repeats 3]

(MuJoCo is a benchmark-only dependency: ``pip install -e '.[bench]'``; without it the MuJoCo
lines are skipped and the last line is ``plant_rtf``.)

Builds the FMU from the working tree into a temporary folder (unless --fmu is given), then runs
60 simulated seconds at 5 ms communication steps (12 000 steps, step_size 0.5 ms -> 10 RK4
substeps per step) three times through ``cosim.fmu_host.PlantFmu.open`` (fmpy, preallocated ctypes
buffers: one fmi2SetReal of the 16 inputs, fmi2DoStep, one fmi2GetReal of the 52 Real outputs and
one fmi2GetInteger of ``rotor_saturated`` per step, SIGINT/SIGTERM held meanwhile). Prints:

* us per doStep, setReal and getReal (medians of per-call timings), for PlantFmu and for fmpy's
  plain ``FMU2Slave.setReal/getReal`` (which build ctypes arrays on every call);
* the in-process costs: ``Assembly.step(nsub=10)`` (the fast path, docs/dynamics.md Sec. 7) and
  ``Assembly.step_reference`` (the Lagrange-multiplier form), the slave's ``do_step`` called
  directly (no FMI), and us per dynamics evaluation = (step with nsub=20 minus nsub=10) / 40, i.e.
  the slope per RK4 derivative evaluation, without what happens once per call;
* ``plant_rtf`` = simulated / wall time, median of the repeats, and ``plant_rtf_median_step`` =
  5 ms / the median time of one ``PlantFmu.step`` (robust to the preemptions of a shared machine,
  which put a few steps at milliseconds and dominate a wall-time mean);
* MuJoCo (``mujoco`` package) on the same tree: the merged 9-DOF tree of the plant (floating base
  with the UAV and the arm base, three hinges; the same masses, inertias, placements and joint
  friction) as MJCF, ``integrator="RK4"``, ``timestep`` 0.5 ms, contacts off, hover thrust as a
  constant applied force, one ``mj_step(model, data, 10)`` per 5 ms (no Python per stage);
* the same FMU through ``PlantFmu`` bound as the orchestrator binds it (``bind_fmu``, default
  outputs: the 38 states, the residual norm, the energy, rotor_saturated): the multipliers lambda
  and r_lambda are not read, so the FMU does not compute lambda (it does so when read).
Each repeat runs the three back to back; the ratios are those of the median-step real-time
factors of the same repeat, medians over the repeats (the wall-time ratios are printed per
repeat): ``plant_rtf_over_mujoco_every_output`` for ``PlantFmu.open`` (every Real output read, lambda
computed each step), and as the LAST line ``plant_rtf_over_mujoco: R x`` for the orchestrator's
binding, which is what a run pays. MuJoCo's step computes neither multipliers nor energy.

The process ends with ``os._exit`` after flushing (pythonfmu's exit hook, toolchain notes).
Exit status 1 if plant_rtf_median_step < 20.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DT = 0.005
REQUIRED_RTF = 20.0


def _median_us(samples) -> float:
    return statistics.median(samples) * 1e6


def in_process_costs() -> dict:
    from dynamics.aerial_manipulator import hover_thrust, set_plant_loads, true_assembly
    from dynamics.modules import PlantParams
    from fmu_plant.aerial_manipulator_slave import AerialManipulator

    p = PlantParams()
    asm = true_assembly(p)
    L = asm.loads()
    x = asm.initial_state()
    u = np.array([hover_thrust(p)] * 4 + [0.0] * 3)
    set_plant_loads(L, asm, p, u, np.zeros(9))

    def per_call(fn, n=400, reps=7):
        """Median over ``reps`` batches of ``n`` calls (the median, like the FMU timings)."""
        per = []
        for _ in range(reps):
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            per.append((time.perf_counter() - t0) / n)
        return statistics.median(per)

    x0 = x.copy()

    def step(nsub, fn=asm.step):
        x[:] = x0
        fn(x, L, 5e-4, nsub)

    t10, t20 = per_call(lambda: step(10), reps=15), per_call(lambda: step(20), reps=15)
    r10 = per_call(lambda: step(10, asm.step_reference), reps=15)
    r20 = per_call(lambda: step(20, asm.step_reference), reps=15)
    t_loads = per_call(lambda: set_plant_loads(L, asm, p, u, np.zeros(9)), n=100)
    s = AerialManipulator(instance_name="bench")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    n_in = 16
    z = [hover_thrust(p)] * 4 + [0.0] * 12
    s.set_real(list(range(n_in)), z)
    x_start = s._x.copy()

    def slave_step():
        s._x[:] = x_start
        s.do_step(0.0, DT)

    t_slave = per_call(slave_step)
    t_kernel = per_call(lambda: (s._x.__setitem__(slice(None), x_start), s._k.step(5e-4, 10)))
    return {"assembly_step_nsub10_us": t10 * 1e6, "per_eval_us": (t20 - t10) / 40 * 1e6,
            "reference_step_nsub10_us": r10 * 1e6, "reference_per_eval_us": (r20 - r10) / 40 * 1e6,
            "fixed_per_call_us": (t10 - 40 * (t20 - t10) / 40) * 1e6,
            "set_plant_loads_us": t_loads * 1e6, "slave_do_step_us": t_slave * 1e6,
            "slave_kernel_us": t_kernel * 1e6}


def run_plantfmu(fmu: Path, seconds: float) -> dict:
    from dynamics.aerial_manipulator import hover_thrust
    from dynamics.modules import PlantParams
    from cosim.fmu_host import PlantFmu

    n = int(round(seconds / DT))
    z = [hover_thrust(PlantParams())] * 4 + [0.0] * 12
    with PlantFmu.open(fmu) as plant:
        f = plant._fmu
        comp, ivr, ival, ovr, oval = f.component, plant._in_vr, plant._in_val, plant._out_vr, plant._out_val
        ni, no = len(ivr), len(ovr)
        # the FMI calls of PlantFmu.step, instrumented per call
        ts, td, tg = [], [], []
        pc = time.perf_counter
        t_wall = pc()
        for k in range(n):
            a = pc()
            ival[:] = z
            f.fmi2SetReal(comp, ivr, ni, ival)
            b = pc()
            f.fmi2DoStep(comp, k * DT, DT, 1)
            c = pc()
            f.fmi2GetReal(comp, ovr, no, oval)
            d = pc()
            ts.append(b - a), td.append(c - b), tg.append(d - c)
        wall_instr = pc() - t_wall
        # the same, uninstrumented, through the public method: this is plant_rtf
        tp = []
        t0 = pc()
        for k in range(n):
            a = pc()
            plant.step(k * DT, DT, z)
            tp.append(pc() - a)
        wall = pc() - t0
        final_z = plant.output("rho1_z")
    mean = lambda v: statistics.fmean(v) * 1e6  # noqa: E731
    return {"wall_s": wall, "rtf": seconds / wall, "rtf_instrumented": seconds / wall_instr,
            "step_median_us": _median_us(tp), "rtf_median": DT / statistics.median(tp),
            "set_us": _median_us(ts), "do_step_us": _median_us(td), "get_us": _median_us(tg),
            "set_mean_us": mean(ts), "do_step_mean_us": mean(td), "get_mean_us": mean(tg), "rho1_z": final_z}


def run_orchestrator_reads(fmu: Path, seconds: float) -> dict:
    """``PlantFmu.step`` bound as the orchestrator binds it (``cosim.orchestrator``: ``bind_fmu``,
    default outputs): it reads the 38 states, the residual norm, the energy and rotor_saturated,
    not lambda and r_lambda, which the FMU then does not compute (docs/fmu.md, Costs)."""
    from fmpy import read_model_description

    from cosim.fmu_host import PlantFmu, bind_fmu
    from dynamics.aerial_manipulator import hover_thrust
    from dynamics.modules import PlantParams

    n = int(round(seconds / DT))
    z = [hover_thrust(PlantParams())] * 4 + [0.0] * 12
    md = read_model_description(str(fmu))
    with PlantFmu(fmu, md, bind_fmu(md, str(fmu)), {}) as plant:
        tp, pc = [], time.perf_counter
        t0 = pc()
        for k in range(n):
            a = pc()
            plant.step(k * DT, DT, z)
            tp.append(pc() - a)
        wall = pc() - t0
        n_out = len(plant._out_vr)
    return {"wall_s": wall, "rtf": seconds / wall, "step_median_us": _median_us(tp),
            "rtf_median": DT / statistics.median(tp), "n_out": n_out}


def _mj_inertial(params) -> str:
    """MJCF <inertial> of 10 inertial parameters about the body origin (m, m c, I_o)."""
    m = params[0]
    c = np.asarray(params[1:4]) / m
    Io = np.array([[params[4], params[7], params[8]], [params[7], params[5], params[9]], [params[8], params[9], params[6]]])
    Ic = Io - m * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    full = " ".join(f"{v:.17g}" for v in (Ic[0, 0], Ic[1, 1], Ic[2, 2], Ic[0, 1], Ic[0, 2], Ic[1, 2]))
    pos = " ".join(f"{v:.17g}" for v in c)
    return f'<inertial pos="{pos}" mass="{m:.17g}" fullinertia="{full}"/>'


def mujoco_tree_xml() -> str:
    """MJCF of the plant's merged tree: the fixture makes the UAV base and the arm base one body."""
    from dynamics.aerial_manipulator import true_assembly
    from dynamics.modules import PlantParams
    from dynamics.quaternion import from_matrix

    p = PlantParams()
    uav, arm = true_assembly(p).modules
    base = np.asarray(uav.bodies[0].inertia) + np.asarray(arm.bodies[0].inertia)
    children: dict = {}
    for i, b in enumerate(arm.bodies[1:], start=1):
        children.setdefault(b.parent, []).append(i)

    def body_xml(i: int) -> str:
        b = arm.bodies[i]
        quat = " ".join(f"{v:.17g}" for v in from_matrix(np.asarray(b.placement_R).reshape(3, 3)))
        pos = " ".join(f"{v:.17g}" for v in b.placement_p)
        axis = " ".join(f"{v:.17g}" for v in b.axis)
        inner = "".join(body_xml(k) for k in children.get(i, []))
        return (f'<body name="{b.name}" pos="{pos}" quat="{quat}"><joint type="hinge" axis="{axis}" '
                f'damping="{p.joint_friction:.17g}"/>{_mj_inertial(b.inertia)}{inner}</body>')

    kids = "".join(body_xml(k) for k in children.get(0, []))
    return (f'<mujoco model="aerial_manipulator_tree"><option timestep="0.0005" integrator="RK4" '
            f'gravity="0 0 {-p.gravity:.17g}"><flag contact="disable"/></option><worldbody>'
            f'<body name="base"><freejoint/>{_mj_inertial(base)}{kids}</body></worldbody></mujoco>')


def mujoco_same_tree_check() -> float:
    """max |M_MuJoCo - G^T M G| at a bent-arm state: the MJCF is the plant's tree (MuJoCo's free
    joint velocity [world linear, body angular] is the paper's base coordinates; G maps the 9
    minimal velocities onto the 15 of the assembly, dynamics/reduced.c)."""
    import mujoco

    from dynamics.aerial_manipulator import true_assembly
    from dynamics.modules import PlantParams

    asm = true_assembly(PlantParams())
    x = asm.initial_state()
    joints = np.array([0.3, -0.5, 0.7])
    x[asm.qoff[1] + 6:asm.qoff[1] + 9] = joints
    G = np.zeros((asm.nq, 9))
    for m in range(2):
        G[asm.qoff[m]:asm.qoff[m] + 6, 0:6] = np.eye(6)
    G[asm.qoff[1] + 6:asm.qoff[1] + 9, 6:9] = np.eye(3)
    model = mujoco.MjModel.from_xml_string(mujoco_tree_xml())
    data = mujoco.MjData(model)
    data.qpos[7:10] = joints
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    return float(np.max(np.abs(M - G.T @ asm.mass_matrix(x) @ G)))


def run_mujoco(seconds: float) -> dict:
    """MuJoCo's C RK4 on the same tree, 10 substeps of 0.5 ms per 5 ms call."""
    import mujoco

    from dynamics.aerial_manipulator import hover_thrust
    from dynamics.modules import PlantParams

    model = mujoco.MjModel.from_xml_string(mujoco_tree_xml())
    data = mujoco.MjData(model)
    data.xfrc_applied[1, 2] = 4 * hover_thrust(PlantParams())
    nsub = int(round(DT / model.opt.timestep))
    n = int(round(seconds / DT))
    step, pc = mujoco.mj_step, time.perf_counter
    tp = []
    t0 = pc()
    for _ in range(n):
        a = pc()
        step(model, data, nsub)
        tp.append(pc() - a)
    wall = pc() - t0
    return {"wall_s": wall, "rtf": seconds / wall, "nv": model.nv, "z": float(data.qpos[2]),
            "step_median_us": _median_us(tp), "rtf_median": DT / statistics.median(tp)}


def run_plain_fmpy(fmu: Path, seconds: float) -> dict:
    """fmpy's FMU2Slave convenience methods (new ctypes arrays each call) plus getInteger."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from dynamics.aerial_manipulator import hover_thrust
    from dynamics.modules import PlantParams
    from interfaces import contract

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    ivr = [vr[v.name] for v in contract.INPUTS]
    ovr = [vr[v.name] for v in contract.OUTPUTS if v.type == "Real"]
    sat = [vr["rotor_saturated"]]
    d = extract(str(fmu))
    f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plain")
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    z = [hover_thrust(PlantParams())] * 4 + [0.0] * 12
    n = int(round(seconds / DT))
    pc = time.perf_counter
    ts, td, tg, ti = [], [], [], []
    t0 = pc()
    for k in range(n):
        a = pc()
        f.setReal(ivr, z)
        b = pc()
        f.doStep(k * DT, DT)
        c = pc()
        f.getReal(ovr)
        e = pc()
        f.getInteger(sat)
        g = pc()
        ts.append(b - a), td.append(c - b), tg.append(e - c), ti.append(g - e)
    wall = pc() - t0
    f.terminate()
    f.freeInstance()
    import shutil

    shutil.rmtree(d, ignore_errors=True)
    return {"rtf": seconds / wall, "set_us": _median_us(ts), "do_step_us": _median_us(td),
            "get_us": _median_us(tg), "get_int_us": _median_us(ti)}


def _run_repeats(fmu: Path, seconds: float, repeats: int, have_mj: bool):
    """Each repeat: the every-output binding, the orchestrator's binding and (with mujoco) MuJoCo, in turn;
    returns (every-output runs, orchestrator runs, MuJoCo runs, ratios orchestrator / MuJoCo, ratios every
    output / MuJoCo), one entry a repeat."""
    runs, orch, mj, ratios, ratios_all = [], [], [], [], []
    for r in range(repeats):
        res = run_plantfmu(fmu, seconds)
        runs.append(res)
        o = run_orchestrator_reads(fmu, seconds)
        orch.append(o)
        print(f"repeat {r + 1}: PlantFmu as the orchestrator binds it ({o['n_out']} Real outputs read, lambda not): "
              f"median step {o['step_median_us']:.1f} us -> {o['rtf_median']:.1f} x; wall {o['rtf']:.1f} x")
        print(f"repeat {r + 1}: PlantFmu {seconds:g} s simulated in {res['wall_s']:.2f} s -> {res['rtf']:.1f} x wall; "
              f"median step {res['step_median_us']:.1f} us -> {res['rtf_median']:.1f} x; per call (median, instrumented "
              f"run): setReal {res['set_us']:.1f} us, doStep {res['do_step_us']:.1f} us, getReal {res['get_us']:.1f} us")
        if have_mj:
            m = run_mujoco(seconds)
            mj.append(m)
            ratios_all.append(res["rtf_median"] / m["rtf_median"])
            ratios.append(o["rtf_median"] / m["rtf_median"])
            print(f"repeat {r + 1}: MuJoCo RK4 on the same tree (nv {m['nv']}) {seconds:g} s in {m['wall_s']:.2f} s "
                  f"-> {m['rtf']:.1f} x wall; median step {m['step_median_us']:.1f} us -> {m['rtf_median']:.1f} x; "
                  f"ratio of the medians: every output {ratios_all[-1]:.2f}, the orchestrator's {ratios[-1]:.2f}; "
                  f"of the wall times {res['rtf'] / m['rtf']:.2f}, {o['rtf'] / m['rtf']:.2f}")
    return runs, orch, mj, ratios, ratios_all


def _print_summary(runs, orch, mj, ratios, ratios_all, ip) -> float:
    """The medians over the repeats, the breakdown of the median repeat and the last lines; returns the
    median real-time factor from the median step (every output)."""
    rtf = statistics.median(r["rtf"] for r in runs)
    per_step = DT / rtf * 1e6
    mid = sorted(runs, key=lambda r: r["rtf"])[len(runs) // 2]
    ds, st, gt = mid["do_step_mean_us"], mid["set_mean_us"], mid["get_mean_us"]
    per_instr = DT / mid["rtf_instrumented"] * 1e6
    print(f"breakdown (instrumented run of the median repeat, means): {per_instr:.1f} us per step = "
          f"doStep {ds:.1f} + setReal {st:.1f} + getReal {gt:.1f} + host loop and timers {per_instr - ds - st - gt:.1f}; "
          f"doStep ~ kernel {ip['slave_kernel_us']:.1f} + slave Python {ip['slave_do_step_us'] - ip['slave_kernel_us']:.1f} "
          f"(in-process medians, measured earlier) + FMI bridge and drift {ds - ip['slave_do_step_us']:.1f}")
    print("load average after: %.2f %.2f %.2f" % os.getloadavg())
    print(f"kernel-bound ceiling: {DT * 1e6 / ip['slave_kernel_us']:.0f} x (the slave's kernel call alone)")
    print(f"plant_rtf (wall, median of the repeats): {rtf:.1f} x ({per_step:.1f} us per 5 ms step)")
    med = statistics.median(r["rtf_median"] for r in runs)
    if ratios:
        print(f"mujoco_rtf (wall): {statistics.median(m['rtf'] for m in mj):.1f} x; from the median step: "
              f"{statistics.median(m['rtf_median'] for m in mj):.1f} x")
    print(f"plant_rtf_median_step: {med:.1f} x ({DT / med * 1e6:.1f} us per 5 ms step)")
    med_o = statistics.median(r["rtf_median"] for r in orch)
    print(f"plant_rtf_median_step, the orchestrator's outputs: {med_o:.1f} x ({DT / med_o * 1e6:.1f} us per 5 ms step)")
    if ratios:
        print(f"plant_rtf_over_mujoco_every_output (all 52 Real outputs read, lambda computed): "
              f"{statistics.median(ratios_all):.2f} x")
        print(f"plant_rtf_over_mujoco: {statistics.median(ratios):.2f} x")
    return med


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu", type=Path, help="use this FMU instead of building one from the working tree")
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per repeat (default 60)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    tmp = None
    if args.fmu is None:
        from fmu_plant.build import build_fmu

        tmp = tempfile.TemporaryDirectory(prefix="mrs-bench-")
        t0 = time.perf_counter()
        fmu = build_fmu(Path(tmp.name) / "AerialManipulator.fmu", smoke=False).path
        print(f"built {fmu} in {time.perf_counter() - t0:.1f} s")
    else:
        fmu = args.fmu

    print("load average before: %.2f %.2f %.2f (a 2-core machine shared with other jobs slows the kernel)" % os.getloadavg())
    ip = in_process_costs()
    print(f"in-process: Assembly.step(nsub=10) (fast path) {ip['assembly_step_nsub10_us']:.1f} us "
          f"= {ip['per_eval_us']:.2f} us per derivative evaluation x 40 "
          f"+ {ip['fixed_per_call_us']:.1f} us per call (final lambda, state mapping, ctypes)")
    print(f"in-process: Assembly.step_reference(nsub=10) (Lagrange multipliers) {ip['reference_step_nsub10_us']:.1f} us, "
          f"{ip['reference_per_eval_us']:.2f} us per derivative evaluation")
    print(f"in-process: slave do_step (no FMI) {ip['slave_do_step_us']:.1f} us, of which kernel "
          f"{ip['slave_kernel_us']:.1f} us; the slave's input mapping replaces set_plant_loads, which costs {ip['set_plant_loads_us']:.1f} us")

    plain = run_plain_fmpy(fmu, min(args.seconds, 10.0))
    print(f"fmpy FMU2Slave.setReal/doStep/getReal/getInteger: {plain['set_us']:.1f} / {plain['do_step_us']:.1f} / "
          f"{plain['get_us']:.1f} / {plain['get_int_us']:.1f} us per call (median), rtf {plain['rtf']:.1f} x")

    try:
        import mujoco  # noqa: F401 - benchmark-only dependency
        have_mj = True
    except ImportError:
        have_mj = False
        print("mujoco not installed (pip install -e '.[bench]'): no MuJoCo reference in this run")
    if have_mj:
        print(f"MuJoCo model is the plant's tree: max |M_mujoco - G^T M G| = {mujoco_same_tree_check():.2g}")
    runs, orch, mj, ratios, ratios_all = _run_repeats(fmu, args.seconds, args.repeats, have_mj)
    med = _print_summary(runs, orch, mj, ratios, ratios_all, ip)
    sys.stdout.flush()
    if tmp is not None:
        tmp.cleanup()
    if med < REQUIRED_RTF:
        print(f"plant_speed: below the required {REQUIRED_RTF:g} x (see the load average above)", file=sys.stderr)
    return 0 if med >= REQUIRED_RTF else 1


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
