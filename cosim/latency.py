"""The lockstep latency of a HIL run: one definition for ``summary.json`` and ``mrs inspect``.

For step k: from the later of the first PLANT_STATE_A and the first PLANT_STATE_B frame of step k
leaving the plant's link, to the first ACTUATOR_COMMAND of step k the link accepted, in
microseconds. Both instants are the link-hook stamps that also go into ``telemetry.tlog``
(``interfaces.tlog.now_usec()`` with the two low bits cleared, 4 us resolution), so
``inspection.inspect.analyze`` recomputes exactly these numbers from the log.
"""
from __future__ import annotations

from typing import Any

import numpy as np

_STATE = ("PLANT_STATE_A", "PLANT_STATE_B")


def stamp(t_usec: int) -> int:
    """A tlog record's time stamp: the two low bits carry its link id (interfaces/tlog.py)."""
    return int(t_usec) & ~3


class LockstepLatency:
    """Fills ``latency_us`` (n,) from the link's frames, fed by :meth:`on_frame` (a link hook)."""

    def __init__(self, latency_us: np.ndarray):
        self.latency_us = latency_us
        self._halves: dict[int, list] = {}   # step -> [first A stamp, first B stamp]

    def on_frame(self, direction: str, msg: Any, t_usec: int) -> None:
        mtype = msg.get_type()
        if direction == "tx" and mtype in _STATE:
            self.on_state_sent(_STATE.index(mtype), msg.step, t_usec)
        elif direction == "rx" and mtype == "ACTUATOR_COMMAND":
            self.on_command(msg.step, t_usec)

    def on_state_sent(self, slot: int, step: int, t_usec: int) -> None:
        """A PLANT_STATE_A (slot 0) or _B (slot 1) frame of ``step`` left at ``t_usec``."""
        h = self._halves.setdefault(step, [-1, -1])
        if h[slot] < 0:
            h[slot] = t_usec

    def on_command(self, s: int, t_usec: int) -> None:
        """An ACTUATOR_COMMAND frame of step ``s`` was accepted at ``t_usec``."""
        h = self._halves.get(s)
        if h is not None and min(h) >= 0 and 0 <= s < len(self.latency_us) and np.isnan(self.latency_us[s]):
            self.latency_us[s] = float(t_usec - max(h))
        if len(self._halves) > 256:        # steps long answered or lost
            for old in [k for k in self._halves if k < s - 128]:
                del self._halves[old]
