# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Command line: ``blender -c liedt <command> ...`` (and ``python -m liedt_addon <command> ...``).

The commands load meshes with Blender's own importers (OBJ, PLY, glTF) or open a .blend, run the
add-on's operators (``bpy.ops.liedt.*``), and write the result. No maths here: everything goes
through the operators, so the command line behaves exactly like the panel.

Exit codes: 0 done, 2 bad usage or bad input (one line on stderr says why), 1 unexpected failure.
"""

import argparse
import atexit
import os
import sys
import traceback

from .cli_files import (
    UsageError,
    check_output,
    check_strength,
    file_suffix,
    import_bake_files,
    new_objects,
    object_names,
    run_operator,
    save_blend,
    write,
)
from .core import METHODS, STRENGTH_RANGE

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2

CLI_COMMAND_ID = "liedt"

POSE_OUTPUT_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".blend")
SHAPE_KEY_OUTPUT_SUFFIXES = (".glb", ".gltf", ".blend")  # OBJ and PLY cannot hold shape keys
# Bake output file suffix -> the Bake Animation output that writes it.
BAKE_OUTPUTS = {".pc2": "PC2", ".abc": "ALEMBIC", ".usd": "USD", ".usdc": "USD", ".usda": "USD"}

DESCRIPTION = """\
Transfer deformations between characters on the Lie-body manifold. Characters that share mesh
connectivity (same vertices, same polygons, same order) transfer directly; a target of another
mesh goes through a correspondence fitted between the two rest meshes (--correspondence keeps it
in a file for the next run).

Objects come either from mesh files (OBJ, PLY, glTF/GLB, read with Blender's importers, one mesh
per file) or, with --blend FILE, are object names in that .blend file."""

EPILOG = """\
examples (one per command; --help after a command shows all its options):
  blender -c liedt pose --source-rest a_rest.obj --source-pose a_run.obj --target b_rest.obj \\
      --output b_run.obj
  blender -c liedt shape-keys --blend face.blend --source FaceA --target FaceB --output out.blend
  blender -c liedt bake --blend anim.blend --source A_rigged --target B --output b.pc2
  python -m liedt_addon batch liedt_addon/batch/example_job/job.toml

`blender -c liedt` exists once the extension is installed and enabled in that Blender; with the
bpy module (from the repository or pip install .) the same commands are `python -m liedt_addon`
or `liedt`. The batch runner comes with the Python package and the repository, not with the
extension.

exit codes: 0 done, 2 bad usage or input (reason on stderr), 1 unexpected failure"""

BATCH_HELP = "bake every clip of a job file onto every target, on Dask distributed"
BATCH_MISSING = ("liedt batch: the batch runner comes with the liedt Python package and the "
                 'repository (pip install ".[batch]", then python -m liedt_addon batch), not '
                 "with the Blender extension")


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting, so Blender's command handler gets an exit code."""

    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")

    def exit(self, status=0, message=None):
        if message:
            print(message, file=sys.stderr, end="")
        raise SystemExit(status)


def _required(parser):
    """The group of a command's required options, listed apart in --help."""
    return parser.add_argument_group("required options")


