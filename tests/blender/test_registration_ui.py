# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Registration, the panel, the picker helpers, and a `blender --background`-style script run."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import bpy
import numpy as np
import pytest
from bpy_helpers import build_mesh_object
from bpy_helpers import default_transfer as transfer  # the operators' defaults

import liedt_addon
from liedt_addon.blender import panel, properties

REPO = Path(__file__).resolve().parents[2]
OPERATORS = ("transfer_pose", "transfer_shape_keys", "bake_animation", "compare_reference",
             "from_selection", "swap_sources", "live_preview")


def _registered():
    return {name: hasattr(bpy.types, f"LIEDT_OT_{name}") for name in OPERATORS} | {
        "panel": hasattr(bpy.types, "VIEW3D_PT_liedt"),
        "settings": hasattr(bpy.types.Scene, "liedt"),
    }


def test_register_unregister_twice():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    for _ in range(2):
        liedt_addon.register()
        assert all(_registered().values()), _registered()
        assert bpy.context.scene.liedt.method == "LIE"
        liedt_addon.unregister()
        assert not any(_registered().values()), _registered()


def test_register_when_already_registered_does_not_duplicate():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    liedt_addon.register()
    liedt_addon.register()
    assert all(_registered().values())
    liedt_addon.unregister()
    assert not any(_registered().values())


def test_package_import_does_not_import_bpy():
    code = "import sys, liedt_addon, liedt_addon.core; assert 'bpy' not in sys.modules, 'bpy'"
    run = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                         check=False, timeout=120)
    assert run.returncode == 0, run.stderr


def test_operator_options_and_properties(addon):
    """Every panel option is also an operator property, and every operator is REGISTER + UNDO."""
    shared = {"source_rest", "target", "method", "strength", "mask_vertex_group", "overwrite"}
    pose_props = {p.identifier for p in bpy.ops.liedt.transfer_pose.get_rna_type().properties}
    assert shared | {"source_pose", "source_shape_key", "use_modifiers", "output",
                     "output_name"} <= pose_props
    key_props = {p.identifier
                 for p in bpy.ops.liedt.transfer_shape_keys.get_rna_type().properties}
    assert shared | {"name_filter"} <= key_props
    for name in OPERATORS:
        assert getattr(bpy.types, f"LIEDT_OT_{name}").bl_options >= {"REGISTER", "UNDO"}
    methods = [i.identifier for i in properties.LIEDT_PG_settings.bl_rna.properties["method"]
               .enum_items]
    assert methods == ["LIE", "SUMNER", "OFFSET"]
    strength = properties.LIEDT_PG_settings.bl_rna.properties["strength"]
    assert (strength.hard_min, strength.hard_max, strength.default) == (-1.0, 2.0, 1.0)
    assert [i.identifier for i in properties.LIEDT_PG_settings.bl_rna.properties["output"]
            .enum_items] == ["NEW_OBJECT", "SHAPE_KEY"]


def test_pickers_accept_only_meshes(addon, anny_low):
    verts, faces = anny_low
    mesh_obj = build_mesh_object("Body", verts[0, 0], faces)
    camera = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    empty = bpy.data.objects.new("Empty", None)
    assert properties.poll_mesh_object(addon, mesh_obj)
    assert not properties.poll_mesh_object(addon, camera)
    assert not properties.poll_mesh_object(addon, empty)
    for name in ("source_rest", "source_pose", "target"):
        prop = properties.LIEDT_PG_settings.bl_rna.properties[name]
        assert prop.fixed_type.identifier == "Object"


class RecordingLayout:
    """Stands in for UILayout: checks that every drawn property and operator exists."""

    def __init__(self, log):
        self.log = log
        self.use_property_split = self.use_property_decorate = False

    def _sub(self, *args, **kwargs):
        return RecordingLayout(self.log)

    column = row = box = split = _sub

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties, name
        self.log.append(("prop", name))

    def prop_search(self, data, name, search_data, search_name, **kwargs):
        assert name in data.bl_rna.properties, name
        assert search_name in search_data.bl_rna.properties, search_name
        self.log.append(("prop_search", name))

    def operator(self, idname, **kwargs):
        module, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, module), name), idname
        icon = kwargs.get("icon")
        if icon is not None:
            icons = bpy.types.UILayout.bl_rna.functions["operator"].parameters["icon"].enum_items
            assert icon in icons, icon
        self.log.append(("operator", idname))

    def label(self, **kwargs):
        self.log.append(("label", kwargs.get("text")))

    def separator(self, **kwargs):
        pass


