"""The UDP endpoint on a real loopback socket: garbage, timeouts, peers, signing."""
from __future__ import annotations

import os
import time

import numpy as np
import pytest

from interfaces import codec, contract, link, mavlink_dialect

from mavlink_helpers import message_attributes, random_fields, twin_links


@pytest.fixture(scope="module")
def mod():
    return mavlink_dialect.load()


@pytest.fixture
def pair():
    """A receiver and a sender aimed at it (system ids 1 and 2)."""
    rx = link.MavlinkLink(link.LinkOptions(system_id=1))
    tx = link.MavlinkLink(link.LinkOptions(system_id=2, peer=rx.address))
    yield rx, tx
    rx.close()
    tx.close()


def command(step):
    return codec.encode_command(step * 0.005, step, np.arange(7.0) + step, status=codec.StatusFlag.ARMED)


# --- basics ----------------------------------------------------------------------------------------
def test_send_recv_and_peer_learning(pair):
    rx, tx = pair
    assert rx.peer is None
    x = np.linspace(-1, 1, contract.N_X)
    assert tx.send_many(codec.encode_state(0.5, 100, x))  # one datagram, two frames
    asm = codec.StateAssembler()
    got = None
    while got is None:
        m = rx.recv(1.0)
        assert m is not None
        got = asm.push(m)
    assert got.step == 100 and np.array_equal(got.x, x)
    assert rx.counters.datagrams_received == 1 and rx.counters.frames_received == 2
    assert rx.peer == tx.address  # learnt from the accepted frame
    assert rx.send(command(100))
    c = codec.decode_command(tx.recv(1.0))
    assert c.step == 100
    assert tx.counters.sent == 2 and tx.counters.datagrams_sent == 1


def test_recv_times_out_and_never_hangs(pair):
    rx, _ = pair
    t0 = time.monotonic()
    assert rx.recv(0.0) is None
    assert time.monotonic() - t0 < 0.05
    t0 = time.monotonic()
    assert rx.recv(0.05) is None
    assert 0.045 <= time.monotonic() - t0 < 0.5
    assert rx.recv_match("ACTUATOR_COMMAND", 0.02) is None


def test_recv_match_skips_other_types(pair):
    rx, tx = pair
    tx.send(codec.encode_heartbeat(2))
    tx.send(command(3))
    m = rx.recv_match({"ACTUATOR_COMMAND"}, 1.0)
    assert m.get_type() == "ACTUATOR_COMMAND" and rx.counters.ignored == 1


def test_send_without_peer_and_to_a_vanished_peer(mod):
    a = link.MavlinkLink()
    assert a.send(command(0)) is False and a.counters.send_errors == 1
    gone = link.MavlinkLink()
    port = gone.address
    gone.close()
    a.peer = port
    for _ in range(3):
        a.send(command(1))  # no exception, whatever the kernel reports
    assert a.recv(0.02) is None  # a pending ConnectionRefusedError is absorbed
    a.close()


def test_non_loopback_bind_needs_the_flag():
    with pytest.raises(link.LinkError, match="allow_non_loopback"):
        link.MavlinkLink(link.LinkOptions(bind=("0.0.0.0", 0)))
    with link.MavlinkLink(link.LinkOptions(bind=("0.0.0.0", 0), allow_non_loopback=True)) as ok:
        assert ok.address[1] > 0


def test_wrong_system_id_is_dropped_and_counted():
    rx = link.MavlinkLink(link.LinkOptions(system_id=1, accept_systems=frozenset({2})))
    intruder = link.MavlinkLink(link.LinkOptions(system_id=7, peer=rx.address))
    friend = link.MavlinkLink(link.LinkOptions(system_id=2, peer=rx.address))
    intruder.send(command(1))
    friend.send(command(2))
    assert codec.decode_command(rx.recv(1.0)).step == 2
    assert rx.counters.wrong_system == 1 and rx.counters.frames_received == 1
    for link_ in (rx, intruder, friend):
        link_.close()


def test_hooks_see_sent_and_accepted_frames(pair):
    rx, tx = pair
    seen = []
    tx.add_hook(lambda d, f, m: seen.append((d, bytes(f), m.get_type())))
    rx.add_hook(lambda d, f, m: seen.append((d, bytes(f), m.get_type())))
    tx.send_raw(b"\x00garbage")
    tx.send(command(5))
    rx.recv(1.0)
    assert [(d, t) for d, _, t in seen] == [("tx", "ACTUATOR_COMMAND"), ("rx", "ACTUATOR_COMMAND")]
    assert seen[0][1] == seen[1][1]  # the same bytes on both sides


