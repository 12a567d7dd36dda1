"""Light payloads under the disturbance: the model-to-plant ratio and the stabilizable model set.

    python benchmarks/payload_zero.py [--duration 30] [--payloads 0 0.05 0.25] [--law rd2] [--margin 1]
                                      [--path segment] [--set KEY=VALUE ...] [--plot PNG]

In-process closed loops of the paper scenario (true plant of spec 2, spec 2.5 disturbance, 200 Hz)
with ``plant.payload_mass`` at each ``--payloads`` value (offset 0.025 m), the law with
``stabilizable_models`` off (the box projection only) and on (controller_service/model_set.py).
Per run, over the second half: joint and position RMS, the peak joint torque and the share of
samples with a joint torque at the 2 N m limit; over the whole run, every 10th sample:
``kappa_true`` = lambda_max(L(theta_true) L(theta_hat)^-1), how many times lighter than the model
the plant is in the joint rows (L the joint block of M^-1 Phi_lambda, Eq 6), as median / max, and
``h g kappa`` at its max (the sampled joint row's zero-order-hold limit is 2), with the observer on
``max(h g, a_d) kappa`` (its sampled loop has the same limit, a_d = 1 - exp(-lambda_d h)).

``--law`` adaptive_pid sets c_w = 0; ``--law composite`` is rd2 with ``adaptation: composite``;
``--law composite_observer`` adds ``attitude_reference_acceleration: uav_model`` and
``disturbance_observer: matched`` (scenarios/paper_disturbed_composite.yaml). ``--margin`` is
``stabilizable_gain_margin`` of the runs with the set (1: the limit itself; 2: the joint-rate rule's margin).
``--path`` is ``stabilizable_path``. ``--shifts N``: each run at the time shifts w(t + phi), phi =
``--first`` (default 0), + ``--step``, ... (benchmarks/cw_ensemble.py), one row per shift and a median row (with the count of
runs over a stress limit of sweeps/stress.py: joint RMS 0.5 rad, position 0.2 m, a torque at the limit,
here over the second half). "kappa_phys(theta_true)": the set's ratio (controller_service/model_set.py)
of the plant's own model, every 10th sample, against the set's bound ``kappa_max``: above it, the set
keeps the model lighter than the plant. The column "first t past 2 / at the limit": the first sample
(every 10th) with ``max(h g, a_d) kappa_true > 2`` and the first with a joint torque at the limit.
``--set KEY=VALUE``: ControllerParams overrides for every run (after the law's). ``--plot PNG``: the
first payload's two runs over time (joint errors, torques, theta_m2 and theta_i, max(h g, a_d)
kappa_true). The LAST line is ``payload0_joint_rms_ratio: r x``: the (median) joint RMS with the set
over the one without, at the first payload.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Optional

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


LAWS = {"rd2": {}, "adaptive_pid": dict(law="adaptive_pid", c_w=0.0), "composite": dict(adaptation="composite"),
        "composite_observer": dict(adaptation="composite", attitude_reference_acceleration="uav_model",
                                   disturbance_observer="matched")}


def run(mass: float, on: bool, duration: float, law: str, margin: float = 1.0, path: str = "segment",
        over: Optional[dict] = None, phi: float = 0.0) -> dict:
    from controller_service.aerial import AerialManipulatorLaw
    from controller_service.aerial_layout import U_TAU, Y2
    from controller_service.model_set import joint_inverse_inertia, plant_to_model_ratio
    from cosim.closed_loop import harmonic_disturbance, run_closed_loop
    from dynamics.modules import PlantParams
    from interfaces.controller_params import ControllerParams

    opts = dict(LAWS[law], **(over or {}))
    params = ControllerParams(stabilizable_models=on, stabilizable_gain_margin=margin, stabilizable_path=path, **opts)
    plant = dataclasses.replace(PlantParams(), payload_mass=mass, payload_offset=0.025)
    tr = run_closed_loop(params, duration, plant, disturbance=lambda t: harmonic_disturbance(t + phi))
    n = len(tr.t)
    half = n // 2
    rms = lambda a: float(np.sqrt(np.mean(np.sum(a ** 2, axis=1))))
    tau = np.abs(tr.u[:, U_TAU])
    model = AerialManipulatorLaw(params, plant, native=False)
    ws = model.workspace()
    th_true = plant.theta_true()
    # the set of these options (built whether or not the run used it): kappa_phys of the true model
    ms = AerialManipulatorLaw(dataclasses.replace(params, stabilizable_models=True), plant, native=False).model_set
    kap, kphys = [], []
    for k in range(0, n, 10):
        M0, _, J, _, _, Mk, _ = ws.terms(tr.x[k])
        J = J[:model.asm.nlam]
        L = lambda th: joint_inverse_inertia(M0 + np.tensordot(th, Mk, axes=1), J)
        kap.append(plant_to_model_ratio(L(th_true), L(tr.theta_hat[k])))
        if ms is not None:
            kphys.append(plant_to_model_ratio(L(ms.light), L(th_true)))
    g = model.g2
    hg = model.h * g.c1 * float(np.max(np.diag(g.base_KRK)[Y2["delta"]]))
    if model.dob_lam is not None:
        hg = max(hg, 1.0 - float(np.exp(-model.dob_lam * model.h)))
    kap = np.array(kap)
    lim = np.flatnonzero(tau.max(axis=1) >= 2.0 - 1e-9)
    past = np.flatnonzero(hg * kap > 2.0)
    return dict(joint=rms(tr.joint_error[half:]), pos=rms(tr.position_error[half:]), tau=float(tau.max()),
                t_limit=float(tr.t[lim[0]]) if len(lim) else None, t_past=float(tr.t[10 * past[0]]) if len(past) else None,
                at_limit=float(np.mean(tau[half:].max(axis=1) >= 2.0 - 1e-9)), k_med=float(np.median(kap)),
                k_max=float(np.max(kap)), hgk=hg * float(np.max(kap)), failed=tr.failed,
                kphys=float(np.max(kphys)) if kphys else float("nan"), kappa_max=ms.kappa_max if ms is not None else float("nan"),
                theta=tr.theta_hat[half:].mean(axis=0), trace=tr, kap=np.array(kap), loop=hg, th_true=th_true)


def plot(runs: dict, path: Path, title: str) -> None:
    """Per run (off, on): the joint errors, the joint torques, theta_m2 and theta_i against the truth,
    and max(h g, a_d) kappa_true against the limit 2."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from figure_file import save_figure

    fig, ax = plt.subplots(4, 2, figsize=(12, 10), sharex=True, squeeze=False)
    for c, (label, r) in enumerate(runs.items()):
        tr = r["trace"]
        ax[0, c].plot(tr.t, tr.joint_error)
        ax[0, c].set_title(f"{title}, set {label}: joint RMS (2nd half) {r['joint']:.3g} rad", fontsize=9)
        ax[0, c].set_ylabel("joint error (rad)")
        ax[1, c].plot(tr.t, tr.u[:, 4:7], lw=0.6)
        ax[1, c].set_ylabel("joint torque (N m)")
        for j, name in ((2, "theta_m2 (kg)"), (3, "theta_i x 100 (kg m^2)")):
            s = 100.0 if j == 3 else 1.0
            ax[2, c].plot(tr.t, s * tr.theta_hat[:, j], label=name, color=f"C{j}")
            ax[2, c].axhline(s * r["th_true"][j], color=f"C{j}", ls=":")
        ax[2, c].legend(loc="upper right", fontsize=8)
        ax[2, c].set_ylabel("estimate (dotted: true)")
        ax[3, c].semilogy(tr.t[::10][:len(r["kap"])], r["loop"] * r["kap"])
        ax[3, c].axhline(2.0, color="k", ls="--", label="limit 2")
        ax[3, c].set_ylabel("max(h g, a_d) kappa_true")
        ax[3, c].set_xlabel("t (s)")
        ax[3, c].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def _t(v: Optional[float]) -> str:
    return "-" if v is None else f"{v:.3f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--payloads", type=float, nargs="+", default=[0.0, 0.05, 0.25])
    ap.add_argument("--law", choices=tuple(LAWS), default="rd2")
    ap.add_argument("--shifts", type=int, default=1, help="time shifts w(t + phi) per run, phi = 0, step, ...")
    ap.add_argument("--step", type=float, default=0.25, help="spacing of the shifts (s)")
    ap.add_argument("--first", type=float, default=0.0, help="the first shift phi (s)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a ControllerParams override for every run (e.g. adaptation=off)")
    ap.add_argument("--plot", type=Path, default=None, metavar="PNG", help="figure of the first payload's two runs")
    ap.add_argument("--path", choices=("segment", "information"), default="segment",
                    help="stabilizable_path of the runs with the set")
    ap.add_argument("--margin", type=float, default=1.0, help="stabilizable_gain_margin of the runs with the set (>= 1)")
    a = ap.parse_args(argv)
    if not a.duration > 0 or any(m < 0 for m in a.payloads):
        ap.error("--duration must be > 0 and every --payloads value >= 0")
    if a.shifts < 1 or not a.step > 0:
        ap.error("--shifts must be >= 1 and --step > 0")
    if not 1.0 <= a.margin <= 100.0:
        ap.error(f"--margin = {a.margin}: expected 1 <= margin <= 100")
    from disturbance_phase import parse_overrides
    over = parse_overrides(ap, a.set)
    print(f"law {a.law}, {a.duration:g} s disturbed, errors over the second half, set's gain margin {a.margin:g}, "
          f"path {a.path}" + (f", overrides {over}" if over else ""))
    print("| payload kg | stabilizable_models | joint RMS rad | position RMS m | peak abs(u_tau) N m | "
          "samples at the torque limit | kappa_true median / max | max(h g, a_d) kappa max | first t past 2 / at the limit s | "
          "kappa_phys(theta_true) max / the set's bound | theta_hat mean (2nd half) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    first, shown = {}, {}
    phis = [round(a.first + i * a.step, 10) for i in range(a.shifts)]
    for m in a.payloads:
        for on in (False, True):
            rs = []
            for phi in phis:
                r = run(m, on, a.duration, a.law, a.margin, a.path, over, phi)
                rs.append(r)
                note = f" ({r['failed']})" if r["failed"] else ""
                shift = f" (phi {phi:g})" if len(phis) > 1 or phi != 0.0 else ""
                print(f"| {m:g} | {'on' if on else 'off'}{shift} | {r['joint']:.4f}{note} | {r['pos']:.4f} | {r['tau']:.2f} | "
                      f"{100 * r['at_limit']:.1f} % | {r['k_med']:.1f} / {r['k_max']:.1f} | {r['hgk']:.2f} | "
                      f"{_t(r['t_past'])} / {_t(r['t_limit'])} | {r['kphys']:.2f} / {r['kappa_max']:.2f} | "
                      f"{np.array2string(r['theta'], precision=3)} |", flush=True)
            if len(phis) > 1:
                j_ = [r["joint"] for r in rs]
                p_ = [r["pos"] for r in rs]
                bad = sum(1 for r in rs if r["failed"] or r["joint"] > 0.5 or r["pos"] > 0.2 or r["at_limit"] > 0)
                print(f"| {m:g} | {'on' if on else 'off'}: median of {len(rs)} | {np.median(j_):.4f} ({min(j_):.4f} - "
                      f"{max(j_):.4f}) | {np.median(p_):.4f} | | {bad} of {len(rs)} over a stress limit | | | | | |", flush=True)
            if m == a.payloads[0]:
                first[on] = float(np.median([r["joint"] for r in rs]))
                shown["on" if on else "off"] = rs[0]
    if a.plot is not None:
        plot(shown, a.plot, f"{a.law}, {a.payloads[0]:g} kg, phi {phis[0]:g} s")
    print(f"payload0_joint_rms_ratio: {first[True] / first[False]:.3f} x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
