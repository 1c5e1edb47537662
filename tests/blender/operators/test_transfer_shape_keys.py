# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""liedt.transfer_shape_keys: names, ranges, value, mute, vertex groups and relative keys kept;
coordinates equal the core's, keys relative to other keys use those keys as bases."""

import bpy
import numpy as np
import pytest
from bpy_helpers import DefaultTransfer as Transfer  # the operators' defaults
from bpy_helpers import build_mesh_object, data_snapshot, key_co, positions_of

from liedt_addon.blender import transfer_cache

ATOL = 2e-6


def set_key(obj, name, co, relative=None):
    key_block = obj.shape_key_add(name=name, from_mix=False)
    for point, value in zip(key_block.data, co):
        point.co = value
    if relative is not None:
        key_block.relative_key = obj.data.shape_keys.key_blocks[relative]
    return key_block


@pytest.fixture
def keyed(addon, anny_low):
    """Source (subject 0) with keys P1 (range -1..2, value 0.3), P2 (muted, vertex group), P3
    relative to P1, other_key (left out by the filter 'P*'); target subject 2."""
    verts, faces = anny_low
    source = build_mesh_object("Source", verts[0, 0], faces)
    target = build_mesh_object("Target", verts[2, 0], faces)
    source.vertex_groups.new(name="face")
    target.vertex_groups.new(name="face")
    source.shape_key_add(name="Basis", from_mix=False)
    p1 = set_key(source, "P1", verts[0, 1])
    p1.slider_min, p1.slider_max, p1.value = -1.0, 2.0, 0.3
    p2 = set_key(source, "P2", verts[0, 2])
    p2.mute, p2.vertex_group, p2.value = True, "face", 0.0
    p3 = set_key(source, "P3", verts[0, 3], relative="P1")
    p3.value = 0.7
    p3.interpolation = "KEY_CARDINAL"
    set_key(source, "other_key", verts[0, 4])
    return source, target


def core_reference(anny_low):
    verts, faces = anny_low
    t = Transfer(verts[0, 0], verts[2, 0], faces)
    p1 = t(verts[0, 1])
    return {
        "P1": p1,
        "P2": t(verts[0, 2]),
        # P3 is relative to P1 in the source: transferred from P1 onto the target's P1.
        "P3": t(verts[0, 3], source_rest=verts[0, 1], target_rest=p1),
        "other_key": t(verts[0, 4]),
    }


def test_keys_transferred_with_settings(keyed, anny_low):
    _source, target = keyed
    source_before = data_snapshot()
    assert bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target",
                                             name_filter="P*") == {"FINISHED"}
    blocks = target.data.shape_keys.key_blocks
    assert [k.name for k in blocks] == ["Basis", "P1", "P2", "P3"]
    np.testing.assert_array_equal(key_co(blocks["Basis"]), anny_low[0][2, 0])
    want = core_reference(anny_low)
    for name in ("P1", "P2", "P3"):
        np.testing.assert_allclose(key_co(blocks[name]), want[name], atol=ATOL, rtol=0)
    assert (blocks["P1"].slider_min, blocks["P1"].slider_max) == (-1.0, 2.0)
    assert blocks["P1"].value == pytest.approx(0.3)
    assert blocks["P2"].mute and blocks["P2"].vertex_group == "face"
    assert blocks["P2"].value == 0.0
    assert not blocks["P1"].mute
    assert blocks["P3"].value == pytest.approx(0.7)
    assert blocks["P3"].interpolation == "KEY_CARDINAL"
    assert blocks["P1"].relative_key == blocks["Basis"]
    assert blocks["P2"].relative_key == blocks["Basis"]
    assert blocks["P3"].relative_key == blocks["P1"]
    # The source is untouched.
    after = data_snapshot()
    for name, value in source_before.items():
        if name.startswith("key:Source") or name == "mesh:Source":
            assert after[name] == value


def test_all_keys_with_default_filter(keyed, anny_low):
    _source, target = keyed
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target")
    blocks = target.data.shape_keys.key_blocks
    assert [k.name for k in blocks] == ["Basis", "P1", "P2", "P3", "other_key"]
    np.testing.assert_allclose(key_co(blocks["other_key"]), core_reference(anny_low)["other_key"],
                               atol=ATOL, rtol=0)


def test_filter_is_case_sensitive_fnmatch(keyed):
    _source, target = keyed
    message = r"No shape key of 'Source' matches the filter 'p\[12\]'"
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target",
                                          name_filter="p[12]")  # the keys are 'P1', 'P2'
    assert target.data.shape_keys is None


