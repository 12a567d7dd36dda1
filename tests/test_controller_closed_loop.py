"""The aerial manipulator in the in-process closed loop (cosim.closed_loop): short runs.

The paper scenario's long checks (60 s, disturbed) belong to the scenario runner; these are the
fast properties every change must keep.
"""
import numpy as np
import pytest

from controller_service.aerial import FLAG_SATURATED, ControllerParams
from cosim.closed_loop import run_closed_loop
from dynamics.modules import PlantParams

P = PlantParams()
HOVER = dict(a_A=(0.0, 0.0, 0.0), omega_c=(0.0, 0.0, 0.0))  # every reference constant at x(0)


@pytest.fixture(scope="module")
def adaptive_run():
    """Multi-loop, undisturbed, projected adaptation from theta_hat(0) = 0, paper reference, 4 s."""
    return run_closed_loop(ControllerParams(), 4.0, P)


def test_multiloop_adaptive_run_completes(adaptive_run):
    tr = adaptive_run
    assert tr.failed is None
    assert tr.t[-1] == pytest.approx(4.0 - 1 / 200)
    assert np.all(np.isfinite(tr.x))


def test_multiloop_thrusts_within_rotor_limits(adaptive_run):
    u_f = adaptive_run.u[:, 0:4]
    assert u_f.min() >= P.thrust_min - 1e-12
    assert u_f.max() <= P.thrust_max + 1e-12
    # with the smooth start the 2 m initial offset (r_x(0) = 2 m, x(0) = 0) is taken up without
    # saturating; without it the limits are reached and the desaturation hands control back
    sat = (adaptive_run.flags & FLAG_SATURATED) != 0
    assert not np.any(sat)
    hard = run_closed_loop(ControllerParams(reference_blend_s=0.0), 2.0, P)
    sat = (hard.flags & FLAG_SATURATED) != 0
    assert np.any(sat[hard.t < 0.2]) and not np.any(sat[hard.t > 1.0])
    assert hard.u[:, 0:4].min() >= P.thrust_min - 1e-12 and hard.u[:, 0:4].max() <= P.thrust_max + 1e-12


def test_paper_disturbed_scenario_60s():
    """Issue acceptance 3 (in-process, true plant, spec 2.5 disturbance, adaptation on, 60 s):
    errors and estimate bounded, thrusts in [0, 40] N, joint torques below 2 N m over the whole
    run (Fig 5) with a margin (the prototype's peak was 1.84 N m), steady-state errors below the
    prototype's (spec 3.0)."""
    from cosim.closed_loop import harmonic_disturbance, steady_state_metrics
    tr = run_closed_loop(ControllerParams(), 60.0, P, disturbance=harmonic_disturbance)
    assert tr.failed is None
    u = tr.u
    assert u[:, 0:4].min() >= P.thrust_min and u[:, 0:4].max() <= P.thrust_max
    assert np.abs(u[:, 4:7]).max() < 1.6
    m = steady_state_metrics(tr, 30.0)
    # spec 3.0's yardsticks (a prototype run): joint-error norm 0.19 rad RMS, position 0.027 m RMS
    assert m["rms_track_position_error_m"] < 0.027 and m["rms_track_joint_error_rad"] < 0.19 and m["rms_track_attitude_error_rad"] < 0.1
    b = np.asarray(ControllerParams().theta_bounds)
    assert np.all(tr.theta_hat >= b[:, 0]) and np.all(tr.theta_hat <= b[:, 1])
    # bounded, not growing: the last 10 s no worse than the 10 s before
    je = np.linalg.norm(tr.joint_error, axis=1)
    assert je[tr.t >= 50].max() < 1.5 * je[(tr.t >= 40) & (tr.t < 50)].max()


def test_multiloop_estimate_within_bounds(adaptive_run):
    b = np.asarray(ControllerParams().theta_bounds)
    th = adaptive_run.theta_hat
    assert np.all(th >= b[:, 0] - 1e-15) and np.all(th <= b[:, 1] + 1e-15)


def test_multiloop_errors_bounded(adaptive_run):
    tr = adaptive_run
    pe = np.linalg.norm(tr.position_error, axis=1)
    je = np.linalg.norm(tr.joint_error, axis=1)
    ae = np.linalg.norm(tr.attitude_error, axis=1)
    assert pe.max() <= 2.0 + 1e-9          # never further than the initial 2 m offset
    assert pe[tr.t > 3.0].max() < 1.0      # and closing in
    assert je.max() < 1.0 and ae.max() < 1.0
    assert np.max(np.abs(tr.residual)) < 1e-9


@pytest.mark.parametrize("variant", ["fully_actuated", "underactuated"])
def test_hover_with_true_theta_has_zero_error(variant):
    """Exact property: the true theta in the model, no disturbance, a constant reference equal to
    x(0) (hover): the feed-forward holds the plant at rest, so the control error stays zero (to
    rounding), in both variants."""
    c = ControllerParams(variant=variant, theta_hat0=tuple(P.theta_true()), adaptation="off", **HOVER)
    tr = run_closed_loop(c, 2.0, P)
    assert tr.failed is None
    for err in (tr.position_error, tr.joint_error, tr.attitude_error):
        assert np.max(np.abs(err)) < 1e-12
    assert np.max(np.abs(tr.x[:, :30])) < 1e-12   # q and q_dot stay at x(0)


def test_hover_with_nominal_model_is_not_exact():
    """Control for the exactness test: with theta_hat = 0 (model without theta_M and payload) and
    adaptation off, the same hover does leave the set point."""
    c = ControllerParams(variant="fully_actuated", adaptation="off", **HOVER)
    tr = run_closed_loop(c, 1.0, P)
    assert tr.failed is None
    assert np.max(np.abs(tr.position_error)) > 1e-3


@pytest.mark.parametrize("model", ["exact", "adaptive"])
def test_robust_term_lowers_joint_error(model):
    """Fig 6's ordering, paired over time shifts of the disturbance (a single run cannot order c_w:
    docs/controller.md): c_w = 0 -> 0.1 -> 0.2 lowers the joint-error RMS at every shift, with the
    exact model and no adaptation, and with the default adaptive law (the outer loop's robust term
    on its position rows). Short version of benchmarks/cw_ensemble.py (3 shifts, 20 s)."""
    from cosim.closed_loop import harmonic_disturbance, steady_state_metrics
    over = dict(adaptation="off", theta_hat0=tuple(P.theta_true())) if model == "exact" else {}
    for phi in (0.0, 1.0, 2.0):
        rms = []
        for c_w in (0.0, 0.1, 0.2):
            tr = run_closed_loop(ControllerParams(c_w=c_w, **over), 20.0, P,
                                 disturbance=lambda t: harmonic_disturbance(t + phi))
            assert tr.failed is None
            rms.append(steady_state_metrics(tr, 10.0)["rms_track_joint_error_rad"])
        assert rms[0] > rms[1] > rms[2], (phi, rms)
