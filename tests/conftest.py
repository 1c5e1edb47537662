# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The test runs' side of the bpy exit workaround (liedt_addon.cli.BPY_EXIT_BROKEN says which bpy
modules break in the interpreter's exit, and why): pytest's status is handed to ``cli.leave``
after pytest has reported everything (the last ``pytest_unconfigure``). On bpy 5.x, and in runs
that never import bpy, the run ends the ordinary way."""

import pytest

_status = {}


def pytest_sessionfinish(session, exitstatus):
    _status["code"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    from liedt_addon import cli

    if "code" in _status and cli.bpy_exit_is_broken():
        cli.leave(_status["code"])
