"""The controller service as a child process of the run: started, watched, stopped."""
from __future__ import annotations

import ctypes
import json
import os
import re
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
        With :func:`use_warm_controllers` on, a ``controller_service.cli`` service is the warm
        process started ahead instead (same arguments, same log; a fresh process all the same)."""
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
        """SIGTERM (then SIGKILL after ``timeout_s``); the status the service printed, if any."""
        if self.proc is not None and self.proc.poll() is None:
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


class WarmControllers:
    """One controller service process kept ready for the next run (``controller_service.zygote``:
    imports done, waiting for its arguments); each run takes it and (``spare``) the next one starts
    at once, so a run no longer waits for the service's imports. Every run still gets its own
    process. ``spare=False``: one process for one run (``mrs run`` starts it before its own
    imports and the scenario, so the two start-ups overlap: :func:`start_controller_early`)."""

    def __init__(self, python: str = sys.executable, spare: bool = True):
        self.python = python
        self.spare = spare
        self._next: Optional[subprocess.Popen] = None

    def serves(self, argv: list) -> bool:
        return list(argv[:3]) == [self.python, "-m", "controller_service.cli"]

    def _start(self) -> subprocess.Popen:
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        return subprocess.Popen([self.python, "-m", "controller_service.zygote"], stdin=subprocess.PIPE,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                                preexec_fn=_set_pdeathsig if sys.platform.startswith("linux") else None)

    def prime(self) -> None:
        """Start the ready process now (else the first :meth:`take` starts it)."""
        if self._next is None or self._next.poll() is not None:
            self._next = self._start()

    def take(self, args: list, log_path: Path) -> subprocess.Popen:
        """The ready process, told to serve with ``args`` (logging to ``log_path``); the next one
        starts (``spare``)."""
        proc = self._next if self._next is not None and self._next.poll() is None else self._start()
        self._next = self._start() if self.spare else None
        req = {"argv": list(args), "log": str(Path(log_path).resolve()), "cwd": os.getcwd()}
        proc.stdin.write((json.dumps(req) + "\n").encode())
        proc.stdin.close()
        return proc

    def close(self) -> None:
        """Let the ready process go: end of its input (it exits), or SIGTERM if it is still
        importing (it holds nothing; a run that did not need it does not wait for its imports)."""
        if self._next is not None:
            proc, self._next = self._next, None
            try:
                proc.stdin.close()
                proc.wait(0.05)
            except (OSError, subprocess.TimeoutExpired):
                proc.terminate()
                try:
                    proc.wait(2.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(2.0)


_WARM: Optional[WarmControllers] = None


def use_warm_controllers(python: str = sys.executable) -> WarmControllers:
    """Turn warm controller processes on for this process (a sweep's warm worker); idempotent."""
    global _WARM
    if _WARM is None or _WARM.python != python:
        _WARM = WarmControllers(python)
    return _WARM


def start_controller_early(python: str = sys.executable) -> bool:
    """For a process that makes one HIL run (``mrs run``): start its controller service process
    now, before the run's own imports and scenario (they overlap; the service learns its arguments
    when the run spawns it, :meth:`ControllerProcess.spawn`). False (nothing done) when warm
    controllers are already on. :func:`stop_warm_controllers` lets an unused one go."""
    global _WARM
    if _WARM is not None:
        return False
    _WARM = WarmControllers(python, spare=False)
    _WARM.prime()
    return True


def release_early_controller() -> None:
    """Let the process :func:`start_controller_early` started go now (the run attaches to a
    running controller instead); warm controllers of a sweep worker stay on."""
    if _WARM is not None and not _WARM.spare:
        stop_warm_controllers()


def stop_warm_controllers() -> None:
    """Turn warm controller processes off again (the ready one exits)."""
    global _WARM
    if _WARM is not None:
        _WARM.close()
        _WARM = None
