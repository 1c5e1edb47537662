# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Runs inside a venv that has bpy but no SciPy (see test_install.py), with BLENDER_USER_RESOURCES
pointing to an empty temporary folder:

    python install_check.py <extension.zip> <anny_lowres.npz>

Installs the zip as a user extension, checks that SciPy now comes from the extension's bundled
wheel, runs liedt.transfer_pose on sample bodies, uninstalls, and checks nothing is left behind.
Prints INSTALL_CHECK_OK last. Any exception exits 1 here, because Blender code paths may print a
traceback and carry on; the caller also rejects any 'Traceback' in the output.
"""

import importlib.util
import os
import sys
import traceback
from pathlib import Path

EXTENSION_ID = "liedt"
REPO_MODULE = "user_default"
ADDON_MODULE = f"bl_ext.{REPO_MODULE}.{EXTENSION_ID}"


def check(condition, message):
    if not condition:
        raise AssertionError(message)


def files_under(root):
    return {p.relative_to(root).as_posix() for p in Path(root).rglob("*") if p.is_file()}


def main(zip_path, data_path):
    check(importlib.util.find_spec("scipy") is None, "the test venv must not have SciPy")
    check(importlib.util.find_spec("threadpoolctl") is None,
          "the test venv must not have threadpoolctl")
    check(importlib.util.find_spec("qdldl") is None, "the test venv must not have qdldl")
    check(importlib.util.find_spec("cholespy") is None, "the test venv must not have cholespy")
    check(importlib.util.find_spec("liedt_addon") is None,
          "liedt_addon is importable from the checkout: the test would not use the installed zip")
    user_resources = os.environ["BLENDER_USER_RESOURCES"]

    import bpy
    import numpy as np

    extensions_root = Path(bpy.utils.user_resource("EXTENSIONS"))
    check(extensions_root.is_relative_to(user_resources),
          f"extensions folder {extensions_root} is not under {user_resources}")
    repo_dir = Path(bpy.utils.user_resource("EXTENSIONS", path=REPO_MODULE))
    before = files_under(user_resources)

    result = bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo=REPO_MODULE, enable_on_install=True)
    check(result == {"FINISHED"}, f"package_install_files returned {result}")
    check((repo_dir / EXTENSION_ID / "__init__.py").is_file(), f"not installed in {repo_dir}")
    check(ADDON_MODULE in bpy.context.preferences.addons, f"{ADDON_MODULE} is not enabled")
    check(hasattr(bpy.types, "LIEDT_OT_transfer_pose"), "liedt.transfer_pose is not registered")
    cli = sys.modules.get(f"{ADDON_MODULE}.cli")
    check(cli is not None and cli._cli_handle is not None,
          "enabling the extension did not register `blender -c liedt` (cli.register_cli)")

    import scipy
    import scipy.sparse.linalg  # what the core's solver uses

    site_packages = (extensions_root / ".local" / "lib"
                     / f"python{sys.version_info[0]}.{sys.version_info[1]}" / "site-packages")
    scipy_file = Path(scipy.__file__).resolve()
    check(scipy_file.is_relative_to(site_packages.resolve()),
          f"scipy was imported from {scipy_file}, not the bundled wheel in {site_packages}")
    import threadpoolctl

    threadpoolctl_file = Path(threadpoolctl.__file__).resolve()
    check(threadpoolctl_file.is_relative_to(site_packages.resolve()),
          f"threadpoolctl was imported from {threadpoolctl_file}, not the bundled wheel")
    import qdldl

    qdldl_file = Path(qdldl.__file__).resolve()
    check(qdldl_file.is_relative_to(site_packages.resolve()),
          f"qdldl was imported from {qdldl_file}, not the bundled wheel")
    core = sys.modules.get(f"{ADDON_MODULE}.core")
    check(core is not None and Path(core.__file__).resolve().is_relative_to(repo_dir.resolve()),
          "the add-on's core was not loaded from the installed extension")
    qdldl_ldl = sys.modules[f"{ADDON_MODULE}.core.factorisations.qdldl_ldl"]
    cholmod = sys.modules[f"{ADDON_MODULE}.core.factorisations.cholmod"]
    factorisations = sys.modules[f"{ADDON_MODULE}.core.factorisations"]
    check(qdldl_ldl.qdldl is qdldl, "the core does not use the bundled qdldl")
    import cholespy

    cholespy_file = Path(cholespy.__file__).resolve()
    check(cholespy_file.is_relative_to(site_packages.resolve()),
          f"cholespy was imported from {cholespy_file}, not the bundled wheel")
    check(cholmod.cholespy is cholespy, "the core does not use the bundled cholespy")
    # Nothing but the packages and their metadata in the site-packages every extension shares
    # (the PyPI cholespy wheels would add bin/, lib/ and include/ with METIS programs).
    installed_tops = sorted(p.name for p in site_packages.iterdir())
    stray = [name for name in installed_tops
             if not (name.endswith(".dist-info") or name.split(".")[0] in
                     ("scipy", "qdldl", "cholespy", "threadpoolctl"))]
    check(not stray, f"unexpected top-level names in {site_packages}: {stray}")
    print("site-packages:", installed_tops)
    # The batch runner is not in the extension: `blender -c liedt batch` says so in one line.
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = cli.main(["batch", "--help"])
    check(code == 2 and err.getvalue().strip() == cli.BATCH_MISSING,
          f"`liedt batch` in the extension: exit {code}, stderr {err.getvalue()!r}")
    check(importlib.util.find_spec(f"{ADDON_MODULE}.batch") is None, "batch/ was installed")
    # The bundled CHOLMOD works in Blender's Python (meshes this small use qdldl by default).
    import scipy.sparse as sp

    A = sp.diags([-1.0, 2.5, -1.0], [-1, 0, 1], shape=(50, 50), format="csc")
    b = np.arange(100.0).reshape(50, 2)
    x = factorisations.factorise(A, "cholmod").solve(np.asfortranarray(b))
    error = np.abs(A @ x - b).max()
    check(error < 1e-9, f"the bundled CHOLMOD's solve is off by {error}")
    print(f"scipy {scipy.__version__} from {scipy_file}")

    # Target = source rest: the transferred pose must be the source pose itself.
    data = np.load(data_path)
    verts, faces = data["verts"].astype(np.float64), data["faces"].tolist()
    rest, posed = verts[0, 0], verts[0, 3]

    def add_mesh(name, positions):
        mesh = bpy.data.meshes.new(name)
        mesh.from_pydata(positions.tolist(), [], faces)
        obj = bpy.data.objects.new(name, mesh)
        bpy.context.scene.collection.objects.link(obj)
        return obj

    add_mesh("source_rest", rest)
    add_mesh("source_pose", posed)
    add_mesh("target", rest)
    existing = set(bpy.data.objects)
    result = bpy.ops.liedt.transfer_pose(source_rest="source_rest", source_pose="source_pose",
                                         target="target", output="NEW_OBJECT")
    check(result == {"FINISHED"}, f"liedt.transfer_pose returned {result}")
    created = [obj for obj in bpy.data.objects if obj not in existing]
    check(len(created) == 1, f"expected one new object, got {[o.name for o in created]}")
    got = np.array([v.co[:] for v in created[0].data.vertices])
    error = np.abs(got - posed).max()
    check(error < 1e-5, f"target = source rest should give the source pose; max error {error} m")
    print(f"transfer_pose max error {error:.2e} m")

    repo_index = [r.module for r in bpy.context.preferences.extensions.repos].index(REPO_MODULE)
    result = bpy.ops.extensions.package_uninstall(repo_index=repo_index, pkg_id=EXTENSION_ID)
    check(result == {"FINISHED"}, f"package_uninstall returned {result}")
    check(ADDON_MODULE not in bpy.context.preferences.addons, "still enabled after uninstall")
    check(not hasattr(bpy.types, "LIEDT_OT_transfer_pose"), "operator still registered")
    check(cli._cli_handle is None, "`blender -c liedt` still registered after uninstall")
    check(not (repo_dir / EXTENSION_ID).exists(), "extension folder left after uninstall")
    # Blender keeps its own bookkeeping (compatibility cache, repository index); nothing else may
    # stay.
    new_files = files_under(user_resources) - before
    bookkeeping = {p for p in new_files
                   if p.startswith("extensions/.cache/") or "/.blender_ext/" in p}
    leftovers = sorted(new_files - bookkeeping)
    check(not leftovers, f"files left after uninstall: {leftovers[:10]} ({len(leftovers)} in all)")
    check(not any(EXTENSION_ID in p or "scipy" in p for p in bookkeeping),
          f"bookkeeping names the extension: {sorted(bookkeeping)}")
    print("left by Blender's own bookkeeping:", sorted(bookkeeping))
    print("INSTALL_CHECK_OK", flush=True)


if __name__ == "__main__":
    # os._exit in both cases, after all work is done: the bpy 4.2 / 4.5 modules break in the
    # interpreter's exit once an add-on registered a property with a Python callback (see
    # liedt_addon.cli.BPY_EXIT_BROKEN; this script cannot import liedt_addon from the checkout).
    status = 0
    try:
        main(*sys.argv[1:3])
    except BaseException:  # noqa: BLE001 - any failure, including SystemExit from Blender code
        traceback.print_exc()
        status = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
