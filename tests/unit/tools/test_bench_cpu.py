"""The benchmarks' CPU clock of another process: every thread's time, exited threads'
too, finer than the 10 ms clock tick that /proc/PID/stat counts in."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import psutil
import pytest

from himm_services.tools.bench.cpu import machine_busy_s, process_cpu_s

#: Burns CPU in a thread for the time argv[1] gives (by the thread's own CPU clock, so a
#: loaded machine only makes it slower), lets the thread exit, says so, then waits.
BURNER = """
import sys, threading, time
def burn():
    end = time.thread_time() + float(sys.argv[1])
    while time.thread_time() < end:
        pass
t = threading.Thread(target=burn)
t.start()
t.join()
print("done", flush=True)
sys.stdin.read()
"""


@contextmanager
def burnt(seconds: float) -> Iterator[int]:
    """The pid of a process whose thread has burnt ``seconds`` of CPU and exited (the
    process waits, idle, until the block ends and it is killed)."""
    with subprocess.Popen(
        [sys.executable, "-c", BURNER, str(seconds)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    ) as child:
        try:
            assert child.stdout is not None and child.stdout.readline() == "done\n"
            yield child.pid
        finally:
            child.kill()


def test_a_process_clock_counts_the_cpu_of_a_thread_that_has_exited() -> None:
    with burnt(0.123) as pid:
        used = process_cpu_s(pid)
        # the burning thread's 0.123 s, and the interpreter's start-up beside it
        assert 0.123 <= used < 0.123 + 5.0
        # not rounded to a clock tick: two readings of an idle process differ by less than one
        again = process_cpu_s(pid)
        assert 0.0 <= again - used < 0.01
        assert any(abs(x * 100 - round(x * 100)) > 1e-6 for x in (used, again))


def test_a_process_that_has_gone_is_no_such_process() -> None:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    with pytest.raises(psutil.NoSuchProcess):
        process_cpu_s(child.pid)


def test_the_machine_counts_what_a_process_burns() -> None:
    before = machine_busy_s()
    with burnt(0.2) as pid:
        used = process_cpu_s(pid)
    # everything else that ran meanwhile only adds; the machine counts in ticks (10 ms a core)
    assert machine_busy_s() - before >= used - 0.02