@pytest.mark.parametrize("pose_type", ["OBJECT", "SHAPE_KEY"])
def test_panel_draws_every_control(addon, anny_low, pose_type):
    verts, faces = anny_low
    rest = build_mesh_object("Rest", verts[0, 0], faces)
    rest.shape_key_add(name="Basis")
    addon.source_rest = rest
    addon.target = build_mesh_object("Target", verts[1, 0], faces)
    addon.source_pose_type = pose_type
    assert panel.VIEW3D_PT_liedt.bl_space_type == "VIEW_3D"
    assert panel.VIEW3D_PT_liedt.bl_region_type == "UI"
    assert panel.VIEW3D_PT_liedt.bl_category == "Liedt"
    log = []

    class FakePanel:
        layout = RecordingLayout(log)

    panel.VIEW3D_PT_liedt.draw(FakePanel(), bpy.context)
    drawn = {name for _kind, name in log}
    assert {"source_rest", "target", "method", "strength", "mask_vertex_group", "use_modifiers",
            "output", "output_name", "overwrite", "name_filter", "liedt.from_selection",
            "liedt.swap_sources", "liedt.transfer_pose", "liedt.transfer_shape_keys"} <= drawn
    assert ("source_shape_key" if pose_type == "SHAPE_KEY" else "source_pose") in drawn
    bake_registered = hasattr(bpy.types, "LIEDT_OT_bake_animation")
    assert ("liedt.bake_animation" in drawn) == bake_registered
    compare_registered = hasattr(bpy.types, "LIEDT_OT_compare_reference")
    assert ("liedt.compare_reference" in drawn) == compare_registered


@pytest.fixture
def three(addon, anny_low):
    verts, faces = anny_low
    objs = [build_mesh_object(name, verts[i, 0], faces) for i, name in enumerate("CAB")]
    camera = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    bpy.context.scene.collection.objects.link(camera)
    return objs, camera


def _select(objects, active):
    for obj in bpy.data.objects:
        obj.select_set(obj in objects)
    bpy.context.view_layer.objects.active = active


def test_from_selection_three_meshes(three, addon):
    (c, a, b), camera = three
    _select([a, b, c, camera], active=c)  # a non-mesh in the selection is ignored
    assert bpy.ops.liedt.from_selection() == {"FINISHED"}
    assert addon.target == c
    assert (addon.source_rest, addon.source_pose) == (a, b)  # by name when no rest is set
    assert addon.source_pose_type == "OBJECT"
    # With a source rest already picked it stays the source rest.
    addon.source_rest = b
    _select([a, b, c], active=c)
    bpy.ops.liedt.from_selection()
    assert (addon.source_rest, addon.source_pose, addon.target) == (b, a, c)


def test_from_selection_two_meshes_sets_rest_and_target(three, addon):
    (c, a, _b), _camera = three
    _select([a, c], active=a)
    bpy.ops.liedt.from_selection()
    assert (addon.source_rest, addon.target) == (c, a)
    assert addon.source_pose is None


@pytest.mark.parametrize("count", [1])  # 4+: several targets, tests/blender/test_many_targets.py
def test_from_selection_wrong_count_changes_nothing(three, addon, anny_low, count):
    (c, a, b), _camera = three
    extra = build_mesh_object("D", anny_low[0][3, 0], anny_low[1])
    selection = [a, b, c, extra][:count]
    _select(selection, active=selection[0])
    before = (addon.source_rest, addon.source_pose, addon.target)
    with pytest.raises(RuntimeError, match=f"Select three meshes .*; {count} selected"):
        bpy.ops.liedt.from_selection()
    assert (addon.source_rest, addon.source_pose, addon.target) == before


def test_from_selection_active_must_be_selected(three, addon):
    (c, a, b), camera = three
    _select([a, b, c], active=camera)
    with pytest.raises(RuntimeError, match="The active object must be one of the selected"):
        bpy.ops.liedt.from_selection()
    assert addon.target is None


def test_swap_sources(three, addon):
    (c, a, b), _camera = three
    addon.source_rest, addon.source_pose, addon.target = a, b, c
    assert bpy.ops.liedt.swap_sources() == {"FINISHED"}
    assert (addon.source_rest, addon.source_pose, addon.target) == (b, a, c)


