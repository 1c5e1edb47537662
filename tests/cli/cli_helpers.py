# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The command run as a user runs it (a module of its own: several test folders have a conftest)."""

import os
import subprocess
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


def run_liedt(args, cwd, *, as_set_up=False, drop_file_rights=False, timeout=300):
    """``python -m liedt_addon ARGS`` with this venv's Python, from ``cwd``.

    The child sees this checkout through PYTHONPATH, or, with ``as_set_up``, only as the README
    sets it up (the Makefile's liedt-checkout.pth in the venv, no PYTHONPATH). With
    ``drop_file_rights`` it runs without the capabilities that let root write anywhere, so that
    permission bits apply as they do for every other user."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    if not as_set_up:
        env["PYTHONPATH"] = str(REPO_ROOT)
    command = [sys.executable, "-m", "liedt_addon", *map(str, args)]
    if drop_file_rights and os.geteuid() == 0:
        command = ["setpriv", "--bounding-set=-dac_override,-dac_read_search,-fowner", "--",
                   *command]
    return subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)


def imported_checkout(cwd):
    """The folder ``liedt_addon`` is imported from by this venv's Python set up as the README
    says (no PYTHONPATH), from ``cwd``; None if it is not importable."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    probe = ("import importlib.util, pathlib; s = importlib.util.find_spec('liedt_addon'); "
             "print(pathlib.Path(s.origin).resolve().parents[1] if s else '')")
    out = subprocess.run([sys.executable, "-c", probe], cwd=cwd, env=env, capture_output=True,
                         text=True, check=True).stdout.strip()
    return Path(out) if out else None