# --- garbage -----------------------------------------------------------------------------------
def garbage_datagrams(rng, mod, n):
    """n datagrams of seven kinds: random, truncated, bit-flipped, bad CRC, fake header, unknown id, empty."""
    src = mod.MAVLink(None, srcSystem=9, srcComponent=1)
    templates = []
    for k in range(20):
        x = rng.standard_normal(contract.N_X)
        for m in codec.encode_state(k * 0.005, k, x) + [command(k), codec.encode_heartbeat(2)]:
            templates.append(bytearray(m.pack(src)))
            src.seq = (src.seq + 1) & 0xFF
    out = []
    for i in range(n):
        kind = i % 7
        f = bytearray(templates[rng.integers(len(templates))])
        if kind == 0:
            d = rng.integers(0, 256, rng.integers(1, 300), dtype=np.uint8).tobytes()
        elif kind == 1:
            d = bytes(f[: rng.integers(1, len(f))])
        elif kind == 2:
            for _ in range(rng.integers(1, 4)):
                b = rng.integers(len(f))
                f[b] ^= 1 << int(rng.integers(8))
            d = bytes(f)
        elif kind == 3:
            f[-1] ^= 0xFF & int(rng.integers(1, 256))
            d = bytes(f)
        elif kind == 4:
            d = bytes([0xFD, 255, 0]) + rng.integers(0, 256, rng.integers(0, 60), dtype=np.uint8).tobytes()
        elif kind == 5:
            f[7:10] = (60999).to_bytes(3, "little")  # id not in the dialect
            d = bytes(f)
        else:
            d = b"" if i % 70 == 6 else bytes(rng.integers(0, 256, 1, dtype=np.uint8))
        out.append(d)
    return out


def test_garbage_on_a_real_socket(mod, pair):
    """10,000 bad datagrams interleaved with 1,000 valid ones: all valid decoded, counters add up."""
    rx, tx = pair
    rng = np.random.default_rng(2026)
    garbage = garbage_datagrams(rng, mod, 10_000)
    t0 = time.monotonic()
    for i in range(1000):
        before = rx.counters.frames_rejected
        dropped = rx.counters.datagrams_dropped
        for g in garbage[10 * i: 10 * i + 10]:
            tx.send_raw(g)
        tx.send(command(i))
        m = rx.recv(2.0)
        assert m is not None, f"valid frame {i} lost"
        c = codec.decode_command(m)
        assert c.step == i and np.array_equal(c.u, np.arange(7.0) + i)
        assert rx.counters.datagrams_dropped - dropped == 10
        assert rx.counters.frames_rejected - before >= 10  # every dropped datagram has a reason
    assert rx.recv(0.05) is None
    elapsed = time.monotonic() - t0
    c = rx.counters
    assert c.datagrams_received == 11_000
    assert c.datagrams_accepted == 1000 and c.frames_received == 1000
    assert c.datagrams_dropped == 10_000
    assert c.bytes_received == sum(map(len, garbage)) + tx.counters.bytes_sent
    for reason in ("bad_crc", "bad_prefix", "truncated", "unknown", "empty"):
        assert getattr(c, reason) > 0, reason
    assert c.parse_exceptions == 0
    assert elapsed < 15


def test_truncated_frame_does_not_swallow_the_next_datagram(mod, pair):
    rx, tx = pair
    frame = codec.encode_state(0.0, 1, np.zeros(contract.N_X))[0].pack(mod.MAVLink(None, 2, 1))
    for i in range(50):
        tx.send_raw(frame[:40])  # a state frame cut short: the parser wants 224 more bytes
        tx.send(command(i))
        assert codec.decode_command(rx.recv(1.0)).step == i
    assert rx.counters.truncated == 50


def test_garbage_and_frames_in_one_datagram(mod, pair):
    rx, tx = pair
    mav = mod.MAVLink(None, 2, 1)
    f1, f2 = command(1).pack(mav), command(2).pack(mav)
    tx.send_raw(b"\x01\x02junk" + f1 + f2)
    assert codec.decode_command(rx.recv(1.0)).step == 1
    assert codec.decode_command(rx.recv(1.0)).step == 2
    assert rx.counters.bad_prefix == 1 and rx.counters.frames_received == 2


