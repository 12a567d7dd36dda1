"""The compiled MAVLink 2 wire path of the link's per-period messages (``interfaces/wire.c``).

:class:`interfaces.link.MavlinkLink` frames and scans the messages of every control period
(``codec.FAST_MESSAGE_NAMES``) here; pymavlink keeps everything else (other messages, garbage,
MAVLink 1). Two calls, each one ctypes call:

* :meth:`Wire.frame` ``(index, payload, seq, sysid, compid, timestamp)``: the frame
  ``msg.pack(mav)`` builds (header, payload with trailing zeros removed, CRC-16/MCRF4XX with the
  message's CRC_EXTRA, and on a signing wire the MAVLink 2 signature);
* :meth:`Wire.scan` ``(data)``: the frames of a datagram made only of complete, CRC-valid frames
  of those messages (signed exactly when the wire signs), each with its header fields and whether
  its signature verifies; None for any other datagram (the link's generic path then counts it).

The table of message ids and CRC_EXTRA bytes is read from the generated dialect's classes when a
:class:`Wire` is made (never copied by hand), and each payload is the class's own struct
(``codec.MessageFormat``). ``tests/test_wire.py`` compares frames with pymavlink's byte for byte
(signed and unsigned), the SHA-256 with hashlib and the CRC with pymavlink's ``x25crc``, and runs
damaged datagrams through both parsers.

The library is built at install (``setup.py``; table ``dynamics/native_build.py``: ``WIRE``) and
loaded from beside this file by ``dynamics._native.load_library``, which checks that it was built
from the ``wire.c`` beside it (the ``mrs_source_hash`` it carries).
"""
from __future__ import annotations

import ctypes
import struct
from pathlib import Path
from typing import Any, Optional, Sequence

from dynamics import _native as _dyn
from dynamics.native_build import WIRE

_HERE = Path(__file__).resolve().parent
MAX_MESSAGES = 32        # WIRE_MAX_MESSAGES
MAX_FRAMES = 64          # frames of one datagram the scan reports (a datagram with more: generic path)
_FRAME_ROOM = 10 + 255 + 2 + 13
#: wire.c's WireFrame: start, end, index, len, iflags, cflags, seq, sysid, compid, sig_ok, link_id,
#: (pad), crc, (pad), value_off, timestamp
FRAME = struct.Struct("<iiiiBBBBBBBxHxxiQ")


class WireError(RuntimeError):
    """The wire library is not built, was built from other sources, or its layout does not match."""


_LIB: Optional[ctypes.CDLL] = None


def lib() -> ctypes.CDLL:
    """The loaded library (argtypes set, built from the sources beside it, layout checked)."""
    global _LIB
    if _LIB is None:
        try:
            L = _dyn.load_library(WIRE, _HERE)
        except _dyn.NativeBuildError as e:
            raise WireError(str(e)) from None
        vp, lg = ctypes.c_void_p, ctypes.c_long
        L.mrs_wire_crc.argtypes = [ctypes.c_char_p, lg, ctypes.c_uint16]
        L.mrs_wire_crc.restype = ctypes.c_uint16
        L.mrs_wire_sha256.argtypes = [ctypes.c_char_p, lg, vp]
        # mrs_wire_frame and mrs_wire_scan take C ints and pointers only and are called without
        # argtypes (ctypes' default conversions): ~1 us less per call than with them
        # (mrs_wire_pack too)
        L.mrs_wire_sizeof_frame.restype = lg
        L.mrs_wire_sizeof_context.restype = lg
        if L.mrs_wire_sizeof_frame() != FRAME.size or L.mrs_wire_sizeof_context() != ctypes.sizeof(_Context):
            raise WireError("interfaces/wire.c WireFrame/WireContext layout does not match interfaces/wire.py")
        _LIB = L
    return _LIB


MAX_FIELDS = 16          # WIRE_MAX_FIELDS
MAX_VALUES = 512         # values of one scanned datagram the scan unpacks
#: wire.c's field type codes and sizes, by the generated classes' type names
_TYPES = {"double": (0, 8), "float": (1, 4), "uint32_t": (2, 4), "uint16_t": (3, 2), "uint8_t": (4, 1),
          "uint8_t_mavlink_version": (4, 1), "int32_t": (5, 4), "int16_t": (6, 2), "int8_t": (7, 1)}


class _Field(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int32), ("count", ctypes.c_int32), ("wire_off", ctypes.c_int32),
                ("value_off", ctypes.c_int32)]


class _Context(ctypes.Structure):
    """wire.c's WireContext: the messages a link frames and scans (ids, CRC_EXTRA, layouts), and its signing."""
    _fields_ = [("n", ctypes.c_int), ("msg_id", ctypes.c_uint32 * MAX_MESSAGES),
                ("crc_extra", ctypes.c_uint8 * MAX_MESSAGES), ("size", ctypes.c_int32 * MAX_MESSAGES),
                ("n_values", ctypes.c_int32 * MAX_MESSAGES), ("n_fields", ctypes.c_int32 * MAX_MESSAGES),
                ("field", (_Field * MAX_FIELDS) * MAX_MESSAGES),
                ("signing", ctypes.c_int), ("link_id", ctypes.c_int), ("key", ctypes.c_uint8 * 32)]


