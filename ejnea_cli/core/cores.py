"""The cores a thread may use, and the threads that use them.

Compiled kernels release the GIL, so a batch is cut into one part per core and the
parts run on a pool of threads shared by the process (created once, on first use).
A thread may lower its own limit (`set_cores`): a batch worker process runs one core's
worth, and a thread that computes ahead keeps its caller's limit.
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

LANES = 16    # samples a block of the EJNEA kernel computes side by side: parts of a batch
              # begin at whole blocks
CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
_POOL = []
_POOL_LOCK = threading.Lock()
_LOCAL = threading.local()    # .cores: this thread's limit, see set_cores


def set_cores(n: int) -> int:
    """Spread this thread's work over at most n cores from now on; returns the previous
    limit."""
    old = cores()
    _LOCAL.cores = max(1, int(n))
    return old


def cores() -> int:
    """The cores this thread spreads its work over: its limit, at most the machine's."""
    return min(getattr(_LOCAL, "cores", CORES), CORES)


def on_all_cores(calls) -> list:
    """The results of the calls (functions of no arguments that release the GIL while
    they work), at most this thread's cores of them at once: each core takes every n-th
    call, on the shared pool, this thread taking the last."""
    n = min(len(calls), cores())
    if n < 2:
        return [call() for call in calls]
    with _POOL_LOCK:
        if not _POOL:
            _POOL.append(ThreadPoolExecutor(max(1, CORES - 1), thread_name_prefix="ejnea"))

    def run(k):
        return [call() for call in calls[k::n]]
    jobs = [_POOL[0].submit(run, k) for k in range(n - 1)]
    last = run(n - 1)
    results = [None] * len(calls)
    for k, part in enumerate([job.result() for job in jobs] + [last]):
        results[k::n] = part
    return results