def test_a_parser_exception_is_contained(pair, monkeypatch):
    rx, tx = pair

    def boom(buf):
        raise RuntimeError("parser bug")

    # pymavlink's parser (a message outside the fast set) and the link's fast path (a command)
    monkeypatch.setattr(rx.mav, "decode", boom)
    monkeypatch.setattr(rx, "_parse_fast", boom)
    tx.send(mod_command_long())
    assert rx.recv(0.2) is None
    tx.send(command(1))
    assert rx.recv(0.2) is None
    assert rx.counters.parse_exceptions == 2
    monkeypatch.undo()
    tx.send(command(2))
    assert codec.decode_command(rx.recv(1.0)).step == 2
    tx.send(mod_command_long())
    assert rx.recv(1.0).get_type() == "COMMAND_LONG"


def mod_command_long():
    return mavlink_dialect.load().MAVLink_command_long_message(1, 191, 31011, 0, 0, 0, 0, 0, 0, 0, 0)


# --- signing -------------------------------------------------------------------------------------
def key_file(tmp_path, name, key=None, mode=0o600):
    p = tmp_path / name
    link.write_signing_key(p, key)
    os.chmod(p, mode)
    return p


def test_key_file_checks(tmp_path):
    p = key_file(tmp_path, "k1")
    assert len(link.load_signing_key(p)) == 32
    for mode in (0o644, 0o640, 0o604, 0o660):
        os.chmod(p, mode)
        with pytest.raises(link.SigningKeyError, match="chmod 600"):
            link.load_signing_key(p)
        with pytest.raises(link.SigningKeyError):
            link.MavlinkLink(link.LinkOptions(signing_key_file=p))
    hexfile = tmp_path / "hex"
    hexfile.write_text("ab" * 32 + "\n")
    os.chmod(hexfile, 0o600)
    assert link.load_signing_key(hexfile) == bytes([0xAB]) * 32
    short = tmp_path / "short"
    short.write_bytes(b"x" * 31)
    os.chmod(short, 0o600)
    with pytest.raises(link.SigningKeyError, match="32 raw bytes"):
        link.load_signing_key(short)
    with pytest.raises(link.SigningKeyError, match="No such file"):
        link.load_signing_key(tmp_path / "missing")


def test_signing_accepts_signed_and_rejects_unsigned_wrong_key_and_replayed(tmp_path, mod):
    k_good, k_bad = key_file(tmp_path, "good"), key_file(tmp_path, "bad")
    rx = link.MavlinkLink(link.LinkOptions(system_id=1, signing_key_file=k_good))
    good = link.MavlinkLink(link.LinkOptions(system_id=2, peer=rx.address, signing_key_file=k_good, signing_link_id=1))
    plain = link.MavlinkLink(link.LinkOptions(system_id=2, peer=rx.address))
    # the forger claims the genuine sender's stream and signs with timestamps ten minutes ahead
    forger = link.MavlinkLink(link.LinkOptions(system_id=2, peer=rx.address, signing_key_file=k_bad, signing_link_id=1))
    forger.mav.signing.timestamp = link.signing_timestamp_now() + 600 * 100_000
    captured = []
    good.add_hook(lambda d, f, m: captured.append(bytes(f)))

    # 100 signed with the key: all accepted, and the replies are signed and accepted too
    for i in range(100):
        assert good.send(command(i))
        m = rx.recv(1.0)
        assert m is not None and m.step == i and m._signed
        rx.send(codec.encode_heartbeat(mod.MAV_TYPE_ONBOARD_CONTROLLER))
    for _ in range(100):
        assert good.recv(1.0).get_type() == "HEARTBEAT"
    assert good.counters.frames_received == 100

    def probe(step):
        good.send(command(step))
        m = rx.recv(1.0)
        assert m is not None and m.step == step, "the genuine sender was locked out"

    # 100 unsigned
    for i in range(100):
        plain.send(command(1000 + i))
    probe(1)
    # 100 wrong key, HEARTBEAT among them (pymavlink's allow_unsigned_callback pitfall), future timestamps
    for i in range(100):
        forger.send(codec.encode_heartbeat(2) if i % 2 else command(2000 + i))
    probe(2)
    # 100 replayed frames captured from the genuine sender (signature valid, timestamp old)
    for f in captured[:100]:
        good.send_raw(f)
    probe(3)

    c = rx.counters
    assert c.unsigned == 100
    assert c.bad_signature == 100
    assert c.replayed == 100
    assert c.frames_received == 103
    assert c.datagrams_dropped == 300
    for l_ in (rx, good, plain, forger):
        l_.close()


