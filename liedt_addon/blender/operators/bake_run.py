# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""A checked bake being run, step by step or to the end: the modal bake (Esc) and scripts share it.

Nothing is created until the last step: a cancel or an error leaves no PC2 file (the temporary ones
are removed), no shape key and the scene frame as it was.
"""

import contextlib
import os
import time
import weakref
from concurrent.futures import ThreadPoolExecutor

from ...core import pc2
from .. import cache_export, drivers, preview
from .bake_job import bake_steps, run_to_end


class BakeCancelled(Exception):
    """Raised from the core's progress callback to abandon a setup the user cancelled."""


_running = weakref.WeakSet()  # bakes with open PC2 writers, cancelled if the add-on goes away


def cancel_all():
    """Cancel every bake still running (the add-on is being disabled mid-bake): their temporary
    PC2 files and the folders they made are removed."""
    runs = list(_running)
    for run in runs:
        # Its files go first; restoring the frame may fail on a context already gone.
        with contextlib.suppress(ReferenceError, RuntimeError):
            run.cancel()
    if runs:  # the modal bake's "liedt: baking ..." status line
        import bpy

        with contextlib.suppress(AttributeError, ReferenceError, RuntimeError):
            bpy.context.workspace.status_text_set(None)


class QuietKeyCurves:
    """The targets' shape-key F-curves muted while a bake steps through its frames, unmuted after
    (done, cancelled or failed). Blender evaluates every keyed shape key at each frame change, at
    a cost growing with the square of their number (about 4e-8 n^2 s: 150 ms a frame over 2,000
    keys, 4 s over 10,000), and a re-bake onto a target that holds an earlier bake's keys paid
    it at every frame: hours over 10,000 frames. The bake reads only the animated source, so the
    targets' key curves play no part in it; an action the source's own keys use is left alone,
    and curves muted before stay muted."""

    def __init__(self, jobs):
        source_keys = getattr(jobs[0].animated.data, "shape_keys", None)
        source_anim = None if source_keys is None else source_keys.animation_data
        source_action = None if source_anim is None else source_anim.action
        self.curves = []
        for target in {job.inputs.target for job in jobs}:
            keys = target.data.shape_keys
            anim = None if keys is None else keys.animation_data
            if anim is None or anim.action is None or anim.action == source_action:
                continue
            for curve in drivers.action_fcurves(keys):
                if not curve.mute and curve.data_path.startswith("key_blocks["):
                    curve.mute = True
                    self.curves.append(curve)

    def restore(self):
        curves, self.curves = self.curves, []
        for curve in curves:
            with contextlib.suppress(ReferenceError):  # removed meanwhile (a modal bake)
                curve.mute = False


