"""A controller service process started ahead of its run: imports done, it waits for its arguments.

    python -m controller_service.zygote      # then one JSON line on stdin:
    {"argv": ["serve", "--listen", ...], "log": "RUN/controller.log", "cwd": "..."}

It imports what ``python -m controller_service.cli serve`` imports (numpy, scipy's LAPACK, the law, the
service, the link, the dialect), then blocks on stdin. On its line it points stdout and stderr at
``log``, moves to ``cwd`` and runs ``controller_service.cli.main(argv)``: from then on it is
the process the cold path starts, only without the start-up (cosim.controller_process.WarmControllers
keeps one ready for the next run). End of input without a line (its parent is gone or did not
need it): exit 0.
"""
from __future__ import annotations

import json
import os
import sys


def _prepare() -> None:
    """The imports of a serve (controller_service.cli.serve imports them lazily)."""
    from controller_service import aerial, cli, service  # noqa: F401
    from controller_service.lapack import lapack
    from interfaces import link, mavlink_dialect  # noqa: F401

    mavlink_dialect.load()
    lapack()   # (scipy: imported on first use, and the law's design uses it)


def _redirect(log: str) -> None:
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)


def main() -> int:
    _prepare()
    line = sys.stdin.readline()
    if not line.strip():
        return 0
    req = json.loads(line)
    _redirect(req["log"])
    if req.get("cwd"):
        os.chdir(req["cwd"])
    from controller_service import cli

    return cli.main(list(req["argv"]))


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()   # as controller_service.cli: no interpreter teardown to wait for
    sys.stderr.flush()
    os._exit(code)
