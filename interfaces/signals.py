"""Display helpers on the contract's signals, shared by the run plots (cosim/plots.py) and the log
plots (inspection/plots.py), which may share nothing else.

* :func:`wrap_angle`: an angle wrapped to (-pi, pi] for drawing (``delta_1``'s reference is the
  ramp w3 t: unwrapped it sets the scale), NaN where it wraps so no vertical line is drawn.
* :data:`PAPER_TORQUE_BOUND_NM`: the paper's Fig 5 claim on the joint torques, |u_tau_i| < 2 N m
  (Sec. 4.2), drawn on the torque plots; not a limit of the plant.
"""
from __future__ import annotations

import math

import numpy as np

PAPER_TORQUE_BOUND_NM = 2.0


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """``a`` (n,) wrapped to (-pi, pi], NaN inserted where it jumps (so no vertical line is drawn)."""
    w = np.arctan2(np.sin(a), np.cos(a))
    jumps = np.abs(np.diff(w)) > math.pi
    out = w.astype(float).copy()
    out[1:][jumps] = np.nan
    return out
