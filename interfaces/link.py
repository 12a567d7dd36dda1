"""A UDP MAVLink 2 endpoint that survives garbage: one datagram at a time, every frame counted.

Built on the generated dialect (``interfaces/mavlink_dialect.py``) and a raw UDP socket rather
than ``mavutil``, following the measurements in ``shared/design/mavlink-notes.md``:

* every datagram is parsed on its own: the parser's ``buf``, ``buf_index`` and
  ``expected_length`` are reset first, so a truncated frame never swallows the next datagram and
  a bad prefix never builds a backlog;
* ``robust_parsing = True`` turns errors into ``BAD_DATA`` messages, which are dropped and
  counted by reason; ``MAVError`` and, as a backstop, any ``Exception`` from the parser are caught
  and counted; ``UNKNOWN_*`` messages (ids not in the dialect) are dropped and counted;
* frames from a system id outside ``accept_systems`` are dropped and counted; once
  :meth:`MavlinkLink.restrict` names the one peer of a session (address, system, component),
  every frame from anyone else is dropped and counted (``foreign``);
* every accepted message carries its sender's address (``msg._mrs_addr``); a peer set by the
  caller (``LinkOptions.peer`` or the ``peer`` setter) is kept: a datagram from elsewhere never
  redirects what we send;
* optional MAVLink 2 signing from a 32-byte key file. Unsigned frames are rejected and counted
  here (pymavlink counts them nowhere); ``allow_unsigned_callback`` is never set, because pymavlink
  also consults it for badly signed frames. The signature is verified *before* the stream
  timestamp is updated (pymavlink updates it first, so one forged frame with a future timestamp
  would lock the genuine sender out); wrong-key and replayed frames are counted apart.
* ``recv(timeout)`` returns None at the deadline and never blocks longer; socket errors
  (``OSError``, including ``ConnectionRefusedError`` after the peer is gone) are counted, not
  raised, on both send and receive;
* loopback only, unless ``allow_non_loopback=True``.

A hook ``hook(direction, frame, msg)`` sees every frame sent (``"tx"``, after the datagram left)
and every frame accepted (``"rx"``); :meth:`interfaces.tlog.TlogWriter.link_hook` makes one that
logs.

Fast paths (the messages of every control period, ``codec.FAST_MESSAGE_NAMES``): :meth:`pack`
frames them in compiled code (``interfaces/wire.c``: header, zero truncation, CRC with the class's
CRC_EXTRA, signature) instead of pymavlink's generic ``_pack``, and a datagram that holds nothing
but complete, CRC-valid frames of those types (signed exactly when signing is on) is scanned and
its signatures verified there, then decoded into the message objects ``MAVLink.decode`` builds
(``codec.MessageFormat``) or, for a message with a :meth:`route`, handed to its consumer as values;
:meth:`send_values` sends messages given by their values. Everything else -- garbage, truncated
or corrupted frames, other messages, MAVLink 1 -- takes the generic path, which counts it as
before. Same bytes, messages, signature checks and counters either way (tests/test_mavlink_link.py
and tests/test_wire.py compare the paths).
"""
from __future__ import annotations

import ipaddress
import select
import socket
import time
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Optional, Union

from interfaces import codec, mavlink_dialect, wire
from interfaces.signing import (SigningKeyError, _signed_mavlink_class, load_signing_key,  # noqa: F401
                                signing_timestamp_now, write_signing_key)
from interfaces.link_parse import DatagramParser
from interfaces.link_send import DatagramSender
from interfaces.spin import SpinPolicy, thread_cpu_s

#: ``hook(direction, frame, msg)`` with direction ``"tx"`` or ``"rx"`` and the raw frame bytes.
FrameHook = Callable[[str, bytes, Any], None]

_MAX_DATAGRAM = 65535
_LATE_DATAGRAMS = 256  # datagrams recv() still examines once its deadline has passed


class LinkError(OSError):
    """The endpoint cannot be set up (address refused, bind failed); the message says why."""


