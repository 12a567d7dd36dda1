"""The codec's core: its error, the status bits, the checks of single values and the fast
message objects (``MessageFormat``) of the messages of every control period.

``interfaces/codec.py`` is the codec (its module docstring has the message map) and re-exports
every name here; the other modules of ``interfaces`` build on these.
"""
from __future__ import annotations

import enum
import struct
from typing import Any, Sequence

import numpy as np

from interfaces import mavlink_dialect

_UINT32_MAX = 2**32 - 1

class CodecError(ValueError):
    """A signal does not fit its message (wrong shape, range or message type); says which."""


class StatusFlag(enum.IntFlag):
    """Bits of ACTUATOR_COMMAND.status and CONTROLLER_TELEMETRY.flags (dialect enum MRS_COSIM_STATUS_FLAG)."""

    ROTOR1_SATURATED = 1
    ROTOR2_SATURATED = 2
    ROTOR3_SATURATED = 4
    ROTOR4_SATURATED = 8
    ESTIMATOR_PROJECTION = 16
    FAILSAFE = 32
    ARMED = 64
    SAMPLING_BOUND_EXCEEDED = 128
    STATE_STALE = 256
    NONFINITE_INPUT = 512
    JOINT_TORQUE_LIMITED = 1024

    @classmethod
    def rotors_saturated(cls, saturated: Sequence[bool]) -> "StatusFlag":
        """Bits for rotors 1..4 from four booleans (e.g. ``u_f != clip(u_f)``)."""
        if len(saturated) != 4:
            raise CodecError(f"saturated: expected 4 rotor flags, got {len(saturated)}")
        bits = cls(0)
        for i, s in enumerate(saturated):
            if s:
                bits |= cls(1 << i)
        return bits


def dialect():
    """The generated dialect module (``interfaces.mavlink_dialect.load()``)."""
    return mavlink_dialect.load()


# --- helpers --------------------------------------------------------------------------------------
def _vector(name: str, value: Any, n: int) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CodecError(f"{name}: expected {n} real numbers, got {type(value).__name__}: {exc}") from exc
    if a.shape != (n,):
        raise CodecError(f"{name}: expected shape ({n},), got {a.shape}")
    return a


def _step(step: Any) -> int:
    s = int(step)
    if s != step or not 0 <= s <= _UINT32_MAX:
        raise CodecError(f"step: expected an integer in [0, 2**32 - 1], got {step!r}")
    return s


def _uint16(name: str, v: Any) -> int:
    i = int(v)
    if i != v or not 0 <= i <= 0xFFFF:
        raise CodecError(f"{name}: expected an integer in [0, 65535], got {v!r}")
    return i


