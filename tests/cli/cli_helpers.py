"""The command run as a user runs it (a module of its own: several test folders have a conftest)."""

import os
import subprocess
import sys


def run_liedt(args, cwd, *, drop_file_rights=False, timeout=300):
    """``python -m liedt_addon ARGS`` with this venv's Python, from ``cwd``, as the README says to
    run it (the venv has the checkout on its path, see the Makefile), without this process's
    PYTHONPATH. ``drop_file_rights`` runs it without the capabilities that let root write
    anywhere, so that permission bits apply as they do for every other user."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    command = [sys.executable, "-m", "liedt_addon", *map(str, args)]
    if drop_file_rights and os.geteuid() == 0:
        command = ["setpriv", "--bounding-set=-dac_override,-dac_read_search,-fowner", "--",
                   *command]
    return subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout, check=False)
