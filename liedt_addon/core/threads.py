# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Threads: BLAS threads around the engine's calls, and the engine's own work threads.

The solve is memory-bound: more BLAS threads than one do not make it faster, and on a machine busy
with other work (Blender's own threads, other processes) OpenBLAS's default of one thread per core
made a batch of 100 poses 2x slower than 100 single calls. The engine therefore runs its
factorisation and solves with ``BLAS_THREADS`` BLAS threads (default 1) and restores the caller's
setting after.

This uses threadpoolctl (BSD, pure Python, one ``py3-none-any`` wheel for every platform; shipped in
the extension). Without it (a plain ``pip install`` of the core without threadpoolctl) the caller's
BLAS threads are left alone: ``CONTROLLED`` says which.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

from .errors import ParameterError

# threadpoolctl is a single top-level module: its bytecode would land in the site-packages folder
# that Blender shares between extensions, where uninstalling the extension does not remove it.
_write_bytecode, sys.dont_write_bytecode = sys.dont_write_bytecode, True
try:
    from threadpoolctl import ThreadpoolController
except ImportError:  # the core still works; threads are then the caller's business
    ThreadpoolController = None
finally:
    sys.dont_write_bytecode = _write_bytecode

BLAS_THREADS: int | None = 1
CONTROLLED = ThreadpoolController is not None
_controller = None


def limited():
    """Context manager running its block with ``BLAS_THREADS`` BLAS threads (None: unchanged)."""
    global _controller
    if ThreadpoolController is None or BLAS_THREADS is None:
        return contextlib.nullcontext()
    if _controller is None:
        # Scanning the loaded libraries costs milliseconds: once per process (every BLAS the
        # engine uses is loaded by then: numpy's and scipy's are imported with the core).
        _controller = ThreadpoolController()
    return _controller.limit(limits=BLAS_THREADS, user_api="blas")


# The engine's own work threads. NumPy's and SciPy's loops release the GIL, so a large pose's
# per-triangle arithmetic (by blocks of triangles) and its right-hand sides (one sparse product per
# coordinate) are shared between WORK_THREADS threads, the calling thread being one of them. On the
# 2-core project machine (docs/threads.md, bench/bench_threads.py: interleaved in one process,
# three runs) two threads made a 1.75M-triangle pose's kernel 1.39-1.62x and its right-hand sides
# 1.35-1.42x faster (the whole pose 1.11-1.21x; 440k 1.06-1.15x), with the same bits; a
# 27k-triangle pose is too small to split. Callers that already run transfers side by side do not
# split them again: the bake's worker threads run in ``serial()``, and the batch runner's local
# processes, one per core, get LIEDT_THREADS=1. ``LIEDT_THREADS`` (a positive whole number)
# overrides the default of min(2, cores): more threads than two were not measured.
THREADS_VARIABLE = "LIEDT_THREADS"
_DEFAULT_WORK_THREADS = max(1, min(2, os.cpu_count() or 1))
WORK_THREADS: int | None = None  # None: LIEDT_THREADS, else the default
_local = threading.local()
_pool = None
_pool_lock = threading.Lock()


def work_threads() -> int:
    """The number of threads a large transfer call works on (1: only the caller)."""
    if WORK_THREADS is not None:
        return max(1, int(WORK_THREADS))
    value = os.environ.get(THREADS_VARIABLE)
    if value is None or value.strip() == "":
        return _DEFAULT_WORK_THREADS
    try:
        count = int(value)
    except ValueError:
        count = 0
    if count < 1:
        raise ParameterError(f"{THREADS_VARIABLE} must be a positive whole number of threads, "
                             f"got {value!r}")
    return count


@contextlib.contextmanager
def serial():
    """Run the engine's calls in this block on the calling thread only: for callers that already
    run several transfers at once."""
    before = getattr(_local, "serial", False)
    _local.serial = True
    try:
        yield
    finally:
        _local.serial = before


def _mark_serial():
    _local.serial = True  # a work thread never splits its own part again


def _executor(workers: int) -> ThreadPoolExecutor:
    global _pool
    with _pool_lock:
        if _pool is None or _pool._max_workers != workers:
            # A pool of another size (the setting changed) is only dropped: a call may still be
            # submitting to it, and its idle threads end when it is collected.
            _pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="liedt-work",
                                       initializer=_mark_serial)
        return _pool


def _forget_pool_in_child() -> None:
    # A forked child has the pool object but none of its threads: work submitted to it would
    # wait forever (a script's multiprocessing pool after a first transfer). The child starts its
    # own pool when it needs one.
    global _pool, _pool_lock
    _pool, _pool_lock = None, threading.Lock()


if hasattr(os, "register_at_fork"):  # POSIX
    os.register_at_fork(after_in_child=_forget_pool_in_child)


def shutdown() -> None:
    """Stop the work threads (they start again on the next large call)."""
    global _pool
    with _pool_lock:
        if _pool is not None:
            _pool.shutdown(wait=True)
            _pool = None


def in_parts(work, n_items: int, max_parts: int) -> None:
    """``work(start, stop)`` over contiguous parts of range(n_items) that together cover it, at
    most ``max_parts`` and one per work thread, the caller's thread doing the first; returns when
    all are done (the first failure re-raised). One call ``work(0, n_items)`` with one work
    thread, inside ``serial()`` and on the work threads themselves. ``work`` must only write what
    its own part owns."""
    available = work_threads()
    count = min(available, n_items, max_parts)
    if count <= 1 or getattr(_local, "serial", False):
        work(0, n_items)
        return
    cuts = [n_items * i // count for i in range(count + 1)]
    pool = _executor(available - 1)
    futures = [pool.submit(work, cuts[i], cuts[i + 1]) for i in range(1, count)]
    try:
        work(cuts[0], cuts[1])
    finally:
        # Every part finishes (or fails) before the caller goes on: no thread may still write
        # into arrays the caller reuses or frees.
        errors = [f.exception() for f in futures]
    for error in errors:
        if error is not None:
            raise error