@dataclass
class LinkCounters:
    """Everything the endpoint saw or did. Each dropped frame lands in exactly one reason counter.

    ``datagrams_received = datagrams_accepted + datagrams_dropped`` where a datagram is accepted
    when it yields at least one accepted frame.
    """

    datagrams_received: int = 0
    datagrams_accepted: int = 0
    datagrams_dropped: int = 0
    bytes_received: int = 0
    frames_received: int = 0  # accepted frames
    bad_crc: int = 0
    bad_prefix: int = 0  # bytes that do not start a frame (a run of them counts once)
    truncated: int = 0  # a datagram ending inside a frame
    empty: int = 0  # zero-length datagrams
    bad_other: int = 0  # bad length, bad incompat flags, unpack errors
    unknown: int = 0  # message id not in the dialect
    wrong_system: int = 0
    foreign: int = 0  # restricted to one session peer: a frame from another address / system / component
    unsigned: int = 0  # signing on: unsigned (or MAVLink 1) frame
    bad_signature: int = 0  # signing on: signature does not verify (wrong key, corrupted)
    replayed: int = 0  # signing on: good signature, timestamp not newer than the stream's last / stale
    parse_errors: int = 0  # MAVError escaping the robust parser
    parse_exceptions: int = 0  # any other exception from the parser (backstop)
    ignored: int = 0  # accepted but not of the type recv_match asked for
    recv_errors: int = 0  # OSError from recvfrom
    sent: int = 0  # frames sent
    bytes_sent: int = 0
    datagrams_sent: int = 0
    send_errors: int = 0  # OSError from sendto, or no peer known yet (frames not sent)

    def as_dict(self) -> dict[str, int]:
        return asdict(self)

    @property
    def frames_rejected(self) -> int:
        """Sum of the per-frame reject reasons."""
        return (self.bad_crc + self.bad_prefix + self.truncated + self.empty + self.bad_other + self.unknown
                + self.wrong_system + self.foreign + self.unsigned + self.bad_signature + self.replayed
                + self.parse_errors + self.parse_exceptions)


@dataclass(frozen=True)
class LinkOptions:
    """Configuration of a :class:`MavlinkLink`.

    bind: local (host, port); port 0 picks a free one. peer: where to send; None learns it from
    the first accepted frame (like mavutil's ``udpin``) and follows the latest sender of an
    accepted frame until a peer is set (``MavlinkLink.peer = ...``), which is then kept. system_id/component_id: our ids in sent frames. accept_systems: source system
    ids accepted (None: any). signing_key_file / signing_key: enable MAVLink 2 signing (the file
    is checked by :func:`load_signing_key`; ``signing_key`` is for tests and callers that already
    hold the key). signing_link_id: link id in our signatures. allow_non_loopback: permit binding
    a non-loopback address (e.g. 0.0.0.0). rcvbuf_bytes: SO_RCVBUF to request. spin_s: how long
    :meth:`MavlinkLink.recv` may busy-poll before it sleeps in ``select`` (0: never spin), and only
    while the thread keeps its CPU uncontested (``interfaces/spin.py``). Spinning halves the
    lockstep round trip on two free CPUs (no wake-up of a sleeping process).
    """

    bind: tuple[str, int] = ("127.0.0.1", 0)
    peer: Optional[tuple[str, int]] = None
    system_id: int = 1
    component_id: int = 1
    accept_systems: Optional[frozenset[int]] = None
    signing_key_file: Optional[Union[str, Path]] = None
    signing_key: Optional[bytes] = None
    signing_link_id: int = 0
    allow_non_loopback: bool = False
    rcvbuf_bytes: Optional[int] = 1 << 20
    spin_s: float = 0.0


def _is_loopback(host: str) -> bool:
    try:
        infos = socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0]).is_loopback for i in infos)


