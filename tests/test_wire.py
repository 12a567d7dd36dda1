"""The compiled wire path (interfaces/wire.c) against pymavlink and hashlib: CRC, SHA-256, frames
byte for byte (signed and unsigned), and a fuzz of damaged datagrams through both parsers."""
from __future__ import annotations

import hashlib

import numpy as np
import pytest

from interfaces import codec, codec_values, link, mavlink_dialect, wire

from mavlink_helpers import message_attributes, random_fields, twin_links

KEY = bytes(range(1, 33))


@pytest.fixture(scope="module")
def mod():
    return mavlink_dialect.load()


def test_sha256_is_hashlibs():
    rng = np.random.default_rng(1)
    # every length around the 55/56/64-byte padding boundaries, then the frame sizes signing hashes
    for n in [*range(0, 130), 183, 290, 309, 1000, 4096]:
        data = rng.bytes(n)
        assert wire.sha256(data) == hashlib.sha256(data).digest(), n


def test_crc_is_pymavlinks_x25crc(mod):
    from pymavlink.generator.mavcrc import x25crc

    rng = np.random.default_rng(2)
    for n in (0, 1, 2, 9, 10, 255, 300):
        data = rng.bytes(n)
        assert wire.crc(data) == x25crc(data).crc, n
    # the check value of CRC-16/MCRF4XX ("123456789" -> 0x6F91)
    assert wire.crc(b"123456789") == 0x6F91


def test_the_table_is_the_dialects(mod):
    """Message ids and CRC_EXTRA come from the generated classes (compare a freshly built wire's
    context with pymavlink's own map)."""
    fmts = list(codec.message_formats().values())
    w = wire.Wire([f.cls for f in fmts])
    for i, f in enumerate(fmts):
        cls = mod.mavlink_map[f.msg_id]
        assert (w._ctx.msg_id[i], w._ctx.crc_extra[i]) == (cls.id, cls.crc_extra)


@pytest.mark.parametrize("signed", [False, True])
def test_frames_are_pymavlinks_byte_for_byte(mod, signed):
    """Every fast message with random, special and all-zero values, framed by wire.c and by
    pymavlink's MAVLink_message.pack (its own signing), is the same bytes."""
    rng = np.random.default_rng(3)
    fmts = list(codec.message_formats().values())
    w = wire.Wire([f.cls for f in fmts], KEY if signed else None, link_id=3)
    mav = mod.MAVLink(None, srcSystem=17, srcComponent=191)
    if signed:
        mav.signing.secret_key = KEY
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 3
        mav.signing.timestamp = 0x123456789AB
    checked = 0
    for trial in range(30):
        for i, f in enumerate(fmts):
            m = f.cls(*random_fields(f.cls, rng, zeros=trial == 0))
            ts = mav.signing.timestamp
            seq = mav.seq
            ours = w.frame(i, f.payload(m), seq, 17, 191, ts)
            theirs = m.pack(mav)      # advances seq (and the timestamp when signing)
            assert ours == bytes(theirs), (f.cls.msgname, trial)
            checked += 1
    assert checked == 30 * len(fmts)


