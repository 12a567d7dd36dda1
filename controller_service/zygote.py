"""A fork server of controller services for a warm sweep worker: imports done once, a fresh process per run.

    python -m controller_service.zygote      # then one JSON line on stdin per service:
    {"argv": ["serve", "--listen", ...], "log": "RUN/controller.log", "cwd": "...", "parent": PID}

It imports what ``python -m controller_service.cli serve`` imports (numpy, scipy, the law, the
service, the link, the dialect) once, then reads its input line by line. For each line it forks a
service process (double fork: the service is orphaned at once and adopted by ``parent``, the
worker, which has made itself the child subreaper, so the worker waits for it and gets its exit
status like any child's; cosim.controller_process.WarmControllers) and answers with the service's
pid on one line of stdout. The service points stdout and stderr at ``log``, moves to ``cwd``,
asks for SIGTERM when the worker dies, and runs ``controller_service.cli.main(argv)``: from then on
it is the process the cold path starts (a copy of this server right after its imports: no state
of another run, only the imported modules), without the start-up. End of input (its parent is
gone or the sweep is over): exit 0. Linux only (fork, the child subreaper).
"""
from __future__ import annotations

import json
import os
import sys
import time

#: How long a service waits to be adopted by its worker before it goes on anyway (s).
ADOPTION_TIMEOUT_S = 5.0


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


def _service(req: dict) -> int:
    """The forked service: adopted by the worker, then ``controller_service.cli.main(argv)``."""
    deadline = time.monotonic() + ADOPTION_TIMEOUT_S
    while os.getppid() != req.get("parent") and time.monotonic() < deadline:
        time.sleep(0.0005)
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, 15)  # PR_SET_PDEATHSIG, SIGTERM: the worker's death
    except Exception:  # noqa: BLE001
        pass
    _redirect(req["log"])
    if req.get("cwd"):
        os.chdir(req["cwd"])
    from controller_service import cli

    return cli.main(list(req["argv"]))


def serve() -> int:
    """Fork one service per input line (see the module docstring); returns in the service itself
    with its exit status, in the server at the end of input with 0."""
    while True:
        line = sys.stdin.readline()
        if not line.strip():
            return 0
        req = json.loads(line)
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:                      # the intermediate: fork the service, report its pid, go
            os.close(r)
            service = os.fork()
            if service == 0:
                os.close(w)
                return _service(req)
            os.write(w, f"{service}\n".encode())
            os._exit(0)
        os.close(w)
        os.waitpid(pid, 0)                # the intermediate has gone: the service is the worker's now
        sys.stdout.write(os.read(r, 64).decode())
        sys.stdout.flush()
        os.close(r)


def main() -> int:
    _prepare()
    return serve()


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()   # as controller_service.cli: no interpreter teardown to wait for (a service
    sys.stderr.flush()   # has written its status line and logs; the server has nothing left)
    os._exit(code)
