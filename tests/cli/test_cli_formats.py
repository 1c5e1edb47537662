# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""``liedt bake`` with pipeline files: an FBX clip, Alembic and USD caches as the animated source,
FBX and USD targets, and Alembic / USD caches as the output.

The inputs are made here with Blender's exporters from one rigged scene, saved as a .blend too:
the same animation read from each file must bake to what it bakes to from the .blend (to the
float32 precision those files store), and a file that lacks what a bake needs is refused in one
line, exit 2, with nothing written.
"""

import os

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object
from rig_scene import rig_body

from liedt_addon import cli, scene_import
from liedt_addon.core import pc2

FIRST, LAST = 1, 5  # the rig's keys: frames 1, 3, 5
RTOL = 1e-5  # float32 files, relative to the body's size


def select_only(*objects):
    for obj in bpy.context.view_layer.objects:
        obj.select_set(obj in objects)
    bpy.context.view_layer.objects.active = objects[0]


@pytest.fixture
def files(addon, anny_low, tmp_path):
    """anim.blend (Walker rigged, Target) and the same characters exported: walk.fbx (mesh and
    armature clip), walk.abc / walk.usd (the evaluated mesh per frame), walker_rest.obj and the
    target as .obj, .fbx and .usdc."""
    verts, faces = anny_low
    walker = build_mesh_object("Walker", verts[0, 0], faces)
    target = build_mesh_object("Target", verts[1, 0], faces)
    rig = rig_body(walker, n_frames=LAST)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = FIRST, LAST
    folder = tmp_path / "in"
    folder.mkdir()
    out = {"blend": folder / "anim.blend"}
    bpy.ops.wm.save_as_mainfile(filepath=str(out["blend"]), copy=True)
    select_only(walker, rig)
    out["fbx"] = folder / "walk.fbx"
    # Blender's default animation export (each action from its first frame).
    bpy.ops.export_scene.fbx(filepath=str(out["fbx"]), use_selection=True, bake_anim=True,
                             add_leaf_bones=False, object_types={"ARMATURE", "MESH"},
                             bake_anim_simplify_factor=0.0)
    select_only(walker)
    out["abc"] = folder / "walk.abc"
    bpy.ops.wm.alembic_export(filepath=str(out["abc"]), start=FIRST, end=LAST, selected=True,
                              flatten=True, as_background_job=False)
    out["usd"] = folder / "walk.usd"
    bpy.ops.wm.usd_export(filepath=str(out["usd"]), selected_objects_only=True,
                          export_animation=True, export_armatures=False, export_materials=False)
    walker.modifiers["Armature"].show_viewport = False  # the rest shape alone
    out["rest"] = folder / "walker_rest.obj"
    bpy.ops.wm.obj_export(filepath=str(out["rest"]), export_selected_objects=True,
                          export_materials=False, export_uv=False, export_normals=False)
    select_only(target)
    out["target_obj"] = folder / "target.obj"
    bpy.ops.wm.obj_export(filepath=str(out["target_obj"]), export_selected_objects=True,
                          export_materials=False, export_uv=False, export_normals=False)
    out["target_fbx"] = folder / "target.fbx"
    bpy.ops.export_scene.fbx(filepath=str(out["target_fbx"]), use_selection=True,
                             object_types={"MESH"}, bake_anim=False)
    out["target_usdc"] = folder / "target.usdc"
    bpy.ops.wm.usd_export(filepath=str(out["target_usdc"]), selected_objects_only=True,
                          export_animation=False, export_materials=False)
    out["size"] = float(np.ptp(verts[1, 0], axis=0).max())
    return {key: (str(value) if key != "size" else value) for key, value in out.items()}


def bake(*argv):
    return cli.main(["bake", *map(str, argv)])


def target_matrix(path):
    """The world matrix Blender's importer gives the target of ``path``."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene_import.import_file(path)
    (obj,) = [o for o in bpy.data.objects if o.type == "MESH"]
    return np.array(obj.matrix_world, np.float64)


def reference(files, tmp_path):
    """The bake of the .blend's Walker onto Target."""
    path = tmp_path / "reference.pc2"
    assert bake("--blend", files["blend"], "--source", "Walker", "--target", "Target",
                "--frame-start", FIRST, "--frame-end", LAST, "--output", path) == 0
    return pc2.read_pc2(path)[0]


@pytest.mark.parametrize("source, target", [("fbx", "target_obj"), ("fbx", "target_usdc"),
                                            ("abc", "target_fbx"), ("usd", "target_obj")])
def test_file_sources_bake_like_the_blend(files, tmp_path, capsys, source, target):
    expected = reference(files, tmp_path)
    out = tmp_path / f"from_{source}.pc2"
    rest = [] if source == "fbx" else ["--source-rest", files["rest"]]
    # No frame range given: the file's own (the FBX clip's action, the cache's samples).
    assert bake("--source", files[source], *rest, "--target", files[target], "--output",
                out) == 0, capsys.readouterr().err
    samples, header = pc2.read_pc2(out)
    assert header.start_frame == FIRST and header.num_samples == LAST - FIRST + 1
    # The cache is in the imported target's own coordinates (OBJ import turns the object).
    matrix = target_matrix(files[target])
    world = samples @ matrix[:3, :3].T + matrix[:3, 3]
    np.testing.assert_allclose(world, expected, rtol=0, atol=RTOL * files["size"])
    assert f"frames {FIRST}-{LAST} of 'walk' on 'target'" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["bob.abc", "bob.usda"])
