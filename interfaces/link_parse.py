"""Parsing one received datagram for :class:`interfaces.link.MavlinkLink`: every frame counted.

The generic path is pymavlink's robust parser, reset before each datagram; the fast path decodes a
datagram that holds only complete, CRC-valid frames of ``codec.FAST_MESSAGE_NAMES`` into the
objects ``MAVLink.decode`` builds (``codec.MessageFormat``). Both hand each message to
:meth:`DatagramParser._accept` (system and session filters, queue, hooks); what is dropped lands
in one reason counter of ``LinkCounters``. The link's module docstring has the rules.
"""
from __future__ import annotations

from typing import Any, Optional


class RouteFailure(Exception):
    """An exception raised by a route's handler (its ``__cause__``), carried past the parser's
    backstop and re-raised once the datagram is counted."""


class DatagramParser:
    """The receiving half of :class:`interfaces.link.MavlinkLink` (a mixin): it uses the link's
    ``counters``, ``options``, ``mav``, ``signing``, ``_mod``, ``_fast``, ``_fast_fmts``, ``_wire``,
    ``_queue``, ``_hooks``, ``_session``, ``_peer`` / ``_peer_fixed`` and the per-datagram
    ``_addr`` / ``_accepted``, all set by ``MavlinkLink.__init__``."""

    def _handle_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        c = self.counters
        c.datagrams_received += 1
        c.bytes_received += len(data)
        if not data:
            c.empty += 1
            c.datagrams_dropped += 1
            return
        frames = self._fast_frames(data) if self._fast else None
        self._accepted = 0   # frames of this datagram accepted so far (counted by _accept)
        self._addr = addr
        failed = None
        try:
            if frames is not None:
                self._parse_fast(data, frames)
            else:
                self._parse_generic(data)
        except RouteFailure as exc:   # the consumer's own error, not the parser's: it propagates
            failed = exc
        except self._mod.MAVError:
            c.parse_errors += 1
        except Exception:  # backstop: a parser bug must not take the link down
            c.parse_exceptions += 1
        if self._accepted:
            c.datagrams_accepted += 1
            if not self._peer_fixed:
                self._peer = addr
        else:
            c.datagrams_dropped += 1
        if failed is not None:
            raise failed.__cause__

    def _admitted(self, sysid: int, compid: int) -> bool:
        """Whether a well-formed frame from (``_addr``, sysid, compid) passes the system and session
        filters; counts it (accepted, or the reason it is dropped)."""
        c = self.counters
        accept_systems = self.options.accept_systems
        if accept_systems is not None and sysid not in accept_systems:
            c.wrong_system += 1
        elif self._session is not None and (self._addr != self._session[0] or sysid != self._session[1]
                                            or compid != self._session[2]):
            c.foreign += 1
        else:
            self._accepted += 1
            c.frames_received += 1
            return True
        return False

    def _accept(self, m: Any) -> None:
        """Count, queue and hook one decoded message (or count why it is dropped)."""
        mid = m.get_msgId()
        if mid == self._bad_data_id:
            self._count_bad(m)
        elif mid == self._unknown_id:
            self.counters.unknown += 1
        elif self._admitted(m.get_srcSystem(), m.get_srcComponent()):
            m._mrs_addr = self._addr
            self._queue.append(m)
            if self._hooks:
                frame = bytes(m.get_msgbuf())
                for h in self._hooks:
                    h("rx", frame, m)

    def _parse_generic(self, data: bytes) -> None:
        """pymavlink's robust parser on one datagram (any content: garbage, other messages)."""
        mav = self.mav
        # One datagram at a time: forget whatever the previous one left in the parser.
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = self._mod.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False
        m = mav.parse_char(data)
        while m is not None:
            self._accept(m)
            m = mav.parse_char(b"")
        if mav.buf_len() > 0:
            self.counters.truncated += 1

    def _fast_frames(self, data: bytes) -> Optional[list]:
        """The frames of a datagram that consists only of complete MAVLink 2 frames of the fast set
        (codec.FAST_MESSAGE_NAMES) with a valid CRC, unsigned on a plain link and signed on a
        signing one, each with whether its signature verifies (``interfaces.wire.Wire.scan``, one
        compiled call). None for anything else; the generic parser then handles the whole datagram
        and counts what is wrong with it. Reads only, changes no state."""
        return self._wire.scan(data)

    def _parse_fast(self, data: bytes, frames: list) -> None:
        """Decode the frames :meth:`_fast_frames` found, as ``MAVLink.parse_char``/``decode``
        would: signature first (in order, so a replay is caught the same way; the digest from the
        scan, the stream timestamps by ``check_stream``), then the same message object, handed to
        :meth:`_accept` (system filter, queue, hooks); pymavlink's counters too."""
        mav = self.mav
        header = self._mod.MAVLink_header
        fmts = self._fast_fmts
        mav.total_bytes_received += len(data)
        routes = self._routes
        for pos, end, index, mlen, iflags, cflags, seq, sysid, compid, sig_ok, link_id, crc, voff, ts in frames:
            fmt = fmts[index]
            mav.total_packets_received += 1
            if iflags:   # a signing link (else the frame took the generic path)
                sg = mav.signing
                sg.sig_count += 1
                if not sig_ok:
                    mav.last_signature_reject = "bad_signature"
                if not sig_ok or not mav.check_stream(link_id, sysid, compid, ts):
                    sg.badsig_count += 1
                    mav.total_receive_errors += 1
                    self._count_bad(self._mod.MAVLink_bad_data(bytearray(data[pos:end]), "Invalid signature"))
                    continue
                sg.goodsig_count += 1
            route = routes[index]
            if route is not None and voff >= 0:   # the consumer takes the values (see MavlinkLink.route)
                if self._admitted(sysid, compid):   # the hooks first, as for a queued message
                    frame = data[pos:end]
                    self.routed += 1
                    for h in self._hooks:
                        h("rx", frame, None)
                    try:
                        route(voff, frame, sysid, compid, self._addr)
                    except Exception as exc:
                        raise RouteFailure() from exc
                continue
            if mlen >= fmt.size:   # (longer: the extra bytes are ignored, as decode does)
                t = fmt.unpacker.unpack_from(data, pos + 10)
            else:                  # trailing zeros were stripped by the sender: pad them back
                t = fmt.unpacker.unpack(data[pos + 10:pos + 10 + mlen] + bytes(fmt.size - mlen))
            signed = iflags != 0
            msgbuf = bytearray(data[pos:end])
            self._accept(fmt.build(t, header(fmt.msg_id, iflags, cflags, mlen, seq, sysid, compid), msgbuf, crc,
                                   signed, link_id if signed else None))

    def _count_bad(self, m: Any) -> None:
        c = self.counters
        reason = str(m.reason)
        if reason.startswith("invalid MAVLink CRC"):
            c.bad_crc += 1
        elif reason == "Bad prefix" or reason.startswith("invalid MAVLink prefix"):
            c.bad_prefix += 1
        elif reason == "Invalid signature":
            data = m.data
            signed = len(data) > 2 and data[0] == self._mod.PROTOCOL_MARKER_V2 and data[2] & self._mod.MAVLINK_IFLAG_SIGNED
            if not signed:
                c.unsigned += 1
            elif getattr(self.mav, "last_signature_reject", "") == "replayed":
                c.replayed += 1
            else:
                c.bad_signature += 1
        else:
            c.bad_other += 1
