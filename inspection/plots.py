"""``mrs inspect --plot``: UAV position, joint angles, rotor thrusts and joint torques of a tlog
against simulation time (matplotlib, Agg backend), from pymavlink-decoded ``(record, message)``
pairs (inspection/inspect.py ``_load``)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .inspect import InspectError

_IMAGE_SUFFIXES = {".png", ".svg", ".pdf", ".jpg", ".jpeg"}


def _series(items: list[tuple[Any, Any]]) -> dict[str, tuple[np.ndarray, np.ndarray, tuple[str, ...]]]:
    """group -> (sim time (n,), values (n, k), names) for the plotted signal groups."""
    from interfaces import contract
    from interfaces.codec import Q_SLICE

    q_names = contract.STATE_NAMES[Q_SLICE]
    pos_idx = [q_names.index(n) for n in ("rho1_x", "rho1_y", "rho1_z")]
    joint_idx = [q_names.index(n) for n in ("delta_1", "delta_2", "delta_3")]
    thrust_idx = [contract.ACTUATOR_NAMES.index(f"u_f{i}") for i in (1, 2, 3, 4)]
    torque_idx = [contract.ACTUATOR_NAMES.index(f"u_tau{i}") for i in (1, 2, 3)]
    states: dict[int, tuple[float, list[float]]] = {}
    cmds: dict[int, tuple[float, list[float]]] = {}
    for _, msg in items:
        t = msg.get_type()
        if t == "PLANT_STATE_A":
            states.setdefault(msg.step, (msg.time_s, msg.q))
        elif t == "ACTUATOR_COMMAND":
            cmds.setdefault(msg.step, (msg.time_s, msg.u))
    out = {}
    if states:
        ts = np.array([states[s][0] for s in sorted(states)])
        q = np.array([states[s][1] for s in sorted(states)])
        out["position"] = (ts, q[:, pos_idx], ("rho1_x", "rho1_y", "rho1_z"))
        out["joints"] = (ts, q[:, joint_idx], ("delta_1", "delta_2", "delta_3"))
    if cmds:
        tc = np.array([cmds[s][0] for s in sorted(cmds)])
        u = np.array([cmds[s][1] for s in sorted(cmds)])
        out["thrust"] = (tc, u[:, thrust_idx], tuple(contract.ACTUATOR_NAMES[i] for i in thrust_idx))
        out["torque"] = (tc, u[:, torque_idx], tuple(contract.ACTUATOR_NAMES[i] for i in torque_idx))
    return out


_LABELS = {"position": ("UAV position (world)", "m"), "joints": ("joint angles", "rad"),
           "thrust": ("rotor thrust commands", "N"), "torque": ("joint torque commands", "N.m")}


def plot(items: list[tuple[Any, Any]], out: Path) -> list[Path]:
    """Draw the main signals into ``out`` (one image, or one per group in folder ``out``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = _series(items)
    if not series:
        raise InspectError("nothing to plot: no PLANT_STATE_A or ACTUATOR_COMMAND messages")

    def draw(ax, group):
        t, v, names = series[group]
        for k, n in enumerate(names):
            ax.plot(t, v[:, k], label=n, lw=1.0)
        title, unit = _LABELS[group]
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(unit)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")

    written = []
    if out.suffix.lower() in _IMAGE_SUFFIXES:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig, axes = plt.subplots(len(series), 1, figsize=(8, 2.2 * len(series)), sharex=True, squeeze=False)
        for ax, group in zip(axes[:, 0], series):
            draw(ax, group)
        axes[-1, 0].set_xlabel("simulation time (s)")
        fig.tight_layout()
        fig.savefig(out, dpi=100)
        plt.close(fig)
        written.append(out)
    else:
        out.mkdir(parents=True, exist_ok=True)
        for group in series:
            fig, ax = plt.subplots(figsize=(8, 3))
            draw(ax, group)
            ax.set_xlabel("simulation time (s)")
            fig.tight_layout()
            p = out / f"{group}.png"
            fig.savefig(p, dpi=100)
            plt.close(fig)
            written.append(p)
    return written


# --- CLI ----------------------------------------------------------------------------------------


__all__ = ["plot"]
