"""Lost messages and the sampled estimators (docs/controller.md, "Lost messages and the sampled
estimators"): a sample that does not end one period of the law's own last command starts a new
period of the disturbance observer's and composite's rows instead of closing one.

The loop knows what the plant received, the law does not: on the true plant without dissipation
and with the law's model exact, the observer's estimate is the Q-filtered rows N^T W_d w of the
disturbance the plant received (tests/test_disturbance_observer.py). Here states and commands are
dropped as a lossy link drops them (the plant holds the last command it got and reports its age;
the law is not stepped for a lost state), and the estimate is compared with the disturbance rows
the plant received, against the same loop without losses.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from controller_service import composite as comp
from controller_service.aerial import AerialManipulatorLaw, ControllerParams
from controller_service.predictor import DelayCompensatedLaw
from cosim.closed_loop import harmonic_disturbance, plant_inputs
from dynamics import aerial_manipulator as am
from dynamics.modules import PlantParams

PLANT = PlantParams(damping_force=0.0, damping_torque=0.0, joint_friction=0.0)
THETA_TRUE = tuple(PLANT.theta_true())
LOST_STATES = {97, 211, 212, 340}          # the law never sees these states
LOST_COMMANDS = {150, 151, 152, 275, 420}  # the law's answers to these never reach the plant
GAP = 4                                    # the longest run of samples without a measurement, plus one


def _fly(lossy: bool, rule: bool = True, n: int = 500):
    """(max |d_hat - F| over the samples >= 100 the law stepped on, the steps at which the law's
    rows were reseeded). F: the disturbance rows N^T W_d w the plant received, through the
    observer's Q-filter (D3), sample by sample. ``rule`` False: the estimators close a period at
    every sample, as before the rule."""
    p = ControllerParams(adaptation="off", theta_hat0=THETA_TRUE, disturbance_observer="on")
    pred = DelayCompensatedLaw(AerialManipulatorLaw(p, PLANT))
    ws = pred.workspace()
    tru = am.true_assembly(PLANT)
    loads, x, st = tru.loads(), tru.initial_state(), pred.initial_state()
    a = 1.0 - np.exp(-p.disturbance_observer_rad_s * p.h)
    applied, cmd_step = None, -1
    F = np.zeros(comp.N_FREE)
    worst, reseeds, hist = 0.0, [], []
    for k in range(n):
        t = k * p.h
        if not (lossy and k in LOST_STATES):
            age = k - cmd_step if cmd_step >= 0 else 0
            if not pred._one_period_of_last_command(st, k, age):
                reseeds.append(k)
                if not rule:
                    age = 1
                    st = dataclasses.replace(st, sent=st.sent + ((k - 1, st.sent[-1][1]),))
            u, st, _ = pred.step(t, x, st, k, age, ws)
            if k >= 100:
                worst = max(worst, float(np.max(np.abs(st.law.dob.d_hat - F))))
            if not (lossy and k in LOST_COMMANDS):
                applied, cmd_step = u, k
        w = harmonic_disturbance(t)
        N = comp.free_basis(np.array(ws.law.terms(x)[2], copy=True))
        F = F + a * (N.T @ am.disturbance_jacobian_T(tru, x) @ w - F)   # the estimate at k+1 is of [t_k, t_k+1]
        hist.append(F.copy())
        act, dist = plant_inputs(p.variant, applied, w)
        am.set_plant_loads(loads, tru, PLANT, act, dist)
        assert tru.step(x, loads, 0.5e-3, int(round(p.h / 0.5e-3))) is not None
    return worst, reseeds, max(float(np.max(np.abs(b - a_))) for a_, b in zip(hist, hist[GAP:]))


def test_lost_states_and_commands_start_new_periods_and_the_estimate_stays_on_the_disturbance():
    """Each gap starts a new period; the estimate then holds (no measurement: Sinopoli et al. 2004),
    so it lags the received disturbance by at most what the filtered rows move over a gap, while
    closing a period across the gap (the code before the rule) puts the gap's error into it."""
    clean, none, _ = _fly(lossy=False)
    lossy, reseeds, moved = _fly(lossy=True)
    before, _, _ = _fly(lossy=True, rule=False)
    print(f"max |d_hat - F|: no loss {clean:.3g}, loss {lossy:.3g} (F moves {moved:.3g} over {GAP} periods), "
          f"loss without the rule {before:.3g}")
    assert none == []
    # a new period after each gap: the first state after a lost state, the state after a lost command
    after_lost_state = {k + 1 for k in LOST_STATES if k + 1 not in LOST_STATES}
    after_lost_command = {k + 1 for k in LOST_COMMANDS}
    assert set(reseeds) == after_lost_state | after_lost_command
    assert lossy <= moved + 3.0 * clean
    assert before >= 10.0 * lossy
