# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The ``liedt`` command (``blender -c liedt``), called directly as ``cli.main(argv)``.

Expected results come from properties of deformation transfer that hold for any correct method
(target = source rest gives the source pose; strength 0 gives the target rest; a uniformly scaled
target gives the scaled pose up to translation) and from Blender's own evaluation of the source,
read back from the written files with plain parsers or Blender's importers.
"""

import os
from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object, key_co, positions_of
from cli_helpers import REPO_ROOT, imported_checkout, run_liedt

from liedt_addon import cli, cli_files
from liedt_addon.core import pc2

OBJ_TOL = 2e-6  # Blender's OBJ exporter writes 6 decimals (metres)
FLOAT32_TOL = 1e-5  # PLY, glTF and PC2 store float32


def write_obj(path, verts, faces):
    with open(path, "w") as fh:
        fh.writelines(f"v {x:.9f} {y:.9f} {z:.9f}\n" for x, y, z in verts)
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces)
    return str(path)


def read_obj(path):
    verts, faces = [], []
    with open(path) as fh:
        for line in fh:
            parts = line.split()
            if parts and parts[0] == "v":
                verts.append([float(p) for p in parts[1:4]])
            elif parts and parts[0] == "f":
                faces.append([int(p.split("/")[0]) - 1 for p in parts[1:]])
    return np.array(verts), np.array(faces)


def write_ascii_ply(path, verts, faces):
    with open(path, "w") as fh:
        fh.write(f"ply\nformat ascii 1.0\nelement vertex {len(verts)}\n"
                 "property float x\nproperty float y\nproperty float z\n"
                 f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
        fh.writelines(f"{x:.9f} {y:.9f} {z:.9f}\n" for x, y, z in verts)
        fh.writelines(f"3 {a} {b} {c}\n" for a, b, c in faces)
    return str(path)


def import_positions(path):
    """Vertex positions of the single mesh in ``path``, read back with Blender's importer."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    if path.endswith(".ply"):
        bpy.ops.wm.ply_import(filepath=path)
    else:
        bpy.ops.import_scene.gltf(filepath=path)
    meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    assert len(meshes) == 1
    return positions_of(meshes[0])


def centred(x):
    return x - x.mean(axis=0)


@pytest.fixture
def bodies(anny_low, tmp_path):
    """OBJ files: subject 0 at rest and in pose 3, a copy of its rest, subject 1 at rest."""
    verts, faces = anny_low
    files = {
        "a_rest": write_obj(tmp_path / "a_rest.obj", verts[0, 0], faces),
        "a_pose": write_obj(tmp_path / "a_pose.obj", verts[0, 3], faces),
        "a_rest_copy": write_obj(tmp_path / "a_rest_copy.obj", verts[0, 0], faces),
        "b_rest": write_obj(tmp_path / "b_rest.obj", verts[1, 0], faces),
        "a_rest_x1_5": write_obj(tmp_path / "a_rest_x1_5.obj", 1.5 * verts[0, 0], faces),
        "quad": write_obj(tmp_path / "quad.obj", [(0, 0, 0), (1, 0, 0), (1, 1, 0)], [(0, 1, 2)]),
    }
    return verts, faces, files


def pose_args(files, target, output, *extra):
    return ["pose", "--source-rest", files["a_rest"], "--source-pose", files["a_pose"],
            "--target", files[target], "--output", str(output), *extra]


def test_help_lists_the_commands_and_exits_0(addon, capsys):
    assert cli.main(["--help"]) == 0
    text = capsys.readouterr().out
    for word in ("pose", "shape-keys", "bake", "--blend", "exit codes"):
        assert word in text
    assert cli.main(["pose", "--help"]) == 0
    text = capsys.readouterr().out
    for option in ("--source-rest", "--source-pose", "--target", "--method", "--strength",
                   "--output", "sumner"):
        assert option in text


def test_obj_target_equal_to_source_rest_gets_the_source_pose(addon, bodies, tmp_path):
    verts, faces, files = bodies
    out = tmp_path / "out.obj"
    assert cli.main(pose_args(files, "a_rest_copy", out)) == 0
    got_verts, got_faces = read_obj(out)
    np.testing.assert_allclose(got_verts, verts[0, 3], atol=OBJ_TOL)
    np.testing.assert_array_equal(got_faces, faces)