def _datagrams(mod, rng, signed):
    """Clean, multi-frame, truncated, bit-flipped, bad-CRC, wrong-key, unsigned, foreign-message and
    garbage datagrams (each a bytes object), in a random order."""
    key = KEY if signed else None
    good = link.MavlinkLink(link.LinkOptions(system_id=1, signing_key=key, signing_link_id=1))
    wrong = link.MavlinkLink(link.LinkOptions(system_id=1, signing_key=bytes(32) if signed else None))
    plain = link.MavlinkLink(link.LinkOptions(system_id=1))
    fmts = list(codec.message_formats().values())
    out = []
    for i in range(600):
        f = fmts[rng.integers(len(fmts))]
        m = f.cls(*random_fields(f.cls, rng, zeros=i % 50 == 0))
        data = good.pack(m)
        if i % 4 == 0:
            g = fmts[rng.integers(len(fmts))]
            data += good.pack(g.cls(*random_fields(g.cls, rng)))
        kind = rng.integers(9)
        if kind == 1:
            data = data[:rng.integers(len(data))]                          # truncated (maybe empty)
        elif kind == 2:
            b = bytearray(data)
            b[rng.integers(len(b))] ^= 1 << rng.integers(8)                  # one bit flipped anywhere
            data = bytes(b)
        elif kind == 3:
            b = bytearray(data)
            b[-1 - (13 if signed else 0)] ^= 0xFF                            # the CRC itself
            data = bytes(b)
        elif kind == 4:
            data = wrong.pack(m)                                             # wrong key / no key
        elif kind == 5:
            data = plain.pack(m)                                             # unsigned
        elif kind == 6:
            data = mod.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(good.mav)
        elif kind == 7:
            data = rng.bytes(rng.integers(1, 300))                           # garbage
        elif kind == 8:
            data = bytes([0xFD]) + rng.bytes(rng.integers(0, 40))           # fake header
        out.append(data)
        if i % 17 == 0:
            out.append(data)                                                  # replayed
    for lk in (good, wrong, plain):
        lk.close()
    return out


def _malformed(c):
    return (c.bad_crc, c.bad_prefix, c.truncated, c.empty, c.bad_other, c.unknown, c.parse_errors, c.parse_exceptions)


@pytest.mark.parametrize("signed", [False, True])
def test_fuzz_the_wire_path_rejects_what_pymavlink_rejects(mod, signed):
    """Every datagram through a link on the wire path and through one on pymavlink's generic parser
    alone: the same accepted messages (every attribute), hooks and LinkCounters, and the scan
    accepts no datagram pymavlink would reject a frame of."""
    rng = np.random.default_rng(11 if signed else 12)
    datagrams = _datagrams(mod, rng, signed)
    opts = link.LinkOptions(system_id=9, signing_key=KEY if signed else None)
    fast, generic, seen = twin_links(opts)
    scanned = 0
    for d in datagrams:
        frames = fast._fast_frames(d)
        before = _malformed(generic.counters)
        for lk in (fast, generic):
            lk._handle_datagram(d, ("127.0.0.1", 4321))
        a, b = list(fast._queue), list(generic._queue)
        assert [message_attributes(m) for m in a] == [message_attributes(m) for m in b]
        if frames is not None:
            # a datagram the scan took: pymavlink found no malformed frame in it
            scanned += 1
            assert _malformed(generic.counters) == before
        fast._queue.clear()
        generic._queue.clear()
    assert fast.counters.as_dict() == generic.counters.as_dict()
    assert seen["fast"] == seen["generic"]
    c = fast.counters
    assert scanned > 100 and c.frames_received > 100 and c.bad_crc > 20 and c.truncated > 20 and c.bad_prefix > 20
    if signed:
        assert c.unsigned > 20 and c.bad_signature > 20 and c.replayed > 5
    for attr in ("sig_count", "goodsig_count", "badsig_count", "stream_timestamps", "timestamp"):
        assert getattr(fast.mav.signing, attr) == getattr(generic.mav.signing, attr), attr
    fast.close()
    generic.close()


def _values(cls, fields):
    """A message's values in the wire's order (fieldnames, arrays flattened) from constructor args."""
    out = []
    for v in fields:
        out += list(v) if isinstance(v, list) else [v]
    return np.array(out, dtype=np.float64)