def _add_common(parser, *, output_help, required):
    parser.add_argument("--blend", metavar="FILE",
                        help="open this .blend file; the object arguments are then object names")
    parser.add_argument("--method", choices=METHODS, default="lie",
                        help="lie: Lie-body manifold (default); sumner: deformation gradients "
                        "(Sumner & Popovic 2004); offset: copy vertex offsets")
    parser.add_argument("--joint-aware", action=argparse.BooleanOptionalAction, default=True,
                        help="give the triangles the pose bends less say in the reconstruction: "
                        "fewer folded triangles and never much worse than plain, 2-3x a plain "
                        "pose on the same factorisation (default: on; --no-joint-aware for the "
                        "fastest poses)")
    parser.add_argument("--strength", type=float, default=1.0,
                        help="geodesic fraction of the deformation: 0 rest, 1 full (default), "
                        f"up to {STRENGTH_RANGE[1]:g} exaggerated, down to {STRENGTH_RANGE[0]:g} "
                        "reversed")
    parser.add_argument("--mask", metavar="GROUP", default="",
                        help="target vertex group whose weights scale the deformation per vertex")
    parser.add_argument("--correspondence", metavar="PATH", default="",
                        help="a target of another mesh than the source's: the correspondence "
                        "file (.npz) to load when it exists and was fitted for these rest meshes, "
                        "else to write after the fit ({target} = the target's name)")
    parser.add_argument("--bind-in-place", action="store_true",
                        help="a target of another mesh already placed on the source (a garment, "
                        "an accessory, a cage's render mesh): bind it where it is instead of "
                        "aligning and fitting it")
    required.add_argument("--output", "-o", required=True, metavar="PATH", help=output_help)
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the output file if it exists")


