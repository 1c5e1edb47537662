# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""``liedt batch JOBS``: every clip of a job file baked onto every target, on Dask distributed.

Run it with the bpy module: ``python -m liedt_addon batch jobs.toml [--scheduler tcp://host:8786]
[--workers N] [--retries N] [--force]``. Without ``--scheduler`` a local cluster of one worker
process per core (one thread each: one bpy per process) runs on 127.0.0.1. ``distributed`` is a
dependency of this tool only (requirements-batch.txt), never of the extension, and is imported
only when a batch runs.

Job file (TOML; relative paths are relative to the job file)::

    [output]
    folder = "out"                     # default "liedt_batch_out"
    name = "{target}/{clip}.pc2"       # must hold {clip} and {target}; .pc2, .blend, .abc, .usd*
    method = "lie"                     # lie | sumner | offset
    strength = 1.0                     # [-1, 2]
    joint_aware = true                 # joint-aware weights (best); false: faster
    key_prefix = "liedt_f"             # .blend outputs: shape keys <prefix><frame or key name>

    [[clip]]                           # an animated object, evaluated at every frame
    name = "walk"
    blend = "library.blend"
    object = "Walker"                  # armature, shape-key animation, any modifiers
    rest_object = ""                   # optional: whose undeformed mesh is the rest
    frames = [1, 120]                  # inclusive; default the scene's range

    [[clip]]                           # shape keys of an object, each one pose
    name = "smiles"
    blend = "faces.blend"
    object = "FaceA"
    shape_keys = "smile*"              # fnmatch pattern

    [[clip]]                           # mesh files (OBJ, PLY, glTF): a rest and one file per frame
    name = "scan"
    rest = "scan/rest.obj"
    poses = ["scan/p1.obj", "scan/p2.obj"]

    [[clip]]                           # an animated file: FBX clip, Alembic or USD cache
    name = "run"
    file = "mocap/run.fbx"             # one animated mesh (armature, shape keys, mesh cache)
    rest = ""                          # rest shape file; needed for a point cache (.abc, USD)
    frames = [1, 40]                   # default: the file's range
    fps = 30                           # Alembic keeps seconds: the rate to read them at

    [[target]]
    name = "bob"
    blend = "crowd.blend"
    object = "Bob"

    [[target]]
    name = "eve"
    mesh = "eve.ply"                   # OBJ, PLY, glTF, FBX or USD

    [[target]]
    name = "eve_shirt"
    mesh = "eve_shirt.ply"
    bind_in_place = true               # placed on the clips' rest: bound there, not fitted

Each (clip, target) pair is one task writing ``folder/name``: a PC2 point cache (frames in clip
order; an animation's cache starts at its first frame), a .blend holding the target's mesh with
one shape key per frame, or an Alembic / USD cache of the target (named as in the job file, with
its world transform, at the clip's frame rate). The journal ``folder/liedt_batch_journal.jsonl``
records every finished task with the hash of its inputs (file contents, object names, options): a
re-run skips those whose inputs and output are unchanged.
"""


def main(argv) -> int:
    """``liedt batch`` entry point; returns the exit code (0 done, 1 some failed, 2 bad input)."""
    from .runner import main as run_main

    return run_main(argv)
