"""The codec's values for the link's compiled path (``MavlinkLink.send_values``,
``interfaces/wire.py``): where each field of a message sits among its float64 values
(``MessageValues``), and the state and the pose as values (``StateValues``, ``PoseValues``), the
same numbers :func:`interfaces.codec.encode_state` and :func:`interfaces.codec.encode_pose` put
into message objects (tests/test_wire.py compares the frames byte for byte).
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from interfaces import contract
from interfaces.codec import QD_SLICE, Q_SLICE, XI_SLICE, _pose_fields
from interfaces.codec_core import _step, _uint16, _vector


class MessageValues:
    """Where each field of one message sits among its values for the link's compiled path
    (``MavlinkLink.send_values``; ``where``: ``MavlinkLink.value_layout``): ``slot[name]`` is an
    index (a scalar) or a slice (an array); :meth:`new` gives the zeros of a message whose fields are
    then set by slot (an extension field left alone is 0, as the generated constructor's default)."""

    def __init__(self, where: Mapping[str, tuple[int, int]]):
        self.n = sum(max(1, n) for _, n in where.values())
        self.slot = {f: (slice(o, o + n) if n else o) for f, (o, n) in where.items()}

    def new(self) -> np.ndarray:
        return np.zeros(self.n)

    def of(self, msg: Any) -> np.ndarray:
        """The values of a message object of this type."""
        v = self.new()
        for name, at in self.slot.items():
            v[at] = getattr(msg, name)
        return v


class StateValues:
    """:func:`encode_state` as values for the link's compiled path (``MavlinkLink.send_values``):
    PLANT_STATE_A then PLANT_STATE_B in one float64 array, each in its class's ``fieldnames``
    order (``where_a`` / ``where_b``: ``MavlinkLink.value_layout``), the same numbers."""

    def __init__(self, where_a: Mapping[str, tuple[int, int]], where_b: Mapping[str, tuple[int, int]]):
        self.n_a = sum(max(1, n) for _, n in where_a.values())
        self.n = self.n_a + sum(max(1, n) for _, n in where_b.values())
        b = self.n_a
        self._t = (where_a["time_s"][0], b + where_b["time_s"][0])
        self._k = (where_a["step"][0], b + where_b["step"][0])
        self._age = b + where_b["command_age"][0]
        self._parts = [(slice(where_a[f][0], where_a[f][0] + where_a[f][1]), sl) for f, sl in
                       (("q", Q_SLICE), ("q_dot", QD_SLICE))] + \
                      [(slice(b + where_b["xi"][0], b + where_b["xi"][0] + where_b["xi"][1]), XI_SLICE)]

    def encode(self, time_s: float, step: int, x: np.ndarray, command_age: int = 0) -> np.ndarray:
        """The values of both halves for ``x`` (shape (38,), ``STATE_NAMES`` order); CodecError as
        :func:`encode_state`."""
        xv = _vector("x", x, contract.N_X)
        s, t = _step(step), float(time_s)
        v = np.empty(self.n)
        v[self._t[0]] = v[self._t[1]] = t
        v[self._k[0]] = v[self._k[1]] = s
        v[self._age] = _uint16("command_age", command_age)
        for dst, src in self._parts:
            v[dst] = xv[src]
        return v


class PoseValues:
    """:func:`encode_pose` as values for ``MavlinkLink.send_values``: ATTITUDE_QUATERNION then
    LOCAL_POSITION_NED in one array (``where_att`` / ``where_pos``: ``MavlinkLink.value_layout``)."""

    _ATT = ("q1", "q2", "q3", "q4", "rollspeed", "pitchspeed", "yawspeed")
    _POS = ("x", "y", "z", "vx", "vy", "vz")

    def __init__(self, where_att: Mapping[str, tuple[int, int]], where_pos: Mapping[str, tuple[int, int]]):
        self.att, self.pos = MessageValues(where_att), MessageValues(where_pos)
        self.n_att = self.att.n
        self._ms = (self.att.slot["time_boot_ms"], self.n_att + self.pos.slot["time_boot_ms"])
        self._at = [self.att.slot[f] for f in self._ATT] + [self.n_att + self.pos.slot[f] for f in self._POS]

    def encode(self, time_s: float, x: np.ndarray) -> np.ndarray:
        ms, v = _pose_fields(time_s, x)
        out = np.zeros(self.n_att + self.pos.n)        # (repr_offset_q: zeros, as encode_pose)
        out[self._ms[0]] = out[self._ms[1]] = ms
        out[self._at] = v
        return out
