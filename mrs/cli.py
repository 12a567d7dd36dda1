"""The ``mrs`` command line: one entry point, subcommands provided by the packages.

    mrs fmu build | describe FMU      plant FMU (fmu_plant.cli)
    mrs controller serve --listen ... the RD2 controller service (controller_service.cli)
    mrs run SCENARIO.yaml --out DIR   one scenario through the HIL path (cosim.runner)
    mrs inspect LOG.tlog              MAVLink log inspection (inspection.inspect)
    mrs sweep SWEEP.yaml --out DIR    scenario sweeps (sweeps.cli)
    mrs bench stress | report         the controller benchmark (sweeps.bench)
    mrs demo --out DIR                the paper's disturbed scenario end to end

Library code raises; this module turns an error into one line on stderr and an exit code
(2: bad input, 1: failure, 3: controller lost during a run).
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Optional

# subcommand -> module providing add_parser(subparsers) and run(args) -> int
_COMMANDS = {
    "fmu": "fmu_plant.cli",
    "controller": "controller_service.cli",
    "run": "cosim.run_cli",
    "inspect": "inspection.inspect",
    "sweep": "sweeps.cli",
    "report": "sweeps.report_cli",
    "bench": "sweeps.bench",
    "demo": "cosim.demo",
}


_NOT_YET: set = set()


def build_parser(only: Optional[str] = None) -> tuple[argparse.ArgumentParser, dict]:
    """The parser and handlers of every subcommand, or of ``only`` (a subcommand name): then only
    its module is imported (``mrs run`` does not pay for the sweep, report and inspection imports)."""
    parser = argparse.ArgumentParser(
        prog="mrs",
        description="mrs-cosim: HIL-style co-simulation of the RD2 robust adaptive controller on a "
                    "constrained aerial manipulator (plant FMU + controller service over MAVLink 2).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    handlers = {}
    for name, modname in _COMMANDS.items():
        if only is not None and name != only:
            continue
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname:
                raise
            # not built yet: say so honestly instead of failing obscurely
            sub.add_parser(name, help="(not built yet)", add_help=False)
            handlers[name] = lambda args, n=name: _not_yet(n)
            _NOT_YET.add(name)
            continue
        mod.add_parser(sub)
        handlers[name] = mod.run
    return parser, handlers


def _not_yet(name: str) -> int:
    print(f"mrs {name}: not yet built in this version (see the open issues); nothing was run", file=sys.stderr)
    return 1


def _command_of(argv: list) -> Optional[str]:
    """The subcommand named by ``argv`` (its first argument), if it names one."""
    return argv[0] if argv and argv[0] in _COMMANDS else None


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser, handlers = build_parser(_command_of(argv))
    args, extra = parser.parse_known_args(argv)
    if extra and args.command not in _NOT_YET:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if not args.command:
        parser.print_help()
        return 2
    try:
        code = int(handlers[args.command](args) or 0)
        sys.stdout.flush()          # a closed pipe shows here, not at interpreter exit
        return code
    except BrokenPipeError:         # `mrs ... | head`: the reader has gone; stop quietly
        _silence_stdout()
        return 0
    except KeyboardInterrupt:
        print("mrs: interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, KeyError, TypeError) as exc:
        print(f"mrs {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - the CLI's last line of defence
        print(f"mrs {args.command}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's last flush does not raise again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except OSError:
        pass


if __name__ == "__main__":
    sys.exit(main())
