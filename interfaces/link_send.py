"""Sending for :class:`interfaces.link.MavlinkLink`: framing (pymavlink's ``pack``, or the
compiled wire path for the per-period messages), datagrams, counters and the tx hooks; messages
given as values (:meth:`DatagramSender.send_values`). The link's module docstring has the rules.
"""
from __future__ import annotations

from typing import Any, Optional, Sequence

from interfaces.signing import signing_timestamp_now


class DatagramSender:
    """The sending half of :class:`interfaces.link.MavlinkLink` (a mixin): it uses the link's
    ``counters``, ``mav``, ``signing``, ``sock``, ``_mod``, ``_fast``, ``_fast_tx``, ``_fast_index``,
    ``_wire``, ``_hooks`` and ``_peer``, all set by ``MavlinkLink.__init__``."""

    def pack(self, msg: Any) -> bytes:
        """Frame ``msg`` with our ids, the next sequence number and (if on) a signature."""
        mav = self.mav
        if self.signing:
            now = signing_timestamp_now()
            if now > mav.signing.timestamp:
                mav.signing.timestamp = now
        fast = self._fast_tx.get(type(msg)) if self._fast else None
        buf = msg.pack(mav) if fast is None else self._frame(msg, *fast)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    def _frame(self, msg: Any, index: int, fmt: Any) -> bytes:
        """``msg.pack(self.mav)`` for a message of the fast set (codec.FAST_MESSAGE_NAMES): the
        same bytes and the same attributes left on ``msg`` (``_header``, ``_payload``,
        ``_msgbuf``, ``_crc``). The payload from the class's own struct (``fmt.payload``), the rest
        (zero truncation, header, CRC-16/MCRF4XX with the CRC extra, signature) in one compiled call
        (interfaces/wire.c), as ``MAVLink_message._pack`` and ``sign_packet`` do."""
        mav = self.mav
        sg = mav.signing
        frame = self._wire.frame(index, fmt.payload(msg), mav.seq, mav.srcSystem, mav.srcComponent, sg.timestamp)
        if self.signing:
            sg.timestamp += 1
        plen = frame[1]
        msg._header = self._mod.MAVLink_header(fmt.msg_id, frame[2], 0, plen, mav.seq, mav.srcSystem,
                                               mav.srcComponent)
        msg._payload = frame[10:10 + plen]
        msg._msgbuf = bytearray(frame)
        msg._crc = frame[10 + plen] | frame[11 + plen] << 8
        return frame

    def send(self, msg: Any) -> bool:
        """Send one message in its own datagram; False (and counted) when it could not be sent."""
        return self.send_many((msg,), coalesce=False)

    def send_many(self, msgs: Sequence[Any], coalesce: bool = True) -> bool:
        """Send messages, by default as one datagram of consecutive frames (one syscall, one wake-up).

        Returns True when every datagram left. Frames not sent still used a sequence number, so the
        receiver sees the loss as a gap.
        """
        if len(msgs) == 1:       # the common case (a command, a telemetry message): no grouping
            return self._send_one(msgs[0])
        frames = [self.pack(m) for m in msgs]
        if self._peer is None:
            self.counters.send_errors += len(frames)
            return False
        if coalesce and len(frames) > 1 and sum(map(len, frames)) <= 65507:
            datagrams = [(b"".join(frames), range(len(frames)))]
        else:
            datagrams = [(f, range(i, i + 1)) for i, f in enumerate(frames)]
        ok = True
        c = self.counters
        for data, idx in datagrams:
            try:
                self.sock.sendto(data, self._peer)
            except OSError:  # includes ConnectionRefusedError, BlockingIOError (socket buffer full)
                ok = False
                c.send_errors += len(idx)
                continue
            c.datagrams_sent += 1
            c.bytes_sent += len(data)
            c.sent += len(idx)
            for i in idx:
                for h in self._hooks:
                    h("tx", frames[i], msgs[i])
        return ok

    def message_index(self, name: str) -> int:
        """The compiled path's index of message ``name`` (one of ``codec.FAST_MESSAGE_NAMES``)."""
        return self._fast_index[name]

    def send_values(self, values: Any, messages: Sequence[tuple[int, int]]) -> bool:
        """Send messages given by their values as one datagram: ``messages`` = ``[(index, offset)]``
        (``message_index``), each message's values at ``values[offset:]`` (float64, the class's
        ``fieldnames`` order, arrays flattened: ``value_layout``). Framed as :meth:`pack` frames a
        message object (sequence numbers, signing), in compiled code; the same bytes. The hooks see
        the frames with ``msg`` None. ValueError when an integer field's value is not an integer in
        its range (nothing is sent)."""
        wire, mav = self._wire, self.mav
        n = len(values)
        wire.values_in[:n] = values
        sg = mav.signing
        if self.signing:
            now = signing_timestamp_now()
            if now > sg.timestamp:
                sg.timestamp = now
        frames = []
        for index, offset in messages:
            frame = wire.pack(index, offset, mav.seq, mav.srcSystem, mav.srcComponent, sg.timestamp)
            if frame is None:
                raise ValueError(f"{wire.classes[index].msgname}: a value does not fit its integer field")
            if self.signing:
                sg.timestamp += 1
            mav.seq = (mav.seq + 1) & 0xFF
            frames.append(frame)
        data = b"".join(frames)
        c = self.counters
        if self._peer is None:
            c.send_errors += len(frames)
            return False
        try:
            self.sock.sendto(data, self._peer)
        except OSError:
            c.send_errors += len(frames)
            return False
        c.datagrams_sent += 1
        c.bytes_sent += len(data)
        c.sent += len(frames)
        for frame in frames:
            for h in self._hooks:
                h("tx", frame, None)
        return True

    def _send_one(self, msg: Any) -> bool:
        """:meth:`send_many` of one message (its own datagram)."""
        frame = self.pack(msg)
        c = self.counters
        if self._peer is None:
            c.send_errors += 1
            return False
        try:
            self.sock.sendto(frame, self._peer)
        except OSError:
            c.send_errors += 1
            return False
        c.datagrams_sent += 1
        c.bytes_sent += len(frame)
        c.sent += 1
        for h in self._hooks:
            h("tx", frame, msg)
        return True

    def send_raw(self, data: bytes, address: Optional[tuple[str, int]] = None) -> bool:
        """Send bytes as they are (tests, replay); not counted as frames, not hooked."""
        try:
            self.sock.sendto(data, address or self._peer)
        except (OSError, TypeError):
            self.counters.send_errors += 1
            return False
        return True
