"""The controller service as a child process of the run: started, watched, stopped."""
from __future__ import annotations

import ctypes
import json
import math
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

from .errors import ControllerLostError

_LISTEN_RE = re.compile(r"listening on udp:([0-9.]+):(\d+)")
_STATUS_RE = re.compile(r"^mrs controller: status (\{.*\})\s*$", re.M)


def _set_pdeathsig() -> None:  # pragma: no cover - runs in the child
    """Linux: the controller gets SIGTERM if the orchestrator dies (no orphaned services)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        pass


class ControllerProcess:
    """``python -m controller_service.cli serve`` as a child process, logging to ``log_path``."""

    def __init__(self, argv: list[str], log_path: Path):
        self.argv = argv
        self.log_path = Path(log_path)
        self.proc: Optional[subprocess.Popen] = None
        self._log = None

    def start(self, timeout_s: float) -> tuple[str, int]:
        """Start it and wait (at most ``timeout_s``) for its ``listening on`` line; (host, port)."""
        self.spawn()
        return self.wait_ready(timeout_s)

    def spawn(self) -> None:
        """Start the process and return at once (its start-up then overlaps the caller's work).
        With :func:`use_warm_controllers` on, a ``controller_service.cli`` service is forked by the
        warm server instead (same arguments, same log; a fresh process all the same)."""
        warm = _WARM if _WARM is not None and _WARM.serves(self.argv) else None
        if warm is not None:
            self.proc = warm.take(self.argv[3:], self.log_path)
            return
        self._log = open(self.log_path, "wb")
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        # same process group as the orchestrator (Ctrl-C and a supervisor's killpg reach both; each
        # stops cleanly), and PR_SET_PDEATHSIG in case the orchestrator dies without cleaning up
        self.proc = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=env, preexec_fn=_set_pdeathsig if sys.platform.startswith("linux") else None)

    def wait_ready(self, timeout_s: float) -> tuple[str, int]:
        """Wait (at most ``timeout_s``) for the spawned service's ``listening on`` line; (host, port)."""
        deadline = time.monotonic() + timeout_s
        while True:
            text = self.log_text()
            m = _LISTEN_RE.search(text)
            if m:
                return m.group(1), int(m.group(2))
            if self.proc.poll() is not None:
                tail = " | ".join(text.strip().splitlines()[-3:]) or "no output"
                raise ControllerLostError(f"controller service exited with status {self.proc.returncode} at start: {tail}")
            if time.monotonic() > deadline:
                raise ControllerLostError(f"controller service did not report its port within {timeout_s:g} s "
                                          f"(log: {self.log_path})")
            time.sleep(0.01)

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    @property
    def returncode(self) -> Optional[int]:
        return None if self.proc is None else self.proc.poll()

    def stop(self, timeout_s: float = 3.0) -> Optional[dict]:
        """SIGTERM (then SIGKILL after ``timeout_s``); the status the service printed, if any.
        A warm service (:class:`ForkedService`) is not waited for once it has printed its status,
        its last output: it finishes exiting while the next run starts (WarmControllers reaps it)."""
        if isinstance(self.proc, ForkedService) and self.proc.poll() is None and _WARM is not None:
            self.proc.terminate()
            deadline = time.monotonic() + timeout_s
            while self.proc.poll() is None and not _STATUS_RE.search(self.log_text()) and time.monotonic() < deadline:
                time.sleep(0.002)
            _WARM.reap_later(self.proc)
        if self.proc is not None and self.proc.poll() is None and not isinstance(self.proc, ForkedService):
            try:
                self.proc.terminate()
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout_s)
            except OSError:
                pass
        if self._log is not None:
            self._log.close()
            self._log = None
        m = None
        for m in _STATUS_RE.finditer(self.log_text()):
            pass
        if m is None:
            return None
        try:
            return json.loads(m.group(1))
        except json.JSONDecodeError:
            return None


class ForkedService:
    """A controller service forked by the warm server (``controller_service.zygote``) and adopted
    by this process (the child subreaper): the part of ``subprocess.Popen`` that
    :class:`ControllerProcess` uses (poll, wait, terminate, kill, returncode), by pid."""

    def __init__(self, pid: int):
        self.pid = pid
        self.returncode: Optional[int] = None
        self.stopped_at = math.inf

    def poll(self) -> Optional[int]:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:       # not adopted (or reaped elsewhere): gone, status unknown
                self.returncode = -1
                return self.returncode
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: Optional[float] = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(f"controller service pid {self.pid}", timeout)
            time.sleep(0.002)
        return self.returncode

    def _signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def terminate(self) -> None:
        self._signal(signal.SIGTERM)

    def kill(self) -> None:
        self._signal(signal.SIGKILL)


