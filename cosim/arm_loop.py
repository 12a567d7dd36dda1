"""The fixed-base arm in closed loop with the true plant (the arm with the payload of docs/model.md
section 2.4): the controller package holds only the law and its nominal model.

:func:`run_arm_closed_loop` steps :class:`controller_service.arm.ArmLaw` against the true arm (RK4 at
``plant_step``, zero-order hold over the control period, joint friction on or off).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from controller_service.arm import I_DELTA, N_X, ArmLaw, ArmParams, arm_initial_state, fixed_arm_assembly
from dynamics.modules import PlantParams


def arm_theta_true(p: PlantParams) -> np.ndarray:
    """The payload of spec 2.4 on [theta_m1, theta_m2, theta_i] (exact)."""
    return p.theta_true()[1:]



def joint_disturbance(t: float) -> np.ndarray:
    """Spec 2.5's joint-torque disturbance w_2tau = 0.05 s(t) 1_3."""
    s = np.sin(5 * t) + np.sin(7.5 * t) + np.sin(10 * t)
    return 0.05 * s * np.ones(3)


@dataclass
class ArmTrace:
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    theta_hat: np.ndarray
    e_I: np.ndarray
    joint_error: np.ndarray
    joint_rate_error: np.ndarray
    hg: np.ndarray
    G_scale: np.ndarray
    flags: np.ndarray
    residual: np.ndarray
    wall_s: float
    failed: Optional[str] = None


def run_arm_closed_loop(params: ArmParams, duration_s: float, plant: Optional[PlantParams] = None,
                        payload: bool = True, friction: bool = False,
                        disturbance: Optional[Callable[[float], np.ndarray]] = None,
                        x0: Optional[np.ndarray] = None, plant_step: float = 0.5e-3,
                        record_every: int = 1, residual_every: int = 10, law: Optional[ArmLaw] = None,
                        progress: Optional[Callable[[float], None]] = None) -> ArmTrace:
    """The true arm (payload of spec 2.4 unless ``payload=False``; joint friction of spec 2.2 if
    ``friction``) integrated by RK4 at ``plant_step`` under the law's torques held over each control
    period; ``disturbance(t)`` (3 joint torques) sampled at the start of each period. Every
    ``record_every``-th sample is recorded; the constraint residual is evaluated at every
    ``residual_every``-th recorded sample and held in between (it costs a model evaluation)."""
    plant = plant or PlantParams()
    law = law or ArmLaw(params, plant)
    asm = fixed_arm_assembly(plant, payload=payload)
    loads = asm.loads()
    h = params.h
    nsub = int(round(h / plant_step))
    if nsub < 1 or abs(nsub * plant_step - h) > 1e-9 * h:
        raise ValueError(f"plant_step = {plant_step} must divide the control period {h}")
    x = arm_initial_state() if x0 is None else np.array(x0, float)
    st, ws = law.initial_state(), law.workspace()
    loads.clear()
    loads.damping[:] = 0.0
    if friction:
        loads.damping[I_DELTA] = plant.joint_friction
    n = int(round(duration_s / h))
    m = (n + record_every - 1) // record_every
    T = np.zeros(m); X = np.zeros((m, N_X)); U = np.zeros((m, 3)); TH = np.zeros((m, 3)); EI = np.zeros((m, 3))
    JE = np.zeros((m, 3)); JD = np.zeros((m, 3)); HG = np.zeros(m); GS = np.zeros(m); FL = np.zeros(m, int); RES = np.zeros(m)
    failed = None
    j = 0
    t0 = time.perf_counter()
    for k in range(n):
        t = k * h
        try:
            u, st, tel = law.step(t, x, st, ws)
        except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
            failed = f"controller failed at t = {t:.3f} s: {exc}"
            break
        w = disturbance(t) if disturbance else 0.0
        if k % record_every == 0:
            T[j], X[j], U[j], TH[j], EI[j] = t, x, u, tel.theta_hat, tel.e_I
            JE[j], JD[j], HG[j], GS[j], FL[j] = tel.joint_error, tel.joint_rate_error, tel.hg, tel.G_scale, tel.flags
        loads.gen_force[I_DELTA] = u + w
        if asm.step(x, loads, plant_step, nsub) is None or np.max(np.abs(x)) > 1e6:
            failed = f"plant diverged at t = {t:.3f} s"
            break
        if k % record_every == 0:
            if j % residual_every == 0:
                res_last = asm.residual_norm(x)
            RES[j] = res_last
            j += 1
        if progress and k % 1000 == 0:
            progress(t)
    sl = slice(0, j)
    return ArmTrace(T[sl], X[sl], U[sl], TH[sl], EI[sl], JE[sl], JD[sl], HG[sl], GS[sl], FL[sl], RES[sl],
                    time.perf_counter() - t0, failed)
