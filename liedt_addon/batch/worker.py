# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The function a Dask worker runs for one (clip, target) task, with its worker-local caches.

One bpy per worker process, one thread per worker (bpy is not thread-safe). The prepared core
``Transfer`` (the factorisation, which depends on the target only) is cached by target, and the
evaluated clip (posed source frames) by clip, so a worker that gets all of a target's tasks
factorises it once and evaluates each clip once. A target whose mesh differs from the clip's gets a
``CrossTopologyTransfer`` instead, its correspondence fitted once per (clip rest, target) pair and
cached likewise. Outputs are written to a temporary file in the output folder and renamed into
place, so a task run twice (a retry, or a worker presumed dead that was still running) writes the
same complete file and never a partial one.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections import OrderedDict

import numpy as np

from .. import core
from ..core import pc2
from ..core import threads as core_threads
from .jobfile import JobFileError
from .tasks import FileHasher, Task

# scene_io (and so bpy) is imported by the task itself, on the thread that runs tasks: a bpy
# imported on the worker's event-loop thread (where Dask unpickles the task) and then used from
# the task thread crashes in its first operator.

EVENT_TOPIC = "liedt-batch-attempt"  # one event per failed attempt, read by the runner

# Bounds of the worker-local caches (a worker is one process: these are per bpy instance).
MAX_TARGETS = int(os.environ.get("LIEDT_BATCH_MAX_TARGETS", "8"))
MAX_CLIP_BYTES = int(os.environ.get("LIEDT_BATCH_CLIP_CACHE_MB", "512")) << 20

_targets: OrderedDict = OrderedDict()  # target_key -> (TargetData, core.Transfer)
_clips: OrderedDict = OrderedDict()  # clip_key -> ClipData
_target_data: OrderedDict = OrderedDict()  # target_key -> TargetData (read, not factorised)
# (target_key, clip rest digest) -> (core.CrossTopologyTransfer, fit seconds)
_cross: OrderedDict = OrderedDict()


def _cached(cache: OrderedDict, key, build, too_big):
    """(value, built) for ``key``: the cached value (made most recent), else ``build()`` kept and
    the oldest entries dropped while ``too_big(cache)`` (the newest always stays)."""
    value = cache.get(key)
    if value is not None:
        cache.move_to_end(key)
        return value, False
    cache[key] = value = build()
    while len(cache) > 1 and too_big(cache):
        cache.popitem(last=False)
    return value, True


def _read_target(task: Task):
    """The target's rest and topology (cached by target; no factorisation)."""
    from . import scene_io

    return _cached(_target_data, task.target_key, lambda: scene_io.read_target(task.target),
                   lambda c: len(c) > MAX_TARGETS)[0]


def _prepared_target(task: Task):
    def build():
        data = _read_target(task)
        return data, core.Transfer(data.rest, data.rest, data.faces, method=task.method,
                                   adaptive=task.joint_aware)

    return _cached(_targets, task.target_key, build, lambda c: len(c) > MAX_TARGETS)


def _cross_transfer(task: Task, target, clip):
    """((CrossTopologyTransfer, fit seconds), built) for a clip whose mesh differs from the
    target's: the correspondence of the clip's rest onto the target's rest, fitted once."""
    from . import scene_io

    h = hashlib.blake2b(digest_size=16)
    h.update(clip.topology.digest())
    h.update(np.ascontiguousarray(clip.source_rest, np.float64).tobytes())

    def build():
        started = time.perf_counter()
        source_faces = scene_io.triangulate(clip.topology, clip.source_rest)
        corr = core.correspond(clip.source_rest, source_faces, target.rest, target.faces,
                               in_place=task.target.bind_in_place)
        transfer = core.CrossTopologyTransfer(clip.source_rest, source_faces, target.rest,
                                              target.faces, method=task.method,
                                              adaptive=task.joint_aware, correspondence=corr)
        return transfer, time.perf_counter() - started

    return _cached(_cross, (task.target_key, h.hexdigest()), build,
                   lambda c: len(c) > MAX_TARGETS)


def _clip_data(task: Task):
    from . import scene_io

    return _cached(_clips, task.clip_key, lambda: scene_io.read_clip(task.clip),
                   lambda c: sum(clip.nbytes for clip in c.values()) > MAX_CLIP_BYTES)


def run_task(task: Task, run_id: str = "") -> dict:
    """Bake one clip onto one target and write its output; return what the journal records.
    ``run_id`` tags the failed-attempt events of this run (a cluster outlives runs)."""
    try:
        return _run(task)
    except Exception as err:
        _log_attempt(task, err, run_id)
        raise


def _run(task: Task) -> dict:
    from . import scene_io

    started = time.perf_counter()
    target = _read_target(task)
    clip, evaluated = _clip_data(task)
    cross = {}
    if scene_io.same_mesh(target.topology, clip.topology):
        (target, transfer), factorised = _prepared_target(task)
        results = transfer(clip.frames, strength=task.strength, source_rest=clip.source_rest)
    else:  # another mesh: through the correspondence of the clip's rest onto the target's
        (transfer, setup_seconds), factorised = _cross_transfer(task, target, clip)
        results = transfer(clip.frames, strength=task.strength)
        distance = transfer.correspondence.distance
        cross = {"correspondence": {"setup_seconds": round(setup_seconds, 4),
                                    "mean_fit_mm": round(float(np.mean(distance)) * 1e3, 3),
                                    "fitted": factorised}}
    os.makedirs(os.path.dirname(task.output), exist_ok=True)
    if task.format == "pc2":
        pc2.write_pc2(task.output, results, start_frame=clip.start_frame)
    elif task.format in ("abc", "usd"):
        scene_io.write_cache(task.output, task.target.name, target, results, clip.start_frame,
                             clip.fps)
    else:
        scene_io.write_shape_key_blend(task.output, task.target.name, target.topology, target.rest,
                                       results, clip.labels, task.key_prefix)
    st = os.stat(task.output)
    return {
        "task": task.id, "status": "done", "key": task.input_key, "output": task.output,
        "output_hash": FileHasher()(task.output), "size": st.st_size, "mtime_ns": st.st_mtime_ns,
        "frames": len(results), "seconds": round(time.perf_counter() - started, 4),
        "worker": _worker_address(), "pid": os.getpid(),
        "factorised": factorised, "evaluated": evaluated,
        "work_threads": core_threads.work_threads(),
        **cross,
    }


def _worker_address():
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return ""


def _log_attempt(task, err, run_id):
    try:
        from distributed import get_worker

        get_worker().log_event(EVENT_TOPIC, {"task": task.id, "run": run_id,
                                             "error": error_line(err), "pid": os.getpid()})
    except (ImportError, ValueError):  # not on a Dask worker (direct call)
        pass


def error_line(err) -> str:
    """One line: the message for input problems (they already name the entry), else the type."""
    message = " ".join(str(err).split())
    if isinstance(err, (core.LiedtError, JobFileError)):
        return message
    return f"{type(err).__name__}: {message}" if message else type(err).__name__