def test_fbx_clip_to_a_cache_matches_the_pc2(files, tmp_path, name):
    """The cache written from an FBX clip holds, at every frame, what the PC2 bake holds."""
    expected = reference(files, tmp_path)
    out = tmp_path / name
    assert bake("--source", files["fbx"], "--target", files["target_obj"], "--output", out) == 0
    target = target_matrix(files["target_obj"])
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if name.endswith(".abc"):
        bpy.ops.wm.alembic_import(filepath=str(out), set_frame_range=True)
    else:
        bpy.ops.wm.usd_import(filepath=str(out), set_frame_range=True)
    (obj,) = [o for o in bpy.data.objects if o.type == "MESH"]
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end) == (FIRST, LAST)
    if name.endswith(".abc"):
        assert obj.name == "target"
    else:  # Blender names the imported object after the mesh prim; the Xform is the target's
        assert 'def Xform "target"' in out.read_text()
    # The OBJ target's importer turned its object: the cache carries that transform.
    matrix = np.array(obj.matrix_world, np.float64)
    np.testing.assert_allclose(matrix, target, atol=1e-6)
    for k, frame in enumerate(range(FIRST, LAST + 1)):
        scene.frame_set(frame)
        mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
        co = np.empty(len(mesh.vertices) * 3, np.float32)
        mesh.vertices.foreach_get("co", co)
        world = co.reshape(-1, 3) @ matrix[:3, :3].T + matrix[:3, 3]
        np.testing.assert_allclose(world, expected[k], rtol=0, atol=RTOL * files["size"])


def _armature_only_fbx(files, folder):
    bpy.ops.wm.open_mainfile(filepath=files["blend"])
    select_only(bpy.data.objects["Walker_rig"])
    path = folder / "rig_only.fbx"
    bpy.ops.export_scene.fbx(filepath=str(path), use_selection=True, object_types={"ARMATURE"})
    return path


BAD_FILES = {
    "no mesh": (lambda f, d: ["--source", _armature_only_fbx(f, d), "--target", f["target_obj"]],
                "rig_only.fbx' holds no mesh"),
    "no animation": (lambda f, d: ["--source", f["target_fbx"], "--target", f["target_obj"]],
                     "target.fbx' holds no animation"),
    "corrupt fbx": (lambda f, d: ["--source", _garbage(d, "clip.fbx"), "--target",
                                  f["target_obj"]], "clip.fbx' cannot be imported"),
    "corrupt abc": (lambda f, d: ["--source", _garbage(d, "clip.abc"), "--source-rest", f["rest"],
                                  "--target", f["target_obj"]], "clip.abc' cannot be imported"),
    "corrupt usd": (lambda f, d: ["--source", _garbage(d, "clip.usd"), "--source-rest", f["rest"],
                                  "--target", f["target_obj"]], "clip.usd' cannot be imported"),
    "unsupported source": (lambda f, d: ["--source", f["target_obj"], "--target",
                                         f["target_fbx"]], "bake needs --blend FILE"),
    "unsupported target": (lambda f, d: ["--source", f["fbx"], "--target", f["abc"]],
                           "unsupported file type"),
    "cache without rest": (lambda f, d: ["--source", f["abc"], "--target", f["target_obj"]],
                           "walk.abc' is a point cache and holds no rest shape"),
    "range outside the cache": (lambda f, d: ["--source", f["abc"], "--source-rest", f["rest"],
                                              "--target", f["target_obj"], "--frame-end", "9"],
                                "walk.abc' holds frames 1-5; frames 1-9 are outside it"),
    "range outside the clip": (lambda f, d: ["--source", f["fbx"], "--target", f["target_obj"],
                                             "--frame-start", "0"],
                               "walk.fbx' holds frames 1-5; frames 0-5 are outside it"),
    "cache output suffix": (lambda f, d: ["--source", f["fbx"], "--target", f["target_obj"],
                                          "--output", str(d / "out" / "x.usdz")],
                            "a bake writes a .pc2"),
}


def _garbage(folder, name):
    path = folder / name
    path.write_bytes(b"this is not a scene file\n" * 40)
    return path


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_files_exit_2_with_one_line_and_nothing_written(files, tmp_path, capsys, case):
    out = tmp_path / "out"
    out.mkdir()
    argv, message = BAD_FILES[case]
    argv = argv(files, tmp_path)
    if "--output" not in argv:
        argv += ["--output", out / "bake.abc"]
    capsys.readouterr()
    assert bake(*argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("liedt bake: ")
    assert message in err
    assert os.listdir(out) == []


def test_several_file_targets_get_a_cache_each_at_the_given_rate(files, tmp_path):
    """--target repeated with files: each cache is named after its imported target; --fps sets
    the rate a USD source (which keeps frame numbers) is baked and written at."""
    out = tmp_path / "caches"
    out.mkdir()
    assert bake("--source", files["usd"], "--source-rest", files["rest"], "--target",
                files["target_fbx"], "--target", files["target_usdc"], "--fps", "30",
                "--output", out / "{target}.usda") == 0
    # Both files hold an object named "target": Blender names the second "target.001".
    assert sorted(os.listdir(out)) == ["target.usda", "target_001.usda"]
    for name in os.listdir(out):
        text = (out / name).read_text()
        assert "timeCodesPerSecond = 30" in text
        assert f"startTimeCode = {FIRST}" in text and f"endTimeCode = {LAST}" in text


@pytest.mark.parametrize("extra, message", [
    (["--fps", "0"], "--fps 0 must be in (0, 1000]"),
    (["--blend", "anim.blend", "--fps", "30"], "--fps is for animated files"),
    (["--fps", "30"], "walk.fbx' is an FBX file, which carries its own rate"),
])
def test_bad_fps_exits_2_with_nothing_written(files, tmp_path, capsys, extra, message):
    out = tmp_path / "out"
    out.mkdir()
    capsys.readouterr()
    assert bake("--source", files["fbx"], "--target", files["target_obj"], *extra,
                "--output", out / "bake.abc") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert os.listdir(out) == []
