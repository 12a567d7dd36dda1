"""Light payloads under the disturbance: the model-to-plant ratio and the stabilizable model set.

    python benchmarks/payload_zero.py [--duration 30] [--payloads 0 0.05 0.25] [--law rd2]

In-process closed loops of the paper scenario (true plant of spec 2, spec 2.5 disturbance, 200 Hz)
with ``plant.payload_mass`` at each ``--payloads`` value (offset 0.025 m), the law with
``stabilizable_models`` off (the box projection only) and on (controller_service/model_set.py).
Per run, over the second half: joint and position RMS, the peak joint torque and the share of
samples with a joint torque at the 2 N m limit; over the whole run, every 10th sample:
``kappa_true`` = lambda_max(L(theta_true) L(theta_hat)^-1), how many times lighter than the model
the plant is in the joint rows (L the joint block of M^-1 Phi_lambda, Eq 6), as median / max, and
``h g kappa`` at its max (the sampled joint row's zero-order-hold limit is 2).

``--law`` adaptive_pid sets c_w = 0; ``--law composite`` is rd2 with ``adaptation: composite``.
The LAST line is ``payload0_joint_rms_ratio: r x``: the joint RMS with the set over the one
without, at the first payload.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def run(mass: float, on: bool, duration: float, law: str) -> dict:
    from controller_service.aerial import AerialManipulatorLaw
    from controller_service.aerial_layout import U_TAU, Y2
    from controller_service.model_set import joint_inverse_inertia, plant_to_model_ratio
    from cosim.closed_loop import harmonic_disturbance, run_closed_loop
    from dynamics.modules import PlantParams
    from interfaces.controller_params import ControllerParams

    opts = {"adaptive_pid": dict(law="adaptive_pid", c_w=0.0), "composite": dict(adaptation="composite")}.get(law, {})
    params = ControllerParams(stabilizable_models=on, **opts)
    plant = dataclasses.replace(PlantParams(), payload_mass=mass, payload_offset=0.025)
    tr = run_closed_loop(params, duration, plant, disturbance=harmonic_disturbance)
    n = len(tr.t)
    half = n // 2
    rms = lambda a: float(np.sqrt(np.mean(np.sum(a ** 2, axis=1))))
    tau = np.abs(tr.u[:, U_TAU])
    model = AerialManipulatorLaw(params, plant, native=False)
    ws = model.workspace()
    th_true = plant.theta_true()
    kap = []
    for k in range(0, n, 10):
        M0, _, J, _, _, Mk, _ = ws.terms(tr.x[k])
        J = J[:model.asm.nlam]
        L = lambda th: joint_inverse_inertia(M0 + np.tensordot(th, Mk, axes=1), J)
        kap.append(plant_to_model_ratio(L(th_true), L(tr.theta_hat[k])))
    g = model.g2
    hg = model.h * g.c1 * float(np.max(np.diag(g.base_KRK)[Y2["delta"]]))
    return dict(joint=rms(tr.joint_error[half:]), pos=rms(tr.position_error[half:]), tau=float(tau.max()),
                at_limit=float(np.mean(tau[half:].max(axis=1) >= 2.0 - 1e-9)), k_med=float(np.median(kap)),
                k_max=float(np.max(kap)), hgk=hg * float(np.max(kap)), failed=tr.failed,
                theta=tr.theta_hat[half:].mean(axis=0))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--payloads", type=float, nargs="+", default=[0.0, 0.05, 0.25])
    ap.add_argument("--law", choices=("rd2", "adaptive_pid", "composite"), default="rd2")
    a = ap.parse_args(argv)
    if not a.duration > 0 or any(m < 0 for m in a.payloads):
        ap.error("--duration must be > 0 and every --payloads value >= 0")
    print(f"law {a.law}, {a.duration:g} s disturbed, errors over the second half")
    print("| payload kg | stabilizable_models | joint RMS rad | position RMS m | peak abs(u_tau) N m | "
          "samples at the torque limit | kappa_true median / max | h g kappa max | theta_hat mean (2nd half) |")
    print("|---|---|---|---|---|---|---|---|---|")
    first = {}
    for m in a.payloads:
        for on in (False, True):
            r = run(m, on, a.duration, a.law)
            if m == a.payloads[0]:
                first[on] = r["joint"]
            note = f" ({r['failed']})" if r["failed"] else ""
            print(f"| {m:g} | {'on' if on else 'off'} | {r['joint']:.4f}{note} | {r['pos']:.4f} | {r['tau']:.2f} | "
                  f"{100 * r['at_limit']:.1f} % | {r['k_med']:.1f} / {r['k_max']:.1f} | {r['hgk']:.2f} | "
                  f"{np.array2string(r['theta'], precision=3)} |", flush=True)
    print(f"payload0_joint_rms_ratio: {first[True] / first[False]:.3f} x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
