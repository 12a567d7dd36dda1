"""Spin-then-block for :meth:`interfaces.link.MavlinkLink.recv`, spinning only on an uncontested CPU.

A receive that finds its socket empty busy-polls it for up to ``window_s`` before it sleeps in
``select``. A datagram that arrives during the spin is read at once: no wake-up of a sleeping
process, which on a 2-vCPU VM costs the *sender* 30-40 us inside its ``sendto`` and the receiver
as much again (docs/hil.md, "Spinning on a free CPU"). In the lockstep loop both processes wait
about 0.1 ms at a time for each other, so on two free CPUs spinning halves the round trip.

Spinning is only free while nobody else wants the CPU. When a third runnable task competes for
the two vCPUs, a spinning process takes CPU time from it or from its peer, and the loop slows
down (docs/hil.md measured 4.1x spinning against 5.8x not spinning with one CPU-bound job). The
rule, the user-space form of the kernel's optimistic spinning (Linux spins on a mutex only while
its owner runs and nothing else needs the CPU, ``need_resched``; see also Karlin, Li, Manasse &
Owicki, "Empirical studies of competitive spinning for a shared-memory multiprocessor", SOSP
1991): **spin only while no other task wants a CPU.** At the end of each spin episode (first empty
poll to the datagram or the end of the window) of at least ``MIN_EPISODE_S``, two signs of a
competitor are read: the number of runnable tasks on the machine (``/proc/loadavg``'s fourth
field, which counts this spinning thread and a peer that is running) above the number of CPUs;
or this thread's CPU time (``time.thread_time``, user + system, so the polling system calls
count) short of the episode's wall time by more than ``CONTENDED_SHARE``: it was descheduled while
runnable. The first sees a competitor whether it took this thread's CPU or the peer's (the
case where a spinner keeps its own CPU and slows its peer down); the second also catches a
preemption the instantaneous count missed, and a hypervisor taking the vCPU. Either makes the
episode contended, and the next ``backoff`` receives then block at once. A short-lived task (an
interrupt's thread, a daemon waking up) shows in about one episode in a hundred on a quiet
machine; a CPU-bound competitor in nearly every one. So the back-off doubles (up to
``MAX_BACKOFF``) only when contention comes back within ``PROBE_EPISODES`` episodes of the last
back-off, and is forgotten once that many clean episodes followed it: a quiet machine loses a few
short back-offs per run, a busy one is driven to the bound within a few hundred receives and pays
a few probing spins every ``MAX_BACKOFF`` receives, and a machine that quiets down is back to
spinning at the end of the current back-off (at most ``MAX_BACKOFF`` receives, a few seconds of
lockstep).
"""
from __future__ import annotations

import os
import time
from typing import Callable, Optional

#: an episode is contended when its CPU time falls short of its wall time by more than this share
CONTENDED_SHARE = 0.25
#: episodes shorter than this say nothing (clock reads and one poll)
MIN_EPISODE_S = 20.0e-6
#: receives that block at once after the first contended episode, and their upper bound
FIRST_BACKOFF = 16
MAX_BACKOFF = 8192
#: contention within this many episodes after a back-off doubles it; this many clean ones forget it
PROBE_EPISODES = 16


class SpinPolicy:
    """How long the next receive may spin, and what the last episodes said about contention.

    ``window(timeout_s)`` is the spin allowed to one receive (0 while backed off or with
    ``window_s`` 0); ``episode(wall_s, cpu_s)`` reports the wall and thread CPU seconds of its spin.
    ``cpus`` (default :func:`usable_cpus`) and ``runnable`` (default :func:`runnable_tasks`) are for
    tests.
    Counted: ``episodes``, ``contended`` (episodes that backed off), ``blocked_receives``
    (receives that did not spin because of a back-off).
    """

    def __init__(self, window_s: float, cpus: Optional[int] = None,
                 runnable: Callable[[], Optional[int]] = None) -> None:
        self.window_s = max(0.0, float(window_s))
        self._cpus = cpus or usable_cpus()
        self._runnable = runnable if runnable is not None else runnable_tasks
        self.episodes = 0
        self.contended = 0
        self.blocked_receives = 0
        self._skip = 0
        self._backoff = 0
        self._clean = 0     # clean episodes since the last contended one

    def window(self, timeout_s: float) -> float:
        if self.window_s <= 0.0:
            return 0.0
        if self._skip:
            self._skip -= 1
            self.blocked_receives += 1
            return 0.0
        return min(self.window_s, timeout_s)

    def episode(self, wall_s: float, cpu_s: float) -> None:
        if wall_s < MIN_EPISODE_S:
            return
        self.episodes += 1
        crowded = (self._runnable() or 0) > self._cpus
        if crowded or wall_s - cpu_s > CONTENDED_SHARE * wall_s:
            self.contended += 1
            self._backoff = min(MAX_BACKOFF, 2 * self._backoff) if self._backoff else FIRST_BACKOFF
            self._skip = self._backoff
            self._clean = 0
        else:
            self._clean += 1
            if self._clean >= PROBE_EPISODES:
                self._backoff = 0

    def counts(self) -> dict:
        """The counters, named as in a run's ``link_counters`` and the service's status."""
        return {"spin_episodes": self.episodes, "spin_contended": self.contended,
                "spin_blocked_receives": self.blocked_receives}


def thread_cpu_s() -> float:
    """This thread's CPU seconds (user + system)."""
    return time.thread_time()


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask; ``os.cpu_count()`` where there is
    none): a run pinned to one CPU counts its peer as a competitor, and does not spin."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


_LOADAVG_FD: Optional[int] = None


def runnable_tasks() -> Optional[int]:
    """The machine's runnable tasks now (``/proc/loadavg``, "running/total": running counts this
    thread); None where it cannot be read (no procfs). One ``pread`` of an open descriptor, ~1 us."""
    global _LOADAVG_FD
    try:
        if _LOADAVG_FD is None:
            _LOADAVG_FD = os.open("/proc/loadavg", os.O_RDONLY)
        return int(os.pread(_LOADAVG_FD, 128, 0).split()[3].split(b"/")[0])
    except (OSError, IndexError, ValueError):
        return None