def layout(cls: Any) -> tuple[list, dict, int]:
    """A generated message class's layout: ``[(type code, count, wire offset, value offset)]`` in
    wire order (``ordered_fieldnames``), ``{field: (value offset, count)}`` (the values: the
    constructor's ``fieldnames`` order, arrays flattened; count 0 for a scalar) and the number of
    values. Checked against the class's own struct size. ValueError for char and 64-bit fields."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    if any(t not in _TYPES for t in types.values()):
        raise ValueError(f"{cls.msgname}: field types {sorted(set(types.values()) - set(_TYPES))} are not on the wire path")
    where, n_values = {}, 0
    for name in cls.fieldnames:
        where[name] = (n_values, lengths[name])
        n_values += max(1, lengths[name])
    fields, wire_off = [], 0
    for name in cls.ordered_fieldnames:
        code, size = _TYPES[types[name]]
        count = max(1, lengths[name])
        fields.append((code, count, wire_off, where[name][0]))
        wire_off += size * count
    if wire_off != cls.unpacker.size or len(fields) > MAX_FIELDS:
        raise ValueError(f"{cls.msgname}: layout of {wire_off} bytes in {len(fields)} fields, its struct has "
                         f"{cls.unpacker.size} bytes")
    return fields, where, n_values


def crc(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX of ``data`` continued from ``crc`` (pymavlink's ``x25crc``)."""
    return lib().mrs_wire_crc(bytes(data), len(data), crc)


def sha256(data: bytes) -> bytes:
    """SHA-256 of ``data`` (wire.c's own, for the signature)."""
    out = ctypes.create_string_buffer(32)
    lib().mrs_wire_sha256(bytes(data), len(data), out)
    return out.raw


class Wire:
    """Framing and scanning for the message classes ``classes`` (a sequence; index = position),
    signed with ``key`` (32 bytes) and ``link_id`` when a key is given, else unsigned.

    ``values_in`` / ``values_out`` (float64 arrays) carry message values to :meth:`pack` and from
    :meth:`scan`, in each class's ``fieldnames`` order with arrays flattened (``where[index]``:
    ``{field: (offset, count)}``). One per link: it owns its buffers (not thread-safe, as the link).
    """

    def __init__(self, classes: Sequence[Any], key: Optional[bytes] = None, link_id: int = 0):
        import numpy as np

        if len(classes) > MAX_MESSAGES:
            raise ValueError(f"at most {MAX_MESSAGES} message classes, got {len(classes)}")
        if key is not None and len(key) != 32:
            raise ValueError(f"signing key: expected 32 bytes, got {len(key)}")
        L = lib()
        self.classes = tuple(classes)
        self._ctx = c = _Context()
        c.n = len(classes)
        self.where, self.n_values = [], []
        for i, cls in enumerate(classes):
            fields, where, n_values = layout(cls)
            c.msg_id[i] = cls.id              # from the generated dialect
            c.crc_extra[i] = cls.crc_extra
            c.size[i] = cls.unpacker.size
            c.n_values[i] = n_values
            c.n_fields[i] = len(fields)
            for j, f in enumerate(fields):
                c.field[i][j] = _Field(*f)
            self.where.append(where)
            self.n_values.append(n_values)
        c.signing = key is not None
        c.link_id = int(link_id) & 0xFF
        if key is not None:
            ctypes.memmove(c.key, key, 32)
        self._ctx_p = ctypes.c_void_p(ctypes.addressof(c))
        self._out = ctypes.create_string_buffer(_FRAME_ROOM)
        self._frames = ctypes.create_string_buffer(FRAME.size * MAX_FRAMES)
        self.values_in = np.zeros(MAX_VALUES)
        self.values_out = np.zeros(MAX_VALUES)
        self._in_p = ctypes.c_void_p(self.values_in.ctypes.data)
        self._out_p = ctypes.c_void_p(self.values_out.ctypes.data)
        self._frame_fn, self._pack_fn, self._scan_fn = L.mrs_wire_frame, L.mrs_wire_pack, L.mrs_wire_scan

    def frame(self, index: int, payload: bytes, seq: int, sysid: int, compid: int, timestamp: int = 0) -> bytes:
        """The frame of the message ``classes[index]`` with this (untruncated) payload, signed (with
        the 48-bit ``timestamp``) when the wire was made with a key."""
        n = self._frame_fn(self._ctx_p, index, payload, len(payload), (seq << 16) | (sysid << 8) | compid,
                           timestamp & 0xFFFFFF, (timestamp >> 24) & 0xFFFFFF, self._out)
        return ctypes.string_at(self._out, n)

    def pack(self, index: int, offset: int, seq: int, sysid: int, compid: int, timestamp: int = 0) -> Optional[bytes]:
        """As :meth:`frame`, the payload built from ``values_in[offset:]``; None when an integer
        field's value is not an integer in its range (the caller's codec then says which)."""
        n = self._pack_fn(self._ctx_p, index, self._in_p, offset, (seq << 16) | (sysid << 8) | compid,
                          timestamp & 0xFFFFFF, (timestamp >> 24) & 0xFFFFFF, self._out)
        return ctypes.string_at(self._out, n) if n > 0 else None

    def scan(self, data: bytes) -> Optional[list]:
        """``[(start, end, index, len, iflags, cflags, seq, sysid, compid, sig_ok, link_id, crc,
        value_off, timestamp)]`` for a datagram of well-formed frames of our messages (see the
        module docstring), else None; each frame's values in ``values_out[value_off:]`` (value_off
        -1: they did not fit)."""
        n = self._scan_fn(self._ctx_p, data, len(data), self._frames, MAX_FRAMES, self._out_p, MAX_VALUES)
        if n < 0:
            return None
        buf, size = self._frames, FRAME.size
        return [FRAME.unpack_from(buf, i * size) for i in range(n)]