def build_parser():
    parser = _Parser(prog="liedt", description=DESCRIPTION, epilog=EPILOG,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    pose = commands.add_parser(
        "pose", help="transfer one pose onto the target",
        description="Transfer the pose (source rest -> source pose) onto the target and write the "
        "posed target.", formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  blender -c liedt pose --source-rest a_rest.obj --source-pose a_run.obj "
        "--target b_rest.obj --output b_run.obj")
    pose_required = _required(pose)
    pose_required.add_argument("--source-rest", required=True, metavar="MESH",
                      help="source character in its rest shape (file, or object name with --blend)")
    pose_required.add_argument("--source-pose", required=True, metavar="MESH",
                      help="source character in the pose to transfer; with --blend, an object "
                      "name or else the name of a shape key of the source rest object")
    pose_required.add_argument("--target", required=True, metavar="MESH",
                               help="character that receives the pose, in its rest shape")
    _add_common(pose, required=pose_required,
                output_help="result: .obj/.ply/.glb/.gltf (the posed target) or .blend "
                "(the whole scene with the result added)")

    keys = commands.add_parser(
        "shape-keys", help="transfer all shape keys of the source onto the target",
        description="Transfer the shape keys of the source onto the target (names, ranges, "
        "relative keys kept). Sources with shape keys: .blend objects or glTF morph targets.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  blender -c liedt shape-keys --blend face.blend --source FaceA "
        "--target FaceB --output out.blend")
    keys_required = _required(keys)
    keys_required.add_argument("--source", required=True, metavar="MESH",
                               help="object whose shape keys are transferred (its basis is the "
                               "rest shape)")
    keys_required.add_argument("--target", required=True, metavar="MESH",
                               help="object receiving the keys")
    keys.add_argument("--filter", default="*", metavar="PATTERN",
                      help="only keys whose name matches this fnmatch pattern (default: all)")
    _add_common(keys, required=keys_required,
                output_help="result: .blend, or .glb/.gltf (the target with morph targets)")

    bake = commands.add_parser(
        "bake", help="bake an animation onto the target as a PC2, Alembic or USD cache",
        description="Evaluate the animated source at every frame, transfer each frame onto the "
        "target, and write a PC2 point cache (play it back with a Mesh Cache modifier), or an "
        "Alembic or USD cache.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  blender -c liedt bake --blend anim.blend --source A_rigged "
        "--target B --output b.pc2\n  blender -c liedt bake --blend crowd.blend --source A_rigged "
        "--target B --target C --output 'caches/{target}.pc2'\n  blender -c liedt bake "
        "--source clips/run.fbx --target bob.fbx --output caches/bob_run.abc")
    bake_required = _required(bake)
    bake_required.add_argument("--source", required=True, metavar="OBJECT",
                               help="animated source object (armature, shape keys, modifiers); "
                               "without --blend an animated file: .fbx (armature clip), .abc or "
                               ".usd/.usdc/.usda (mesh cache, skeleton), its frame range the "
                               "default")
    bake.add_argument("--source-rest", default="", metavar="OBJECT",
                      help="object whose undeformed mesh is the source rest (default: the "
                      "animated source's own mesh)")
    bake_required.add_argument("--target", required=True, metavar="OBJECT", action="append",
                      help="object receiving it; repeat for several targets (the source is "
                      "evaluated once per frame for all of them; --output then names "
                      "{target}, e.g. 'caches/{target}.pc2')")
    bake.add_argument("--frame-start", type=int, help="first frame (default: the scene's)")
    bake.add_argument("--frame-end", type=int, help="last frame (default: the scene's)")
    bake.add_argument("--fps", type=float, metavar="RATE",
                      help="frames per second of an Alembic or USD source: Alembic times are "
                      "read and caches written at it (default 24; USD keeps frame numbers; an "
                      "FBX file carries its own rate)")
    bake.add_argument("--save-blend", metavar="FILE",
                      help="also save the .blend with the target's Mesh Cache modifier set up")
    _add_common(bake, required=bake_required,
                output_help="the .pc2 point cache, .abc Alembic or .usd/.usdc/.usda USD cache to "
                "write")

    # Listed for --help only: main() hands `batch ...` to the batch runner's own parser.
    commands.add_parser(
        "batch", help=BATCH_HELP, add_help=False,
        description=f"{BATCH_HELP}; `liedt batch --help` shows its options and an example job "
        "file")
    return parser


def _batch_available():
    import importlib.util

    return importlib.util.find_spec(f"{__package__}.batch") is not None


def _common_operator_options(args):
    options = {"method": args.method.upper(), "joint_aware": args.joint_aware,
               "strength": args.strength, "mask_vertex_group": args.mask}
    if args.correspondence:
        options["correspondence_file"] = os.path.abspath(args.correspondence)
    # Scripts say what they mean, as a job file's targets do: fitted unless bound in place (the
    # panel's Auto decides per target).
    options["correspondence"] = "IN_PLACE" if args.bind_in_place else "FIT"
    return options


def run_pose(args):
    import bpy

    check_output(args.output, POSE_OUTPUT_SUFFIXES, args.overwrite)
    check_strength(args.strength)
    pairs = (("source_rest", "--source-rest"), ("source_pose", "--source-pose"),
             ("target", "--target"))
    names = object_names(args, pairs, pose_may_be_key=True)
    pose = {key: names[key] for key in ("source_pose", "source_shape_key") if key in names}
    before = set(bpy.data.objects)
    run_operator(bpy.ops.liedt.transfer_pose, source_rest=names["source_rest"],
                  target=names["target"], output="NEW_OBJECT", **pose,
                  **_common_operator_options(args))
    created = [obj for obj in new_objects(before) if obj.type == "MESH"]
    if len(created) != 1:
        raise RuntimeError(f"liedt.transfer_pose created {len(created)} objects, expected 1")
    write(created[0], args.output)
    what = (f"shape key '{names['source_shape_key']}'" if "source_shape_key" in names
            else f"'{names['source_pose']}'")
    print(f"liedt: wrote {args.output} (pose of {what} on "
          f"'{names['target']}', method {args.method}, strength {args.strength:g})")


def run_shape_keys(args):
    import bpy

    check_output(args.output, SHAPE_KEY_OUTPUT_SUFFIXES, args.overwrite)
    check_strength(args.strength)
    names = object_names(args, (("source", "--source"), ("target", "--target")))
    target = bpy.data.objects[names["target"]]
    run_operator(bpy.ops.liedt.transfer_shape_keys, source_rest=names["source"],
                  target=names["target"], name_filter=args.filter,
                  overwrite=args.overwrite, **_common_operator_options(args))
    keys = target.data.shape_keys
    n_keys = 0 if keys is None else len(keys.key_blocks) - 1
    write(target, args.output)
    print(f"liedt: wrote {args.output} ('{names['target']}' now has {n_keys} shape keys)")


def run_bake(args):
    import bpy

    output = BAKE_OUTPUTS.get(file_suffix(args.output))
    if output is None:
        raise UsageError(f"--output '{args.output}': a bake writes a .pc2 point cache, an .abc "
                         "Alembic or a .usd / .usdc / .usda USD cache")
    targets = list(dict.fromkeys(args.target))
    if len(targets) < len(args.target):
        raise UsageError("--target: the same target is given twice")
    if len(targets) > 1 and "{target}" not in args.output:
        raise UsageError(f"--output '{args.output}': with several targets it must contain "
                         "{target}, so each target gets its own cache file")
    outputs = {name: args.output.replace("{target}", bpy.path.clean_name(name))
               for name in targets}
    for path in outputs.values():
        check_output(path, tuple(BAKE_OUTPUTS), args.overwrite)
    if args.save_blend:
        check_output(args.save_blend, (".blend",), args.overwrite, label="--save-blend")
    check_strength(args.strength)
    if args.fps is not None:
        if args.blend:
            raise UsageError("--fps is for animated files; a .blend has its scene's rate")
        if not 0 < args.fps <= 1000:
            raise UsageError(f"--fps {args.fps:g} must be in (0, 1000]")
        if file_suffix(args.source) == ".fbx":
            raise UsageError(f"--fps: '{args.source}' is an FBX file, which carries its own rate")
    space = {}  # a .blend: the operator's default
    if args.blend:
        args.target = targets[0]  # looked up like any object; the others below
        names = object_names(args, (("source", "--source"), ("source_rest", "--source-rest"),
                                     ("target", "--target")))
        for name in targets[1:]:
            if bpy.data.objects.get(name) is None:
                raise UsageError(f"--target: '{args.blend}' has no object named '{name}'")
        scene = bpy.context.scene
        frame_start = scene.frame_start if args.frame_start is None else args.frame_start
        frame_end = scene.frame_end if args.frame_end is None else args.frame_end
    else:  # files: an FBX, Alembic or USD source, mesh / FBX / USD targets
        names, targets, (frame_start, frame_end) = import_bake_files(args, targets)
        # Each importer puts its file's axes into Blender's world its own way (OBJ turns the
        # object, FBX and USD the points): the files agree in world space.
        space = {"space": "WORLD"}
        outputs = {name: args.output.replace("{target}", bpy.path.clean_name(name))
                   for name in targets}  # named after the imported targets
        for path in outputs.values():
            check_output(path, tuple(BAKE_OUTPUTS), args.overwrite)
    chosen = ({"targets": ", ".join(targets)} if len(targets) > 1
              else {"target": names["target"]})
    run_operator(bpy.ops.liedt.bake_animation, source_pose=names["source"],
                  source_rest=names["source_rest"], **chosen, **space,
                  frame_start=frame_start, frame_end=frame_end, use_scene_range=False,
                  output=output, filepath=os.path.abspath(args.output), overwrite=args.overwrite,
                  **_common_operator_options(args))
    if args.save_blend:
        save_blend(args.save_blend)
    for name, path in outputs.items():
        print(f"liedt: wrote {path} (frames {frame_start}-{frame_end} of '{names['source']}' "
              f"on '{name}')")


COMMANDS = {"pose": run_pose, "shape-keys": run_shape_keys, "bake": run_bake}


def main(argv):
    """Entry point for ``blender -c liedt`` and ``python -m liedt_addon``; returns the exit code."""
    if list(argv)[:1] == ["batch"]:  # Dask batch runner: its own parser (liedt_addon/batch)
        if not _batch_available():  # the extension zip goes without it
            print(BATCH_MISSING, file=sys.stderr)
            return EXIT_USAGE
        from .batch import main as batch_main

        return batch_main(list(argv)[1:])
    parser = build_parser()
    command = None
    try:
        args = parser.parse_args(list(argv))
        command = args.command
        if command is None:
            raise UsageError("liedt: missing COMMAND (pose, shape-keys, bake or batch); "
                             "see --help")
        COMMANDS[command](args)
    except SystemExit as done:  # --help
        return done.code if isinstance(done.code, int) else EXIT_USAGE
    except UsageError as err:
        message = " ".join(str(err).split())  # one line, whatever the source message
        if not message.startswith("liedt"):
            message = f"liedt {command}: {message}"
        print(message, file=sys.stderr)
        return EXIT_USAGE
    except Exception:  # noqa: BLE001 - a bug: report it with its traceback, not as bad input
        traceback.print_exc()
        print(f"liedt {command}: internal error (traceback above)", file=sys.stderr)
        return EXIT_FAILURE
    return EXIT_OK


def console_main():
    """The ``liedt`` console script (``pip install .``): ``python -m liedt_addon``. Without a bpy
    module only ``--help`` runs; the commands say in one line what they need."""
    import importlib.util

    argv = sys.argv[1:]
    if importlib.util.find_spec("bpy") is None and argv[:1] != ["batch"]:
        if not argv or argv[0] in ("-h", "--help"):
            build_parser().print_help()
            leave(EXIT_OK if argv else EXIT_USAGE)
        print("liedt: the commands run Blender's importers and operators: they need the bpy "
              "module in this Python (pip install bpy, the version of your Blender), or run "
              "them in Blender as blender -c liedt ...", file=sys.stderr)
        leave(EXIT_USAGE)
    from .__main__ import run

    leave(run(argv))


# -- leaving the process ---------------------------------------------------------------------------

# The bpy modules (not Blender, the application) crash at the interpreter's exit while an add-on's
# Python classes are still registered: 4.2 and 4.5 (SIGSEGV in bpy_class_free -> PyGILState_Ensure,
# from SpaceType::~SpaceType in the C exit handlers, after Python is gone). So the add-on
# unregisters itself at exit when it runs in a bpy module (unregister_at_exit), and on 4.2 its
# pickers register no poll callback (blender/options.py, PICKER_POLL): 4.2 also crashes after a
# PropertyGroup with a Python poll callback was registered, even once unregistered
# (tests/packaging/bpy_exit_repro.py shows both without liedt). With both, a script that enables the
# add-on and ends normally exits with its own code on 4.2, 4.5 and 5.x
# (tests/packaging/test_interpreter_exit.py). What stays: the 4.5 module can hang in its exit
# handlers after a long session (GlobalState::~GlobalState in pthread_cond_destroy while Blender's
# own threads wait), so the project's entry points leave without the teardown there (leave()).
BPY_EXIT_BROKEN = {(4, 5)}


def unregister_at_exit(unregister):
    """In a bpy module, run ``unregister`` when the interpreter exits (see BPY_EXIT_BROKEN); in
    Blender itself, nothing (Blender unregisters add-ons itself)."""
    bpy = sys.modules.get("bpy")
    if bpy is not None and not bpy.app.binary_path:
        atexit.register(unregister)


def cancel_unregister_at_exit(unregister):
    atexit.unregister(unregister)


def bpy_exit_is_broken():
    bpy = sys.modules.get("bpy")
    return bpy is not None and tuple(bpy.app.version[:2]) in BPY_EXIT_BROKEN


def leave(code):
    """End the process with ``code`` once everything is written: without the interpreter's
    teardown where the bpy module breaks in it (see BPY_EXIT_BROKEN), the ordinary way elsewhere.
    The one place for that workaround: ``python -m liedt_addon``, the demo and the test runs."""
    sys.stdout.flush()
    sys.stderr.flush()
    if bpy_exit_is_broken():
        os._exit(code)
    sys.exit(code)


# -- registration (called by the add-on's register()/unregister()) --------------------------------

_cli_handle = None


def register_cli():
    """Make ``blender -c liedt ...`` available (Blender 4.2+)."""
    global _cli_handle
    import bpy

    if _cli_handle is None and hasattr(bpy.utils, "register_cli_command"):
        _cli_handle = bpy.utils.register_cli_command(CLI_COMMAND_ID, main)


def unregister_cli():
    global _cli_handle
    import bpy

    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