@pytest.mark.parametrize("method", ["lie", "sumner"])
def test_obj_scaled_target_gets_the_scaled_pose(addon, bodies, tmp_path, method):
    verts, _faces, files = bodies
    out = tmp_path / "out.obj"
    assert cli.main(pose_args(files, "a_rest_x1_5", out, "--method", method)) == 0
    got, _ = read_obj(out)
    np.testing.assert_allclose(centred(got), centred(1.5 * verts[0, 3]), atol=5 * OBJ_TOL)


def test_ply_in_and_out_strength_zero_keeps_the_target_rest(addon, anny_low, tmp_path):
    verts, faces = anny_low
    names = {"a_rest": verts[0, 0], "a_pose": verts[0, 3], "b_rest": verts[1, 0]}
    files = {k: write_ascii_ply(tmp_path / f"{k}.ply", v, faces) for k, v in names.items()}
    out = str(tmp_path / "out.ply")
    assert cli.main(pose_args(files, "b_rest", out, "--strength", "0")) == 0
    np.testing.assert_allclose(import_positions(out), verts[1, 0], atol=FLOAT32_TOL)


def test_gltf_in_and_out(addon, anny_low, tmp_path):
    """glTF files written by Blender's exporter; the result is compared as a point set because the
    glTF exporter may order vertices its own way."""
    from scipy.spatial import cKDTree

    verts, faces = anny_low
    files = {}
    for name, positions in {"a_rest": verts[0, 0], "a_pose": verts[0, 3],
                            "a_rest_copy": verts[0, 0]}.items():
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        obj = build_mesh_object(name, positions, faces)
        obj.data.shade_smooth()  # flat faces would split every vertex per face in glTF
        obj.select_set(True)
        files[name] = str(tmp_path / f"{name}.glb")
        bpy.ops.export_scene.gltf(filepath=files[name], use_selection=True, export_format="GLB")
    out = str(tmp_path / "out.glb")
    assert cli.main(pose_args(files, "a_rest_copy", out)) == 0
    got = import_positions(out)
    assert got.shape == verts[0, 3].shape
    # glTF is Y-up; Blender's importer converts back to Z-up.
    distance, _ = cKDTree(verts[0, 3]).query(got)
    assert distance.max() < FLOAT32_TOL


def save_blend(path, objects):
    """Fresh file with mesh objects {name: (verts, faces)} saved to ``path``."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    for name, (v, f) in objects.items():
        build_mesh_object(name, v, f)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return str(path)


def test_blend_objects_pose_into_a_new_blend(addon, anny_low, tmp_path):
    verts, faces = anny_low
    scene = save_blend(tmp_path / "scene.blend", {"A": (verts[0, 0], faces),
                                                  "A_pose": (verts[0, 3], faces),
                                                  "A_copy": (verts[0, 0], faces)})
    scene_bytes = Path(scene).read_bytes()
    out = tmp_path / "result.blend"
    argv = ["pose", "--blend", scene, "--source-rest", "A", "--source-pose", "A_pose",
            "--target", "A_copy", "--output", str(out)]
    assert cli.main(argv) == 0
    assert Path(scene).read_bytes() == scene_bytes  # the input file is not touched
    bpy.ops.wm.open_mainfile(filepath=str(out))
    new = [o for o in bpy.data.objects if o.name not in ("A", "A_pose", "A_copy")]
    assert len(new) == 1
    np.testing.assert_allclose(positions_of(new[0]), verts[0, 3], atol=FLOAT32_TOL)
    np.testing.assert_allclose(positions_of(bpy.data.objects["A_copy"]), verts[0, 0],
                               atol=FLOAT32_TOL)


def keyed_pair(verts, faces, source, other, keys):
    """A fresh file with object ``source`` (subject 0 at rest, shape keys {name: pose index}) and
    ``other`` (a copy of that rest); returns the source object."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    obj = build_mesh_object(source, verts[0, 0], faces)
    build_mesh_object(other, verts[0, 0], faces)
    obj.shape_key_add(name="Basis", from_mix=False)
    for name, pose in keys.items():
        key = obj.shape_key_add(name=name, from_mix=False)
        for point, co in zip(key.data, verts[0, pose]):
            point.co = co
    return obj


