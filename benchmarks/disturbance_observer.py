"""The disturbance observer's estimate against the true disturbance, and the tracking with and without it.

    python benchmarks/disturbance_observer.py [--duration 20] [--phi 0] [--set KEY=VALUE ...] [--plot OUT.png]

In process (true plant, 200 Hz, the spec 2.5 disturbance at the time shift ``w(t + phi)``), two runs
with the ``--set`` overrides (e.g. ``adaptation=composite``): ``disturbance_observer: off`` and
``on`` (or the form given with ``--set disturbance_observer=matched``). For the run with the observer, over the window t >= duration / 2, per group of free rows
(UAV force, UAV torque, joints) the RMS of the true rows ``N^T W_d w = w`` (the plant's W_d acts on
the free rows only, controller_service/disturbance_observer.py), of the estimate ``d_hat`` and of
its error against the true rows passed through the same Q-filter one period late (what an exact
model would estimate, D3), and its error against the true rows themselves. Both runs: joint,
position and attitude RMS. ``--plot``: the joint and position errors of both runs and d_hat against
w (x force, x torque, joint 3) over a 2 s stretch of the window. The LAST line is
``dob_joint_estimate_error_rel: r``: the joint rows' RMS error against the filtered true rows over
the RMS of those rows.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from figure_file import save_figure  # noqa: E402


def run(p, duration: float, phi: float) -> dict:
    """One closed-loop run with the law's state recorded: t, w, d_hat (None when off), errors."""
    from controller_service.laws import bound_step, make_law
    from cosim.closed_loop import harmonic_disturbance
    from dynamics import aerial_manipulator as am
    from dynamics.modules import PlantParams
    from interfaces.contract import plant_inputs
    plant = PlantParams()
    law = make_law(p, plant)
    asm = am.true_assembly(plant)
    loads = asm.loads()
    x, st, step = asm.initial_state(), law.initial_state(), bound_step(law)
    h, n = p.h, int(round(duration * p.rate_hz))
    nsub = int(round(h / 0.5e-3))
    rec = {k: [] for k in ("t", "w", "d_hat", "je", "pe", "ae")}
    failed = None
    for k in range(n):
        t = k * h
        u, st, tel = step(t, x, st)
        w = harmonic_disturbance(t + phi)
        act, dist = plant_inputs(p.variant, u, w)
        for key, v in (("t", t), ("w", w), ("je", tel.joint_error), ("pe", tel.position_error), ("ae", tel.attitude_error),
                       ("d_hat", st.dob.d_hat.copy() if getattr(st, "dob", None) is not None else np.zeros(9))):
            rec[key].append(v)
        am.set_plant_loads(loads, asm, plant, act, dist)
        if asm.step(x, loads, 0.5e-3, nsub) is None or np.max(np.abs(x)) > 1e6:
            failed = f"plant diverged at t = {t:.3f} s"
            break
    out = {k: np.array(v) for k, v in rec.items()}
    out["failed"] = failed
    return out


