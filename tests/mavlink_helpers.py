"""Shared helpers of the MAVLink tests."""
from __future__ import annotations

import math


def random_fields(cls, rng, zeros=False):
    """Constructor arguments for ``cls`` (fieldnames order): specials, zeros, random values."""
    specials = [0.0, -0.0, math.inf, -math.inf, math.nan, 5e-324, 1e-40, 3.4e38]

    def value(ftype):
        if zeros:
            return 0.0 if ftype in ("double", "float") else 0
        if ftype in ("double", "float"):
            return specials[rng.integers(len(specials))] if rng.random() < 0.3 else float(rng.normal() * 100)
        bits_ = {"uint8_t": 8, "uint16_t": 16, "uint32_t": 32, "uint8_t_mavlink_version": 8}[ftype]
        return int(rng.integers(0, 2 ** bits_))

    out = []
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    for name in cls.fieldnames:
        n = lengths[name]
        out.append([value(types[name]) for _ in range(n)] if n else value(types[name]))
    return out


def message_attributes(m) -> dict:
    """Every attribute of a pymavlink message object, the header's too (NaN-safe through repr)."""
    d = {k: repr(v) for k, v in vars(m).items() if k != "_header"}
    d["_header"] = repr(sorted(vars(m._header).items()))
    return d


def twin_links(opts):
    """(fast, generic, seen): two links with ``opts``, the first on the compiled wire path, the
    second on pymavlink's generic parser alone, with the same signing timestamp, and each one's
    hook calls as (datagram, frame bytes, message type) in ``seen["fast"]`` / ``seen["generic"]``."""
    from interfaces import link

    fast, generic = link.MavlinkLink(opts), link.MavlinkLink(opts)
    generic._fast = False
    generic.mav.signing.timestamp = fast.mav.signing.timestamp
    seen = {"fast": [], "generic": []}
    fast.add_hook(lambda d, f, m: seen["fast"].append((d, bytes(f), m.get_type())))
    generic.add_hook(lambda d, f, m: seen["generic"].append((d, bytes(f), m.get_type())))
    return fast, generic, seen
