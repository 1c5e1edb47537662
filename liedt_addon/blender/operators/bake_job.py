# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""A checked bake (``BakeJob``, one per target) and the frame loop shared by every target: Blender
evaluates each frame once on the main thread while batches are transferred onto every target on
worker threads (numpy, qdldl and SuperLU release the GIL; the cached Transfers are only read:
Joint-Aware iterates on each target's one factor). Results are written in frame order. The loop is
a generator (``bake_steps``) so that a modal bake can run it a step per timer tick and cancel it
between steps."""

from __future__ import annotations

import functools
import os
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ...core import threads
from .. import checks, mesh_io
from ..progress import Progress
from .transfer_inputs import TransferInputs

# Batches in flight at once: two workers use both cores of a 2-core machine.
WORKERS = max(1, min(2, os.cpu_count() or 1))


def _serially(solve, batch):
    # The bake's workers already use the cores side by side: each batch on its own thread only.
    with threads.serial():
        return solve(batch)


@dataclass
class BakeJob:
    inputs: TransferInputs      # source rest, target, method, strength, mask
    animated: object            # Object evaluated at every frame
    frames: list[int]
    output: str                 # "PC2", "SHAPE_KEYS", "ALEMBIC" or "USD"
    batch_size: int
    path: str = ""              # PC2, ALEMBIC, USD: absolute path of the cache file
    scratch: str = ""           # ALEMBIC, USD: the folder of the PC2 that feeds the exporter
    filepath_setting: str = ""  # PC2: the path as the user gave it (may be "//" relative)
    existing_modifier: object = None   # PC2: the liedt Mesh Cache modifier to reuse
    key_names: list[str] = field(default_factory=list)  # SHAPE_KEYS: one per frame
    new_folders: list[str] = field(default_factory=list)  # PC2: folders of the path to create
    carry_motion: bool = False  # add the source object's motion since the first frame
    motion_distance: float = 0.0  # set by the bake: how far the source object travelled
    motion_followed: bool = False  # set by the bake: the target travelled with it (a parent)

    @property
    def n_vertices(self):
        return self.inputs.topology.n_vertices


def _size(obj, positions):
    world = positions @ np.array(obj.matrix_world, np.float64)[:3, :3].T
    return float(np.linalg.norm(np.ptp(world, axis=0)))


class _TargetStream:
    """One target's side of the shared frame loop: its solve, its writer, its results."""

    def __init__(self, job, writer, n_frames):
        inputs = job.inputs
        self.job, self.writer = job, writer
        self.solve = functools.partial(
            inputs.prepared(), strength=inputs.strength, weights=inputs.weights,
            source_rest=inputs.source_rest_co, target_rest=inputs.target_rest_co)
        keep = job.output == "SHAPE_KEYS"
        self.baked = np.empty((n_frames, job.n_vertices, 3), np.float32) if keep else None
        self.target_matrix = np.array(inputs.target.matrix_world, np.float64)
        self.scale = (_size(inputs.target, mesh_io.rest_positions(inputs.target))
                      / max(_size(inputs.source_rest, mesh_io.rest_positions(inputs.source_rest)),
                            1e-30))

    def submit(self, pool, batch, source_linear):
        if self.job.inputs.world:
            batch = batch @ source_linear.T
        return pool.submit(_serially, self.solve, batch)

    def finish(self, first, result, matrices, target_matrices):
        result = self.job.inputs.to_target_local(result)
        if self.job.carry_motion:
            frames = slice(first, first + len(result))
            result = self._with_motion(result, matrices[frames], matrices[0],
                                       target_matrices[frames])
        if self.writer is not None:
            self.writer.write(result)
        if self.baked is not None:
            self.baked[first:first + len(result)] = result

    def _with_motion(self, result, frame_matrices, first_matrix, target_frames):
        """Each frame moved as the source object moved since the first frame: another character
        turns about its own origin and travels as far as its size is to the source's; a target
        bound in place on the source moves with it exactly (turned about the source's origin,
        its whole travel), as a garment on the body. Written in the target's frame at that frame
        (``target_frames``), so what its own parent already moves it by is not added twice (a
        garment parented to the source's rig)."""
        t = self.target_matrix
        origin = t[:3, 3]
        moved = np.empty_like(result)
        first_full_inverse = np.linalg.inv(first_matrix)
        first_inverse = np.linalg.inv(first_matrix[:3, :3])
        for k, (x, m, now) in enumerate(zip(result, frame_matrices, target_frames)):
            if self.job.inputs.in_place:
                motion = m @ first_full_inverse
            else:
                motion = np.eye(4)
                motion[:3, :3] = m[:3, :3] @ first_inverse
                travel = self.scale * (m[:3, 3] - first_matrix[:3, 3])
                motion[:3, 3] = origin - motion[:3, :3] @ origin + travel
            local = np.linalg.inv(now) @ motion @ t  # target local -> itself, moved
            moved[k] = x @ local[:3, :3].T + local[:3, 3]
        return moved


def bake_frames(context, jobs, writers):
    """Evaluate every frame once and transfer it onto every job's target, writing it to that job's
    writer (a PC2Writer or None); returns each job's (F, V, 3) results for a shape-key bake, else
    None. Sets each job's ``motion_distance``."""
    return run_to_end(bake_steps(context, jobs, writers))


def run_to_end(steps):
    """Exhaust a generator of :func:`bake_steps`; its return value."""
    while True:
        try:
            next(steps)
        except StopIteration as stop:
            return stop.value


def bake_steps(context, jobs, writers):
    """:func:`bake_frames` as a generator: yields (frames done, frames in total) after every
    evaluated frame and every written batch, and returns the results. Closing it (a modal bake's
    cancel) stops at the last yield: queued batches are dropped and the worker threads joined."""
    scene = context.scene
    first_job = jobs[0]
    # The source's vertices (a target of another mesh has its own count: job.n_vertices).
    frames, n_vertices = first_job.frames, first_job.inputs.source_vertex_count
    animated = first_job.animated
    streams = [_TargetStream(job, writer, len(frames)) for job, writer in zip(jobs, writers)]
    matrices = np.empty((len(frames), 4, 4), np.float64)
    # Each target's placement per frame (a parent may move it): see _TargetStream._with_motion.
    target_matrices = np.empty((len(streams), len(frames), 4, 4), np.float64)
    pending = deque()  # (first index, [future per target]) in frame order
    chunk_of = {}
    written = 0

    def finish_oldest(progress):
        first, futures = pending.popleft()
        for i, (stream, future) in enumerate(zip(streams, futures)):
            stream.finish(first, future.result(), matrices, target_matrices[i])
        done = first + len(chunk_of[first])
        progress.update(done, "frames")
        return done

    with Progress(context, len(frames), "bake") as progress, \
            ThreadPoolExecutor(max_workers=WORKERS) as pool:
        try:
            for first in range(0, len(frames), first_job.batch_size):
                chunk = chunk_of[first] = frames[first:first + first_job.batch_size]
                batch = np.empty((len(chunk), n_vertices, 3), np.float32)
                for k, frame in enumerate(chunk):
                    scene.frame_set(frame)
                    depsgraph = context.evaluated_depsgraph_get()
                    evaluated = animated.evaluated_get(depsgraph)
                    mesh = evaluated.data
                    try:
                        checks.evaluated_vertex_count(animated, len(mesh.vertices), n_vertices)
                    except checks.InputError as err:
                        raise checks.InputError(f"At frame {frame}: {err}") from None
                    batch[k] = mesh_io.read_positions(mesh)
                    matrices[first + k] = np.array(evaluated.matrix_world, np.float64)
                    for i, stream in enumerate(streams):
                        target_matrices[i, first + k] = np.array(
                            stream.job.inputs.target.evaluated_get(depsgraph).matrix_world,
                            np.float64)
                    yield written, len(frames)
                # The source's orientation at the first frame: its later object motion is not
                # part of the deformation (see carry_motion).
                linear = matrices[0, :3, :3]
                pending.append((first, [s.submit(pool, batch, linear) for s in streams]))
                # Bounded look-ahead: memory stays at a few batches per target.
                while len(pending) > max(1, WORKERS // len(streams)):
                    written = finish_oldest(progress)
                    yield written, len(frames)
            while pending:
                written = finish_oldest(progress)
                yield written, len(frames)
        finally:
            for _, futures in pending:  # on failure or cancel: do not start batches still queued
                for future in futures:
                    future.cancel()
    distance = float(np.linalg.norm(matrices[:, :3, 3] - matrices[0, :3, 3], axis=1).max())
    for job, placed in zip(jobs, target_matrices):
        # A target whose parent moved it with the source has the motion already.
        own = float(np.linalg.norm((placed[:, :3, 3] - placed[0, :3, 3])
                                   - (matrices[:, :3, 3] - matrices[0, :3, 3]), axis=1).max())
        job.motion_distance = distance
        job.motion_followed = own <= 1e-6 * max(distance, 1e-30) + 1e-9
    return [stream.baked for stream in streams]
