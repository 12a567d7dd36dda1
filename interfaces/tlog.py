"""Telemetry logs (.tlog): write MAVLink frames with timestamps, read them back.

Format (the one QGroundControl, MAVProxy and pymavlink's ``mavlogdump.py`` read): a sequence of
records, each an 8-byte big-endian unsigned microsecond timestamp (Unix epoch) followed by one raw
MAVLink frame. The two low bits of the timestamp carry a link id (0..3) -- mavutil exposes them as
``msg._link`` and ``mavlogdump.py --link N`` filters on them -- so timestamps have 4 us
resolution. This project uses the id as ``2 * link + direction`` with direction 0 = sent (tx) and
1 = received (rx), link 0 or 1 (see :func:`link_direction_id`).

The writer hands every record (or, with :meth:`TlogWriter.write_records`, every batch of whole
records) to the kernel with one ``os.write`` call on an unbuffered file descriptor, so a crash or
a ``kill -9`` of the process never leaves half a record and loses nothing already written; ``sync_interval_s`` additionally ``fsync``s that often (power-loss
durability at the price of a possible multi-millisecond stall, hence off by default).
"""
from __future__ import annotations

import atexit
import os
import struct
import time
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Optional, Union

from interfaces import mavlink_dialect

DIR_TX = 0
DIR_RX = 1
_HEADER = struct.Struct(">Q")
_MAGIC_V1 = 0xFE
_MAGIC_V2 = 0xFD
_SIGNED = 0x01


class TlogFormatError(ValueError):
    """The file is not a tlog, or a record is truncated; the message names the file and byte offset."""


def link_direction_id(link: int, direction: str) -> int:
    """The 2-bit record id of frames of ``link`` (0 or 1) going ``direction`` (``"tx"`` or ``"rx"``)."""
    if link not in (0, 1):
        raise ValueError(f"link: expected 0 or 1, got {link!r}")
    if direction not in ("tx", "rx"):
        raise ValueError(f"direction: expected 'tx' or 'rx', got {direction!r}")
    return 2 * link + (DIR_RX if direction == "rx" else DIR_TX)


def now_usec() -> int:
    """Current Unix time in microseconds."""
    return time.time_ns() // 1000


_open_writers: "weakref.WeakSet[TlogWriter]" = weakref.WeakSet()


@atexit.register
def _close_all() -> None:
    for w in list(_open_writers):
        w.close()