@pytest.mark.parametrize("signed", [False, True])
def test_values_pack_and_scan_are_pymavlinks(mod, signed):
    """Frames packed from values (wire.c's layout from the classes) are pymavlink's bytes, and a
    scan's values are what pymavlink decodes (floats from float32 fields exactly)."""
    rng = np.random.default_rng(4)
    fmts = list(codec.message_formats().values())
    key = KEY if signed else None
    w = wire.Wire([f.cls for f in fmts], key, link_id=2)
    mav = mod.MAVLink(None, srcSystem=3, srcComponent=4)
    if signed:
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = KEY, True, 2
        mav.signing.timestamp = 0x5A5A5A5A5A
    for trial in range(25):
        for i, f in enumerate(fmts):
            fields = random_fields(f.cls, rng, zeros=trial == 0)
            v = _values(f.cls, fields)
            assert len(v) == w.n_values[i]
            w.values_in[:len(v)] = v
            ts = mav.signing.timestamp
            ours = w.pack(i, 0, mav.seq, 3, 4, ts)
            theirs = bytes(f.cls(*fields).pack(mav))
            assert ours == theirs, (f.cls.msgname, trial)
            frames = w.scan(ours)
            assert frames is not None and len(frames) == 1 and (frames[0][9] == 1) == signed
            off = frames[0][12]
            decoded = mod.MAVLink(None).decode(bytearray(ours))
            expect = _values(f.cls, [getattr(decoded, n) for n in f.cls.fieldnames])
            np.testing.assert_array_equal(w.values_out[off:off + len(v)], expect)


def test_values_that_do_not_fit_an_integer_field_are_refused(mod):
    fmts = list(codec.message_formats().values())
    w = wire.Wire([f.cls for f in fmts])
    i = [f.cls.msgname for f in fmts].index("PLANT_STATE_B")
    where = w.where[i]
    for bad in (-1.0, 2.0 ** 32, 0.5, np.nan, np.inf):
        w.values_in[:w.n_values[i]] = 0.0
        w.values_in[where["step"][0]] = bad
        assert w.pack(i, 0, 0, 1, 1) is None, bad
    w.values_in[where["step"][0]] = 2.0 ** 32 - 1
    assert w.pack(i, 0, 0, 1, 1) is not None


@pytest.mark.parametrize("signed", [False, True])
def test_a_state_sent_from_values_is_the_state_sent_as_messages(mod, signed):
    """codec_values.StateValues + MavlinkLink.send_values put on the wire the bytes of codec.encode_state +
    send_many, and the receiver's route gets back the state bit for bit."""
    key = KEY if signed else None
    rx = link.MavlinkLink(link.LinkOptions(system_id=9, signing_key=key))
    opts = link.LinkOptions(system_id=1, signing_key=key, signing_link_id=0, peer=rx.address)
    a, b = link.MavlinkLink(opts), link.MavlinkLink(opts)
    sv = codec_values.StateValues(b.value_layout("PLANT_STATE_A"), b.value_layout("PLANT_STATE_B"))
    layout = ((b.message_index("PLANT_STATE_A"), 0), (b.message_index("PLANT_STATE_B"), sv.n_a))
    got = {"a": [], "b": []}
    a.add_hook(lambda d, f, m: got["a"].append(bytes(f)))
    b.add_hook(lambda d, f, m: got["b"].append(bytes(f)))
    asm = codec.StateAssembler()
    halves = []
    for slot, name, arrays in ((0, "PLANT_STATE_A", ("q", "q_dot")), (1, "PLANT_STATE_B", ("xi",))):
        lay = rx.value_layout(name)
        lo, n = lay[arrays[0]][0], sum(lay[x][1] for x in arrays)

        def on_half(off, frame, sysid, compid, addr, slot=slot, lay=lay, lo=lo, n=n):
            v = rx.values
            halves.append(codec.StateHalf(slot, float(v[off + lay["time_s"][0]]), int(v[off + lay["step"][0]]),
                                          v[off + lo:off + lo + n].copy(),
                                          int(v[off + lay["command_age"][0]]) if slot else 0))
        rx.route(name, on_half)
    rng = np.random.default_rng(8)
    for k in range(50):
        x = rng.normal(size=38) * 10.0 ** rng.integers(-20, 20)
        x[rng.integers(38)] = [np.nan, np.inf, -0.0, 5e-324][k % 4]
        ts = link.signing_timestamp_now() + 10 ** 9 + k * 10
        a.mav.signing.timestamp = b.mav.signing.timestamp = ts
        assert a.send_many(codec.encode_state(k * 0.005, k, x, k % 3))
        assert b.send_values(sv.encode(k * 0.005, k, x, k % 3), layout)
        assert a.mav.seq == b.mav.seq
        while rx.drain():
            pass
        st = None
        for h in halves:
            st = asm.push_half(h) or st
        halves.clear()
        assert st is not None and st.step == k and st.command_age == k % 3
        assert st.x.tobytes() == x.tobytes()
    assert got["a"] == got["b"] and len(got["a"]) == 100
    for lk in (rx, a, b):
        lk.close()