class MavlinkLink(DatagramSender, DatagramParser):
    """A MAVLink 2 endpoint on one UDP socket (see the module docstring).

    >>> with MavlinkLink(LinkOptions(peer=("127.0.0.1", 14560))) as link:  # doctest: +SKIP
    ...     link.send_many(codec.encode_state(t, k, x))
    ...     msg = link.recv_match({"ACTUATOR_COMMAND"}, timeout=0.05)
    """

    def __init__(self, options: Optional[LinkOptions] = None, *, hooks: Iterable[FrameHook] = ()) -> None:
        self.options = opts = options if options is not None else LinkOptions()
        self.counters = LinkCounters()
        #: wall seconds spent parsing received datagrams (``recv``), for per-phase accounting
        self.parse_time_s = 0.0
        #: the busy-poll of :meth:`recv` and what it measured (``interfaces/spin.py``)
        self.spin = SpinPolicy(opts.spin_s)
        self._hooks: list[FrameHook] = list(hooks)
        self._queue: deque = deque()
        self._peer: Optional[tuple[str, int]] = opts.peer
        self._peer_fixed = opts.peer is not None
        self._session: Optional[tuple[tuple[str, int], int, int]] = None   # restrict(): the one peer
        self._addr: Optional[tuple[str, int]] = None   # sender of the datagram being parsed
        self._mod = mavlink_dialect.load()
        self._bad_data_id = self._mod.MAVLINK_MSG_ID_BAD_DATA
        self._unknown_id = self._mod.MAVLINK_MSG_ID_UNKNOWN

        key: Optional[bytes] = None
        if opts.signing_key_file is not None:
            key = load_signing_key(opts.signing_key_file)
        elif opts.signing_key is not None:
            key = bytes(opts.signing_key)
            if len(key) != 32:
                raise SigningKeyError(f"signing_key: expected 32 bytes, got {len(key)}")
        self.signing = key is not None

        cls = _signed_mavlink_class(self._mod.MAVLink) if self.signing else self._mod.MAVLink
        self.mav = cls(None, srcSystem=opts.system_id, srcComponent=opts.component_id)
        self.mav.robust_parsing = True
        # Fast paths for the messages of every control period (codec.FAST_MESSAGE_NAMES): framing
        # (pack) and parsing (datagrams holding only well-formed frames of those types) in compiled
        # code (interfaces/wire.c) instead of pymavlink's generic code; the same bytes, messages and
        # counters. Off with MAV_IGNORE_CRC (pymavlink then accepts any CRC).
        self._fast = not self._mod.MAVLINK_IGNORE_CRC
        formats = list(codec.message_formats().values())
        self._wire = wire.Wire([f.cls for f in formats], key, opts.signing_link_id)
        self._fast_fmts = formats                                   # by the wire's table index
        self._fast_tx = {f.cls: (i, f) for i, f in enumerate(formats)}
        self._fast_index = {f.cls.msgname: i for i, f in enumerate(formats)}
        self._routes: list = [None] * len(formats)   # route(): consumers of values, by the wire's index
        #: the values of the frames of the datagram being parsed (a route reads them at its offset)
        self.values = self._wire.values_out
        #: frames handed to a route so far (recv returns None early once a datagram fed a route)
        self.routed = 0
        self._accepted = 0   # frames of the datagram being parsed that were accepted
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = opts.signing_link_id
            self.mav.signing.timestamp = signing_timestamp_now()
            self.mav.signing.allow_unsigned_callback = None  # also consulted for bad signatures: never set

        host, port = opts.bind
        if not opts.allow_non_loopback and not _is_loopback(host):
            raise LinkError(f"refusing to bind {host}:{port}: not a loopback address (pass allow_non_loopback=True to expose the link)")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if opts.rcvbuf_bytes:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(opts.rcvbuf_bytes))
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise LinkError(f"cannot bind UDP {host}:{port}: {exc.strerror or exc}") from exc
        self.sock.setblocking(False)

    # --- properties ---------------------------------------------------------------------------
    def counts(self) -> dict:
        """:class:`LinkCounters` and the receive spin's counters (``SpinPolicy.counts``), flat."""
        return {**self.counters.as_dict(), **self.spin.counts()}

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port)."""
        return self.sock.getsockname()

    @property
    def peer(self) -> Optional[tuple[str, int]]:
        """Where :meth:`send` sends (None until known)."""
        return self._peer

    @peer.setter
    def peer(self, address: Optional[tuple[str, int]]) -> None:
        self._peer = address
        self._peer_fixed = address is not None

    def restrict(self, address: tuple[str, int], system_id: int, component_id: int) -> None:
        """Accept frames only from ``address`` with this source system and component (the peer a
        session was opened with); everything else is dropped and counted as ``foreign``. Also
        fixes the peer to ``address``."""
        host = address[0]
        try:
            host = socket.gethostbyname(host)     # frames arrive from the numeric address
        except OSError:
            pass
        self._session = ((host, int(address[1])), int(system_id), int(component_id))
        self.peer = self._session[0]

    @property
    def session(self) -> Optional[tuple[tuple[str, int], int, int]]:
        """(address, system, component) given to :meth:`restrict`, else None."""
        return self._session

    def fileno(self) -> int:
        return self.sock.fileno()

    def route(self, name: str, handler: Optional[Callable]) -> None:
        """Hand the accepted frames of message ``name`` (one of ``codec.FAST_MESSAGE_NAMES``) that
        arrive on the fast path to ``handler(offset, frame, sysid, compid, addr)`` instead of the
        queue: their values (the class's ``fieldnames`` order, arrays flattened) are
        ``link.values[offset:]``, valid until the next datagram is parsed; ``frame`` is the raw
        frame. Everything else is as for any frame (signature, system and session filters, counters,
        peer); the hooks see the frame (with ``msg`` None) before the route does. Frames of that type on the generic path
        (a datagram also holding garbage or other messages) still arrive as messages: the consumer
        handles both. :meth:`recv` returns None (before its deadline) once a datagram fed a route and
        queued no message, so that the caller sees the route's effect; ``routed`` counts the routed
        frames (a caller tells that apart from a timeout by it). None removes the route."""
        self._routes[self._fast_index[name]] = handler

    def value_layout(self, name: str) -> dict:
        """``{field: (offset, count)}`` of message ``name``'s values (count 0: a scalar)."""
        return self._wire.where[self._fast_index[name]]

    def add_hook(self, hook: FrameHook) -> None:
        """Call ``hook(direction, frame, msg)`` for every sent and every accepted frame."""
        self._hooks.append(hook)

    # --- receiving ----------------------------------------------------------------------------
    def recv(self, timeout: float = 0.0) -> Optional[Any]:
        """The next accepted message, waiting at most ``timeout`` seconds (0: poll); None on timeout
        (or once a datagram went to a route: :meth:`route`)."""
        if self._queue:
            return self._queue.popleft()
        start = time.monotonic()
        deadline = start + max(0.0, float(timeout))
        spin_until = start + self.spin.window(deadline - start)
        spin_cpu = -1.0       # thread CPU seconds at the first empty poll of a spin (-1: none yet)
        sock = self.sock
        late_budget = _LATE_DATAGRAMS
        while True:
            try:
                data, addr = sock.recvfrom(_MAX_DATAGRAM)
            except BlockingIOError:
                now = time.monotonic()
                if now < spin_until:  # busy-poll: no sleep, no wake-up latency (spin_until <= deadline)
                    if spin_cpu < 0.0:
                        spin_cpu, spin_wall = thread_cpu_s(), now
                    continue
                if spin_cpu >= 0.0:   # the window is over: report the episode
                    self.spin.episode(now - spin_wall, thread_cpu_s() - spin_cpu)
                    spin_cpu = spin_until = -1.0
                remaining = deadline - now
                if remaining <= 0:
                    return None
                try:
                    select.select((sock,), (), (), remaining)
                except (OSError, ValueError):
                    self.counters.recv_errors += 1
                    return None
                continue
            except ConnectionRefusedError:  # reported once after an ICMP port unreachable
                self.counters.recv_errors += 1
                if time.monotonic() >= deadline:
                    return None
                continue
            except OSError:  # closed socket, ...: nothing more will come
                self.counters.recv_errors += 1
                return None
            if spin_cpu >= 0.0:       # a datagram ended the spin
                self.spin.episode(time.monotonic() - spin_wall, thread_cpu_s() - spin_cpu)
                spin_cpu = spin_until = -1.0
            t_parse = time.perf_counter()
            routed = self.routed
            self._handle_datagram(data, addr)
            self.parse_time_s += time.perf_counter() - t_parse
            if self._queue:
                return self._queue.popleft()
            if self.routed != routed:   # a route took it: let the caller look at the effect
                return None
            if time.monotonic() >= deadline:
                # Past the deadline: look at a bounded number of datagrams already waiting (a valid
                # frame may sit behind garbage), so a flood of garbage cannot keep us here.
                late_budget -= 1
                if late_budget <= 0:
                    return None

    def recv_match(self, types: Union[str, Iterable[str]], timeout: float = 0.0) -> Optional[Any]:
        """The next accepted message whose type is in ``types``; others are dropped (counted as ignored)."""
        wanted = {types} if isinstance(types, str) else set(types)
        deadline = time.monotonic() + max(0.0, float(timeout))
        while True:
            routed = self.routed
            msg = self.recv(max(0.0, deadline - time.monotonic()))
            if msg is None:
                if self.routed != routed and time.monotonic() < deadline:
                    continue     # a route took a datagram: keep waiting
                return None
            if msg.get_type() in wanted:
                return msg
            self.counters.ignored += 1

    def drain(self) -> int:
        """Discard every message already received or waiting in the socket (routed ones go to their
        route); return how many messages were discarded."""
        n = 0
        while True:
            routed = self.routed
            if self.recv(0.0) is not None:
                n += 1
            elif self.routed == routed:
                return n

    # --- lifecycle ----------------------------------------------------------------------------
    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass

    def __enter__(self) -> "MavlinkLink":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        try:
            addr = self.address
        except OSError:
            addr = ("closed", 0)
        return f"MavlinkLink(bind={addr[0]}:{addr[1]}, peer={self._peer}, signing={self.signing})"


__all__ = ["FrameHook", "LinkCounters", "LinkError", "LinkOptions", "MavlinkLink", "SigningKeyError",
           "load_signing_key", "signing_timestamp_now", "write_signing_key"]
