# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The command line with a target of another mesh: two OBJ files of different topology, the
correspondence fitted and saved by the first run (``--correspondence``), loaded by the next, and
the result the engine's through that correspondence."""

import bpy
import numpy as np
from bpy_helpers import build_mesh_object, positions_of, shirt

from liedt_addon import cli, core
from liedt_addon.blender import mesh_io, transfer_cache

OBJ_TOL = 2e-6  # Blender's OBJ exporter writes 6 decimals (metres)


def write_obj(path, verts, polygons):
    with open(path, "w") as fh:
        fh.writelines(f"v {x:.9f} {y:.9f} {z:.9f}\n" for x, y, z in verts)
        fh.writelines("f " + " ".join(str(i + 1) for i in p) + "\n" for p in polygons)
    return str(path)


def read_obj_vertices(path):
    with open(path) as fh:
        return np.array([[float(v) for v in line.split()[1:4]] for line in fh
                         if line.startswith("v ")])


def decimated_body(verts, faces):
    """(vertices, polygons) of ``verts``/``faces`` after Blender's Decimate modifier."""
    obj = build_mesh_object("body", verts, faces)
    obj.modifiers.new("decimate", "DECIMATE").ratio = 0.5
    mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
    out = positions_of(mesh), [list(p.vertices) for p in mesh.polygons]
    bpy.data.objects.remove(obj)
    return out


def imported(path):
    """Positions and topology of an OBJ file as Blender's importer (the command's) reads it."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.wm.obj_import(filepath=path)
    obj = next(o for o in bpy.data.objects if o.type == "MESH")
    return mesh_io.read_positions(obj.data).astype(np.float64), mesh_io.mesh_topology(obj.data)


def test_pose_onto_an_obj_of_another_mesh(addon, anny_low, tmp_path, capsys):
    verts, faces = anny_low
    target_verts, target_polygons = decimated_body(verts[1, 0], faces)
    files = {"a_rest": write_obj(tmp_path / "a_rest.obj", verts[0, 0], faces),
             "a_pose": write_obj(tmp_path / "a_pose.obj", verts[0, 3], faces),
             "b": write_obj(tmp_path / "b_decimated.obj", target_verts, target_polygons)}
    corr_path = tmp_path / "a_to_b.npz"
    args = ["pose", "--source-rest", files["a_rest"], "--source-pose", files["a_pose"],
            "--target", files["b"], "--correspondence", str(corr_path)]
    transfer_cache.clear()
    assert cli.main([*args, "--output", str(tmp_path / "first.obj")]) == 0
    out = capsys.readouterr().out
    assert "different mesh: transferred through a correspondence fitted in" in out
    assert f"saved to {corr_path}" in out and corr_path.exists()
    transfer_cache.clear()  # as a new process: the file is loaded, nothing fitted
    assert cli.main([*args, "--output", str(tmp_path / "second.obj")]) == 0
    assert f"correspondence loaded from {corr_path}" in capsys.readouterr().out

    # The engine's result through the saved correspondence, in Blender's coordinates (the
    # importer turns Y-up files Z-up), brought back to the file's axes as the exporter does.
    source_rest, source_topo = imported(files["a_rest"])
    source_pose, _ = imported(files["a_pose"])
    target_rest, target_topo = imported(files["b"])
    corr = core.Correspondence.load(str(corr_path))
    source_faces = mesh_io.triangulate(source_topo, source_rest)
    target_faces = mesh_io.triangulate(target_topo, target_rest)
    assert corr.matches(source_rest, source_faces, target_rest, target_faces)
    want = core.CrossTopologyTransfer(source_rest, source_faces, target_rest, target_faces,
                                      adaptive=True, correspondence=corr)(source_pose)
    axes = np.linalg.lstsq(target_rest, np.asarray(target_verts), rcond=None)[0]
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-6)  # a rotation
    for name in ("first.obj", "second.obj"):
        np.testing.assert_allclose(read_obj_vertices(tmp_path / name), want @ axes,
                                   atol=5 * OBJ_TOL)


def test_bind_in_place_onto_an_obj_garment(addon, anny_low, tmp_path, capsys):
    """``--bind-in-place``: a shirt placed on the source body (its torso 2 cm out along the
    normals, another mesh) is bound where it is; the saved correspondence says so, and the result
    is the engine's through it."""
    verts, faces = anny_low
    rest, faces = verts[0, 0].astype(np.float64), faces.astype(np.int64)
    shirt_rest, shirt_faces = shirt(rest, faces)
    files = {"a_rest": write_obj(tmp_path / "a_rest.obj", rest, faces),
             "a_pose": write_obj(tmp_path / "a_pose.obj", verts[0, 3], faces),
             "shirt": write_obj(tmp_path / "shirt.obj", shirt_rest, shirt_faces)}
    corr_path = tmp_path / "shirt.npz"
    transfer_cache.clear()
    # Without the flag a script fits the target, as a job file's target is (the panel's Auto
    # would bind it): refused, nothing written.
    assert cli.main(["pose", "--source-rest", files["a_rest"], "--source-pose", files["a_pose"],
                     "--target", files["shirt"], "--output", str(tmp_path / "fitted.obj")]) == 2
    assert "not two whole characters" in capsys.readouterr().err
    assert not (tmp_path / "fitted.obj").exists()
    assert cli.main(["pose", "--source-rest", files["a_rest"], "--source-pose", files["a_pose"],
                     "--target", files["shirt"], "--bind-in-place", "--correspondence",
                     str(corr_path), "--output", str(tmp_path / "posed.obj")]) == 0
    assert "bound in place on the source, not fitted" in capsys.readouterr().out
    corr = core.Correspondence.load(str(corr_path))
    assert corr.in_place
    source_rest, source_topo = imported(files["a_rest"])
    source_pose, _ = imported(files["a_pose"])
    target_rest, target_topo = imported(files["shirt"])
    want = core.CrossTopologyTransfer(
        source_rest, mesh_io.triangulate(source_topo, source_rest), target_rest,
        mesh_io.triangulate(target_topo, target_rest), adaptive=True,
        correspondence=corr)(source_pose)
    axes = np.linalg.lstsq(target_rest, shirt_rest, rcond=None)[0]
    np.testing.assert_allclose(read_obj_vertices(tmp_path / "posed.obj"), want @ axes,
                               atol=5 * OBJ_TOL)
