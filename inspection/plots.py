"""``mrs inspect LOG.tlog --plot OUT``: the signals of a log against simulation time.

Groups (one axis each, or one PNG each when OUT is a folder):

* ``position``: UAV position rho1 (PLANT_STATE_A ``q``) against the reference the controller
  tracked, r = rho1 - e (``e`` its CONTROLLER_TELEMETRY position error of the same step: the paper's
  reference of Sec. 4.1 after the smooth start, ``controller.reference.blend_s``);
* ``joints``: joint angles against that reference, wrapped to (-pi, pi] (delta_1's reference is
  the ramp w3 t, which would otherwise set the scale);
* ``position_error``, ``joint_error``: the controller's errors (``e_track_*``, as in
  ``timeseries.csv``), y axis fitted to the second half of the log (the start-up is clipped);
* ``thrust``, ``torque``: the commanded rotor thrusts with ``thrust_min``/``thrust_max`` and the
  joint torques with the paper's Fig 5 bound (2 N m).

The thrust bounds come from ``controller_params.json`` beside the log when a run wrote one
(``mrs run``), else the contract's defaults (0 and 40 N). The log alone is read: the reference is
the controller's, as it reported it (float32 on the wire).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from interfaces import contract
from interfaces.signals import PAPER_TORQUE_BOUND_NM, wrap_angle

IMAGE_SUFFIXES = {".png", ".svg", ".pdf", ".jpg", ".jpeg"}
_LABELS = {"position": ("UAV position rho1 against the reference the controller tracked", "m"),
           "joints": ("joint angles against the reference the controller tracked, wrapped to (-pi, pi]", "rad"),
           "position_error": ("position error e_track_rho1 (the controller's telemetry)", "m"),
           "joint_error": ("joint error e_track_delta (the controller's telemetry)", "rad"),
           "thrust": ("rotor thrust commands", "N"), "torque": ("joint torque commands", "N m")}


def thrust_bounds(log: Path) -> tuple[float, float]:
    """(thrust_min, thrust_max) of the run that wrote ``log``: its controller_params.json, else the contract's."""
    lo, hi = contract.BY_NAME["thrust_min"].start, contract.BY_NAME["thrust_max"].start
    f = log.parent / "controller_params.json"
    try:
        plant = json.loads(f.read_text()).get("plant", {}) if f.is_file() else {}
        return float(plant.get("thrust_min", lo)), float(plant.get("thrust_max", hi))
    except (ValueError, TypeError, AttributeError, OSError):
        return float(lo), float(hi)


def series(items: list) -> dict:
    """group -> (sim time (n,), values (n, k), names, reference (n, k) or None)."""
    from interfaces.codec import Q_SLICE

    q_names = contract.STATE_NAMES[Q_SLICE]
    pos_idx = [q_names.index(f"rho1_{a}") for a in "xyz"]
    joint_idx = [q_names.index(f"delta_{i}") for i in (1, 2, 3)]
    states: dict = {}
    cmds: dict = {}
    tel: dict = {}
    for _, msg in items:
        t = msg.get_type()
        if t == "PLANT_STATE_A":
            states.setdefault(msg.step, (msg.time_s, msg.q))
        elif t == "ACTUATOR_COMMAND":
            cmds.setdefault(msg.step, (msg.time_s, msg.u))
        elif t == "CONTROLLER_TELEMETRY":
            tel.setdefault(msg.step, (list(msg.position_error), list(msg.joint_error)))
    out: dict = {}
    if states:
        steps = sorted(states)
        ts = np.array([states[s][0] for s in steps])
        q = np.array([states[s][1] for s in steps])
        pos, joints = q[:, pos_idx], q[:, joint_idx]
        pn, jn = tuple(q_names[i] for i in pos_idx), tuple(q_names[i] for i in joint_idx)
        nan3 = [float("nan")] * 3
        e_pos = np.array([tel.get(s, (nan3, nan3))[0] for s in steps], float)
        e_joint = np.array([tel.get(s, (nan3, nan3))[1] for s in steps], float)
        have_tel = bool(tel)
        out["position"] = (ts, pos, pn, pos - e_pos if have_tel else None)
        out["joints"] = (ts, np.column_stack([wrap_angle(joints[:, i]) for i in range(3)]), jn,
                         np.column_stack([wrap_angle(joints[:, i] - e_joint[:, i]) for i in range(3)])
                         if have_tel else None)
        if have_tel:
            out["position_error"] = (ts, e_pos, tuple(f"e_track_{n}" for n in pn), None)
            out["joint_error"] = (ts, e_joint, tuple(f"e_track_{n}" for n in jn), None)
    if cmds:
        tc = np.array([cmds[s][0] for s in sorted(cmds)])
        u = np.array([cmds[s][1] for s in sorted(cmds)])
        for group, prefix, n in (("thrust", "u_f", 4), ("torque", "u_tau", 3)):
            idx = [contract.ACTUATOR_NAMES.index(f"{prefix}{i}") for i in range(1, n + 1)]
            out[group] = (tc, u[:, idx], tuple(contract.ACTUATOR_NAMES[i] for i in idx), None)
    return out


def _draw(ax, group: str, data: tuple, bounds: tuple) -> None:
    t, v, names, ref = data
    for k, n in enumerate(names):
        line, = ax.plot(t, v[:, k], label=n, lw=1.0)
        if ref is not None:
            ax.plot(t, ref[:, k], ls="--", lw=0.9, color=line.get_color(), label=f"reference ({n})")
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

    data, bounds = series(items), thrust_bounds(Path(log))
    if not data:
        raise ValueError("nothing to plot: no PLANT_STATE_A or ACTUATOR_COMMAND messages")
    written = []
    if out.suffix.lower() in IMAGE_SUFFIXES:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig, axes = plt.subplots(len(data), 1, figsize=(10, 2.3 * len(data)), sharex=True, squeeze=False)
        for ax, group in zip(axes[:, 0], data):
            _draw(ax, group, data[group], bounds)
        axes[-1, 0].set_xlabel("simulation time [s]")
        fig.suptitle(f"{Path(log).name}", fontsize=10)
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
        fig.suptitle(f"{Path(log).name}", fontsize=9)
        fig.tight_layout()
        p = out / f"{group}.png"
        fig.savefig(p, dpi=90, bbox_inches="tight")
        plt.close(fig)
        written.append(p)
    return written
