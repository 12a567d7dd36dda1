"""``mrs controller serve``: the RD2 controller as its own process (registered by mrs/cli.py).

    mrs controller serve --listen udp:127.0.0.1:PORT [--signing-key FILE] [--allow-remote]
                         [--params scenario.yaml|params.json] [--paced] [--armed] [--tlog FILE]

Port 0 picks a free port. The first line on stdout (flushed at once) is

    mrs controller: listening on udp:127.0.0.1:PORT (...)

so a parent process (the orchestrator) can start it on a free port and read where it is. On
SIGTERM/SIGINT (or ``--duration``) it stops and prints one status line on stderr,
``mrs controller: status {json}``, with the service and link counters (garbage dropped by
reason, signing rejects, states, commands, parameter sets). Exit status: 0 after a stop, 2 for
bad options (address, key file, parameters). Also runnable as ``python -m controller_service.cli``
(faster start: it imports only the controller).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from typing import Optional


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("controller", help="run the RD2 controller service",
                              description="The RD2 controller as a MAVLink 2 service over UDP.")
    sub = p.add_subparsers(dest="controller_command", metavar="ACTION")
    s = sub.add_parser("serve", help="serve the controller on a UDP port",
                       description="Answer each plant state with an actuator command (MAVLink 2, docs/hil.md).")
    s.add_argument("--listen", default="udp:127.0.0.1:0", metavar="udp:HOST:PORT",
                   help="address to bind (default udp:127.0.0.1:0, a free loopback port)")
    s.add_argument("--allow-remote", action="store_true",
                   help="permit a non-loopback listen address (e.g. udp:0.0.0.0:14560)")
    s.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key (32 bytes or 64 hex digits, mode 0600); unsigned frames are rejected")
    s.add_argument("--params", metavar="FILE",
                   help="controller options: a scenario YAML (its controller and plant sections) or a JSON file")
    s.add_argument("--paced", action="store_true",
                   help="run an own schedule at rate_hz and answer the newest state per tick (default: answer each state at once)")
    s.add_argument("--armed", action="store_true", help="start armed (default: wait for MAV_CMD_COMPONENT_ARM_DISARM)")
    s.add_argument("--system-id", type=int, default=None, help="our MAVLink system id (default 1)")
    s.add_argument("--component-id", type=int, default=None, help="our MAVLink component id (default 191)")
    s.add_argument("--accept-system", type=int, action="append", default=None, metavar="ID",
                   help="accept frames from this source system (repeatable; default 1 and 255)")
    s.add_argument("--accept-any-system", action="store_true", help="accept frames from every source system")
    s.add_argument("--spin-us", type=float, default=1000.0,
                   help="busy-poll at most this long before sleeping while waiting for a message, and only "
                        "while the CPU is uncontested (default 1000; 0: never)")
    s.add_argument("--tlog", metavar="FILE", help="log every frame sent and accepted to this .tlog")
    s.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.set_defaults(_controller_parser=p)
    return p


def run(args) -> int:
    if getattr(args, "controller_command", None) != "serve":
        args._controller_parser.print_help(sys.stderr)
        return 2
    return serve(args)


def _fail(msg: str) -> int:
    print(f"mrs controller: error: {msg}", file=sys.stderr, flush=True)
    return 2


#: a folder: the service's loop runs under cProfile and its statistics are written there as
#: ``controller-PID.prof`` before the service exits (benchmarks/hil_speed.py --profile)
PROFILE_ENV = "MRS_CONTROLLER_PROFILE_DIR"


def _profiler():
    """A cProfile.Profile when ``$MRS_CONTROLLER_PROFILE_DIR`` names a folder, else None."""
    folder = os.environ.get(PROFILE_ENV)
    if not folder or not os.path.isdir(folder):
        return None
    import cProfile

    return cProfile.Profile()


def serve(args) -> int:
    from dynamics.modules import PlantParams
    from interfaces.link import LinkError, SigningKeyError

    from .aerial import ControllerParams
    from .service import (CONTROLLER_COMPONENT_ID, CONTROLLER_SYSTEM_ID, DEFAULT_ACCEPT_SYSTEMS, ControllerService,
                          ServiceError, ServiceOptions, load_params_file, parse_listen)

    try:
        listen = parse_listen(args.listen)
        if args.params:
            params, plant = load_params_file(args.params)
        else:
            params, plant = ControllerParams(), PlantParams()
    except (ServiceError, ValueError, OSError) as exc:
        return _fail(str(exc).replace("\n", "; "))
    if args.accept_any_system:
        accept = None
    elif args.accept_system:
        accept = frozenset(args.accept_system)
    else:
        accept = DEFAULT_ACCEPT_SYSTEMS
    opts = ServiceOptions(listen=listen, allow_remote=args.allow_remote, signing_key_file=args.signing_key,
                          paced=args.paced, armed=args.armed,
                          system_id=args.system_id if args.system_id is not None else CONTROLLER_SYSTEM_ID,
                          component_id=args.component_id if args.component_id is not None else CONTROLLER_COMPONENT_ID,
                          accept_systems=accept, spin_s=max(0.0, args.spin_us) * 1e-6, tlog=args.tlog)
    try:
        svc = ControllerService(params, plant, opts, log=lambda s: print(f"mrs controller: {s}", file=sys.stderr, flush=True))
    except LinkError as exc:
        msg = str(exc)
        if "not a loopback address" in msg:
            msg = f"refusing to listen on {listen[0]}: not a loopback address (pass --allow-remote to expose the controller)"
        return _fail(msg)
    except (ServiceError, SigningKeyError, OSError) as exc:
        return _fail(str(exc))

    stop = {"flag": False}

    def on_signal(signum, _frame):
        stop["flag"] = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    mode = "paced" if opts.paced else "event-driven"
    signing = "on" if svc.link.signing else "off"
    print(f"mrs controller: listening on {svc.url} (system {opts.system_id}, component {opts.component_id}, "
          f"variant {params.variant}, {mode}, signing {signing}, {'armed' if opts.armed else 'disarmed'})", flush=True)
    profile = _profiler()
    try:
        if profile is None:
            svc.serve(should_stop=lambda: stop["flag"], duration_s=args.duration)
        else:
            profile.runcall(svc.serve, should_stop=lambda: stop["flag"], duration_s=args.duration)
    finally:
        if profile is not None:
            profile.dump_stats(os.path.join(os.environ[PROFILE_ENV], f"controller-{os.getpid()}.prof"))
        for s, h in old.items():
            signal.signal(s, h)
        status = svc.status()
        svc.close()
        print(f"mrs controller: status {json.dumps(status, sort_keys=True)}", file=sys.stderr, flush=True)
    return 0


def main(argv: Optional[list] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m controller_service.cli")
    sub = parser.add_subparsers(dest="command")
    add_parser(sub)
    args = parser.parse_args(["controller", *(sys.argv[1:] if argv is None else argv)])
    return run(args)


if __name__ == "__main__":
    code = main()
    # the status line and every log are written (serve closed them): skip the interpreter's
    # teardown of numpy, scipy and the compiled law, which the orchestrator waits for
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