def test_existing_name_gets_unique_name_without_overwrite(keyed, anny_low):
    _source, target = keyed
    target.shape_key_add(name="Basis", from_mix=False)
    old = set_key(target, "P1", anny_low[0][2, 5])
    old.value = 0.5
    old_co = key_co(old)
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target", name_filter="P1")
    blocks = target.data.shape_keys.key_blocks
    assert [k.name for k in blocks] == ["Basis", "P1", "P1.001"]
    np.testing.assert_array_equal(key_co(blocks["P1"]), old_co)
    assert blocks["P1"].value == 0.5
    np.testing.assert_allclose(key_co(blocks["P1.001"]), core_reference(anny_low)["P1"],
                               atol=ATOL, rtol=0)


def test_existing_name_replaced_with_overwrite(keyed, anny_low):
    _source, target = keyed
    target.shape_key_add(name="Basis", from_mix=False)
    set_key(target, "P1", anny_low[0][2, 5]).value = 0.5
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target", name_filter="P[13]",
                                      overwrite=True)
    blocks = target.data.shape_keys.key_blocks
    assert [k.name for k in blocks] == ["Basis", "P1", "P3"]
    want = core_reference(anny_low)
    np.testing.assert_allclose(key_co(blocks["P1"]), want["P1"], atol=ATOL, rtol=0)
    assert blocks["P1"].value == pytest.approx(0.3)  # the source's settings
    assert blocks["P3"].relative_key == blocks["P1"]
    np.testing.assert_allclose(key_co(blocks["P3"]), want["P3"], atol=ATOL, rtol=0)


def test_relative_key_left_out_uses_same_named_target_key(keyed, anny_low):
    """P3 is relative to P1; with P1 filtered out, the target's own P1 is P3's base."""
    verts, faces = anny_low
    _source, target = keyed
    target.shape_key_add(name="Basis", from_mix=False)
    target_p1 = set_key(target, "P1", verts[2, 1])
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target", name_filter="P3")
    blocks = target.data.shape_keys.key_blocks
    assert blocks["P3"].relative_key == target_p1
    want = Transfer(verts[0, 0], verts[2, 0], faces)(
        verts[0, 3], source_rest=verts[0, 1], target_rest=key_co(target_p1))
    np.testing.assert_allclose(key_co(blocks["P3"]), want, atol=ATOL, rtol=0)


def test_strength_and_mask_apply_to_every_key(keyed, anny_low):
    verts, faces = anny_low
    _source, target = keyed
    group = target.vertex_groups.new(name="half")
    half = np.flatnonzero(verts[2, 0, :, 0] > 0).tolist()
    group.add(half, 0.5, "REPLACE")
    weights = np.zeros(len(verts[2, 0]))
    weights[half] = 0.5
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target", name_filter="P2",
                                      strength=1.5, mask_vertex_group="half", method="SUMNER")
    got = key_co(target.data.shape_keys.key_blocks["P2"])
    want = Transfer(verts[0, 0], verts[2, 0], faces, method="sumner")(
        verts[0, 2], strength=1.5, weights=weights)
    np.testing.assert_allclose(got, want, atol=ATOL, rtol=0)


def test_missing_vertex_group_on_target_is_warned(keyed, capfd):
    _source, target = keyed
    target.vertex_groups.remove(target.vertex_groups["face"])
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target", name_filter="P2")
    assert target.data.shape_keys.key_blocks["P2"].vertex_group == "face"
    captured = capfd.readouterr()
    assert ("Shape key 'P2' uses vertex group 'face', which target 'Target' does not have"
            in captured.out + captured.err)


def test_one_factorisation_for_all_keys(keyed, monkeypatch):
    """Every key goes through one prepared Transfer: the core's constructor runs once, and the
    keys relative to the basis are solved in one batched call."""
    from liedt_addon import core

    constructed, calls = [], []
    real = core.Transfer

    class CountingTransfer(real):
        def __init__(self, *args, **kwargs):
            constructed.append(1)
            super().__init__(*args, **kwargs)

        def __call__(self, posed, **kwargs):
            calls.append(np.shape(posed))
            return super().__call__(posed, **kwargs)

    monkeypatch.setattr(core, "Transfer", CountingTransfer)
    transfer_cache.clear()
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target")
    assert len(constructed) == 1
    n = len(keyed[0].data.vertices)
    # P1, P2, other_key share the basis: one (3, V, 3) call; P3 (relative to P1): one more call.
    assert sorted(calls) == [(1, n, 3), (3, n, 3)]
    # A second run reuses the cached factorisation.
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target")
    assert len(constructed) == 1


def test_target_rest_changes_invalidate_the_cache(keyed, anny_low):
    _source, target = keyed
    transfer_cache.clear()
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target", name_filter="P1")
    assert transfer_cache.size() == 1
    # Edit the target rest: a new factorisation is needed and the result follows the new rest.
    verts, faces = anny_low
    target.data.shape_keys.reference_key.data[0].co.z += 0.01
    moved = key_co(target.data.shape_keys.reference_key)
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target", name_filter="P1",
                                      overwrite=True)
    assert transfer_cache.size() == 2
    want = Transfer(verts[0, 0], moved, faces)(verts[0, 1])
    np.testing.assert_allclose(key_co(target.data.shape_keys.key_blocks["P1"]), want, atol=ATOL,
                               rtol=0)