def test_blend_source_pose_may_be_a_shape_key_of_the_source_rest(addon, anny_low, tmp_path):
    """As in the panel: --source-pose names a shape key of the source rest object; target = the
    source rest gives the key's shape."""
    verts, faces = anny_low
    keyed_pair(verts, faces, "A", "A_copy", {"reach": 3})
    scene = str(tmp_path / "keys.blend")
    bpy.ops.wm.save_as_mainfile(filepath=scene)
    out = tmp_path / "result.blend"
    argv = ["pose", "--blend", scene, "--source-rest", "A", "--source-pose", "reach",
            "--target", "A_copy", "--output", str(out)]
    assert cli.main(argv) == 0
    bpy.ops.wm.open_mainfile(filepath=str(out))
    (new,) = [o for o in bpy.data.objects if o.name not in ("A", "A_copy")]
    np.testing.assert_allclose(positions_of(new), verts[0, 3], atol=FLOAT32_TOL)
    argv[6] = "no_such_key"
    assert cli.main(argv[:-1] + [str(tmp_path / "other.blend")]) == 2
    assert not (tmp_path / "other.blend").exists()


def test_blend_shape_keys_all_transferred(addon, anny_low, tmp_path):
    verts, faces = anny_low
    keyed_pair(verts, faces, "Face", "Other", {"reach": 3, "crouch": 5})
    scene = str(tmp_path / "keys.blend")
    bpy.ops.wm.save_as_mainfile(filepath=scene)
    out = tmp_path / "out.blend"
    argv = ["shape-keys", "--blend", scene, "--source", "Face", "--target", "Other",
            "--output", str(out)]
    assert cli.main(argv) == 0
    bpy.ops.wm.open_mainfile(filepath=str(out))
    blocks = bpy.data.objects["Other"].data.shape_keys.key_blocks
    assert [kb.name for kb in blocks][1:] == ["reach", "crouch"]
    np.testing.assert_allclose(key_co(blocks["reach"]), verts[0, 3], atol=FLOAT32_TOL)
    np.testing.assert_allclose(key_co(blocks["crouch"]), verts[0, 5], atol=FLOAT32_TOL)


def test_bake_writes_a_pc2_of_every_frame(addon, anny_low, tmp_path):
    """Target = the source's rest mesh, so each baked frame is the source as Blender evaluates it:
    rest + value(frame) * (pose - rest) for a shape key keyed on every frame."""
    verts, faces = anny_low
    source = keyed_pair(verts, faces, "Anim", "Target", {"reach": 3})
    key = source.data.shape_keys.key_blocks["reach"]
    values = {2: 0.0, 3: 0.25, 4: 0.5, 5: 0.75, 6: 1.0}  # keyed on every frame baked
    for frame, value in values.items():
        key.value = value
        key.keyframe_insert("value", frame=frame)
    scene = str(tmp_path / "anim.blend")
    bpy.ops.wm.save_as_mainfile(filepath=scene)
    out = tmp_path / "target.pc2"
    saved = tmp_path / "with_cache.blend"
    argv = ["bake", "--blend", scene, "--source", "Anim", "--target", "Target",
            "--frame-start", "2", "--frame-end", "6", "--output", str(out),
            "--save-blend", str(saved)]
    assert cli.main(argv) == 0
    samples, header = pc2.read_pc2(out)
    assert samples.shape == (5, len(verts[0, 0]), 3)
    assert header.start_frame == 2
    for i, frame in enumerate(range(2, 7)):
        expected = verts[0, 0] + values[frame] * (verts[0, 3] - verts[0, 0])
        np.testing.assert_allclose(samples[i], expected, atol=FLOAT32_TOL)
    bpy.ops.wm.open_mainfile(filepath=str(saved))
    caches = [m for m in bpy.data.objects["Target"].modifiers if m.type == "MESH_CACHE"]
    assert len(caches) == 1
    assert os.path.samefile(bpy.path.abspath(caches[0].filepath), out)


# -- exit code 2: bad usage or input, one line on stderr, nothing written ---------------------


def _blend_with_a(tmp_path, anny_low):
    verts, faces = anny_low
    return save_blend(tmp_path / "in.blend", {"A": (verts[0, 0], faces),
                                              "B": (verts[1, 0], faces)})