def test_mavlink1_frames_are_unsigned_when_signing(tmp_path, mod):
    k = key_file(tmp_path, "k")
    rx = link.MavlinkLink(link.LinkOptions(signing_key_file=k))
    tx = link.MavlinkLink(link.LinkOptions(system_id=3, peer=rx.address))
    tx.send_raw(codec.encode_heartbeat(2).pack(mod.MAVLink(None, 3, 1), force_mavlink1=True))
    assert rx.recv(0.1) is None and rx.counters.unsigned == 1
    rx.close()
    tx.close()


# --- fast paths: the same bytes, messages and counters as pymavlink's generic code -----------------
def _fast_messages(mod, rng):
    """Messages of every fast type with random, special and all-zero field values."""
    return [fmt.cls(*random_fields(fmt.cls, rng, zeros=trial == 0))
            for fmt in codec.message_formats().values() for trial in range(20)]


@pytest.mark.parametrize("signed", [False, True])
def test_fast_framing_matches_pymavlink(mod, signed):
    key = bytes(range(32))
    opts = link.LinkOptions(system_id=7, component_id=191, signing_key=key if signed else None, signing_link_id=1)
    fast = link.MavlinkLink(opts)
    twin = link.MavlinkLink(opts)
    twin._fast = False            # pymavlink's own pack()
    rng = np.random.default_rng(5)
    msgs = _fast_messages(mod, rng)
    assert fast._fast and all(type(m) in fast._fast_tx for m in msgs)
    for m in msgs:
        m2 = type(m).__new__(type(m))
        m2.__dict__.update(vars(m))
        # in the future, so that pack() keeps it (it moves an older one to now)
        twin.mav.signing.timestamp = fast.mav.signing.timestamp = link.signing_timestamp_now() + 10**9
        assert fast.pack(m) == twin.pack(m2), m.get_type()
        assert message_attributes(m) == message_attributes(m2)             # _header, _payload, _msgbuf, _crc as pymavlink leaves them
        assert fast.mav.seq == twin.mav.seq and fast.mav.signing.timestamp == twin.mav.signing.timestamp
    fast.close()
    twin.close()


@pytest.mark.parametrize("signed", [False, True])
def test_fast_parsing_matches_pymavlink(mod, signed):
    """Datagrams of fast-type frames (one or several, clean or damaged, signed or not, from
    accepted and foreign systems, replayed) give the same messages and counters on both paths."""
    key = bytes(range(32))
    rng = np.random.default_rng(9)

    def sender(sysid, k=key if signed else None):
        return link.MavlinkLink(link.LinkOptions(system_id=sysid, signing_key=k, signing_link_id=1))

    senders = [sender(1), sender(2), sender(1, k=None), sender(1, k=bytes(32))]
    msgs = _fast_messages(mod, rng)
    datagrams = []
    for i, m in enumerate(msgs):
        s = senders[0] if i % 5 else senders[rng.integers(len(senders))]
        group = [m] + ([msgs[(i * 7) % len(msgs)]] if i % 3 == 0 else [])
        data = b"".join(s.pack(g) for g in group)
        datagrams.append(data)
        if i % 11 == 0:
            datagrams.append(data)                                   # replayed / duplicated
        if i % 13 == 0:
            datagrams.append(data[:-1])                              # truncated
            bad = bytearray(data)
            bad[len(bad) // 2] ^= 0x40
            datagrams.append(bytes(bad))                             # corrupted (CRC)
    opts = link.LinkOptions(system_id=9, accept_systems=frozenset({1}), signing_key=key if signed else None)
    fast, generic, seen = twin_links(opts)
    for d in datagrams:
        for lk in (fast, generic):
            lk._handle_datagram(d, ("127.0.0.1", 1234))
        a, b = list(fast._queue), list(generic._queue)
        assert [message_attributes(m) for m in a] == [message_attributes(m) for m in b]
        fast._queue.clear()
        generic._queue.clear()
    assert fast.counters.as_dict() == generic.counters.as_dict()
    assert fast.counters.frames_received > 50 and fast.counters.bad_crc > 0
    if signed:
        assert fast.counters.unsigned > 0 and fast.counters.bad_signature > 0 and fast.counters.replayed > 0
    assert seen["fast"] == seen["generic"]
    for attr in ("total_packets_received", "total_bytes_received", "total_receive_errors"):
        assert getattr(fast.mav, attr) == getattr(generic.mav, attr), attr
    for attr in ("sig_count", "goodsig_count", "badsig_count", "stream_timestamps", "timestamp"):
        assert getattr(fast.mav.signing, attr) == getattr(generic.mav.signing, attr), attr
    for lk in senders + [fast, generic]:
        lk.close()
