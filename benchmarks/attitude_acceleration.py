"""The attitude reference's UAV acceleration (``attitude_reference_acceleration``): errors and rate.

    python benchmarks/attitude_acceleration.py [--duration 60] [--phi 0] [--workers 2]
                                               [--set KEY=VALUE ...] [--plot OUT.png]

In process (true plant, 200 Hz, the paper scenario, ``adaptation: composite`` unless ``--set``
says otherwise), the Python law, undisturbed and disturbed (spec 2.5, shifted by ``--phi``), for
``attitude_reference_acceleration`` = ``thrust`` (default) and ``uav_model``:

* position and attitude RMS over t >= duration / 2;
* the consistency of the attitude reference's rate: RMS over t >= duration / 2 of
  ``w_r - w_fd``, with ``w_r`` the analytic body rate the inner loop tracks and ``w_fd`` the
  central difference of the sampled reference quaternions, ``2 vec(conj(xi_r,k-1) xi_r,k+1) / 2h``
  (the rate the reference actually moves at). The reference of each sample is recorded by wrapping
  the Python law's ``_attitude_reference`` in the worker process (instrumentation only).

``--payloads N`` also flies N payloads drawn at random (seed 2026: mass 0.1-0.5 kg, offset 0-0.05 m,
theta_M 1-4 kg, as tests/test_controller_composite.py draws them), disturbed at ``--phi``, and prints
their joint / position RMS and theta_M error per mode.

``--plot`` draws the position and attitude error norms of the four runs against time. The LAST
line is ``position_rms_ratio_disturbed: r x``: disturbed position RMS of ``uav_model`` over
``thrust``.
"""
from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ["MRS_COSIM_PYTHON_LAW"] = "1"      # the Python law, whose attitude reference is recorded
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from figure_file import save_figure  # noqa: E402

MODES = ("thrust", "uav_model")


def _rate_mismatch(xi: np.ndarray, w: np.ndarray, h: float, sel: np.ndarray) -> float:
    """RMS of w_r - (central difference of xi_r) over the samples ``sel`` (interior only)."""
    from dynamics.quaternion import qconj, qmul
    d = []
    for k in np.flatnonzero(sel):
        if 0 < k < len(xi) - 1:
            a, b = xi[k - 1], xi[k + 1]
            b = b if np.dot(a, b) >= 0 else -b
            d.append(w[k] - qmul(qconj(a), b)[1:] / h)
    return float(np.sqrt(np.mean(np.sum(np.square(d), axis=1))))


def _run(args):
    """(mode, disturbed, failed, t, |e_pos|, |e_att|, pos RMS, att RMS, rate mismatch RMS)."""
    mode, disturbed, over, duration, phi = args
    import dataclasses
    from controller_service import aerial
    from cosim.closed_loop import harmonic_disturbance, run_closed_loop
    rec = []
    orig = aerial.AerialManipulatorLaw._attitude_reference

    def recorded(self, *a, **k):
        r = orig(self, *a, **k)
        rec.append((r.xi_r.copy(), r.w_r.copy()))
        return r

    aerial.AerialManipulatorLaw._attitude_reference = recorded
    p = dataclasses.replace(aerial.ControllerParams(), **dict(dict(adaptation="composite"), **over),
                            attitude_reference_acceleration=mode)
    dist = (lambda t: harmonic_disturbance(t + phi)) if disturbed else None
    tr = run_closed_loop(p, duration, disturbance=dist)
    ep = np.linalg.norm(tr.position_error, axis=1)
    ea = np.linalg.norm(tr.attitude_error, axis=1)
    sel = tr.t >= duration / 2
    if tr.failed or not np.any(sel):
        return mode, disturbed, tr.failed or "too short", tr.t, ep, ea, np.nan, np.nan, np.nan
    xi = np.array([r[0] for r in rec[:len(tr.t)]])
    w = np.array([r[1] for r in rec[:len(tr.t)]])
    rms = lambda e: float(np.sqrt(np.mean(e[sel] ** 2)))
    return mode, disturbed, None, tr.t, ep, ea, rms(ep), rms(ea), _rate_mismatch(xi, w, p.h, sel)


