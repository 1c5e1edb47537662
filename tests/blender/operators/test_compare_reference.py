# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""liedt.compare_reference (per-vertex error stored as attributes, figures reported), the headless
render helpers, and the bench's driver of Blender's built-in Transfer Shape Key
(bench/evaluate.py end to end: tests/bench/test_evaluate_quick.py)."""

import math
import os
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object, data_snapshot, read_png

from liedt_addon.blender.operators import compare_reference as operators_compare

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, os.fspath(ROOT / "tools"))
import render


@pytest.fixture
def compare(addon):
    return bpy.ops.liedt.compare_reference


def kabsch_per_vertex(X, Y):
    """Independent reference: distance per vertex after the best proper rotation + translation."""
    Xc, Yc = X - X.mean(axis=0), Y - Y.mean(axis=0)
    U, _, Vt = np.linalg.svd(Xc.T @ Yc)
    d = np.sign(np.linalg.det(U @ Vt))
    R = (U @ np.diag([1.0, 1.0, d]) @ Vt).T
    return np.linalg.norm(Xc @ R.T - Yc, axis=1)


def face_angles_deg(X, Y, faces):
    """Independent reference: per-triangle normal angle of X (Kabsch-aligned to Y) against Y."""
    Xc, Yc = X - X.mean(axis=0), Y - Y.mean(axis=0)
    U, _, Vt = np.linalg.svd(Xc.T @ Yc)
    d = np.sign(np.linalg.det(U @ Vt))
    Xa = Xc @ (U @ np.diag([1.0, 1.0, d]) @ Vt)

    def normals(P):
        n = np.cross(P[faces[:, 1]] - P[faces[:, 0]], P[faces[:, 2]] - P[faces[:, 0]])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    cos = np.clip(np.sum(normals(Xa) * normals(Yc), axis=1), -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def stored_error_mm(obj):
    return np.array([d.value for d in obj.data.attributes[operators_compare.ERROR_ATTRIBUTE].data])


def stored_colors(obj):
    attr = obj.data.color_attributes[operators_compare.ERROR_COLOR_ATTRIBUTE]
    return np.array([d.color_srgb[:] for d in attr.data])


def snapshot():
    """data_snapshot plus attribute names and ID properties, which this operator writes."""
    snap = data_snapshot()
    for mesh in bpy.data.meshes:
        snap[f"attrs:{mesh.name}"] = sorted(a.name for a in mesh.attributes)
        snap[f"active_color:{mesh.name}"] = mesh.color_attributes.active_color_name
    for obj in bpy.data.objects:
        snap[f"props:{obj.name}"] = sorted(obj.keys())
    return snap


@pytest.fixture
def bodies(compare, anny_low):
    """Ground truth (subject 2, pose 4) and a result = the truth bent locally (the right arm
    vertices lifted), then moved rigidly, as mesh data."""
    verts, faces = anny_low
    truth = verts[2, 4].astype(np.float64)
    result = truth.copy()
    arm = truth[:, 0] < np.percentile(truth[:, 0], 10)
    result[arm, 2] += 0.03
    angle = math.radians(30.0)
    rot = np.array([[math.cos(angle), -math.sin(angle), 0.0],
                    [math.sin(angle), math.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    result = result @ rot.T + np.array([0.5, -0.2, 0.1])
    gt = build_mesh_object("GT", truth, faces)
    res = build_mesh_object("Result", result, faces)
    return res, gt, faces


def mesh_positions(obj):
    return np.array([v.co[:] for v in obj.data.vertices], dtype=np.float64)


def test_error_attribute_and_summary_match_independent_kabsch(bodies):
    res, gt, faces = bodies
    assert bpy.ops.liedt.compare_reference(result="Result", reference="GT") == {"FINISHED"}
    expected = kabsch_per_vertex(mesh_positions(res), mesh_positions(gt))
    stored = stored_error_mm(res)
    assert stored.shape == (len(res.data.vertices),)
    np.testing.assert_allclose(stored, expected * 1e3, atol=1e-3)
    assert expected.max() > 0.02  # the lifted arm really shows up
    summary = res[operators_compare.SUMMARY_PROPERTY]
    assert summary["mean_mm"] == pytest.approx(expected.mean() * 1e3, abs=1e-3)
    assert summary["median_mm"] == pytest.approx(np.median(expected) * 1e3, abs=1e-3)
    assert summary["max_mm"] == pytest.approx(expected.max() * 1e3, abs=1e-3)
    angles = face_angles_deg(mesh_positions(res), mesh_positions(gt), np.asarray(faces))
    assert summary["normal_angle_deg"] == pytest.approx(angles.mean(), abs=1e-3)
    assert summary["flipped_triangles"] == int(np.count_nonzero(angles > 90.0))
    assert summary["paper_error"] > 0.0
    # The reference is not written to.
    assert operators_compare.ERROR_ATTRIBUTE not in gt.data.attributes


def test_colour_attribute_is_displayed_and_follows_the_error(bodies):
    res, _gt, _faces = bodies
    bpy.ops.liedt.compare_reference(result="Result", reference="GT")
    mesh = res.data
    assert mesh.color_attributes.active_color_name == operators_compare.ERROR_COLOR_ATTRIBUTE
    attr = mesh.color_attributes[operators_compare.ERROR_COLOR_ATTRIBUTE]
    assert (attr.domain, attr.data_type) == ("POINT", "FLOAT_COLOR")
    colors, error = stored_colors(res), stored_error_mm(res)
    # Default range 0..max: the worst vertex gets the top colour, the best the bottom one.
    top, bottom = operators_compare.error_colors(np.array([1.0, 0.0]), 0.0, 1.0)
    np.testing.assert_allclose(colors[np.argmax(error)], top, atol=1e-4)
    assert np.abs(colors[np.argmin(error)] - bottom).max() < 0.05


def test_colour_range_option_saturates(bodies):
    res, _gt, _faces = bodies
    bpy.ops.liedt.compare_reference(result="Result", reference="GT", color_range_mm=1.0)
    colors, error = stored_colors(res), stored_error_mm(res)
    top = operators_compare.error_colors(np.array([1.0]), 0.0, 1.0)[0]
    above = error > 1.0
    assert above.any() and (~above).any()
    np.testing.assert_allclose(colors[above], np.broadcast_to(top, colors[above].shape), atol=1e-4)
    assert res[operators_compare.SUMMARY_PROPERTY]["color_range_mm"] == pytest.approx(1.0)


def test_selection_and_object_transforms(compare, anny_low):
    """Active = result, other selected = reference; world transforms count, so the same mesh moved
    and turned rigidly by its object matrix has zero error, while an object scale does not."""
    verts, faces = anny_low
    gt = build_mesh_object("GT", verts[1, 2], faces)
    res = build_mesh_object("Result", verts[1, 2], faces)
    res.location = (3.0, 1.0, 0.0)
    res.rotation_euler = (0.0, 0.0, 1.2)
    for obj in bpy.context.view_layer.objects:
        obj.select_set(False)
    gt.select_set(True)
    res.select_set(True)
    bpy.context.view_layer.objects.active = res
    assert bpy.ops.liedt.compare_reference() == {"FINISHED"}
    assert stored_error_mm(res).max() < 1e-3  # float32 round-off only, in mm
    res.scale = (1.1, 1.1, 1.1)
    bpy.context.view_layer.update()
    assert bpy.ops.liedt.compare_reference() == {"FINISHED"}
    assert stored_error_mm(res).mean() > 10.0


def test_evaluated_shape_keys_are_compared(compare, anny_low):
    """A result held in a shape key (as the transfer operators write it) is compared as shown."""
    verts, faces = anny_low
    gt = build_mesh_object("GT", verts[3, 5], faces)
    res = build_mesh_object("Result", verts[3, 0], faces)
    res.shape_key_add(name="Basis", from_mix=False)
    key = res.shape_key_add(name="pose", from_mix=False)
    for point, co in zip(key.data, verts[3, 5].tolist()):
        point.co = co
    key.value = 1.0
    assert bpy.ops.liedt.compare_reference(result=res.name, reference=gt.name) == {"FINISHED"}
    assert stored_error_mm(res).max() < 1e-3
    key.value = 0.0
    assert bpy.ops.liedt.compare_reference(result=res.name, reference=gt.name) == {"FINISHED"}
    assert stored_error_mm(res).mean() > 10.0


def test_second_run_replaces_attributes(bodies):
    res, _gt, _faces = bodies
    bpy.ops.liedt.compare_reference(result="Result", reference="GT")
    names = sorted(a.name for a in res.data.attributes)
    bpy.ops.liedt.compare_reference(result="Result", reference="GT")
    assert sorted(a.name for a in res.data.attributes) == names


@pytest.mark.parametrize("case, message", [
    ("missing_result", "Result: there is no object named 'Nope'"),
    ("missing_reference", "Reference: there is no object named 'Nope'"),
    ("same", "Result and reference are the same object 'Result'"),
    ("vertex_count", "Vertex counts differ"),
    ("topology", ("Same vertex count but different polygons: polygon 0 of reference 'Other' "
                 "differs from polygon 0 of result 'Result'")),
    ("not_mesh", "is not a mesh"),
    ("no_selection", "select exactly one other object"),
])
def test_bad_input_cancels_and_changes_nothing(compare, anny_low, case, message):
    verts, faces = anny_low
    gt = build_mesh_object("GT", verts[0, 1], faces)
    res = build_mesh_object("Result", verts[1, 1], faces)
    kwargs = {"result": "Result", "reference": "GT"}
    if case == "missing_result":
        kwargs["result"] = "Nope"
    elif case == "missing_reference":
        kwargs["reference"] = "Nope"
    elif case == "same":
        kwargs["reference"] = "Result"
    elif case == "vertex_count":
        build_mesh_object("Small", verts[0, 1][:3], [(0, 1, 2)])
        kwargs["reference"] = "Small"
    elif case == "topology":
        swapped = np.asarray(faces).copy()
        swapped[0] = swapped[0][[0, 2, 1]]
        build_mesh_object("Other", verts[0, 1], swapped)
        kwargs["reference"] = "Other"
    elif case == "not_mesh":
        empty = bpy.data.objects.new("Empty", None)
        bpy.context.scene.collection.objects.link(empty)
        kwargs["reference"] = "Empty"
    elif case == "no_selection":
        kwargs = {}
        for obj in bpy.context.view_layer.objects:
            obj.select_set(False)
        res.select_set(True)
        bpy.context.view_layer.objects.active = res
    del gt
    before = snapshot()
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.liedt.compare_reference(**kwargs)
    assert snapshot() == before


def test_error_colors_map():
    rgba = operators_compare.error_colors(np.array([-5.0, 0.0, 5.0, 10.0, 20.0]), 0.0, 10.0)
    assert rgba.shape == (5, 4) and rgba.dtype == np.float32
    np.testing.assert_array_equal(rgba[0], rgba[1])  # clamped below
    np.testing.assert_array_equal(rgba[3], rgba[4])  # clamped above
    assert not np.allclose(rgba[1], rgba[3])
    np.testing.assert_array_equal(rgba[:, 3], 1.0)
    with pytest.raises(ValueError, match="vmax > vmin"):
        operators_compare.error_colors(np.zeros(2), 1.0, 1.0)


def test_render_grid_workbench_headless(addon, anny_low, tmp_path):
    """Two bodies, a label and a colour bar render headless; the scene and everything in it are
    removed afterwards and the user's data is untouched."""
    verts, faces = anny_low
    before = data_snapshot()
    layout = render.grid_layout([[verts[0, 1], verts[1, 1]]], yaw_deg=20.0)
    scene = render.new_render_scene("t", resolution=(160, 90))
    render.set_shading(scene, "matcap", matcap="ceramic_lightbulb.exr")
    red = np.tile([1.0, 0.0, 0.0, 1.0], (len(verts[0, 1]), 1))
    render.add_mesh(scene, "a", layout.placed[0][0], faces)
    render.add_mesh(scene, "b", layout.placed[0][1], faces, colors=red)
    render.add_text(scene, "label", (0.0, -1.0, 2.0), size=0.1)
    (x0, z0), (x1, z1) = layout.bounds
    render.add_color_bar(scene, 0.0, 10.0, (x1 + 0.1, -1.0, z0), 0.05, 1.0, unit=" mm")
    render.frame_camera(scene, (x0, z0), (x1 + 0.5, z1 + 0.2))
    path = tmp_path / "grid.png"
    seconds = render.render_to_file(scene, str(path))
    render.remove_render_scene(scene)
    assert seconds > 0 and path.exists()
    pixels = read_png(path)[..., :3]
    assert pixels.shape == (90, 160, 3)
    background = np.all(pixels > 0.97, axis=2)
    assert 0.05 < 1.0 - background.mean() < 0.9  # something drawn, not everything
    # Left half: the grey body; right half: the red one (matcap tinted by the colour attribute).
    left, right = pixels[:, :80][~background[:, :80]], pixels[:, 80:][~background[:, 80:]]
    assert np.median(right[:, 0] - right[:, 1]) > 0.2
    assert np.median(np.abs(left[:, 0] - left[:, 1])) < 0.05
    assert data_snapshot() == before
    assert [s.name for s in bpy.data.scenes] == [bpy.context.scene.name]


def test_builtin_transfer_driver_reproduces_pose(addon, anny_low):
    """bench/evaluate.py drives bpy.ops.object.shape_key_transfer: identical source and target
    give the pose back in every mode, a different target does not, and the target keeps no key."""
    sys.path.insert(0, os.fspath(ROOT / "bench"))
    try:
        import evaluate
    finally:
        sys.path.remove(os.fspath(ROOT / "bench"))
    verts, faces = anny_low
    worst = evaluate.check_builtin_driver(verts[0, 0].astype(np.float64),
                                          verts[0, 1:].astype(np.float64), faces)
    assert set(worst) == set(evaluate.BUILTIN_MODES)
    source = evaluate.make_builtin_source("src", verts[0, 0], verts[0, 1:], faces)
    target = build_mesh_object("tgt", verts[2, 0], faces)
    X, _ = evaluate.builtin_transfer(source, 3, target, "OFFSET")
    # Offset mode is target rest + (source pose - source rest): checked against that formula.
    np.testing.assert_allclose(X, verts[2, 0] + verts[0, 3] - verts[0, 0], atol=1e-5)
    assert len(target.data.shape_keys.key_blocks) == 1  # only the Basis the operator added
