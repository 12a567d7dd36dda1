"""In-process closed loop: the true plant model and the controller stepped together.

The plant (dynamics, spec section 2) is integrated with RK4 at ``plant_step`` under zero-order-hold
inputs over each control period; the disturbance is sampled at the start of each period (the HIL
orchestrator feeds it to the FMU the same way, so both paths compute the same numbers).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from dynamics import aerial_manipulator as am
from dynamics.modules import PlantParams

from interfaces.contract import N_X, plant_inputs
from interfaces.controller_params import ControllerParams
from controller_service.laws import bound_step, make_law


def harmonic_disturbance(t: float) -> np.ndarray:
    """Spec 2.5: s(t) = sin 5t + sin 7.5t + sin 10t; w = [s 1_3, 0.5 s 1_3, 0.05 s 1_3]."""
    s = np.sin(5 * t) + np.sin(7.5 * t) + np.sin(10 * t)
    return np.concatenate([s * np.ones(3), 0.5 * s * np.ones(3), 0.05 * s * np.ones(3)])


@dataclass
class Trace:
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    theta_hat: np.ndarray
    position_error: np.ndarray
    joint_error: np.ndarray
    attitude_error: np.ndarray
    hg: np.ndarray
    flags: np.ndarray
    residual: np.ndarray
    eps_norm: np.ndarray
    wall_s: float
    s_W: float
    failed: Optional[str] = None


def run_closed_loop(ctrl: ControllerParams, duration_s: float, plant: Optional[PlantParams] = None,
                    disturbance: Optional[Callable[[float], np.ndarray]] = None, plant_step: float = 0.5e-3,
                    x0: Optional[np.ndarray] = None, progress: Optional[Callable[[float], None]] = None) -> Trace:
    plant = plant or PlantParams()
    law = make_law(ctrl, plant)
    asm = am.true_assembly(plant)
    loads = asm.loads()
    h = ctrl.h
    nsub = int(round(h / plant_step))
    if abs(nsub * plant_step - h) > 1e-9 * h:
        raise ValueError(f"plant_step = {plant_step} must divide the control period {h}")
    x = asm.initial_state() if x0 is None else np.array(x0, float)
    st = law.initial_state()
    step = bound_step(law)     # law.step with its scratch bound (an RD2 law's workspace)
    n = int(round(duration_s / h))
    nu = 9 if ctrl.variant == "fully_actuated" else 7
    T = np.zeros(n); X = np.zeros((n, N_X)); U = np.zeros((n, nu)); TH = np.zeros((n, 4))
    PE = np.zeros((n, 3)); JE = np.zeros((n, 3)); AE = np.zeros((n, 3)); HG = np.zeros(n); FL = np.zeros(n, int); RES = np.zeros(n); EPS = np.zeros(n)
    t0 = time.perf_counter()
    failed = None
    k = 0
    for k in range(n):
        t = k * h
        try:
            u, st, tel = step(t, x, st)
        except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
            failed = f"controller failed at t = {t:.3f} s: {exc}"
            break
        w = disturbance(t) if disturbance else np.zeros(9)
        act, dist = plant_inputs(ctrl.variant, u, w)
        T[k], X[k], U[k], TH[k] = t, x, u, tel.theta_hat
        PE[k], JE[k], AE[k], HG[k], FL[k], EPS[k] = tel.position_error, tel.joint_error, tel.attitude_error, tel.hg, tel.flags, tel.eps_norm
        am.set_plant_loads(loads, asm, plant, act, dist)
        if asm.step(x, loads, plant_step, nsub) is None or np.max(np.abs(x)) > 1e6:
            failed = f"plant diverged at t = {t:.3f} s"
            break
        RES[k] = asm.residual_norm(x)
        if progress and k % 200 == 0:
            progress(t)
    m = k + 1 if failed is None else k
    sl = slice(0, m)
    return Trace(T[sl], X[sl], U[sl], TH[sl], PE[sl], JE[sl], AE[sl], HG[sl], FL[sl], RES[sl], EPS[sl],
                 time.perf_counter() - t0, getattr(law, "s_W", float("nan")), failed)


def steady_state_metrics(tr: Trace, start_s: float) -> dict:
    sel = tr.t >= start_s
    if not np.any(sel):
        sel = slice(None)
    rms = lambda a: float(np.sqrt(np.mean(np.sum(a[sel] ** 2, axis=1))))
    return {
        "rms_track_position_error_m": rms(tr.position_error),
        "rms_track_joint_error_rad": rms(tr.joint_error),
        "rms_track_attitude_error_rad": rms(tr.attitude_error),
        "max_track_joint_error_rad": float(np.max(np.linalg.norm(tr.joint_error[sel], axis=1))),
    }
