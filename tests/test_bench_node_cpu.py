"""bench/node_cpu.py's reading of a process's threads: each thread's CPU time, against the kernel's own count."""

from __future__ import annotations

import os
import threading
import time

from _bench import load_bench


def _bench():
    return load_bench("node_cpu")


def _spin(seconds: float) -> None:
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


def test_the_threads_cpu_rises_by_what_a_live_thread_spent_and_a_gone_process_reads_empty():
    bench = _bench()
    spun = threading.Event()
    done = threading.Event()

    def work():
        _spin(0.3)
        spun.set()
        done.wait(5.0)  # alive while it is read: a joined thread's task is gone from /proc

    before = sum(bench.thread_cpu(os.getpid()).values())
    worker = threading.Thread(target=work)
    worker.start()
    spun.wait(5.0)
    after = sum(bench.thread_cpu(os.getpid()).values())
    done.set()
    worker.join()
    assert 0.25 <= after - before <= 0.45  # its 0.3 s of CPU, in clock ticks; the other threads sleep
    assert bench.thread_cpu(2 ** 22 + 12345) == {}  # no such process
