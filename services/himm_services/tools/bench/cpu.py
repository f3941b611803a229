"""CPU time of other processes, to the nanosecond where the system can tell it, and of
the whole machine.

psutil's figures (``/proc/PID/stat`` on Linux) count in clock ticks of 10 ms, too coarse
for a service that uses a few milliseconds a second over a window of seconds: a fleet
router at 0.25% of a core moves by one tick in 4 s, or by none. Linux keeps each process's
CPU time in nanoseconds, all its threads, those that have exited too, and reads it
through the process's CPU-time clock (``clock_getcpuclockid(3)``, which Python does not
wrap: the clock's id is made from the pid as the C library makes it).
"""

from __future__ import annotations

import sys
import time

import psutil

#: The C library's id of a process's CPU-time clock: the bitwise complement of the pid,
#: shifted left by 3, with CPUCLOCK_SCHED (2): the scheduler's runtime, not sampled ticks.
_CPUCLOCK_SCHED = 2


def _process_clock(pid: int) -> int:
    return ((~pid) << 3) | _CPUCLOCK_SCHED


def process_cpu_s(pid: int) -> float:
    """CPU seconds process ``pid`` has used so far, user and system, all its threads
    (Linux: to the nanosecond; elsewhere psutil's, to the clock tick). Raises
    psutil.NoSuchProcess if there is no such process."""
    if sys.platform.startswith("linux"):
        try:
            return time.clock_gettime(_process_clock(pid))
        except OSError:  # EINVAL: no such process (any more)
            if not psutil.pid_exists(pid):
                raise psutil.NoSuchProcess(pid) from None
    times = psutil.Process(pid).cpu_times()
    return float(times.user + times.system)


def machine_busy_s() -> float:
    """CPU seconds the whole machine has spent busy since boot, all cores (psutil's, to
    the clock tick: over a window of seconds and two cores, a tick is little)."""
    t = psutil.cpu_times()
    # guest time is already inside user and nice on Linux
    return float(sum(getattr(t, f, 0.0) for f in ("user", "nice", "system", "irq", "softirq", "steal")))