BAD_CASES = {
    "no command": (lambda f, o, b: [], "missing COMMAND"),
    "unknown command": (lambda f, o, b: ["frobnicate"], "invalid choice"),
    "missing options": (lambda f, o, b: ["pose", "--output", o], "required"),
    "unknown method": (lambda f, o, b: pose_args(f, "b_rest", o, "--method", "nope"),
                       "invalid choice"),
    "strength out of range": (lambda f, o, b: pose_args(f, "b_rest", o, "--strength", "5"),
                              "outside [-1, 2]"),
    "strength not a number": (lambda f, o, b: pose_args(f, "b_rest", o, "--strength", "x"),
                              "invalid float value"),
    "input missing": (lambda f, o, b: ["pose", "--source-rest", "missing.obj", "--source-pose",
                                       f["a_pose"], "--target", f["b_rest"], "--output", o],
                      "no such file"),
    "input type": (lambda f, o, b: ["pose", "--source-rest", "a.stl", "--source-pose",
                                    f["a_pose"], "--target", f["b_rest"], "--output", o],
                   "unsupported file type"),
    "output type": (lambda f, o, b: pose_args(f, "b_rest", o.replace(".obj", ".fbx")),
                    "unsupported file type"),
    "output folder": (lambda f, o, b: pose_args(f, "b_rest", os.path.join(o, "x", "y.obj")),
                      "does not exist"),
    "same file twice": (lambda f, o, b: ["pose", "--source-rest", f["a_rest"], "--source-pose",
                                         f["a_rest"], "--target", f["b_rest"], "--output", o],
                        "same file is given twice"),
    # The target may have another mesh (test_cli_cross_topology.py); the pose not the rest's.
    "different meshes": (lambda f, o, b: ["pose", "--source-rest", f["a_rest"], "--source-pose",
                                          f["quad"], "--target", f["b_rest"], "--output", o],
                         "Vertex counts differ"),
    "blend missing": (lambda f, o, b: ["pose", "--blend", "nope.blend", "--source-rest", "A",
                                       "--source-pose", "A", "--target", "B", "--output", o],
                      "no such file"),
    "blend object missing": (lambda f, o, b: ["pose", "--blend", b, "--source-rest", "A",
                                              "--source-pose", "Z", "--target", "B",
                                              "--output", o],
                             "has no object named 'Z'"),
    "shape keys to obj": (lambda f, o, b: ["shape-keys", "--blend", b, "--source", "A",
                                           "--target", "B", "--output", o],
                          "unsupported file type"),
    "no shape keys": (lambda f, o, b: ["shape-keys", "--blend", b, "--source", "A",
                                       "--target", "B", "--output", o.replace(".obj", ".blend")],
                      "has no shape keys"),
    "bake without blend": (lambda f, o, b: ["bake", "--source", f["a_rest"], "--target",
                                            f["b_rest"], "--output", o.replace(".obj", ".pc2")],
                           "needs --blend"),
    "bake to obj": (lambda f, o, b: ["bake", "--blend", b, "--source", "A", "--target", "B",
                                     "--output", o], "a bake writes a .pc2"),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_usage_or_input_exits_2_with_one_line(addon, bodies, anny_low, tmp_path, capsys,
                                                   case):
    _verts, _faces, files = bodies
    build_argv, message = BAD_CASES[case]
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    blend = _blend_with_a(tmp_path, anny_low)
    capsys.readouterr()
    assert cli.main(build_argv(files, str(out_dir / "result.obj"), blend)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("liedt")
    assert message in err
    assert os.listdir(out_dir) == []


def test_existing_output_is_kept_without_overwrite(addon, bodies, tmp_path, capsys):
    _verts, _faces, files = bodies
    out = tmp_path / "out.obj"
    out.write_text("keep me")
    assert cli.main(pose_args(files, "b_rest", out)) == 2
    assert "already exists; pass --overwrite" in capsys.readouterr().err
    assert out.read_text() == "keep me"
    assert cli.main(pose_args(files, "b_rest", out, "--overwrite")) == 0
    assert read_obj(out)[0].shape == (1229, 3)


def test_register_cli_adds_and_removes_the_command(addon):
    cli.register_cli()
    assert cli._cli_handle is not None
    cli.register_cli()  # idempotent
    cli.unregister_cli()
    assert cli._cli_handle is None


def test_unexpected_failure_exits_1_with_traceback(addon, bodies, tmp_path, capsys, monkeypatch):
    _verts, _faces, files = bodies

    def broken_export(obj, path):
        raise OSError("disk on fire")

    monkeypatch.setattr(cli_files, "export_object", broken_export)
    assert cli.main(pose_args(files, "b_rest", tmp_path / "out.obj")) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "disk on fire" in err and "internal error" in err


def test_addon_registration_adds_and_removes_the_command(addon):
    import liedt_addon

    assert cli._cli_handle is not None, (
        "liedt_addon.register() must call cli.register_cli() so that `blender -c liedt` exists")
    liedt_addon.unregister()
    assert cli._cli_handle is None, "liedt_addon.unregister() must call cli.unregister_cli()"
    liedt_addon.register()


def test_python_m_runs_from_any_folder_and_passes_the_exit_code(bodies, tmp_path):
    """``python -m liedt_addon`` from a folder that is not the checkout registers the add-on itself
    and passes the exit code through."""
    verts, _faces, files = bodies
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    found = imported_checkout(elsewhere)
    assert found == REPO_ROOT, (
        f"this venv imports liedt_addon from {found}, not from {REPO_ROOT}: build the venv with "
        "make in this checkout (it writes liedt-checkout.pth)")
    ok = run_liedt(pose_args(files, "a_rest_copy", tmp_path / "out.obj"), cwd=elsewhere,
                   as_set_up=True)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    np.testing.assert_allclose(read_obj(tmp_path / "out.obj")[0], verts[0, 3], atol=OBJ_TOL)
    bad = run_liedt(pose_args(files, "a_rest_copy", tmp_path / "o2.obj", "--strength", "9"),
                    cwd=elsewhere, as_set_up=True)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        "liedt pose: --strength 9 is outside [-1, 2]"], bad.stderr
    assert not (tmp_path / "o2.obj").exists()


def test_mask_reaches_the_operator(addon, anny_low, tmp_path):
    """A mask group of weight 0 everywhere cancels the deformation (the target stays at rest);
    weight 1 everywhere gives the unmasked result."""
    verts, faces = anny_low
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    for name, positions in (("A", verts[0, 0]), ("A_pose", verts[0, 3]), ("B", verts[1, 0])):
        build_mesh_object(name, positions, faces)
    everything = list(range(len(verts[1, 0])))
    target = bpy.data.objects["B"]
    target.vertex_groups.new(name="none").add(everything, 0.0, "REPLACE")
    target.vertex_groups.new(name="all").add(everything, 1.0, "REPLACE")
    scene = str(tmp_path / "mask.blend")
    bpy.ops.wm.save_as_mainfile(filepath=scene)

    def pose(*extra):
        out = tmp_path / f"out{len(os.listdir(tmp_path))}.obj"
        argv = ["pose", "--blend", scene, "--source-rest", "A", "--source-pose", "A_pose",
                "--target", "B", "--output", str(out), *extra]
        assert cli.main(argv) == 0
        return read_obj(out)[0]

    unmasked, masked_none, masked_all = pose(), pose("--mask", "none"), pose("--mask", "all")
    # OBJ export turns Blender's Z-up into Y-up: (x, y, z) -> (x, z, -y).
    rest_in_obj = verts[1, 0][:, [0, 2, 1]] * [1, 1, -1]
    np.testing.assert_allclose(masked_none, rest_in_obj, atol=5 * OBJ_TOL)
    np.testing.assert_allclose(masked_all, unmasked, atol=OBJ_TOL)
    assert np.abs(unmasked - rest_in_obj).max() > 0.05  # the pose itself moves the body


def test_gltf_shape_keys_in_and_out(addon, anny_low, tmp_path):
    """Morph targets read with Blender's glTF importer, transferred, written and read back; the
    exporter may reorder vertices, so keys are compared through the basis vertex mapping."""
    from scipy.spatial import cKDTree

    verts, faces = anny_low
    files = {}
    for name, keys in (("face", {"reach": 3, "crouch": 5}), ("other", {})):
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        obj = build_mesh_object(name, verts[0, 0], faces)
        obj.data.shade_smooth()
        if keys:
            obj.shape_key_add(name="Basis", from_mix=False)
        for key_name, pose in keys.items():
            key = obj.shape_key_add(name=key_name, from_mix=False)
            for point, co in zip(key.data, verts[0, pose]):
                point.co = co
        obj.select_set(True)
        files[name] = str(tmp_path / f"{name}.glb")
        bpy.ops.export_scene.gltf(filepath=files[name], use_selection=True, export_format="GLB")
    out = str(tmp_path / "out.glb")
    argv = ["shape-keys", "--source", files["face"], "--target", files["other"], "--output", out]
    assert cli.main(argv) == 0
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.import_scene.gltf(filepath=out)
    (obj,) = [o for o in bpy.data.objects if o.type == "MESH"]
    blocks = obj.data.shape_keys.key_blocks
    assert [kb.name for kb in blocks][1:] == ["reach", "crouch"]
    distance, index = cKDTree(verts[0, 0]).query(key_co(blocks[0]))
    assert distance.max() < FLOAT32_TOL
    np.testing.assert_allclose(key_co(blocks["reach"]), verts[0, 3][index], atol=FLOAT32_TOL)
    np.testing.assert_allclose(key_co(blocks["crouch"]), verts[0, 5][index], atol=FLOAT32_TOL)


def test_joint_aware_flag_reaches_the_operator(addon, anny_low, tmp_path):
    """--no-joint-aware gives the core's one-factorisation transfer; default: the adaptive one."""
    from liedt_addon.core import transfer

    verts, faces = anny_low
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    for name, positions in (("A", verts[0, 0]), ("A_pose", verts[0, 3]), ("B", verts[1, 0])):
        build_mesh_object(name, positions, faces)
    scene = str(tmp_path / "joint.blend")
    bpy.ops.wm.save_as_mainfile(filepath=scene)
    results = {}
    for label, extra in (("default", []), ("off", ["--no-joint-aware"])):
        out = tmp_path / f"{label}.obj"
        assert cli.main(["pose", "--blend", scene, "--source-rest", "A", "--source-pose", "A_pose",
                         "--target", "B", "--output", str(out), *extra]) == 0
        results[label] = read_obj(out)[0]
    to_obj = [0, 2, 1]  # OBJ export: (x, y, z) -> (x, z, -y)
    for label, adaptive in (("default", True), ("off", False)):
        want = transfer(verts[0, 0], verts[0, 3], verts[1, 0], faces, adaptive=adaptive)
        np.testing.assert_allclose(results[label], want[:, to_obj] * [1, 1, -1], atol=OBJ_TOL)
    assert np.abs(results["default"] - results["off"]).max() > 10 * OBJ_TOL


def test_bake_onto_several_targets_writes_one_cache_each(addon, anny_low, tmp_path, capsys):
    """--target repeated: one call bakes every target, each into its own {target} file, each equal
    to the bake of that target alone; without {target} in --output nothing runs."""
    verts, faces = anny_low
    source = keyed_pair(verts, faces, "Anim", "T1", {"reach": 3})
    build_mesh_object("T2", verts[2, 0], faces)
    key = source.data.shape_keys.key_blocks["reach"]
    for frame, value in {1: 0.0, 2: 0.5, 3: 1.0}.items():
        key.value = value
        key.keyframe_insert("value", frame=frame)
    scene = str(tmp_path / "crowd.blend")
    bpy.ops.wm.save_as_mainfile(filepath=scene)
    common = ["bake", "--blend", scene, "--source", "Anim", "--frame-start", "1",
              "--frame-end", "3"]
    assert cli.main([*common, "--target", "T1", "--target", "T2", "--output",
                     str(tmp_path / "shared.pc2")]) == 2
    assert "must contain {target}" in capsys.readouterr().err
    assert not (tmp_path / "shared.pc2").exists()
    assert cli.main([*common, "--target", "T1", "--target", "T2", "--output",
                     str(tmp_path / "{target}.pc2")]) == 0
    for name in ("T1", "T2"):
        alone = tmp_path / f"alone_{name}.pc2"
        assert cli.main([*common, "--target", name, "--output", str(alone)]) == 0
        together, _ = pc2.read_pc2(tmp_path / f"{name}.pc2")
        np.testing.assert_array_equal(together, pc2.read_pc2(alone)[0])
    assert np.abs(pc2.read_pc2(tmp_path / "T1.pc2")[0]
                  - pc2.read_pc2(tmp_path / "T2.pc2")[0]).max() > 0.01
