"""Sleeping to absolute deadlines (the node's 1 kHz tick and the benchmark's baseline).

A bare ``time.sleep`` overshoots by the kernel's timer slack (50 us by default on Linux,
~0.08 ms measured); :func:`fine_timer` lowers the calling thread's slack to 1 us, and
:func:`sleep_until` sleeps to :data:`TICK_SPIN_S` before the deadline and spins the rest.
Deadlines are absolute (``t0 + k dt``), so a late tick does not delay the next ones.
:func:`realtime` puts the calling thread under ``SCHED_FIFO`` (``node.rt_priority``): on a
loaded machine the scheduler then runs it as soon as it wakes, as a ros2_control
controller manager's thread. No import beyond the standard library: the benchmark's
baseline process starts in a blink.
"""

from __future__ import annotations

import os
import time

from .._os import libc_prctl

__all__ = ["TICK_SPIN_S", "CommandSlots", "fine_timer", "realtime", "sleep_until"]

#: the spin before each deadline (s); it costs about this fraction of a core at 1 kHz
TICK_SPIN_S = 5e-5


def fine_timer() -> bool:
    """Set the calling thread's timer slack to 1 us (Linux ``prctl(PR_SET_TIMERSLACK)``);
    False where that is not available."""
    prctl = libc_prctl()
    if prctl is None:
        return False
    import ctypes

    return bool(prctl(29, ctypes.c_ulong(1000), 0, 0, 0) == 0)  # PR_SET_TIMERSLACK


def realtime(priority: int) -> str | None:
    """Run the calling thread under ``SCHED_FIFO`` at ``priority`` (1-99); ``None`` when
    done, else why not (no permission: ``CAP_SYS_NICE`` or an ``rtprio`` limit is needed)."""
    if priority <= 0:
        return None
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this system"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except OSError as exc:
        return f"SCHED_FIFO priority {priority} refused ({exc.strerror})"
    return None


def sleep_until(deadline: float, spin: float = TICK_SPIN_S) -> float:
    """Sleep to ``spin`` seconds before ``deadline`` (``time.monotonic()``), then spin to
    it; the time it returned."""
    now = time.monotonic()
    if deadline - now > spin:
        time.sleep(deadline - now - spin)
    now = time.monotonic()
    while now < deadline:
        now = time.monotonic()
    return now


class CommandSlots:
    """The command schedule of the node: one command per slot of ``period`` seconds.

    Slots are on the clock (``t0 + i period``), not every N ticks: the rate holds when ticks
    are late or dropped, as long as one tick runs per period. A slot missed by up to two
    periods is caught up by the next tick; beyond that, slots are skipped (never a burst).
    A tick that has something new to send (the first use of a frame's features) may take
    the next slot early (:meth:`may_pull`), at most one period before its time; the slot
    after it keeps its own time. So every slot carries exactly one command, and the
    interval between two commands lies between 0 and two periods.
    """

    def __init__(self, t0: float, period: float) -> None:
        if not period > 0:
            raise ValueError(f"period: {period} (allowed: > 0 seconds)")
        self.next = float(t0)
        self.period = float(period)

    def due(self, now: float) -> bool:
        """The next slot has come."""
        return now >= self.next

    def may_pull(self, now: float) -> bool:
        """The next slot may be taken now: not yet due, and at most one period ahead."""
        return now < self.next and self.next - now <= self.period

    def sent(self, now: float) -> None:
        """A command was sent at ``now`` (the next slot's)."""
        self.next += self.period
        if self.next + self.period <= now:  # > 2 periods behind: skip, no burst
            self.next = now + self.period