def _loop_gain(over: dict):
    """The algebraic loop an angular-acceleration term would close, at x(0) with theta_hat = theta_true:
    (C, Gw, rho): C = d rho1_ddot / d omega1_dot of the model's momentum rows (3 x 3, m), Gw = d wd_r /
    d acc of the analytic attitude reference (3 x 3, by central differences of the law's own
    ``_attitude_reference``) and rho the spectral radius of Gw C (the loop's gain; > 1: it diverges)."""
    import dataclasses
    from controller_service import aerial_acceleration as acc_mod
    from controller_service.aerial import AerialManipulatorLaw, ControllerParams, _inv_spd
    from controller_service.rd2 import constrained_inverse
    from dynamics import aerial_manipulator as am
    from dynamics.modules import PlantParams
    th = PlantParams().theta_true()
    p = dataclasses.replace(ControllerParams(), **dict(dict(adaptation="composite"), **over))
    law = AerialManipulatorLaw(p, native=False)
    x = am.true_assembly(law.plant).initial_state()
    st = dataclasses.replace(law.initial_state(), theta_hat=np.asarray(th, float))
    mt = law._model(law.workspace(), x, st.theta_hat)
    Minv = _inv_spd(mt.M)
    rp, rj, ryaw, _ = law._references(0.0, x, st, 4)
    res1, eP1, eD1 = law._outer_loop(x, st, mt, Minv, constrained_inverse(Minv, mt.J), rp, rj)
    mhat = law.m_nominal + float(np.sum(th[:3]))
    force = np.array([0.0, 0.0, mhat * law.plant.gravity])
    a0 = acc_mod.uav_model_acceleration(mt.M, mt.H, mt.J, mt.Jd, force, np.zeros(3), rj[2])
    C = np.column_stack([acc_mod.uav_model_acceleration(mt.M, mt.H, mt.J, mt.Jd, force, e, rj[2]) - a0
                         for e in np.eye(3)])
    d = 1e-4
    Gw = np.column_stack([(law._attitude_reference(x, st, res1, eP1, eD1, rp, ryaw, a0 + d * e).wd_r
                           - law._attitude_reference(x, st, res1, eP1, eD1, rp, ryaw, a0 - d * e).wd_r) / (2 * d)
                          for e in np.eye(3)])
    return C, Gw, float(np.max(np.abs(np.linalg.eigvals(Gw @ C))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--phi", type=float, default=0.0, help="time shift of the disturbance (s)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override (all runs)")
    ap.add_argument("--plot", type=Path, default=None, metavar="OUT.png")
    ap.add_argument("--payloads", type=int, default=0, metavar="N", help="also N random payloads (disturbed)")
    a = ap.parse_args(argv)
    from disturbance_phase import parse_overrides
    over = parse_overrides(ap, a.set)
    if "attitude_reference_acceleration" in over:
        ap.error("the script compares attitude_reference_acceleration itself; do not --set it")
    jobs = [(m, d, over, a.duration, a.phi) for d in (False, True) for m in MODES]
    with ProcessPoolExecutor(max(1, a.workers)) as ex:
        res = list(ex.map(_run, jobs))
    print(f"{a.duration:g} s runs, window t >= {a.duration / 2:g} s, phi = {a.phi:g} s, overrides "
          f"{dict(dict(adaptation='composite'), **over)}")
    C, Gw, rho = _loop_gain(over)
    print(f"  at x(0): d rho1_ddot / d omega1_dot (m) rows {np.array2string(C, precision=4)}; d wd_r / d acc "
          f"(rad/m) rows {np.array2string(Gw, precision=2)}; loop gain {rho:.3f} (an omega1_dot term in uav_model "
          "closes this loop, > 1 diverges)")
    for r in res:
        cond = "disturbed" if r[1] else "undisturbed"
        if r[2]:
            print(f"  {r[0]:10s} {cond:12s} FAILED: {r[2]}")
            continue
        print(f"  {r[0]:10s} {cond:12s} position RMS {r[6]:.4f} m, attitude RMS {r[7]:.4f} rad, "
              f"reference rate - its sampled derivative RMS {r[8]:.4f} rad/s")
    if a.payloads > 0:
        _payloads(a.payloads, over, a.duration, a.phi, a.workers)
    if a.plot is not None:
        _plot(a.plot, res, a.phi)
    pos = {(r[0], r[1]): r[6] for r in res}
    print(f"position_rms_ratio_disturbed: {pos[('uav_model', True)] / pos[('thrust', True)]:.3f} x")
    return 0


def _payload_run(args):
    """(mode, payload mass, offset, theta_M, failed, joint RMS, position RMS, theta_M relative error)."""
    mode, over, duration, phi, plant = args
    import dataclasses
    from controller_service.aerial import ControllerParams
    from cosim.closed_loop import harmonic_disturbance, run_closed_loop, steady_state_metrics
    p = dataclasses.replace(ControllerParams(), **dict(dict(adaptation="composite"), **over),
                            attitude_reference_acceleration=mode)
    tr = run_closed_loop(p, duration, plant=plant, disturbance=lambda t: harmonic_disturbance(t + phi))
    head = (mode, plant.payload_mass, plant.payload_offset, plant.theta_M)
    if tr.failed:
        return head + (tr.failed, np.nan, np.nan, np.nan)
    m = steady_state_metrics(tr, duration / 2)
    th_M = float(tr.theta_hat[tr.t >= duration / 2, 0].mean())
    return head + (None, m["rms_track_joint_error_rad"], m["rms_track_position_error_m"], (th_M - plant.theta_M) / plant.theta_M)


def _payloads(n: int, over: dict, duration: float, phi: float, workers: int) -> None:
    from dynamics.modules import PlantParams
    rng = np.random.default_rng(2026)
    plants = [PlantParams(payload_mass=rng.uniform(0.1, 0.5), payload_offset=rng.uniform(0.0, 0.05),
                          theta_M=rng.uniform(1.0, 4.0)) for _ in range(n)]
    jobs = [(m, over, duration, phi, pl) for pl in plants for m in MODES]
    with ProcessPoolExecutor(max(1, workers)) as ex:
        res = list(ex.map(_payload_run, jobs))
    print(f"random payloads, disturbed at phi = {phi:g} s (joint rad / position m / theta_M error):")
    for r in res:
        what = f"FAILED: {r[4]}" if r[4] else f"{r[5]:.4f} / {r[6]:.4f} / {r[7]:+.1%}"
        print(f"  m_p {r[1]:.2f} kg, d_p {r[2]:.3f} m, theta_M {r[3]:.2f} kg, {r[0]:10s} {what}")


def _plot(path: Path, res, phi: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for r in res:
        col = 0 if not r[1] else 1
        c = "tab:orange" if r[0] == "thrust" else "tab:blue"
        ax[0, col].plot(r[3], r[4], color=c, lw=0.7, label=r[0])
        ax[1, col].plot(r[3], r[5], color=c, lw=0.7, label=r[0])
    for col, title in enumerate(("undisturbed", f"disturbed, phi = {phi:g} s")):
        ax[0, col].set_title(f"adaptation composite, {title}", fontsize=9)
        ax[0, col].set_ylabel("|position error| [m]")
        ax[1, col].set_ylabel("|attitude error| [rad]")
        ax[1, col].set_xlabel("t [s]")
        ax[0, col].set_ylim(0, 0.06)
        ax[1, col].set_ylim(0, 0.3)
        ax[0, col].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    save_figure(fig, path)


if __name__ == "__main__":
    sys.exit(main())