def test_progress_lines(keyed, capfd):
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target")
    out = capfd.readouterr().out
    assert "liedt: transfer shape keys: 0/3" in out
    assert "liedt: transfer shape keys: 3/3 written" in out


def test_many_keys_batched_beyond_one_chunk(addon, anny_low):
    """More keys than one core call takes: chunks must be stitched back to the right names."""
    verts, faces = anny_low
    source = build_mesh_object("Source", verts[0, 0], faces)
    target = build_mesh_object("Target", verts[1, 0], faces)
    source.shape_key_add(name="Basis", from_mix=False)
    rng = np.random.default_rng(1)
    poses = []
    for i in range(40):
        a, b = rng.integers(1, 9, size=2)
        w = rng.random()
        poses.append(w * verts[0, a] + (1 - w) * verts[0, b])
        set_key(source, f"k{i:02d}", poses[-1])
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target")
    want = Transfer(verts[0, 0], verts[1, 0], faces)(np.stack(poses))
    blocks = target.data.shape_keys.key_blocks
    for i in (0, 31, 32, 39):
        np.testing.assert_allclose(key_co(blocks[f"k{i:02d}"]), want[i], atol=ATOL, rtol=0)
    assert positions_of(target).shape == (len(verts[1, 0]), 3)


def test_panel_settings_drive_the_operator(keyed, anny_low, addon):
    verts, _faces = anny_low
    source, target = keyed
    target.vertex_groups.new(name="all").add(list(range(len(verts[2, 0]))), 0.5, "REPLACE")
    addon.source_rest, addon.target = source, target
    addon.name_filter = "P2"
    addon.method = "OFFSET"
    addon.mask_vertex_group = "all"
    assert bpy.ops.liedt.transfer_shape_keys() == {"FINISHED"}
    blocks = target.data.shape_keys.key_blocks
    assert [k.name for k in blocks] == ["Basis", "P2"]
    want = verts[2, 0] + 0.5 * (verts[0, 2].astype(np.float64) - verts[0, 0])
    np.testing.assert_allclose(key_co(blocks["P2"]), want, atol=ATOL, rtol=0)
    addon.overwrite = True
    bpy.ops.liedt.transfer_shape_keys(method="LIE", mask_vertex_group="")
    assert [k.name for k in blocks] == ["Basis", "P2"]  # replaced, by the panel's overwrite
    np.testing.assert_allclose(key_co(blocks["P2"]), core_reference(anny_low)["P2"], atol=ATOL,
                               rtol=0)


def test_relative_chain_two_deep(keyed, anny_low):
    """P4 -> P3 -> P1 -> Basis: each level is solved on the target result of its base, and the
    source's key order is kept even though P4 comes first."""
    verts, faces = anny_low
    source, target = keyed
    p4 = set_key(source, "P4", verts[0, 6], relative="P3")
    keys = source.data.shape_keys
    # Move P4 to the top of the list (just after the basis).
    source.active_shape_key_index = list(keys.key_blocks).index(p4)
    bpy.context.view_layer.objects.active = source
    bpy.ops.object.shape_key_move(type="TOP")
    order = [k.name for k in keys.key_blocks]
    assert order[1] == "P4"
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target", name_filter="P[134]")
    blocks = target.data.shape_keys.key_blocks
    assert [k.name for k in blocks] == ["Basis", "P4", "P1", "P3"]
    t = Transfer(verts[0, 0], verts[2, 0], faces)
    p1 = t(verts[0, 1])
    p3 = t(verts[0, 3], source_rest=verts[0, 1], target_rest=p1)
    p4_want = t(verts[0, 6], source_rest=verts[0, 3], target_rest=p3)
    np.testing.assert_allclose(key_co(blocks["P4"]), p4_want, atol=ATOL, rtol=0)
    assert blocks["P4"].relative_key == blocks["P3"]


def test_filter_accepts_comma_separated_patterns(keyed):
    _source, target = keyed
    bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target",
                                      name_filter="P2, other_*")
    assert [k.name for k in target.data.shape_keys.key_blocks] == ["Basis", "P2", "other_key"]


def test_joint_aware_on_a_large_target_says_what_it_costs(keyed, monkeypatch, capfd):
    from liedt_addon.blender import checks

    monkeypatch.setattr(checks, "JOINT_AWARE_SLOW_TRIANGLES", 1000)
    n_triangles = len(keyed[1].data.polygons)
    capfd.readouterr()
    assert bpy.ops.liedt.transfer_shape_keys(source_rest="Source", target="Target",
                                             name_filter="P*") == {"FINISHED"}
    assert (f"Joint-Aware corrected the {n_triangles:,}-triangle result of 'Target' for "
            "each of the 3 poses") in capfd.readouterr().out
