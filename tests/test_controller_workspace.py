"""The law is immutable and its scratch lives in a workspace (Model/Data split, conventions.md 1):
one law instance stepped for two runs at once gives each run the numbers a law of its own gives,
whether the runs interleave sample by sample or step in two threads, Python and compiled."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from controller_service.aerial import AerialManipulatorLaw
from interfaces.contract import state_slice
from interfaces.controller_params import ControllerParams

XI1 = state_slice("xi1")
N_STEPS = 20


def _states(law, seed: int, n: int = N_STEPS) -> list:
    """Plausible measurements near the initial state (seeded), one per sample."""
    rng = np.random.default_rng(seed)
    x0 = law.asm.initial_state()
    out = []
    for _ in range(n):
        x = x0 + rng.normal(0.0, 0.02, x0.shape)
        q = x[XI1]
        x[XI1] = q / np.linalg.norm(q)
        out.append(x)
    return out


CASES = [("python", False, ControllerParams()), ("native", True, ControllerParams()),
         ("python composite", False, ControllerParams(adaptation="composite")),
         ("python fully actuated", False, ControllerParams(variant="fully_actuated"))]


def _law(native, params):
    return AerialManipulatorLaw(params, native=native)


def _alone(native, params, xs):
    law = _law(native, params)
    st, us = law.initial_state(), []
    for k, x in enumerate(xs):
        u, st, _ = law.step(k * law.h, x, st, law.workspace())
        us.append(u)
    return np.array(us), st.theta_hat


@pytest.mark.parametrize("name,native,params", CASES, ids=[c[0] for c in CASES])
def test_interleaved_runs_on_one_law_equal_separate_laws(name, native, params):
    law = _law(native, params)
    assert law.backend == ("native" if native else "python")
    xa, xb = _states(law, 1), _states(law, 2)
    ref_a, ref_b = _alone(native, params, xa), _alone(native, params, xb)
    before = {k: id(v) for k, v in vars(law).items()}
    wa, wb = law.workspace(), law.workspace()
    sa, sb = law.initial_state(), law.initial_state()
    ua, ub = [], []
    for k in range(N_STEPS):
        u, sa, _ = law.step(k * law.h, xa[k], sa, wa)
        ua.append(u)
        u, sb, _ = law.step(k * law.h, xb[k], sb, wb)
        ub.append(u)
    np.testing.assert_array_equal(np.array(ua), ref_a[0])
    np.testing.assert_array_equal(np.array(ub), ref_b[0])
    np.testing.assert_array_equal(sa.theta_hat, ref_a[1])
    np.testing.assert_array_equal(sb.theta_hat, ref_b[1])
    # stepping assigned nothing on the law (no attribute added or rebound)
    assert {k: id(v) for k, v in vars(law).items()} == before


@pytest.mark.parametrize("native", [False, True], ids=["python", "native"])
def test_two_threads_on_one_law_equal_separate_laws(native):
    """The compiled calls release the GIL, so two threads really overlap inside a step."""
    params = ControllerParams()
    law = _law(native, params)
    xs = [_states(law, s) for s in (3, 4)]
    refs = [_alone(native, params, x) for x in xs]
    out = [None, None]

    def run(i):
        ws, st, us = law.workspace(), law.initial_state(), []
        for k, x in enumerate(xs[i]):
            u, st, _ = law.step(k * law.h, x, st, ws)
            us.append(u)
        out[i] = (np.array(us), st.theta_hat)

    threads = [threading.Thread(target=run, args=(i,)) for i in (0, 1)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for (u, th_hat), (u_ref, th_ref) in zip(out, refs):
        np.testing.assert_array_equal(u, u_ref)
        np.testing.assert_array_equal(th_hat, th_ref)


def _arm_states(seed: int, n: int = N_STEPS) -> list:
    """Plausible arm measurements near rest (seeded): joint angles and rates, the base at rest."""
    from controller_service.arm import arm_initial_state

    rng = np.random.default_rng(seed)
    return [arm_initial_state(rng.normal(0.0, 0.3, 3), rng.normal(0.0, 0.3, 3)) for _ in range(n)]


def test_interleaved_arm_runs_on_one_law_equal_separate_laws():
    """The fixed-base arm's law (controller_service/arm.py) keeps its scratch in an ArmWorkspace too."""
    from controller_service.arm import ArmLaw, ArmParams

    xs = [_arm_states(5), _arm_states(6)]

    def alone(x_run):
        law = ArmLaw(ArmParams())
        st, ws, us = law.initial_state(), law.workspace(), []
        for k, x in enumerate(x_run):
            u, st, _ = law.step(k * law.h, x, st, ws)
            us.append(u)
        return np.array(us), st.theta_hat

    refs = [alone(x) for x in xs]
    law = ArmLaw(ArmParams())
    before = {k: id(v) for k, v in vars(law).items()}
    ws, st, us = [law.workspace(), law.workspace()], [law.initial_state(), law.initial_state()], [[], []]
    for k in range(N_STEPS):
        for i in (0, 1):
            u, st[i], _ = law.step(k * law.h, xs[i][k], st[i], ws[i])
            us[i].append(u)
    for i in (0, 1):
        np.testing.assert_array_equal(np.array(us[i]), refs[i][0])
        np.testing.assert_array_equal(st[i].theta_hat, refs[i][1])
    assert np.max(np.abs(refs[0][1] - refs[1][1])) > 0, "the two runs must differ for the test to mean anything"
    assert {k: id(v) for k, v in vars(law).items()} == before
    # the model terms of one caller (views of its workspace) survive another caller's step
    m = law.model(xs[0][0], st[0].theta_hat, copy=False, ws=ws[0])
    kept = (m.Mk.copy(), m.Hk.copy(), m.Jd_lam.copy())
    law.step(0.0, xs[1][1], st[1], ws[1])
    for now, then in zip((m.Mk, m.Hk, m.Jd_lam), kept):
        np.testing.assert_array_equal(now, then)