def _set_subreaper(on: bool = True) -> bool:
    """Linux: orphaned descendants of this process are re-parented to it (PR_SET_CHILD_SUBREAPER),
    so it can wait for the services the warm server forks. False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        return ctypes.CDLL("libc.so.6", use_errno=True).prctl(36, int(on)) == 0
    except Exception:  # noqa: BLE001
        return False


class WarmControllers:
    """A fork server of controller services for this process (``controller_service.zygote``, its
    imports done once per worker): each run gets a fresh service process forked from it in
    milliseconds, instead of a new interpreter importing numpy, scipy, the law and the dialect
    (about 0.4 s of CPU a run). Linux only (fork and the child subreaper); elsewhere the cold
    start of every run stays (``serves`` is False)."""

    def __init__(self, python: str = sys.executable):
        self.python = python
        self._server: Optional[subprocess.Popen] = None
        self._exiting: list[ForkedService] = []   # stopped services still exiting
        self._ok = _set_subreaper(True)

    def reap_later(self, proc: ForkedService) -> None:
        """``proc`` was told to stop: reap it at the next take (SIGKILL it there if it is still
        running 3 s after) or at close."""
        proc.stopped_at = time.monotonic()
        self._exiting.append(proc)

    def _reap(self, wait_s: float = 0.0) -> None:
        left = []
        for proc in self._exiting:
            if proc.poll() is None and time.monotonic() - proc.stopped_at > 3.0:
                proc.kill()
            if proc.poll() is None and wait_s > 0:
                try:
                    proc.wait(wait_s)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(wait_s)
            if proc.poll() is None:
                left.append(proc)
        self._exiting = left

    def serves(self, argv: list) -> bool:
        return self._ok and list(argv[:3]) == [self.python, "-m", "controller_service.cli"]

    def start(self) -> None:
        """Start the server if it is not running (its imports overlap the caller's work)."""
        if self._ok and (self._server is None or self._server.poll() is not None):
            env = dict(os.environ)
            env.setdefault("PYTHONUNBUFFERED", "1")
            self._server = subprocess.Popen([self.python, "-m", "controller_service.zygote"], stdin=subprocess.PIPE,
                                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env,
                                            preexec_fn=_set_pdeathsig if sys.platform.startswith("linux") else None)

    def take(self, args: list, log_path: Path, timeout_s: float = 30.0) -> ForkedService:
        """A fresh service forked by the server, serving with ``args`` and logging to ``log_path``."""
        self._reap()
        self.start()
        srv = self._server
        req = {"argv": list(args), "log": str(Path(log_path).resolve()), "cwd": os.getcwd(), "parent": os.getpid()}
        try:
            srv.stdin.write((json.dumps(req) + "\n").encode())
            srv.stdin.flush()
            ready, _, _ = select.select([srv.stdout], [], [], timeout_s)
            line = srv.stdout.readline() if ready else b""
        except OSError as exc:
            line, why = b"", str(exc)
        else:
            why = f"no answer within {timeout_s:g} s" if not ready else f"exit status {srv.poll()}"
        if not line.strip():
            self.close()
            raise ControllerLostError(f"the warm controller server did not start a service ({why})")
        return ForkedService(int(line))

    def close(self) -> None:
        """Stop the server (end of its input: it exits) and reap the stopped services; a service
        still running runs on until stopped."""
        self._reap(wait_s=3.0)
        if self._server is not None:
            try:
                self._server.stdin.close()
                self._server.wait(5.0)
            except (OSError, subprocess.TimeoutExpired):
                self._server.kill()
                self._server.wait(5.0)
            self._server = None


_WARM: Optional[WarmControllers] = None


def use_warm_controllers(python: str = sys.executable) -> WarmControllers:
    """Turn warm controller processes on for this process (a sweep's warm worker) and start their
    server; idempotent."""
    global _WARM
    if _WARM is None or _WARM.python != python:
        if _WARM is not None:
            _WARM.close()
        _WARM = WarmControllers(python)
    _WARM.start()
    return _WARM


def start_controller_early(python: str = sys.executable) -> bool:
    """For a process that makes one HIL run (``mrs run``): start the controller server now, before
    the run's own imports and scenario, so its imports overlap them; the run's controller is then
    forked from it (``ControllerProcess.spawn``). False (nothing done) when warm controllers are
    already on or cannot be (not Linux). :func:`release_early_controller` lets an unused one go."""
    global _WARM
    if _WARM is not None:
        return False
    w = WarmControllers(python)
    if not w._ok:
        return False
    w.one_shot = True
    w.start()
    _WARM = w
    return True


def release_early_controller() -> None:
    """Stop the server :func:`start_controller_early` started (the run attaches to a running
    controller instead, or is over): SIGTERM first, so nobody waits for imports nobody needs; a
    sweep worker's warm controllers stay on."""
    if _WARM is not None and getattr(_WARM, "one_shot", False):
        srv = _WARM._server
        if srv is not None and srv.poll() is None:
            srv.terminate()
        stop_warm_controllers()


def stop_warm_controllers() -> None:
    """Turn warm controller processes off again (the server exits)."""
    global _WARM
    if _WARM is not None:
        _WARM.close()
        _WARM = None
        _set_subreaper(False)
