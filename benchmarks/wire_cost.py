"""Cost of one lockstep period's link work, hot, per path: pymavlink's generic code, the link's
message objects on the compiled wire path, and the values routes (interfaces/wire.py).

    python benchmarks/wire_cost.py [--repeat 5] [--n 3000] [--unsigned]

In one process, over loopback sockets, signed as the HIL runs are (``--unsigned``: not): the
plant's state (PLANT_STATE_A + B in one datagram) is framed and sent, received and parsed into a
state; the controller's ACTUATOR_COMMAND is framed and sent, received and parsed into a command.
Three ways, each timed as the best of ``--repeat`` rounds of ``--n`` periods (us per period):

* ``generic``: message objects (``codec.encode_state`` / ``encode_command``), pymavlink's own
  ``pack`` and byte-wise parser (the link with its compiled path off);
* ``objects``: the same objects on the compiled path (wire.c frames them and scans the datagram;
  the link builds the message objects pymavlink would);
* ``values``: the per-step paths of the HIL loop: ``codec_values.StateValues`` + ``send_values``, and the
  receiver's ``route`` handing values to ``codec.StateAssembler.push_half`` / to the command's
  fields, no message objects.

The LAST line is ``wire_speedup: N x``: generic / values, measured in the same run.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

KEY = bytes(range(32))


def _pair(signed: bool, fast: bool):
    from interfaces import link

    key = KEY if signed else None
    plant = link.MavlinkLink(link.LinkOptions(system_id=1, component_id=1, signing_key=key, signing_link_id=0))
    ctrl = link.MavlinkLink(link.LinkOptions(system_id=1, component_id=191, signing_key=key, signing_link_id=1))
    plant.peer, ctrl.peer = ctrl.address, plant.address
    plant._fast = ctrl._fast = fast
    return plant, ctrl


def _period_objects(plant, ctrl, k, x, u, asm):
    from interfaces import codec, codec_values

    plant.send_many(codec.encode_state(k * 0.005, k, x, 1))
    st = None
    while st is None:
        st = asm.push(ctrl.recv(1.0))
    ctrl.send(codec.encode_command(st.time_s, st.step, u, 64, 100.0))
    return codec.decode_command(plant.recv(1.0)).step


def _values_setup(plant, ctrl):
    from interfaces import codec, codec_values

    sv = codec_values.StateValues(plant.value_layout("PLANT_STATE_A"), plant.value_layout("PLANT_STATE_B"))
    layout = ((plant.message_index("PLANT_STATE_A"), 0), (plant.message_index("PLANT_STATE_B"), sv.n_a))
    cmd = codec_values.MessageValues(ctrl.value_layout("ACTUATOR_COMMAND"))
    cmd_msg = ((ctrl.message_index("ACTUATOR_COMMAND"), 0),)
    asm, got = codec.StateAssembler(), {}
    for slot, name, arrays in ((0, "PLANT_STATE_A", ("q", "q_dot")), (1, "PLANT_STATE_B", ("xi",))):
        lay = ctrl.value_layout(name)
        lo, n = lay[arrays[0]][0], sum(lay[a][1] for a in arrays)

        def on_half(off, frame, sysid, compid, addr, slot=slot, lay=lay, lo=lo, n=n):
            v = ctrl.values
            st = asm.push_half(codec.StateHalf(slot, float(v[off + lay["time_s"][0]]), int(v[off + lay["step"][0]]),
                                               v[off + lo:off + lo + n].copy(),
                                               int(v[off + lay["command_age"][0]]) if slot else 0))
            if st is not None:
                got["state"] = st
        ctrl.route(name, on_half)
    cl = plant.value_layout("ACTUATOR_COMMAND")

    def on_command(off, frame, sysid, compid, addr):
        v = plant.values
        got["step"] = int(v[off + cl["step"][0]])
        got["u"] = v[off + cl["u"][0]:off + cl["u"][0] + cl["u"][1]].copy()
    plant.route("ACTUATOR_COMMAND", on_command)
    return sv, layout, cmd, cmd_msg, got


def _period_values(plant, ctrl, k, x, u, setup):
    sv, layout, cmd, cmd_msg, got = setup
    plant.send_values(sv.encode(k * 0.005, k, x, 1), layout)
    got.pop("state", None)
    while "state" not in got:
        ctrl.recv(1.0)
    st = got["state"]
    v, sl = cmd.new(), cmd.slot
    v[sl["time_s"]], v[sl["step"]], v[sl["status"]], v[sl["cycle_time_us"]], v[sl["u"]] = \
        st.time_s, st.step, 64, 100.0, u
    ctrl.send_values(v, cmd_msg)
    got.pop("step", None)
    while "step" not in got:
        plant.recv(1.0)
    return got["step"]


def main(argv=None) -> int:
    import numpy as np

    from interfaces import codec, codec_values

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--unsigned", action="store_true")
    args = ap.parse_args(argv)
    signed = not args.unsigned
    rng = np.random.default_rng(1)
    x, u = rng.normal(size=38), rng.normal(size=7)
    best = {}
    k = 0
    for name in ("generic", "objects", "values"):
        plant, ctrl = _pair(signed, fast=name != "generic")
        setup = _values_setup(plant, ctrl) if name == "values" else None
        asm = codec.StateAssembler()
        times = []
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            for _ in range(args.n):
                s = (_period_values(plant, ctrl, k, x, u, setup) if setup else
                     _period_objects(plant, ctrl, k, x, u, asm))
                assert s == k
                k += 1
            times.append((time.perf_counter() - t0) / args.n * 1e6)
        best[name] = min(times)
        print(f"{name:8s}: {best[name]:6.1f} us per period (state out and in, command out and in; rounds "
              f"{', '.join(f'{t:.1f}' for t in times)})")
        plant.close()
        ctrl.close()
    print(f"({'signed' if signed else 'unsigned'}; objects / generic {best['objects'] / best['generic']:.3f}, "
          f"values / generic {best['values'] / best['generic']:.3f})")
    print(f"wire_speedup: {best['generic'] / best['values']:.2f} x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