def filtered_truth(w: np.ndarray, lam: float, h: float) -> np.ndarray:
    """The true rows through the observer's Q-filter (D3), one period late: the estimate at sample
    k is of the period [t_k-1, t_k], over which the loop held w(t_k-1)."""
    a = 1.0 - np.exp(-lam * h)
    F = np.zeros_like(w)
    for k in range(1, len(w)):
        F[k] = F[k - 1] + a * (w[k - 1] - F[k - 1])
    return F


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--phi", type=float, default=0.0, help="time shift of the disturbance (s)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override (both runs)")
    ap.add_argument("--plot", type=Path, default=None, metavar="OUT.png")
    a = ap.parse_args(argv)
    from controller_service.aerial import ControllerParams
    from controller_service.disturbance_observer import ROWS
    from disturbance_phase import parse_overrides
    over = dict(parse_overrides(ap, a.set))
    mode_on = over.pop("disturbance_observer", "on")     # the observer's form of the second run
    if mode_on == "off":
        ap.error("--set disturbance_observer: give the form of the run with the observer (on or matched)")
    runs = {}
    for mode in ("off", mode_on):
        p = dataclasses.replace(ControllerParams(), **over, disturbance_observer=mode)
        runs["on" if mode != "off" else "off"] = run(p, a.duration, a.phi)
        if runs["on" if mode != "off" else "off"]["failed"]:
            print(f"disturbance_observer {mode}: {runs['on' if mode != 'off' else 'off']['failed']}")
    p = dataclasses.replace(ControllerParams(), **over, disturbance_observer=mode_on)
    on = runs["on"]
    sel = on["t"] >= a.duration / 2
    rms = lambda v: float(np.sqrt(np.mean(np.sum(v ** 2, axis=1))))
    F = filtered_truth(on["w"], p.disturbance_observer_rad_s, p.h)
    print(f"{a.duration:g} s, phi = {a.phi:g} s, window t >= {a.duration / 2:g} s, observer {mode_on}, "
          f"lambda_d = {p.disturbance_observer_rad_s:g} rad/s, "
          f"overrides {over}")
    rel = {}
    for name, r in ROWS.items():
        w, d, f = on["w"][sel][:, r], on["d_hat"][sel][:, r], F[sel][:, r]
        rel[name] = rms(d - f) / rms(f)
        print(f"  {name:7s} rows: RMS true {rms(w):.4g}, estimate {rms(d):.4g}, error vs filtered true {rms(d - f):.3g} "
              f"({rel[name]:.1%}), error vs true {rms(d - w):.3g} ({rms(d - w) / rms(w):.1%})")
    for mode, r in runs.items():
        s = r["t"] >= a.duration / 2
        print(f"  observer {mode:3s}: joint RMS {rms(r['je'][s]):.4f} rad, position RMS {rms(r['pe'][s]):.4f} m, "
              f"attitude RMS {rms(r['ae'][s]):.4f} rad")
    if a.plot is not None:
        _plot(a.plot, runs, F, a.duration)
    print(f"dob_joint_estimate_error_rel: {rel['joints']:.4f}")
    return 0


def _plot(path: Path, runs: dict, F: np.ndarray, duration: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    on = runs["on"]
    t0 = duration / 2
    fig, ax = plt.subplots(5, 1, figsize=(9, 11), sharex=False)
    for mode, col in (("off", "tab:orange"), ("on", "tab:blue")):
        r = runs[mode]
        ax[0].plot(r["t"], np.linalg.norm(r["je"], axis=1), color=col, lw=0.7, label=f"observer {mode}")
        ax[1].plot(r["t"], np.linalg.norm(r["pe"], axis=1), color=col, lw=0.7, label=f"observer {mode}")
    ax[0].set_ylabel("|joint error| rad")
    ax[1].set_ylabel("|position error| m")
    ax[0].legend(fontsize=7)
    ax[0].set_title("tracking with and without the observer; below: d_hat against the true rows (2 s of the window)", fontsize=9)
    win = (on["t"] >= t0) & (on["t"] <= t0 + 2.0)
    for i, (k, lab) in enumerate(((0, "UAV force x (N)"), (3, "UAV torque x (N m)"), (8, "joint 3 (N m)"))):
        a = ax[2 + i]
        a.plot(on["t"][win], on["w"][win, k], "k", lw=1.0, label="true w")
        a.plot(on["t"][win], F[win, k], "k--", lw=0.8, label="Q-filtered true w")
        a.plot(on["t"][win], on["d_hat"][win, k], color="tab:blue", lw=0.9, label="d_hat")
        a.set_ylabel(lab)
    ax[2].legend(fontsize=7, loc="upper right")
    ax[-1].set_xlabel("t [s]")
    fig.tight_layout()
    save_figure(fig, path)


if __name__ == "__main__":
    sys.exit(main())
