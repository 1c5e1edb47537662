"""A checked bake (``BakeJob``) and its frame loop: Blender evaluates frames on the main thread
while batches are transferred on worker threads (numpy and SuperLU release the GIL; the cached
Transfer is only read). Results are written in frame order."""

from __future__ import annotations

import functools
import os
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .. import checks, mesh_io
from ..progress import Progress
from .transfer_inputs import TransferInputs

# Batches in flight at once: two workers use both cores of a 2-core machine.
WORKERS = max(1, min(2, os.cpu_count() or 1))


@dataclass
class BakeJob:
    inputs: TransferInputs      # source rest, target, method, strength, mask
    animated: object            # Object evaluated at every frame
    frames: list[int]
    output: str                 # "PC2" or "SHAPE_KEYS"
    batch_size: int
    path: str = ""              # PC2: absolute path of the cache file
    filepath_setting: str = ""  # PC2: the path as the user gave it (may be "//" relative)
    existing_modifier: object = None   # PC2: the liedt Mesh Cache modifier to reuse
    key_names: list[str] = field(default_factory=list)  # SHAPE_KEYS: one per frame

    @property
    def n_vertices(self):
        return self.inputs.topology.n_vertices


def bake_frames(context, job, writer):
    """Evaluate, transfer and write (``writer``: a PC2Writer or None) every frame; returns the
    (F, V, 3) results for a shape-key bake, else None."""
    return run_to_end(bake_steps(context, job, writer))


def run_to_end(steps):
    """Exhaust a generator of :func:`bake_steps`; its return value."""
    while True:
        try:
            next(steps)
        except StopIteration as stop:
            return stop.value


def bake_steps(context, job, writer):
    """:func:`bake_frames` as a generator: yields (frames done, frames in total) after every
    evaluated frame and every written batch, and returns the results. Closing it (a modal bake's
    cancel) stops at the last yield: queued batches are dropped and the worker threads joined."""
    scene = context.scene
    frames, n_vertices = job.frames, job.n_vertices
    keep = job.output == "SHAPE_KEYS"
    baked = np.empty((len(frames), n_vertices, 3), np.float32) if keep else None
    pending = deque()  # (first index, future) in frame order
    inputs = job.inputs
    solve = functools.partial(inputs.prepared(), strength=inputs.strength, weights=inputs.weights,
                              source_rest=inputs.source_rest_co, target_rest=inputs.target_rest_co)
    written = 0

    def finish_oldest(progress):
        first, future = pending.popleft()
        result = future.result()
        if writer is not None:
            writer.write(result)
        if keep:
            baked[first:first + len(result)] = result
        progress.update(first + len(result), "frames")
        return first + len(result)

    with Progress(context, len(frames), "bake") as progress, \
            ThreadPoolExecutor(max_workers=WORKERS) as pool:
        try:
            for first in range(0, len(frames), job.batch_size):
                chunk = frames[first:first + job.batch_size]
                batch = np.empty((len(chunk), n_vertices, 3), np.float32)
                for k, frame in enumerate(chunk):
                    scene.frame_set(frame)
                    mesh = job.animated.evaluated_get(context.evaluated_depsgraph_get()).data
                    try:
                        checks.evaluated_vertex_count(job.animated, len(mesh.vertices),
                                                      n_vertices)
                    except checks.InputError as err:
                        raise checks.InputError(f"At frame {frame}: {err}") from None
                    batch[k] = mesh_io.read_positions(mesh)
                    yield written, len(frames)
                pending.append((first, pool.submit(solve, batch)))
                # Bounded look-ahead: memory stays at a few batches.
                while len(pending) > WORKERS:
                    written = finish_oldest(progress)
                    yield written, len(frames)
            while pending:
                written = finish_oldest(progress)
                yield written, len(frames)
        finally:
            for _, future in pending:  # on failure or cancel: do not start batches still queued
                future.cancel()
    return baked