def test_a_route_receives_values_and_its_errors_are_not_the_parsers():
    """A routed command reaches its handler with the values pymavlink would decode; an exception in
    a handler propagates (it is the consumer's bug, not garbage), after the datagram was counted."""
    rx = link.MavlinkLink(link.LinkOptions(system_id=9))
    tx = link.MavlinkLink(link.LinkOptions(system_id=1, peer=rx.address))
    lay = rx.value_layout("ACTUATOR_COMMAND")
    seen = []

    def on_command(off, frame, sysid, compid, addr):
        v = rx.values
        seen.append((int(v[off + lay["step"][0]]), v[off + lay["u"][0]:off + lay["u"][0] + 7].copy(), sysid, addr))
        if len(seen) == 2:
            raise KeyError("a bug in the consumer")

    rx.route("ACTUATOR_COMMAND", on_command)
    u = np.arange(7.0) - 3.5
    tx.send(codec.encode_command(0.005, 1, u, 64, 10.0))
    assert rx.recv(1.0) is None and rx.routed == 1
    assert seen[0][0] == 1 and np.array_equal(seen[0][1], u) and seen[0][2] == 1 and seen[0][3] == tx.address
    tx.send(codec.encode_command(0.010, 2, u, 64, 10.0))
    with pytest.raises(KeyError):
        rx.recv(1.0)
    c = rx.counters
    assert c.frames_received == 2 and c.datagrams_accepted == 2 and c.parse_exceptions == 0
    rx.route("ACTUATOR_COMMAND", None)       # off: messages again
    tx.send(codec.encode_command(0.015, 3, u, 64, 10.0))
    assert codec.decode_command(rx.recv(1.0)).step == 3
    rx.close()
    tx.close()


def test_the_pose_and_heartbeat_sent_from_values_are_the_messages_bytes():
    """codec_values.PoseValues (+ a HEARTBEAT through MessageValues.of) framed by send_values: the bytes of
    encode_pose + encode_heartbeat through send_many, beyond-float32 values included (+-inf)."""
    rx = link.MavlinkLink(link.LinkOptions(system_id=9))
    opts = link.LinkOptions(system_id=1, peer=rx.address)
    a, b = link.MavlinkLink(opts), link.MavlinkLink(opts)
    pv = codec_values.PoseValues(b.value_layout("ATTITUDE_QUATERNION"), b.value_layout("LOCAL_POSITION_NED"))
    hbv = codec_values.MessageValues(b.value_layout("HEARTBEAT"))
    layout = [(b.message_index("ATTITUDE_QUATERNION"), 0), (b.message_index("LOCAL_POSITION_NED"), pv.n_att),
              (b.message_index("HEARTBEAT"), pv.n_att + pv.pos.n)]
    got = {"a": [], "b": []}
    a.add_hook(lambda d, f, m: got["a"].append(bytes(f)))
    b.add_hook(lambda d, f, m: got["b"].append(bytes(f)))
    mod = mavlink_dialect.load()
    rng = np.random.default_rng(6)
    for k in range(40):
        x = rng.normal(size=38) * 10.0 ** rng.integers(-3, 3)
        if k % 5 == 0:
            x[0] = 1e39                       # beyond float32: +inf on the wire
        hb = codec.encode_heartbeat(mod.MAV_TYPE_QUADROTOR, armed=bool(k % 2))
        assert a.send_many(codec.encode_pose(k * 0.005, x) + [hb])
        assert b.send_values(np.concatenate([pv.encode(k * 0.005, x), hbv.of(hb)]), layout)
    assert got["a"] == got["b"] and len(got["a"]) == 120
    rx.drain()
    for lk in (rx, a, b):
        lk.close()
