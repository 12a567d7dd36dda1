"""The link's spin-then-block (interfaces/spin.py): a spin on a CPU shared with a busy process is
seen as contended and the next receives block at once; a spin ended by a datagram returns it."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from interfaces import codec, link, spin


def alone(window_s):
    """A policy on 2 CPUs with this thread and its peer the only runnable tasks."""
    return spin.SpinPolicy(window_s, cpus=2, runnable=lambda: 2)


def test_policy_backs_off_after_a_contended_episode_and_forgets_a_sporadic_one():
    p = alone(1e-3)
    assert p.window(0.5) == pytest.approx(1e-3)
    assert p.window(2e-4) == pytest.approx(2e-4)          # never past the receive's timeout
    first = spin.FIRST_BACKOFF

    def blocked(n):                                         # of the next n receives, how many do not spin
        return sum(p.window(0.5) == 0.0 for _ in range(n))

    p.episode(1e-3, 0.5e-3)                                 # half the wall time on the CPU: contended
    assert blocked(first + 1) == first and p.blocked_receives == first
    p.episode(1e-3, 0.4e-3)                                 # back soon after the back-off: twice as long
    assert blocked(2 * first + 1) == 2 * first
    for _ in range(spin.PROBE_EPISODES):                    # then a quiet spell: forgotten
        p.episode(1e-3, 0.99e-3)
    p.episode(1e-3, 0.1e-3)
    assert blocked(4 * first) == first
    p.episode(5e-6, 0.0)                                    # too short to say anything
    assert p.window(0.5) > 0 and p.contended == 3


def test_a_third_runnable_task_on_two_cpus_is_contention():
    p = spin.SpinPolicy(1e-3, cpus=2, runnable=lambda: 3)
    p.episode(1e-3, 1e-3)                                   # never descheduled, but a task waits
    assert p.contended == 1 and p.window(0.5) == 0.0
    q = spin.SpinPolicy(1e-3, cpus=2, runnable=lambda: None)   # no procfs: preemption only
    q.episode(1e-3, 1e-3)
    assert q.contended == 0


def test_sustained_contention_drives_the_back_off_to_its_bound():
    p = alone(1e-3)
    for _ in range(20):                                     # every probing spin contended
        p.episode(1e-3, 0.5e-3)
        n = 0
        while p.window(0.5) == 0.0:
            n += 1
    assert n == spin.MAX_BACKOFF


def test_no_spin_when_the_window_is_zero():
    p = alone(0.0)
    assert p.window(1.0) == 0.0 and p.blocked_receives == 0


def test_a_datagram_ends_the_spin_and_is_returned():
    rx = link.MavlinkLink(link.LinkOptions(system_id=1, spin_s=0.2))
    tx = link.MavlinkLink(link.LinkOptions(system_id=2, peer=rx.address))
    try:
        cmd = codec.encode_command(0.005, 1, np.arange(7.0), status=codec.StatusFlag.ARMED)
        threading.Timer(0.02, lambda: tx.send_many([cmd])).start()
        t0 = time.monotonic()
        msg = rx.recv(1.0)
        waited = time.monotonic() - t0
        assert msg is not None and msg.get_type() == "ACTUATOR_COMMAND" and msg.step == 1
        assert waited < 0.2                                  # ended by the datagram, not the window
        assert rx.spin.episodes == 1
    finally:
        rx.close()
        tx.close()


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="needs sched_setaffinity (Linux)")
def test_a_spin_on_a_cpu_shared_with_a_busy_process_backs_off():
    """This thread and a busy-looping process pinned to one CPU: the scheduler shares it, so a
    50 ms spin gets about half of it, and the policy blocks the next receives at once."""
    cpu = min(os.sched_getaffinity(0))
    before = os.sched_getaffinity(0)
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        os.sched_setaffinity(busy.pid, {cpu})
        os.sched_setaffinity(0, {cpu})
        time.sleep(0.05)                                     # the busy process is running
        rx = link.MavlinkLink(link.LinkOptions(system_id=1, spin_s=0.05))
        try:
            for _ in range(3):                               # 3 spins of 50 ms on an empty socket
                assert rx.recv(0.06) is None
                if rx.spin.contended:
                    break
            assert rx.spin.contended >= 1, rx.spin.counts()
            t0 = time.thread_time()
            assert rx.recv(0.02) is None                    # backed off: sleeps in select, no spin
            assert time.thread_time() - t0 < 0.005
            assert rx.spin.blocked_receives == 1
        finally:
            rx.close()
    finally:
        os.sched_setaffinity(0, before)
        busy.kill()
        busy.wait()