def test_background_script(tmp_path):
    """A script drives the operator with names only (no UI state); a traceback anywhere fails it,
    since Blender can exit 0 after a script raised."""
    out = tmp_path / "result.npy"
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent(f"""
        import bpy, numpy as np, liedt_addon
        bpy.ops.wm.read_factory_settings(use_empty=True)
        liedt_addon.register()
        data = np.load({str(REPO / "tests/data/anny_lowres_1229v.npz")!r})
        verts, faces = data["verts"], data["faces"].tolist()
        for name, (s, p) in {{"A": (0, 0), "A2": (0, 2), "B": (3, 0)}}.items():
            mesh = bpy.data.meshes.new(name)
            mesh.from_pydata(verts[s, p].tolist(), [], faces)
            bpy.context.scene.collection.objects.link(bpy.data.objects.new(name, mesh))
        assert bpy.ops.liedt.transfer_pose(source_rest="A", source_pose="A2", target="B",
                                           output="SHAPE_KEY", output_name="p2") == {{"FINISHED"}}
        key = bpy.data.objects["B"].data.shape_keys.key_blocks["p2"]
        np.save({str(out)!r}, np.array([p.co[:] for p in key.data]))
        liedt_addon.unregister()
        print("SCRIPT-DONE", flush=True)
        if bpy.app.version < (5, 0, 0):
            # The bpy 4.2 module segfaults at interpreter exit once a property with a Python
            # callback (the pickers' poll) was registered; the script itself has finished here.
            import os
            os._exit(0)
    """))
    env = dict(os.environ, PYTHONPATH=str(REPO))
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env,
                         check=False, timeout=300)
    assert "Traceback" not in run.stderr, run.stderr
    assert run.returncode == 0 and "SCRIPT-DONE" in run.stdout, run.stdout + run.stderr
    assert "liedt: transfer pose: 2/2" in run.stdout
    data = np.load(REPO / "tests/data/anny_lowres_1229v.npz")
    want = transfer(data["verts"][0, 0], data["verts"][0, 2], data["verts"][3, 0], data["faces"])
    np.testing.assert_allclose(np.load(out), want, atol=2e-6, rtol=0)



def test_progress_uses_the_window_manager_in_the_ui(capfd):
    from types import SimpleNamespace

    from liedt_addon.blender.progress import Progress

    calls = []
    wm = SimpleNamespace(progress_begin=lambda lo, hi: calls.append(("begin", lo, hi)),
                         progress_update=lambda v: calls.append(("update", v)),
                         progress_end=lambda: calls.append(("end",)))
    context = SimpleNamespace(window=object(), window_manager=wm)
    progress = Progress(context, 3, "work", background=False)
    progress.update(1)
    progress.update(3)
    progress.end()
    assert calls == [("begin", 0, 3), ("update", 1), ("update", 3), ("end",)]
    assert "liedt:" not in capfd.readouterr().out
    # No window (e.g. a timer or handler context): no progress calls at all.
    calls.clear()
    progress = Progress(SimpleNamespace(window=None, window_manager=wm), 3, "work",
                        background=False)
    progress.update(2)
    progress.end()
    assert calls == []


def test_every_option_comes_from_the_one_table(addon):
    """Panel and operator properties are generated from options.OPTIONS: same labels and
    descriptions everywhere, hard limits in the panel, soft limits and SKIP_SAVE on operators
    (object names included), methods and strength range from the core."""
    from liedt_addon import core
    from liedt_addon.blender.options import OPTIONS, PANEL_OPTIONS

    by_prop = {}
    for name, option in OPTIONS.items():
        by_prop.setdefault(option.prop or name, []).append(option)
    panel = properties.LIEDT_PG_settings.bl_rna.properties
    for name in OPERATORS:
        rna = getattr(bpy.ops.liedt, name).get_rna_type()
        for prop in rna.properties:
            if prop.identifier == "rna_type":
                continue
            options = by_prop[prop.identifier]
            assert prop.name in {o.label for o in options}, (name, prop.identifier)
            option = next(o for o in options if o.label == prop.name)
            assert prop.description.startswith(option.description), (name, prop.identifier)
            assert prop.is_skip_save == (not option.remember), (name, prop.identifier)
            if option.kind == "object":
                assert prop.type == "STRING"
            key = next(k for k, o in OPTIONS.items() if o is option)
            if key in PANEL_OPTIONS and option.kind != "object":
                assert panel[prop.identifier].description == option.description
    for name in ("transfer_pose", "transfer_shape_keys", "bake_animation"):
        strength = getattr(bpy.ops.liedt, name).get_rna_type().properties["strength"]
        assert (strength.soft_min, strength.soft_max) == core.STRENGTH_RANGE
        assert strength.hard_max > 1e30  # not clamped: the core reports a script's bad value
        methods = getattr(bpy.ops.liedt, name).get_rna_type().properties["method"].enum_items
        assert [i.identifier.lower() for i in methods] == list(core.METHODS)
    assert (panel["strength"].hard_min, panel["strength"].hard_max) == core.STRENGTH_RANGE
    compare = bpy.ops.liedt.compare_reference.get_rna_type().properties
    assert compare["result"].is_skip_save and compare["reference"].is_skip_save
    bake_output = bpy.ops.liedt.bake_animation.get_rna_type().properties["output"]
    assert [i.identifier for i in bake_output.enum_items] == ["PC2", "SHAPE_KEYS", "ALEMBIC",
                                                           "USD"]
    pose_output = bpy.ops.liedt.transfer_pose.get_rna_type().properties["output"]
    assert [i.identifier for i in pose_output.enum_items] == ["NEW_OBJECT", "SHAPE_KEY"]
