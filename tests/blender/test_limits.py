# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Impossible, broken or absurd bakes and transfers: one clear error, nothing left behind.

Each case is a bpy run of the real operator: a 10^6-frame request (refused up front: no
factorisation, no frame, no file), a full disk (an injected ENOSPC from the PC2 file, as a full
filesystem raises), an empty source mesh and a stray vertex far from the rest of the mesh.
"""

import os
import re
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object, data_snapshot

from liedt_addon.blender import transfer_cache
from liedt_addon.blender.operators import bake_animation as bake_run  # BakeRun as it imports it

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "core"))
from disk_faults import fill_disk_after  # tests/core/disk_faults.py


def assert_refused(op, message, **kwargs):
    before = data_snapshot()
    with pytest.raises(RuntimeError, match=message):
        op(**kwargs)
    assert data_snapshot() == before


def _three_bodies(verts, faces):
    for name, positions in (("Rest", verts[0, 0]), ("Pose", verts[0, 3]), ("Target", verts[1, 0])):
        build_mesh_object(name, positions, faces)
    return verts, faces


@pytest.fixture
def body(addon, anny_full):
    return _three_bodies(*anny_full)


@pytest.fixture
def small(addon, anny_low):
    return _three_bodies(*anny_low)


BAKE = {"source_rest": "Rest", "source_pose": "Pose", "target": "Target"}


MILLION_FRAMES = {
    # 165 GB of PC2, more than this machine's disk has free.
    "PC2": r"^Error: Baking 1000000 frames of 13718 vertices needs about 164\.6 GB on disk but "
           r"{dir} has [0-9.]+ GB free: bake a shorter frame range or free some space\n$",
    "SHAPE_KEYS": r"^Error: Baking 1000000 frames of 13718 vertices as shape keys needs about "
                  r"[0-9.]+ GB of memory, [0-9.]+ GB available: bake a shorter frame range, or "
                  r"to a PC2 cache\n$",
}


@pytest.mark.parametrize("output", sorted(MILLION_FRAMES))
def test_a_million_frame_bake_is_refused_before_any_work(body, tmp_path, output, monkeypatch):
    stat = os.statvfs(tmp_path)
    assert 32 + 10**6 * 13718 * 12 > stat.f_bavail * stat.f_frsize
    # What the refusal must come before (asserted, not timed): the factorisation, and the bake's
    # run (its frame loop and PC2 writers).
    work = []
    monkeypatch.setattr(transfer_cache, "prepared_transfer",
                        lambda *a, **k: work.append("factorisation"))
    monkeypatch.setattr(bake_run, "BakeRun", lambda *a, **k: work.append("bake started"))
    assert_refused(bpy.ops.liedt.bake_animation,
                   MILLION_FRAMES[output].replace("{dir}", re.escape(str(tmp_path))),
                   **BAKE, frame_start=1, frame_end=10**6, output=output,
                   filepath=str(tmp_path / "huge.pc2"))
    assert work == []
    assert os.listdir(tmp_path) == []
    assert bpy.context.scene.frame_current == 1
    assert bpy.data.objects["Target"].data.shape_keys is None


def test_a_full_disk_mid_bake_is_one_error_and_leaves_no_file(small, tmp_path, monkeypatch):
    # Room for the header and two frames of 1229 vertices: the disk fills during the bake.
    fill_disk_after(monkeypatch, 32 + 2 * 1229 * 12)
    bpy.context.scene.frame_set(4)
    path = tmp_path / "bake.pc2"
    assert_refused(bpy.ops.liedt.bake_animation,
                   f"^Error: could not write PC2 file {re.escape(str(path))}: No space left on "
                   "device\n$", **BAKE, frame_start=1, frame_end=12, batch_size=2,
                   filepath=str(path))
    assert os.listdir(tmp_path) == []  # no .liedt_*.pc2.tmp left
    assert bpy.context.scene.frame_current == 4


def _empty_object(name):
    obj = bpy.data.objects.new(name, bpy.data.meshes.new(name))
    bpy.context.scene.collection.objects.link(obj)
    return obj


@pytest.mark.parametrize("use_modifiers", [False, True])
def test_an_empty_source_pose_is_named(small, use_modifiers):
    _empty_object("Empty")
    label = "Evaluated source pose" if use_modifiers else "Source pose"
    assert_refused(bpy.ops.liedt.transfer_pose,
                   f"^Error: {label} 'Empty' is an empty mesh \\(no vertices\\): it needs the "
                   "vertices and polygons of source rest 'Rest'\n$",
                   source_rest="Rest", source_pose="Empty", target="Target",
                   use_modifiers=use_modifiers)


def test_an_empty_source_rest_target_or_animated_source_is_named(small, tmp_path):
    _empty_object("Empty")
    assert_refused(bpy.ops.liedt.transfer_pose, "^Error: Source rest 'Empty' is an empty mesh",
                   source_rest="Empty", source_pose="Pose", target="Target")
    assert_refused(bpy.ops.liedt.transfer_shape_keys, "^Error: 'Empty' is an empty mesh",
                   source_rest="Rest", target="Empty")
    assert_refused(bpy.ops.liedt.bake_animation, "^Error: Animated source 'Empty' is an empty mesh",
                   source_rest="Rest", source_pose="Empty", target="Target",
                   filepath=str(tmp_path / "b.pc2"))
    assert os.listdir(tmp_path) == []


def test_a_stray_vertex_in_the_source_pose_is_refused(small, tmp_path):
    verts, faces = small
    stray = verts[0, 3].astype(np.float64)
    stray[100] = (1e20, 0.0, 0.0)
    build_mesh_object("Stray", stray, faces)
    assert_refused(bpy.ops.liedt.transfer_pose,
                   r"^Error: source_posed: vertex 100 is [0-9.e+]+ times the mesh's size away "
                   r"from the other vertices \(a stray vertex\?\)\n$",
                   source_rest="Rest", source_pose="Stray", target="Target")
    # One vertex 1e6 x the body's size away in the animated source: the bake stops, nothing kept.
    height = np.ptp(verts[0, 3][:, 2])
    bpy.data.objects["Stray"].data.vertices[100].co = (1e6 * height, 0.0, 0.0)
    assert_refused(bpy.ops.liedt.bake_animation, "^Error: source_posed: pose 0, vertex 100 is",
                   source_rest="Rest", source_pose="Stray", target="Target",
                   frame_start=1, frame_end=3, filepath=str(tmp_path / "b.pc2"))
    assert os.listdir(tmp_path) == []


def test_a_stray_vertex_in_the_target_rest_is_refused(small):
    target = bpy.data.objects["Target"]
    target.data.vertices[5].co = (0.0, 0.0, -1e9)
    assert_refused(bpy.ops.liedt.transfer_pose, "^Error: target_rest: vertex 5 is",
                   source_rest="Rest", source_pose="Pose", target="Target")
