"""Which parameters the paper's trajectory identifies: the regressor's Gramian over one period.

    python benchmarks/excitation_gramian.py [--start 5] [--periods 1] [--set KEY=VALUE ...]
                                            [--fa-set KEY=VALUE ...]

Flies the paper scenario in process (true plant, w = 0, defaults; and the fully actuated Fig 8
setup, 2000 Hz, no leakage), and over one reference period T = 4 pi s from ``--start`` (after the
smooth start) integrates, from the plant's own accelerations at each sample,

* per loop of the paper's update (Eq 61; outer, inner, fully actuated), the Gramian of the
  tracking regressor ``J_h M^-1 Phi_lambda [H_k - M_k q_ddot]`` weighted by the loop's ``K^T K``
  (what the loop's outputs carry about theta; ``J_h`` at the design outputs of the loop), and
* the Gramian of the constraint-free prediction regressor of composite adaptation,
  ``N^T [M_k q_ddot - H_k]`` (controller_service/composite.py), unweighted and as the composite
  update uses it: rows whitened by the printed W, with the three damping columns, and theta's
  information net of them (the Schur complement),

all in the scaled parameters ``phi = theta / width`` (width: the projection box of each element),
divided by T. Prints per Gramian its eigenvalues (largest first), each eigenvector's components and
the condition number. A direction is identified in one period when its eigenvalue is within
``1e-6`` of the largest (the prediction term's rate along it is then at most 1e-6 of the fastest).
The LAST line is ``excitation_condition_prediction_ua: c``: the condition number of the
prediction Gramian as used, on the paper's trajectory (under-actuated).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

NAMES = ("theta_M", "theta_m1", "theta_m2", "theta_i")
PERIOD_S = 4 * np.pi
IDENTIFIED = 1e-6


def gramians(params, start: float, periods: int = 1) -> dict:
    """{name: scaled Gramian / T} for the loops of ``params`` and the prediction regressor."""
    from controller_service.aerial import AerialManipulatorLaw
    from cosim.closed_loop import plant_inputs, run_closed_loop
    from dataclasses import replace
    from controller_service.composite import damping_columns, exact_regressor, free_basis
    from controller_service.rd2 import constrained_inverse
    from dynamics import aerial_manipulator as am
    from dynamics.modules import PlantParams

    plant = PlantParams()
    T_end = start + periods * PERIOD_S
    tr = run_closed_loop(params, T_end + params.h)
    if tr.failed:
        raise SystemExit(tr.failed)
    law = AerialManipulatorLaw(params, plant, native=False)
    tru = am.true_assembly(plant)
    loads = tru.loads()
    D = np.diag(np.diff(np.asarray(params.theta_bounds, float), axis=1)[:, 0])
    th = plant.theta_true()
    loops = law._design_outputs()
    names = ["outer", "inner"] if params.variant == "underactuated" else ["fully actuated"]
    G = {n: np.zeros((4, 4)) for n in names + ["prediction, unweighted forces"]}
    law_c = AerialManipulatorLaw(replace(params, adaptation="composite"), plant, native=False)
    cg = law_c.comp
    scale = np.concatenate([cg.D, cg.D_damp])
    Qc = np.zeros((len(scale), len(scale)))
    sel = np.nonzero((tr.t >= start) & (tr.t < T_end))[0]
    for i in sel:
        x = tr.x[i]
        act, dist = plant_inputs(params.variant, tr.u[i], np.zeros(9))
        am.set_plant_loads(loads, tru, plant, act, dist)
        qdd, _ = tru.accel(x, loads)
        M0, H0, J, Jd, r, Mk, Hk = law.workspace().terms(x)
        M = M0 + np.einsum("k,kij->ij", th, Mk)
        MinvPhi, _ = constrained_inverse(np.linalg.inv(M), J)
        Z = Hk - np.einsum("kij,j->ik", Mk, qdd)
        for n, (Jh, g) in zip(names, loops):
            R = Jh @ MinvPhi @ Z @ D
            G[n] += R.T @ g.KK @ R
        N = free_basis(J)
        Y, _ = exact_regressor(N, M0, H0, Mk, Hk, np.zeros(len(H0)), qdd)  # Y needs no tau
        R = Y @ D
        G["prediction, unweighted forces"] += R.T @ R
        B = cg.w_inv[:, None] * np.hstack([Y, damping_columns(x[15:30])]) * scale[None, :]
        Qc += B.T @ B
    # what composite adaptation uses: whitened rows, with the damping nuisance columns; theta's
    # information net of the damping estimates is the Schur complement
    n_th = len(th)
    A, Bq, Cq = Qc[:n_th, :n_th], Qc[:n_th, n_th:], Qc[n_th:, n_th:]
    G["prediction as used (whitened, net of damping)"] = A - Bq @ np.linalg.solve(Cq, Bq.T)
    n = max(len(sel), 1)
    return {k: v / n for k, v in G.items()}


def report(title: str, G: dict) -> dict:
    print(f"== {title}")
    cond = {}
    for name, A in G.items():
        w, V = np.linalg.eigh(A)
        w, V = w[::-1], V[:, ::-1]
        cond[name] = w[0] / max(w[-1], 1e-300)
        print(f"  {name}: eigenvalues {' '.join(f'{v:.3g}' for v in w)}; condition {cond[name]:.3g}")
        for j in range(4):
            comp = ", ".join(f"{NAMES[i]} {V[i, j]:+.3f}" for i in range(4))
            ok = "identified" if w[j] >= IDENTIFIED * w[0] else "NOT identified in one period"
            print(f"    v{j + 1} ({w[j] / w[0]:.2e} of the largest, {ok}): {comp}")
    return cond


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--start", type=float, default=5.0, help="start of the period, s (default 5)")
    ap.add_argument("--periods", type=int, default=1, help="number of periods (default 1)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override (under-actuated run)")
    ap.add_argument("--fa-set", action="append", default=[], metavar="KEY=VALUE", help="override (fully actuated run)")
    a = ap.parse_args(argv)
    from disturbance_phase import parse_overrides
    from controller_service.aerial import ControllerParams
    ua = ControllerParams(**parse_overrides(ap, a.set))
    fa = ControllerParams(**{**dict(variant="fully_actuated", rate_hz=2000.0, leakage_sigma=0.0, leakage_e=0.0),
                             **parse_overrides(ap, a.fa_set)})
    print(f"one reference period T = 4 pi s from t = {a.start:g} s, w = 0, phi = theta / box width")
    c_ua = report("under-actuated (paper scenario, defaults)", gramians(ua, a.start, a.periods))
    report("fully actuated (Fig 8 setup: 2000 Hz, no leakage)", gramians(fa, a.start, a.periods))
    print(f"excitation_condition_prediction_ua: {c_ua['prediction as used (whitened, net of damping)']:.4g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
