# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Run a bench script against two checkouts of the add-on, interleaved, and print medians side by
side: ``before`` is another tree (e.g. ``git -C /work/main archive HEAD | tar -x -C /tmp/main``),
``after`` this one. Each run is a fresh interpreter that imports ``liedt_addon`` from its tree and
prints one JSON object of seconds per scenario (the script's ``--json`` mode)."""

import importlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def add_code_argument(parser):
    parser.add_argument("--code", type=Path, default=REPO,
                        help="tree whose liedt_addon is benchmarked (default: this one)")
    parser.add_argument("--before", type=Path,
                        help="also run against this tree, interleaved, and print before/after")
    parser.add_argument("--after", type=Path, default=REPO,
                        help="with --before: the tree to compare against it (default: this one)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds with --before")
    parser.add_argument("--json", action="store_true", help="print one JSON object of medians")


def use_code(argv):
    """Put the tree named by --code (if any) first on sys.path, before liedt_addon is imported."""
    if "--code" in argv:
        sys.path.insert(0, str(Path(argv[argv.index("--code") + 1]).resolve()))
    else:
        sys.path.insert(0, str(REPO))


def before_core(tree):
    """(``liedt_addon.core`` of another tree imported as ``liedt_before.core``, its temporary
    folder): both cores in one process, so variants can be interleaved call by call."""
    tmp = Path(tempfile.mkdtemp())
    shutil.copytree(Path(tree) / "liedt_addon", tmp / "liedt_before",
                    ignore=shutil.ignore_patterns("blender", "samples", "__pycache__"))
    sys.path.insert(0, str(tmp))
    return importlib.import_module("liedt_before.core"), tmp


def clear_cache():
    """The prepared-transfer cache of whichever tree is benchmarked (called after ``use_code``)."""
    try:
        from liedt_addon.blender import transfer_cache
    except ImportError:  # before the cache had its own module
        from liedt_addon.blender import mesh_io

        mesh_io.clear_cache()
    else:
        transfer_cache.clear()


def run_interleaved(script, argv, before, rounds, after=REPO):
    passthrough = [a for a in argv if a != "--json"]
    for option in ("--before", "--after", "--rounds"):
        if option in passthrough:
            i = passthrough.index(option)
            del passthrough[i:i + 2]
    results = {"before": [], "after": []}
    load = [os.getloadavg()[0]]
    for _ in range(rounds):
        for label, tree in (("before", before), ("after", after)):
            run = subprocess.run([sys.executable, str(script), *passthrough, "--code", str(tree),
                                  "--json"], capture_output=True, text=True, check=True)
            results[label].append(json.loads(run.stdout.strip().splitlines()[-1]))
    load.append(os.getloadavg()[0])
    print(f"# before: {before}  after: {after}  ({rounds} interleaved rounds; median of the "
          f"rounds' medians; load average {load[0]:.2f} -> {load[1]:.2f})")
    print(f"| {'scenario':<46} | before s | after s | after/before |")
    print(f"|{'-' * 48}|----------|---------|--------------|")
    for name in results["after"][0]:
        b = statistics.median(r[name] for r in results["before"] if name in r)
        a = statistics.median(r[name] for r in results["after"])
        print(f"| {name:<46} | {b:8.3f} | {a:7.3f} | {a / b:12.2f} |")
