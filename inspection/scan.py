"""What ``mrs inspect`` needs of each tlog record, without pymavlink's decoder: one pass, constant memory.

A 600 s lockstep log holds ~0.5 M records; decoding each into a pymavlink message object (and
keeping them all) took 19.3 s and 1.2 GB (issue 12). The report needs only the header (type,
system, component, sequence), whether the frame is valid (CRC), and for the lockstep timeline
the ``step`` (and ``time_s``) of PLANT_STATE_A/B and ACTUATOR_COMMAND. :func:`light_records`
reads the file in chunks (:class:`interfaces.tlog.RecordScanner`) and yields one tuple
:data:`Light` per record:

    (t_usec, link_id, type name, src_system, src_component, seq, step or None, time_s or None)

with the type ``"BAD_DATA"`` for a frame whose CRC does not match (as pymavlink's decoder) and
``"UNKNOWN_<id>"`` for an id not in the dialect. :func:`light_from_messages` makes the same
tuples from decoded ``(record, message)`` pairs; tests/test_tlog_inspect.py checks the two agree.
"""
from __future__ import annotations

from typing import Any, Iterable, Iterator, Optional

_STEP_TYPES = ("PLANT_STATE_A", "PLANT_STATE_B", "ACTUATOR_COMMAND")


class LightDecoder:
    """Header, CRC and step of one MAVLink 1/2 frame, from the dialect's tables."""

    def __init__(self) -> None:
        import re
        import struct

        from interfaces import mavlink_dialect

        mod = mavlink_dialect.load()
        self._ignore_crc = bool(mod.MAVLINK_IGNORE_CRC)
        crc = getattr(mod, "mcrf4xx", None)
        if crc is None:   # pymavlink without fastcrc: its pure-Python X.25
            from pymavlink.generator.mavcrc import x25crc

            def crc(data: bytes, init: int = 0xFFFF) -> int:
                c = x25crc()
                c.crc = init
                c.accumulate(data)
                return c.crc
        self._crc = crc
        # msg id -> (name, CRC extra byte, (step struct, step offset, time struct, time offset) or None)
        self._types: dict = {}
        for mid, cls in mod.mavlink_map.items():
            steps = None
            if cls.msgname in _STEP_TYPES:
                # byte offset of each field in the payload (wire order): the format's tokens in order
                tokens = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format.lstrip("<"))
                at, off = {}, 0
                for fname, (count, code) in zip(cls.ordered_fieldnames, tokens):
                    at[fname] = (struct.Struct("<" + code), off)
                    off += struct.calcsize(f"<{count}{code}")
                steps = at["step"] + (at.get("time_s") or (None, None))
            self._types[mid] = (cls.msgname, bytes([cls.crc_extra]), steps)

    def decode(self, stamp: int, frame: bytes) -> tuple:
        """The :data:`Light` tuple of one record (``stamp`` with its link-id bits)."""
        t_us, link = stamp & ~3, stamp & 3
        if frame[0] == 0xFD:
            seq, sysid, comp = frame[4], frame[5], frame[6]
            mid = frame[7] | frame[8] << 8 | frame[9] << 16
            body = 10
        else:
            seq, sysid, comp, mid = frame[2], frame[3], frame[4], frame[5]
            body = 6
        crc_at = body + frame[1]
        info = self._types.get(mid)
        if info is None:
            return (t_us, link, f"UNKNOWN_{mid}", sysid, comp, seq, None, None)
        name, extra, steps = info
        if not self._ignore_crc:
            crc = self._crc
            if crc(extra, crc(frame[1:crc_at], 0xFFFF)) != frame[crc_at] | frame[crc_at + 1] << 8:
                return (t_us, link, "BAD_DATA", sysid, comp, seq, None, None)
        if steps is None:
            return (t_us, link, name, sysid, comp, seq, None, None)
        s_step, o_step, s_time, o_time = steps
        payload = frame[body:crc_at]
        need = max(o_step + s_step.size, 0 if s_time is None else o_time + s_time.size)
        if len(payload) < need:                   # MAVLink 2 strips trailing zeros
            payload = payload + bytes(need - len(payload))
        step = s_step.unpack_from(payload, o_step)[0]
        return (t_us, link, name, sysid, comp, seq, step, None if s_time is None else s_time.unpack_from(payload, o_time)[0])


def light_records(scanner: Iterable[tuple[int, int, bytes]], links: Optional[set] = None) -> Iterator[tuple]:
    """:data:`Light` tuples of the records of a :class:`interfaces.tlog.RecordScanner` (only link
    ids in ``links``, if given)."""
    dec = LightDecoder().decode
    for _offset, stamp, frame in scanner:
        if links is None or (stamp & 3) in links:
            yield dec(stamp, frame)


def light_from_messages(items: Iterable[tuple[Any, Any]]) -> Iterator[tuple]:
    """:data:`Light` tuples of decoded ``(TlogRecord, message)`` pairs."""
    for rec, msg in items:
        mtype = msg.get_type()
        if mtype == "BAD_DATA" or mtype.startswith("UNKNOWN"):
            yield (rec.t_usec, rec.link_id, mtype, None, None, None, None, None)
            continue
        hdr = msg.get_header()
        step = getattr(msg, "step", None) if mtype in _STEP_TYPES else None
        t = getattr(msg, "time_s", None) if mtype in _STEP_TYPES else None
        yield (rec.t_usec, rec.link_id, mtype, hdr.srcSystem, hdr.srcComponent, hdr.seq, step, t)


__all__ = ["LightDecoder", "light_from_messages", "light_records"]