class TlogWriter:
    """Appends ``(timestamp, frame)`` records to a .tlog file, one ``os.write`` per record.

    ``append``: keep an existing file's records (else truncate). ``sync_interval_s``: fsync at most
    this often (None: never; records still reach the OS at once). Closed by :meth:`close`, by
    ``with``, or at interpreter exit.
    """

    def __init__(self, path: Union[str, Path], *, append: bool = False, sync_interval_s: Optional[float] = None) -> None:
        self.path = Path(path)
        flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC)
        self._fd: Optional[int] = os.open(str(self.path), flags, 0o644)
        self.sync_interval_s = sync_interval_s
        self._last_sync = time.monotonic()
        self.records_written = 0
        self.bytes_written = 0
        _open_writers.add(self)

    @property
    def closed(self) -> bool:
        return self._fd is None

    def write(self, frame: Union[bytes, bytearray], link_id: int = 0, t_usec: Optional[int] = None) -> None:
        """Write one record: ``frame`` (a raw MAVLink frame) stamped ``t_usec`` (default: now), id ``link_id`` (0..3)."""
        self.write_records(((frame, link_id, now_usec() if t_usec is None else t_usec),))

    def write_records(self, records) -> None:
        """Write several records ``(frame, link_id, t_usec)`` with one ``os.write``: the same bytes
        as :meth:`write` for each in turn, one system call instead of one per record (the
        orchestrator writes a period's frames this way). The batch reaches the file whole, or
        (full disk, signal) up to some byte that the loop then finishes, as :meth:`write` does."""
        if self._fd is None:
            raise ValueError(f"tlog {self.path} is closed")
        pack = _HEADER.pack
        parts = []
        for frame, link_id, t_usec in records:
            if not 0 <= link_id <= 3:
                raise ValueError(f"link_id: expected 0..3, got {link_id!r}")
            parts.append(pack((int(t_usec) & ~3) | link_id))
            parts.append(frame)
        if not parts:
            return
        data = b"".join(parts)
        n = os.write(self._fd, data)
        while n < len(data):  # only on a full disk or a signal; finish the batch
            n += os.write(self._fd, data[n:])
        self.records_written += len(parts) // 2
        self.bytes_written += len(data)
        if self.sync_interval_s is not None and time.monotonic() - self._last_sync >= self.sync_interval_s:
            self.flush()

    def write_message(self, msg: Any, link_id: int = 0, t_usec: Optional[int] = None) -> None:
        """Write a packed or received pymavlink message (its ``get_msgbuf()``)."""
        self.write(msg.get_msgbuf(), link_id, t_usec)

    def link_hook(self, link: int = 0) -> Callable[[str, bytes, Any], None]:
        """A :class:`interfaces.link.MavlinkLink` hook logging tx/rx frames with ids ``2*link + dir``."""
        ids = {"tx": link_direction_id(link, "tx"), "rx": link_direction_id(link, "rx")}

        def hook(direction: str, frame: bytes, msg: Any) -> None:
            if self._fd is not None:
                self.write(frame, ids[direction])

        return hook

    def flush(self) -> None:
        """fsync the file (records are already in the OS after each write)."""
        if self._fd is not None:
            try:
                os.fsync(self._fd)
            except OSError:
                pass
            self._last_sync = time.monotonic()

    def close(self) -> None:
        """Flush and close; idempotent."""
        fd, self._fd = self._fd, None
        if fd is not None:
            try:
                os.fsync(fd)
            except OSError:
                pass
            os.close(fd)
        _open_writers.discard(self)

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


@dataclass(frozen=True)
class TlogRecord:
    """One record: ``t_usec`` with the two id bits cleared, the ``link_id`` they held, the frame bytes."""

    offset: int
    t_usec: int
    link_id: int
    frame: bytes

    @property
    def time_s(self) -> float:
        return self.t_usec * 1e-6


def frame_length(buf: Union[bytes, bytearray, memoryview], pos: int) -> int:
    """Length of the MAVLink frame starting at ``buf[pos]`` from its header (needs 3 bytes there)."""
    magic = buf[pos]
    plen = buf[pos + 1]
    if magic == _MAGIC_V2:
        return 10 + plen + 2 + (13 if buf[pos + 2] & _SIGNED else 0)
    if magic == _MAGIC_V1:
        return 6 + plen + 2
    raise ValueError(f"0x{magic:02x} is not a MAVLink magic byte")


def iter_records(source: Union[str, Path, bytes], *, strict: bool = True) -> Iterator[TlogRecord]:
    """The records of a tlog file (or of its bytes), split by the frames' own length fields.

    Raises :class:`TlogFormatError` where a record does not start with a timestamp and a MAVLink
    magic byte ("not a tlog"), or where the file ends inside a record ("truncated"); with
    ``strict=False`` a truncated last record is silently dropped instead.
    """
    if isinstance(source, (bytes, bytearray)):
        data, name = bytes(source), "<bytes>"
    else:
        name = str(source)
        try:
            data = Path(source).read_bytes()
        except OSError as exc:
            raise TlogFormatError(f"{name}: cannot read: {exc.strerror or exc}") from exc
    pos, n, size = 0, 0, len(data)
    while pos < size:
        if size - pos < 8 + 3:
            if n == 0:
                raise TlogFormatError(f"{name}: not a tlog: {size} bytes, shorter than one record")
            if strict:
                raise TlogFormatError(f"{name}: truncated record {n} at byte {pos}: {size - pos} bytes left, a record needs at least 11")
            return
        magic = data[pos + 8]
        if magic not in (_MAGIC_V1, _MAGIC_V2):
            what = "not a tlog" if n == 0 else f"corrupt record {n}"
            raise TlogFormatError(f"{name}: {what}: byte {pos + 8} is 0x{magic:02x} where a MAVLink frame (0xfd/0xfe) should start")
        flen = frame_length(data, pos + 8)
        end = pos + 8 + flen
        if end > size:
            if strict:
                raise TlogFormatError(f"{name}: truncated record {n} at byte {pos}: frame needs {flen} bytes, {size - pos - 8} left")
            return
        (stamp,) = _HEADER.unpack_from(data, pos)
        yield TlogRecord(pos, stamp & ~3, stamp & 3, data[pos + 8:end])
        pos = end
        n += 1


