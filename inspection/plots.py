"""``mrs inspect LOG.tlog --plot OUT``: the signals of a log against simulation time.

Groups (one axis each, or one PNG each when OUT is a folder):

* ``position``: UAV position rho1 (PLANT_STATE_A ``q``) against the paper's reference r (Sec. 4.1);
* ``joints``: joint angles against the paper's reference, wrapped to (-pi, pi] (delta_1's
  reference is the ramp w3 t, which would otherwise set the scale);
* ``position_error``, ``joint_error``: rho1 - r and delta - r (the paper's reference, double,
  from the logged state), the same definition as ``e_paper_*`` in ``timeseries.csv``;
* ``thrust``, ``torque``: the commanded rotor thrusts (with the 40 N default ``thrust_max`` and
  0 N ``thrust_min``) and joint torques (with the paper's Fig 5 bound, 2 N m).

The reference's amplitudes and frequencies (``a_A``, ``omega_c``) and the thrust bounds come from
``controller_params.json`` beside the log when a run wrote one (``mrs run``), else the defaults
(the plot title says which).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

IMAGE_SUFFIXES = {".png", ".svg", ".pdf", ".jpg", ".jpeg"}
_LABELS = {"position": ("UAV position rho1 against the paper's reference", "m"),
           "joints": ("joint angles against the paper's reference, wrapped to (-pi, pi]", "rad"),
           "position_error": ("position error rho1 - r (paper)", "m"),
           "joint_error": ("joint error delta - r (paper)", "rad"),
           "thrust": ("rotor thrust commands", "N"), "torque": ("joint torque commands", "N m")}


def _run_params(log: Path) -> tuple[Any, Any, str]:
    """(ControllerParams, PlantParams, source) of the run that wrote ``log``."""
    from controller_service.aerial import ControllerParams
    from dynamics.modules import PlantParams

    f = log.parent / "controller_params.json"
    if f.is_file():
        try:
            d = json.loads(f.read_text())
            c = d.get("controller", {})
            params = ControllerParams(**{k: tuple(c[k]) for k in ("a_A", "omega_c") if k in c})
            return params, PlantParams.from_dict(d.get("plant", {})), f.name
        except (ValueError, TypeError, AttributeError):
            pass
    return ControllerParams(), PlantParams(), "default reference (no controller_params.json beside the log)"


def series(items: list, log: Path) -> tuple[dict, str, tuple]:
    """group -> (sim time (n,), values (n, k), names, reference (n, k) or None); the params source;
    the thrust bounds (lo, hi)."""
    from cosim.plots import wrap_angle
    from cosim.runner import paper_reference
    from interfaces import contract
    from interfaces.codec import Q_SLICE

    params, plant, source = _run_params(log)
    q_names = contract.STATE_NAMES[Q_SLICE]
    pos_idx = [q_names.index(f"rho1_{a}") for a in "xyz"]
    joint_idx = [q_names.index(f"delta_{i}") for i in (1, 2, 3)]
    states: dict = {}
    cmds: dict = {}
    for _, msg in items:
        t = msg.get_type()
        if t == "PLANT_STATE_A":
            states.setdefault(msg.step, (msg.time_s, msg.q))
        elif t == "ACTUATOR_COMMAND":
            cmds.setdefault(msg.step, (msg.time_s, msg.u))
    out: dict = {}
    if states:
        ts = np.array([states[s][0] for s in sorted(states)])
        q = np.array([states[s][1] for s in sorted(states)])
        r_rho, r_delta = paper_reference(params, ts)
        pos, joints = q[:, pos_idx], q[:, joint_idx]
        pn, jn = tuple(q_names[i] for i in pos_idx), tuple(q_names[i] for i in joint_idx)
        out["position"] = (ts, pos, pn, r_rho)
        out["joints"] = (ts, np.column_stack([wrap_angle(joints[:, i]) for i in range(3)]), jn,
                         np.column_stack([wrap_angle(r_delta[:, i]) for i in range(3)]))
        out["position_error"] = (ts, pos - r_rho, tuple(f"e_paper_{n}" for n in pn), None)
        out["joint_error"] = (ts, joints - r_delta, tuple(f"e_paper_{n}" for n in jn), None)
    if cmds:
        tc = np.array([cmds[s][0] for s in sorted(cmds)])
        u = np.array([cmds[s][1] for s in sorted(cmds)])
        for group, prefix, n in (("thrust", "u_f", 4), ("torque", "u_tau", 3)):
            idx = [contract.ACTUATOR_NAMES.index(f"{prefix}{i}") for i in range(1, n + 1)]
            out[group] = (tc, u[:, idx], tuple(contract.ACTUATOR_NAMES[i] for i in idx), None)
    return out, source, (plant.thrust_min, plant.thrust_max)


def _draw(ax, group: str, data: tuple, bounds: tuple) -> None:
    from cosim.plots import PAPER_TORQUE_BOUND_NM

    t, v, names, ref = data
    for k, n in enumerate(names):
        line, = ax.plot(t, v[:, k], label=n, lw=1.0)
        if ref is not None:
            ax.plot(t, ref[:, k], ls="--", lw=0.9, color=line.get_color(), label=f"r ({n})")
    if group == "thrust":
        ax.axhline(bounds[1], color="tab:red", ls="--", lw=1.0, label=f"thrust_max {bounds[1]:g} N")
        ax.axhline(bounds[0], color="tab:red", ls="-.", lw=1.0, label=f"thrust_min {bounds[0]:g} N")
    elif group == "torque":
        ax.axhline(PAPER_TORQUE_BOUND_NM, color="tab:red", ls="--", lw=1.0, label="paper Fig 5 bound +/-2 N m")
        ax.axhline(-PAPER_TORQUE_BOUND_NM, color="tab:red", ls="--", lw=1.0)
    elif group.endswith("_error") and len(t) > 1:
        ax.axhline(0.0, color="k", lw=0.6)
        _fit_second_half(ax, t, v)
    title, unit = _LABELS[group]
    ax.set_title(title, fontsize=9)
    ax.set_ylabel(f"[{unit}]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, borderaxespad=0.0)


def _fit_second_half(ax, t: np.ndarray, v: np.ndarray) -> None:
    """Y limits from the second half of the log (the start-up would set the scale); it is clipped."""
    half = t >= t[0] + 0.5 * (t[-1] - t[0])
    vals = v[half][np.isfinite(v[half])]
    if len(vals) and np.any(np.abs(v[np.isfinite(v)]) > np.abs(vals).max() * 1.1):
        lo, hi = float(vals.min()), float(vals.max())
        pad = 0.1 * (hi - lo if hi > lo else max(abs(hi), 1e-9))
        ax.set_ylim(lo - pad, hi + pad)
        ax.text(0.005, 0.03, f"y axis fitted to t >= {t[half][0]:.3g} s; the start-up is clipped",
                transform=ax.transAxes, fontsize=7, color="0.3")


def plot(items: list, out: Path, log: Path) -> list[Path]:
    """Draw the groups into ``out`` (one image if it has an image suffix, else one PNG per group in
    folder ``out``); returns the files written. Raises ValueError when nothing can be drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data, source, bounds = series(items, Path(log))
    if not data:
        raise ValueError("nothing to plot: no PLANT_STATE_A or ACTUATOR_COMMAND messages")
    written = []
    if out.suffix.lower() in IMAGE_SUFFIXES:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig, axes = plt.subplots(len(data), 1, figsize=(10, 2.3 * len(data)), sharex=True, squeeze=False)
        for ax, group in zip(axes[:, 0], data):
            _draw(ax, group, data[group], bounds)
        axes[-1, 0].set_xlabel("simulation time [s]")
        fig.suptitle(f"{Path(log).name} (reference: {source})", fontsize=10)
        fig.tight_layout()
        fig.savefig(out, dpi=90, bbox_inches="tight")
        plt.close(fig)
        written.append(out)
        return written
    out.mkdir(parents=True, exist_ok=True)
    for group in data:
        fig, ax = plt.subplots(figsize=(10, 3.2))
        _draw(ax, group, data[group], bounds)
        ax.set_xlabel("simulation time [s]")
        fig.suptitle(f"{Path(log).name} (reference: {source})", fontsize=9)
        fig.tight_layout()
        p = out / f"{group}.png"
        fig.savefig(p, dpi=90, bbox_inches="tight")
        plt.close(fig)
        written.append(p)
    return written
