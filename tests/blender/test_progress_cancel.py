# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Progress inside long stages and a bake cancelled half-way.

The UI bake runs modally (one frame or batch per timer tick, ESC cancels); headless Blender cannot
deliver window events, so these tests drive the operator's own ``modal`` with timer and ESC events
over the real ``BakeRun``, and interrupt a synchronous bake the way Ctrl-C does in background mode.
"""

import os
import re
import threading
from types import SimpleNamespace

import bpy
import pytest
from bpy_helpers import animated_bodies, data_snapshot

from liedt_addon.blender import transfer_cache
from liedt_addon.blender.operators import bake_animation, bake_run
from liedt_addon.blender.operators.bake_animation import BakeRun, LIEDT_OT_bake_animation
from liedt_addon.core import pc2

BAKE = {"source_rest": "Rest", "source_pose": "Anim", "target": "Target"}


@pytest.fixture
def scene(addon, anny_low):
    return animated_bodies(*anny_low, frame=5)


def test_transfer_pose_shows_the_setup_stages_with_elapsed_time(scene, capfd):
    assert bpy.ops.liedt.transfer_pose(source_rest="Rest", source_pose="Anim", target="Target",
                                       use_modifiers=True) == {"FINISHED"}
    lines = [line for line in capfd.readouterr().out.splitlines() if line.startswith("liedt:")]
    stage = re.compile(r"liedt: transfer pose: (\w+) \((\d+\.\d\d) s\)")
    found = [stage.fullmatch(line) for line in lines]
    assert [m.group(1) for m in found if m] == ["assembly", "factorisation", "placement",
                                                "frames", "done"]
    assert lines[0] == "liedt: transfer pose: 0/2"
    assert lines[-1] == "liedt: transfer pose: 2/2 written"
    # A second transfer reuses the factorisation: no stages.
    assert bpy.ops.liedt.transfer_pose(source_rest="Rest", source_pose="Anim", target="Target",
                                       use_modifiers=True, output_name="again") == {"FINISHED"}
    assert not any(stage.fullmatch(line) for line in capfd.readouterr().out.splitlines())


class _Op:
    """Stand-in for the running operator instance (Blender creates it from the dialog's OK):
    the operator's own modal and write code, with its reports recorded."""

    modal = LIEDT_OT_bake_animation.modal
    _write = LIEDT_OT_bake_animation._write
    _write_all = LIEDT_OT_bake_animation._write_all
    _status = LIEDT_OT_bake_animation._status
    # The operator options _write_all and _write read (their defaults).
    object_motion, overwrite, shape_key_prefix = "REPORT", False, "liedt_f"

    def __init__(self, run):
        self._run, self._timer, self.reports = run, object(), []

    def report(self, kind, message):
        self.reports.append((set(kind).pop(), message))

    def _stop_modal(self, _context):
        self._timer = None


def _prepared_job(output, tmp_path, **options):
    """The checked job the operator's execute would run (its _prepare on real properties)."""
    captured = {}
    real = BakeRun.__init__

    def capture(run, context, job, setup_thread=False):
        captured["job"] = job
        raise LookupError("job captured")  # stop before any frame: only the job is wanted here

    bake_animation.BakeRun.__init__ = capture
    try:
        # bpy.ops reports an exception from execute as a RuntimeError carrying its traceback.
        with pytest.raises(RuntimeError, match="LookupError: job captured"):
            bpy.ops.liedt.bake_animation(**BAKE, frame_start=1, frame_end=12, output=output,
                                         filepath=str(tmp_path / "bake.pc2"), **options)
    finally:
        bake_animation.BakeRun.__init__ = real
    return captured["job"]


@pytest.mark.parametrize("output", ["PC2", "SHAPE_KEYS"])
def test_esc_half_way_leaves_no_keys_no_file_and_the_frame(scene, tmp_path, output,
                                                           monkeypatch):
    monkeypatch.setattr(bake_animation, "STEP_SECONDS", 0.0)  # one step per tick
    job = _prepared_job(output, tmp_path, batch_size=2)
    before = data_snapshot()
    context = bpy.context
    run = BakeRun(context, job)
    op = _Op(run)
    tick = SimpleNamespace(type="TIMER", timer=op._timer)
    for _ in range(9):  # several frames evaluated, a few batches written
        assert op.modal(context, tick) == {"RUNNING_MODAL"}
    assert 0 < run.done < run.total
    if output == "PC2":
        assert [n for n in os.listdir(tmp_path) if n.endswith(".pc2.tmp")]  # really half-way
    assert op.modal(context, SimpleNamespace(type="ESC", timer=None)) == {"CANCELLED"}
    message = f"Bake cancelled after {run.done}/12 frames: nothing was written"
    assert op.reports == [("WARNING", message)]
    assert os.listdir(tmp_path) == []
    assert data_snapshot() == before
    assert context.scene.frame_current == 5


def test_timer_ticks_finish_the_modal_bake_like_execute(scene, tmp_path, monkeypatch):
    monkeypatch.setattr(bake_animation, "STEP_SECONDS", 0.0)  # one step per tick
    job = _prepared_job("PC2", tmp_path, batch_size=5)
    transfer_cache.clear()  # the modal bake factorises on its setup thread
    run = BakeRun(bpy.context, job, setup_thread=True)
    op = _Op(run)
    tick = SimpleNamespace(type="TIMER", timer=op._timer)
    other = SimpleNamespace(type="A", timer=None)  # a key press waits, it does not edit
    results = [op.modal(bpy.context, other)]
    while results[-1] == {"RUNNING_MODAL"}:
        results.append(op.modal(bpy.context, tick))
    assert results[-1] == {"FINISHED"} and len(results) > 12
    _samples, header = pc2.read_pc2(tmp_path / "bake.pc2")
    assert header.num_samples == 12
    modal_bytes = (tmp_path / "bake.pc2").read_bytes()
    assert bpy.data.objects["Target"].modifiers[0].type == "MESH_CACHE"
    assert bpy.context.scene.frame_current == 5
    # The synchronous execute (scripts) writes the same bytes.
    assert bpy.ops.liedt.bake_animation(**BAKE, frame_start=1, frame_end=12, batch_size=5,
                                        filepath=str(tmp_path / "sync.pc2"),
                                        overwrite=True) == {"FINISHED"}
    assert (tmp_path / "sync.pc2").read_bytes() == modal_bytes


def test_ctrl_c_during_a_synchronous_bake_leaves_nothing(scene, tmp_path, monkeypatch):
    from liedt_addon.blender import mesh_io

    real, calls = mesh_io.read_positions, []

    def interrupted(mesh):
        calls.append(1)
        if len(calls) == 7:
            raise KeyboardInterrupt
        return real(mesh)

    monkeypatch.setattr(mesh_io, "read_positions", interrupted)
    for output in ("PC2", "SHAPE_KEYS"):
        calls.clear()
        before = data_snapshot()
        with pytest.raises(RuntimeError, match="KeyboardInterrupt"):
            bpy.ops.liedt.bake_animation(**BAKE, frame_start=1, frame_end=12, output=output,
                                         batch_size=2, filepath=str(tmp_path / "bake.pc2"))
        assert len(calls) == 7
        assert os.listdir(tmp_path) == []
        assert data_snapshot() == before


def test_the_dialogs_bake_runs_modally_and_blender_ending_it_leaves_nothing(scene, tmp_path):
    """``interactive`` (set by the Bake button's dialog) starts the modal bake; when Blender ends
    a running modal operator (here: loading another file) its cancel removes the half-written
    cache."""
    result = bpy.ops.liedt.bake_animation(**BAKE, frame_start=1, frame_end=12, interactive=True,
                                          filepath=str(tmp_path / "bake.pc2"))
    assert result == {"RUNNING_MODAL"}
    assert [n for n in os.listdir(tmp_path) if n.endswith(".pc2.tmp")]  # the writer is open
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert os.listdir(tmp_path) == []


def test_esc_during_the_factorisation_stops_it_at_the_next_stage(scene, tmp_path, monkeypatch):
    job = _prepared_job("PC2", tmp_path)
    transfer_cache.clear()
    reached, gate = threading.Event(), threading.Event()
    real = transfer_cache.prepared_transfer

    def held_at_factorisation(topology, target_rest, method, adaptive=False, progress=None,
                              release_gil=False):
        def stage(name, fraction):
            if name == "factorisation":  # hold the setup here until the test has pressed ESC
                reached.set()
                gate.wait()
            progress(name, fraction)
        return real(topology, target_rest, method, adaptive, stage, release_gil)

    monkeypatch.setattr(transfer_cache, "prepared_transfer", held_at_factorisation)
    before = data_snapshot()
    run = BakeRun(bpy.context, job, setup_thread=True)
    setup = run._setup
    try:
        while not reached.wait(0.01):  # the setup reaches the factorisation or fails before it
            assert not setup.done(), setup.exception()
        op = _Op(run)
        assert op.modal(bpy.context, SimpleNamespace(type="TIMER", timer=op._timer)) == {
            "RUNNING_MODAL"}
        assert run.stage == "assembly"  # the last stage that started
        assert op.modal(bpy.context, SimpleNamespace(type="ESC", timer=None)) == {"CANCELLED"}
    finally:
        gate.set()  # never leave the setup thread held
    assert isinstance(setup.exception(), bake_run.BakeCancelled)  # it ends at its next stage
    assert transfer_cache.size() == 0  # the abandoned setup kept nothing
    assert os.listdir(tmp_path) == []
    assert data_snapshot() == before


def test_the_modal_bakes_setup_thread_factorises_with_what_releases_the_gil(scene, tmp_path,
                                                                            monkeypatch):
    """CHOLMOD holds Python's GIL for its whole factorisation, which would freeze the UI the setup
    thread is there to keep responsive: the modal bake's setup uses qdldl; a synchronous bake
    (scripts, background) the faster CHOLMOD."""
    from liedt_addon.core import factorisations

    monkeypatch.setattr(factorisations, "CHOLMOD_MIN_UNKNOWNS", 100)  # this small body: CHOLMOD
    monkeypatch.setattr(bake_animation, "STEP_SECONDS", 0.0)
    job = _prepared_job("PC2", tmp_path, batch_size=5, joint_aware=False)
    transfer_cache.clear()
    run = BakeRun(bpy.context, job, setup_thread=True)
    op = _Op(run)
    tick = SimpleNamespace(type="TIMER", timer=op._timer)
    while op.modal(bpy.context, tick) == {"RUNNING_MODAL"}:
        pass
    assert job[0].inputs.prepared().solver.factorisation == "qdldl"
    modal_bytes = (tmp_path / "bake.pc2").read_bytes()
    transfer_cache.clear()
    assert bpy.ops.liedt.bake_animation(**BAKE, frame_start=1, frame_end=12, batch_size=5,
                                        joint_aware=False, filepath=str(tmp_path / "sync.pc2"),
                                        overwrite=True) == {"FINISHED"}
    assert job[0].inputs.prepared().solver.factorisation == "cholmod"
    import numpy as np

    modal, sync = (pc2.read_pc2(tmp_path / name)[0] for name in ("bake.pc2", "sync.pc2"))
    assert len(modal_bytes) > 0
    np.testing.assert_allclose(modal, sync, atol=1e-5, rtol=0)  # float32 caches, two solvers
