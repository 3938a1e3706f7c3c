"""Real-time scheduling for the robot interface loops (Linux): what libfranka and the KUKA FRI
client ask of the controller's process, in the standard library and ctypes.

- ``SCHED_FIFO`` at a priority (1-99): the loop is never preempted by ordinary processes, so
  a status is answered within the loop's own compute time, not after another process's time
  slice;
- a CPU of its own (``cpu``): the station and the controller do not compete for one core;
- memory locked (``mlockall``): no page fault in the loop.

``realtime(priority, cpu)`` is a context manager that asks for these, raises
``RealtimeError`` (one line naming what the system refused and how to allow it) when it
cannot have them, and restores the process's scheduling and CPUs on exit (the log and the
figures are written at normal priority). It does not make the kernel real time: a
PREEMPT_RT kernel is what bounds the worst case on a robot.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
from contextlib import contextmanager
from typing import Iterator, Optional

MCL_CURRENT, MCL_FUTURE = 1, 2
#: The SCHED_FIFO priority asked for by ``--realtime`` (libfranka asks for the maximum, 99;
#: 80 stays below the kernel's own real-time threads on a PREEMPT_RT kernel's defaults).
DEFAULT_PRIORITY = 80


class RealtimeError(RuntimeError):
    """The system refused real-time scheduling (the message is one line)."""


def _libc():
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def _set_cpu(cpu: int) -> None:
    allowed = sorted(os.sched_getaffinity(0))
    if cpu not in allowed:
        raise RealtimeError(f"--cpu {cpu}: this process may run on CPUs {allowed}")
    os.sched_setaffinity(0, {cpu})


def _set_fifo(priority: int) -> None:
    lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not lo <= priority <= hi:
        raise RealtimeError(f"--rt-priority {priority}: SCHED_FIFO priorities are {lo}-{hi}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        raise RealtimeError(
            f"SCHED_FIFO priority {priority} was refused (needs root, CAP_SYS_NICE, or an "
            f"rtprio limit in /etc/security/limits.conf); run without --realtime") from None


def _lock_memory() -> None:
    libc = _libc()
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        raise RealtimeError(f"mlockall failed ({os.strerror(err)}; raise the memlock limit, "
                            f"ulimit -l); run without --realtime")


def available() -> bool:
    """Whether this process may have SCHED_FIFO with memory locked (tried, then undone)."""
    try:
        with realtime(1, None):
            return True
    except RealtimeError:
        return False


def describe(priority: Optional[int], cpu: Optional[int]) -> str:
    parts = [f"SCHED_FIFO {priority}, memory locked" if priority is not None
             else "normal scheduling"]
    if cpu is not None:
        parts.append(f"CPU {cpu}")
    return ", ".join(parts)


@contextmanager
def realtime(priority: Optional[int] = DEFAULT_PRIORITY, cpu: Optional[int] = None
             ) -> Iterator[str]:
    """Within the block: SCHED_FIFO at ``priority`` with memory locked (None: unchanged) and
    only CPU ``cpu`` (None: unchanged). Yields a description for logs; restores the previous
    policy, priority and CPUs afterwards (memory stays locked until it is unlocked)."""
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    cpus = os.sched_getaffinity(0)
    try:
        if cpu is not None:
            _set_cpu(cpu)
        if priority is not None:
            _set_fifo(priority)
            _lock_memory()
        yield describe(priority, cpu)
    finally:
        if priority is not None:
            _libc().munlockall()
            os.sched_setscheduler(0, policy, param)
        os.sched_setaffinity(0, cpus)