def _f32(values: Any) -> list[float]:
    """Round to float32 (overflow -> +-inf, never an exception from struct) as Python floats."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.asarray(values, dtype=np.float64).astype(np.float32).astype(np.float64).tolist()


_F32_STRUCTS: dict[int, struct.Struct] = {}


def _f32_list(values: list) -> list[float]:
    """:func:`_f32` of a list of numbers, through ``struct`` (a C double -> float cast, the same
    rounding as numpy's ``astype(float32)``) instead of three numpy calls and an ``errstate``
    context (~0.5 us instead of ~4 us). A finite value beyond the float32 range makes struct raise;
    then :func:`_f32` gives the +-inf."""
    s = _F32_STRUCTS.get(len(values))
    if s is None:
        s = _F32_STRUCTS[len(values)] = struct.Struct(f"<{len(values)}f")
    try:
        return list(s.unpack(s.pack(*values)))
    except (OverflowError, struct.error):
        return _f32(values)


# --- fast message objects -------------------------------------------------------------------------
class MessageFormat:
    """Fast, exact equivalents of three things pymavlink does with a generated message class.

    * :meth:`new` ``(*values)`` builds the object ``cls(*values)`` builds (values in the class's
      ``fieldnames`` order): the same attributes with the same values, without the chain of
      ``__init__`` calls (~0.8 us instead of ~3 us).
    * :meth:`payload` ``(msg)`` is the payload ``msg.pack(mav)`` puts into the frame (before the
      zero truncation), from the class's own ``unpacker`` struct and field order.
    * :meth:`build` ``(t, header, msgbuf, crc, signed, link_id)`` is the object
      ``MAVLink.decode`` returns for a frame whose payload unpacked to the tuple ``t``: same
      array grouping (the decoder's ``orders`` / ``lengths``), same attributes.

    The functions are generated once per class from its metadata (``fieldnames``,
    ``ordered_fieldnames``, ``array_lengths``, ``orders``, ``lengths``) as plain Python source, so
    a call is one function with no loops. Only classes without ``char`` fields qualify (pymavlink
    packs strings through per-class special cases); :data:`FAST_MESSAGE_NAMES` are the ones the
    HIL loop sends every period. ``tests/test_mavlink_codec.py`` checks every one against
    pymavlink (attributes after construction and decoding, bytes after packing).
    """

    def __init__(self, cls: type, header_cls: type):
        types = dict(zip(cls.fieldnames, cls.fieldtypes))
        if any(t == "char" for t in types.values()):
            raise ValueError(f"{cls.msgname}: char fields are not supported by MessageFormat")
        self.cls = cls
        self.msg_id = cls.id
        self.crc_extra = cls.crc_extra
        self.crc_extra_byte = bytes([cls.crc_extra])
        self.unpacker = cls.unpacker
        self.size = cls.unpacker.size
        ns = {"_new": object.__new__, "_cls": cls, "_u": cls.unpacker, "_H": header_cls, "_id": cls.id,
              "_fn": cls.fieldnames, "_type": cls.msgname, "_if": cls.instance_field, "_io": cls.instance_offset}
        fields = list(cls.fieldnames)
        # the payload, as the generated pack(): ordered fields, arrays element by element (pack()
        # indexes [0] .. [n-1]; a slice unpacked into the call passes the same values, faster)
        parts = [f"*m.{name}[:{n}]" if n else f"m.{name}"
                 for name, n in zip(cls.ordered_fieldnames, cls.array_lengths)]
        # the decoded fields, as MAVLink.decode groups the unpacked tuple (fieldnames order)
        decoded = []
        for i, name in enumerate(fields):
            order = cls.orders[i]
            n = cls.lengths[order]
            tip = sum(cls.lengths[:order])
            decoded.append(f"{name!r}: t[{tip}]" if n == 1 else f"{name!r}: list(t[{tip}:{tip + n}])")
        # the object's attribute dict as one dict display (assigned to __dict__: cheaper than setattr)
        base = "'_fieldnames': _fn, '_type': _type, '_instances': None, '_instance_field': _if, '_instance_offset': _io"
        src = (
            f"def new({', '.join(fields)}):\n"
            f"    m = _new(_cls)\n"
            f"    m.__dict__ = {{'_header': _H(_id), '_payload': None, '_msgbuf': bytearray(), '_crc': None,\n"
            f"                  '_signed': False, '_link_id': None, {base},\n"
            f"                  {', '.join(f'{f!r}: {f}' for f in fields)}}}\n"
            f"    return m\n"
            f"def payload(m):\n"
            f"    return _u.pack({', '.join(parts)})\n"
            f"def build(t, header, msgbuf, crc, signed, link_id):\n"
            f"    m = _new(_cls)\n"
            f"    m.__dict__ = {{'_header': header, '_payload': msgbuf[6:len(msgbuf) - (15 if signed else 2)],\n"
            f"                  '_msgbuf': msgbuf, '_crc': crc, '_signed': signed, '_link_id': link_id, {base},\n"
            f"                  {', '.join(decoded)}}}\n"
            f"    return m\n"
        )
        exec(compile(src, f"<MessageFormat {cls.msgname}>", "exec"), ns)  # noqa: S102 - source built above
        self.source = src
        self.new = ns["new"]
        self.payload = ns["payload"]
        self.build = ns["build"]


#: The messages of every control period (both directions, plus the pose and heartbeat); the link
#: frames and parses these on its fast path (interfaces/link.py).
FAST_MESSAGE_NAMES = ("PLANT_STATE_A", "PLANT_STATE_B", "ACTUATOR_COMMAND", "CONTROLLER_TELEMETRY",
                      "HEARTBEAT", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED")
_formats: dict = {"module": None, "formats": {}}


def message_formats() -> dict[str, MessageFormat]:
    """``{message name: MessageFormat}`` of :data:`FAST_MESSAGE_NAMES` for the loaded dialect
    module (built once per process, again only if another module object gets loaded)."""
    mod = dialect()
    if _formats["module"] is not mod:
        by_name = {c.msgname: c for c in mod.mavlink_map.values()}
        _formats["formats"] = {name: MessageFormat(by_name[name], mod.MAVLink_header) for name in FAST_MESSAGE_NAMES}
        _formats["module"] = mod
    return _formats["formats"]


def _check_type(msg: Any, expected: str) -> None:
    t = msg.get_type() if hasattr(msg, "get_type") else type(msg).__name__
    if t != expected:
        raise CodecError(f"expected a {expected} message, got {t}")