class BakeRun:
    """A checked bake being run: its frame loop (:func:`bake_steps`) over every target's job, their
    PC2 writers and the scene frame to restore. ``step()`` advances it, ``cancel()`` stops it with
    nothing written (the PC2 temporary files removed, no shape key made, the frame restored); the
    caller writes the outputs (shape keys, Mesh Cache modifiers) only after the last step."""

    def __init__(self, context, jobs, setup_thread=False):
        """``setup_thread``: factorise (if not cached) on a worker thread during the first steps,
        so the UI stays responsive and a cancel stops it at its next stage (with factorisations
        that release the GIL, ``release_gil``: the main thread's longest wait during qdldl's
        440k-triangle one was 10 ms, where CHOLMOD would hold it for all of its 2.7 s);
        otherwise the job must already be prepared."""
        self.jobs, self.context = jobs, context
        scene = context.scene
        self.frame, self.subframe = scene.frame_current, scene.frame_subframe
        self.total, self.done = len(jobs[0].frames), 0
        self.baked = None
        self.stage = ""  # the core setup stage running on the thread, "" when none
        self.started = time.perf_counter()
        self._cancelled = False
        self._setup = None
        self._quiet = None
        if setup_thread:
            self.stage = "starting"
            self._setup_pool = ThreadPoolExecutor(max_workers=1)
            self._setup = self._setup_pool.submit(self._prepare_all)
            self._setup_pool.shutdown(wait=False)
        self.writers = []
        self._made_folders = []
        try:
            for job in jobs:
                for folder in job.new_folders if job.output == "PC2" else ():
                    if not os.path.isdir(folder):
                        os.mkdir(folder)
                        self._made_folders.append(folder)
                self.writers.append(_writer(job))
        except BaseException:
            self._abort_writers()
            raise
        _running.add(self)
        self._steps = bake_steps(context, jobs, self.writers)
        preview.pause()
        self._paused = True
        self._quiet = QuietKeyCurves(jobs)

    def _prepare_all(self):
        for job in self.jobs:
            job.inputs.prepared(self._on_stage, release_gil=True)

    def _on_stage(self, name, _fraction):
        # Called on the setup thread as each core stage starts: the cancellation point.
        if self._cancelled:
            raise BakeCancelled
        self.stage = name

    def elapsed(self):
        return time.perf_counter() - self.started

    def step(self):
        """Advance by one evaluated frame or written batch (or wait for the setup thread); True
        once every frame is written (the PC2 file then in place, the frame restored). Any
        exception cancels first."""
        try:
            if self._setup is not None:
                if not self._setup.done():
                    return False
                setup, self._setup, self.stage = self._setup, None, ""
                setup.result()  # a core error of the setup is raised here
                return False
            self.done, _ = next(self._steps)
            return False
        except StopIteration as stop:
            self.baked = stop.value
        except BaseException:
            self.cancel()
            raise
        self._finish()
        return True

    def steps_for(self, seconds):
        """Steps until done or ``seconds`` have passed (at least one); True once done."""
        until = time.perf_counter() + seconds
        while True:
            if self.step():
                return True
            if self._setup is not None or time.perf_counter() >= until:
                return False

    def run_to_end(self):
        try:
            self.baked = run_to_end(self._steps)
        except BaseException:
            self.cancel()
            raise
        self._finish()

    def _finish(self):
        try:
            for writer in self.writers:
                if writer is not None:
                    writer.close()
        except BaseException:
            self.cancel()
            raise
        self.done = self.total
        _running.discard(self)
        self._restore_frame()

    def cancel(self):
        self._cancelled = True  # a setup still running stops at its next stage, keeping nothing
        self._setup = None
        self._steps.close()  # joins the worker threads; queued batches are dropped
        self._abort_writers()
        self.baked = None
        self._restore_frame()

    def _abort_writers(self):
        _running.discard(self)
        for writer in self.writers:
            if writer is not None:
                writer.abort()  # removes its temporary file; a closed writer's file stays
        for folder in reversed(self._made_folders):  # made for this bake, empty again
            with contextlib.suppress(OSError):
                os.rmdir(folder)
        self._made_folders = []
        self.remove_scratch()

    def cache_exports(self):
        """The Alembic / USD exports of the finished bake (cache_export.write_caches)."""
        return [cache_export.CacheExport(job.inputs.target, _scratch_pc2(job), job.frames[0],
                                         job.frames[-1], job.path, job.output)
                for job in self.jobs if job.output in cache_export.SUFFIXES]

    def remove_scratch(self):
        """Remove the scratch PC2 folders of Alembic / USD jobs (after the export or a cancel)."""
        for job in self.jobs:
            cache_export.remove_scratch_folder(job.scratch)
            job.scratch = ""

    def _restore_frame(self):
        if self._quiet is not None:
            self._quiet.restore()
        if self._paused:  # previews show the restored frame again
            self._paused = False
            preview.resume()
        self.context.scene.frame_set(self.frame, subframe=self.subframe)


def _scratch_pc2(job):
    return os.path.join(job.scratch, "bake.pc2")


def _writer(job):
    """The PC2 writer of a job: its cache file, or for Alembic / USD the scratch PC2 that the
    exporter plays; None for shape keys."""
    if job.output == "PC2":
        return pc2.PC2Writer(job.path, job.n_vertices, job.frames[0])
    if job.output in cache_export.SUFFIXES:
        job.scratch = cache_export.new_scratch_folder(job.path)
        return pc2.PC2Writer(_scratch_pc2(job), job.n_vertices, job.frames[0])
    return None
