"""Command line: ``blender -c liedt <command> ...`` (and ``python -m liedt_addon <command> ...``).

The commands load meshes with Blender's own importers (OBJ, PLY, glTF) or open a .blend, run the
add-on's operators (``bpy.ops.liedt.*``), and write the result. No maths here: everything goes
through the operators, so the command line behaves exactly like the panel.

Exit codes: 0 done, 2 bad usage or bad input (one line on stderr says why), 1 unexpected failure.
"""

import argparse
import os
import sys
import traceback

from .cli_files import (
    UsageError,
    check_output,
    check_strength,
    file_suffix,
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

DESCRIPTION = """\
Transfer deformations between characters on the Lie-body manifold. Characters that share mesh
connectivity (same vertices, same polygons, same order) transfer directly; a target of another
mesh goes through a correspondence fitted between the two rest meshes (--correspondence keeps it
in a file for the next run).

Objects come either from mesh files (OBJ, PLY, glTF/GLB, read with Blender's importers, one mesh
per file) or, with --blend FILE, are object names in that .blend file."""

EPILOG = """\
examples:
  blender -c liedt pose --source-rest a_rest.obj --source-pose a_run.obj --target b_rest.obj \\
      --output b_run.obj
  blender -c liedt pose --blend chars.blend --source-rest A --source-pose A_run --target B \\
      --output result.blend --strength 0.5
  blender -c liedt shape-keys --blend face.blend --source FaceA --target FaceB --output out.blend
  blender -c liedt bake --blend anim.blend --source A_rigged --target B --output b.pc2

exit codes: 0 done, 2 bad usage or input (reason on stderr), 1 unexpected failure"""


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting, so Blender's command handler gets an exit code."""

    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")

    def exit(self, status=0, message=None):
        if message:
            print(message, file=sys.stderr, end="")
        raise SystemExit(status)


def _add_common(parser, *, output_help):
    parser.add_argument("--blend", metavar="FILE",
                        help="open this .blend file; the object arguments are then object names")
    parser.add_argument("--method", choices=METHODS, default="lie",
                        help="lie: Lie-body manifold (default); sumner: deformation gradients "
                        "(Sumner & Popovic 2004); offset: copy vertex offsets")
    parser.add_argument("--joint-aware", action=argparse.BooleanOptionalAction, default=True,
                        help="give the triangles the pose bends less say in the reconstruction: "
                        "the lowest error measured, one factorisation per pose (default: on; "
                        "--no-joint-aware for one factorisation per target)")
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
    parser.add_argument("--output", "-o", required=True, metavar="PATH", help=output_help)
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the output file if it exists")


def build_parser():
    parser = _Parser(prog="liedt", description=DESCRIPTION, epilog=EPILOG,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    pose = commands.add_parser(
        "pose", help="transfer one pose onto the target",
        description="Transfer the pose (source rest -> source pose) onto the target and write the "
        "posed target.", formatter_class=argparse.RawDescriptionHelpFormatter)
    pose.add_argument("--source-rest", required=True, metavar="MESH",
                      help="source character in its rest shape (file, or object name with --blend)")
    pose.add_argument("--source-pose", required=True, metavar="MESH",
                      help="source character in the pose to transfer; with --blend, an object "
                      "name or else the name of a shape key of the source rest object")
    pose.add_argument("--target", required=True, metavar="MESH",
                      help="character that receives the pose, in its rest shape")
    _add_common(pose, output_help="result: .obj/.ply/.glb/.gltf (the posed target) or .blend "
                "(the whole scene with the result added)")

    keys = commands.add_parser(
        "shape-keys", help="transfer all shape keys of the source onto the target",
        description="Transfer the shape keys of the source onto the target (names, ranges, "
        "relative keys kept). Sources with shape keys: .blend objects or glTF morph targets.")
    keys.add_argument("--source", required=True, metavar="MESH",
                      help="object whose shape keys are transferred (its basis is the rest shape)")
    keys.add_argument("--target", required=True, metavar="MESH", help="object receiving the keys")
    keys.add_argument("--filter", default="*", metavar="PATTERN",
                      help="only keys whose name matches this fnmatch pattern (default: all)")
    _add_common(keys, output_help="result: .blend, or .glb/.gltf (the target with morph targets)")

    bake = commands.add_parser(
        "bake", help="bake an animation onto the target as a PC2 point cache",
        description="Evaluate the animated source at every frame, transfer each frame onto the "
        "target, and write a PC2 point cache (play it back with a Mesh Cache modifier).")
    bake.add_argument("--source", required=True, metavar="OBJECT",
                      help="animated source object (armature, shape keys, modifiers)")
    bake.add_argument("--source-rest", default="", metavar="OBJECT",
                      help="object whose undeformed mesh is the source rest (default: the "
                      "animated source's own mesh)")
    bake.add_argument("--target", required=True, metavar="OBJECT", action="append",
                      help="object receiving it; repeat for several targets (the source is "
                      "evaluated once per frame for all of them; --output then names "
                      "{target}, e.g. 'caches/{target}.pc2')")
    bake.add_argument("--frame-start", type=int, help="first frame (default: the scene's)")
    bake.add_argument("--frame-end", type=int, help="last frame (default: the scene's)")
    bake.add_argument("--save-blend", metavar="FILE",
                      help="also save the .blend with the target's Mesh Cache modifier set up")
    _add_common(bake, output_help="the .pc2 file to write")
    return parser


def _common_operator_options(args):
    options = {"method": args.method.upper(), "joint_aware": args.joint_aware,
               "strength": args.strength, "mask_vertex_group": args.mask}
    if args.correspondence:
        options["correspondence_file"] = os.path.abspath(args.correspondence)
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

    if file_suffix(args.output) != ".pc2":
        raise UsageError(f"--output '{args.output}': a bake writes a .pc2 point cache")
    targets = list(dict.fromkeys(args.target))
    if len(targets) < len(args.target):
        raise UsageError("--target: the same target is given twice")
    if len(targets) > 1 and "{target}" not in args.output:
        raise UsageError(f"--output '{args.output}': with several targets it must contain "
                         "{target}, so each target gets its own cache file")
    outputs = {name: args.output.replace("{target}", bpy.path.clean_name(name))
               for name in targets}
    for path in outputs.values():
        check_output(path, (".pc2",), args.overwrite)
    if args.save_blend:
        check_output(args.save_blend, (".blend",), args.overwrite, label="--save-blend")
    check_strength(args.strength)
    if not args.blend:
        raise UsageError("bake needs --blend FILE: the animated source lives in a .blend")
    args.target = targets[0]  # looked up like any object; the others below
    names = object_names(args, (("source", "--source"), ("source_rest", "--source-rest"),
                                 ("target", "--target")))
    for name in targets[1:]:
        if bpy.data.objects.get(name) is None:
            raise UsageError(f"--target: '{args.blend}' has no object named '{name}'")
    scene = bpy.context.scene
    frame_start = scene.frame_start if args.frame_start is None else args.frame_start
    frame_end = scene.frame_end if args.frame_end is None else args.frame_end
    chosen = ({"targets": ", ".join(targets)} if len(targets) > 1
              else {"target": names["target"]})
    run_operator(bpy.ops.liedt.bake_animation, source_pose=names["source"],
                  source_rest=names["source_rest"], **chosen,
                  frame_start=frame_start, frame_end=frame_end, use_scene_range=False,
                  output="PC2", filepath=os.path.abspath(args.output), overwrite=args.overwrite,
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
        from .batch import main as batch_main

        return batch_main(list(argv)[1:])
    parser = build_parser()
    command = None
    try:
        args = parser.parse_args(list(argv))
        command = args.command
        if command is None:
            raise UsageError("liedt: missing COMMAND (pose, shape-keys or bake); see --help")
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


# -- leaving the process ---------------------------------------------------------------------------

# (major, minor) of the bpy modules that do not survive the interpreter's own exit once an add-on
# registered a property with a Python callback (a PointerProperty poll, an update function), even
# after unregistering it: 4.2 crashes (SIGSEGV in bpy_class_free -> PyGILState_Ensure, from
# SpaceType::~SpaceType in the C exit handlers, after Python is gone); 4.5 can hang
# (GlobalState::~GlobalState in pthread_cond_destroy while Blender's own threads wait). Blender's,
# not liedt's: tests/packaging/bpy_exit_repro.py shows it with a five-line PropertyGroup. Blender
# itself (the application) and the 5.x modules exit normally.
BPY_EXIT_BROKEN = {(4, 2), (4, 5)}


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
