"""BLAS threads around the engine's calls.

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
import sys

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