class RecordScanner:
    """The records of a tlog file, read in chunks (memory bounded by ``chunk_bytes``, not the file),
    as plain tuples ``(offset, stamp, frame)`` (``stamp`` with its link-id bits; ``frame`` bytes).

    A record the file ends inside (a torn last record: the writer was killed mid-write, or the
    file was copied while growing) ends the iteration and is described in :attr:`torn`; a record
    that does not start with a timestamp and a MAVLink magic byte raises :class:`TlogFormatError`
    as :func:`iter_records` does. ``records`` counts what was yielded.
    """

    def __init__(self, path: Union[str, Path], chunk_bytes: int = 1 << 22) -> None:
        self.path = Path(path)
        self.chunk_bytes = int(chunk_bytes)
        self.torn: Optional[str] = None
        self.records = 0

    def __iter__(self) -> Iterator[tuple[int, int, bytes]]:
        name = str(self.path)
        try:
            f = open(self.path, "rb")
        except OSError as exc:
            raise TlogFormatError(f"{name}: cannot read: {exc.strerror or exc}") from exc
        with f:
            buf = b""
            base = 0          # file offset of buf[0]
            pos = 0
            unpack = _HEADER.unpack_from
            while True:
                chunk = f.read(self.chunk_bytes)
                if chunk:
                    buf = buf[pos:] + chunk
                    base += pos
                    pos = 0
                size = len(buf)
                while size - pos >= 11:
                    magic = buf[pos + 8]
                    if magic == _MAGIC_V2:
                        end = pos + 20 + buf[pos + 9] + (13 if buf[pos + 10] & _SIGNED else 0)
                    elif magic == _MAGIC_V1:
                        end = pos + 16 + buf[pos + 9]
                    else:
                        what = "not a tlog" if self.records == 0 else f"corrupt record {self.records}"
                        raise TlogFormatError(f"{name}: {what}: byte {base + pos + 8} is 0x{magic:02x} where a "
                                              f"MAVLink frame (0xfd/0xfe) should start")
                    if end > size:
                        break
                    yield base + pos, unpack(buf, pos)[0], buf[pos + 8:end]
                    self.records += 1
                    pos = end
                if not chunk:
                    break
            left = len(buf) - pos
            if left:
                if self.records == 0:
                    raise TlogFormatError(f"{name}: not a tlog: {left} bytes, shorter than one record")
                self.torn = (f"{name}: the last record (byte {base + pos}, {left} bytes) is torn: the file ends "
                             f"inside it; it is ignored")


def read_messages(source: Union[str, Path, bytes], *, strict: bool = True) -> Iterator[tuple[TlogRecord, Any]]:
    """``(record, message)`` for every record; a frame that does not decode (bad CRC, ...) gives a
    ``BAD_DATA`` message with the reason, an id not in the dialect an ``UNKNOWN_<id>`` one.
    Signatures are not verified (the reader holds no key)."""
    mod = mavlink_dialect.load()
    mav = mod.MAVLink(None)
    for rec in iter_records(source, strict=strict):
        try:
            msg = mav.decode(bytearray(rec.frame))
        except mod.MAVError as exc:
            msg = mod.MAVLink_bad_data(rec.frame, str(exc.message))
        except Exception as exc:  # a parser bug must not stop a log reader
            msg = mod.MAVLink_bad_data(rec.frame, f"{type(exc).__name__}: {exc}")
        yield rec, msg


__all__ = ["DIR_RX", "DIR_TX", "RecordScanner", "TlogFormatError", "TlogRecord", "TlogWriter", "frame_length", "iter_records",
           "link_direction_id", "now_usec", "read_messages"]
