# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Progress of a long operator: the window manager's progress in the UI, numbered lines on stdout
in background mode. A context manager, so the UI progress ends on every path out.

:meth:`Progress.stage` is the core's ``progress(stage, fraction)`` callback (``Transfer``'s setup:
assembly, factorisation, placement, frames): each stage is shown with the time elapsed since the
operator started, so a long factorisation is never silent.
"""

import time

import bpy


class Progress:
    def __init__(self, context, total, title, background=None, counted=True):
        """``counted``: False for a progress made only of core stages (no numbered lines)."""
        self.total = max(int(total), 1)
        self.counted = counted
        self.title = title
        self.background = bpy.app.background if background is None else background
        self.wm = context.window_manager if context.window is not None else None
        self.started = time.perf_counter()
        self.done = 0
        if self.background:
            if counted:
                print(f"liedt: {title}: 0/{self.total}", flush=True)
        elif self.wm is not None:
            self.wm.progress_begin(0, self.total)

    def elapsed(self):
        return time.perf_counter() - self.started

    def update(self, done, detail=""):
        self.done = done
        if self.background:
            suffix = f" {detail}" if detail else ""
            print(f"liedt: {self.title}: {done}/{self.total}{suffix}", flush=True)
        elif self.wm is not None:
            self.wm.progress_update(done)

    def stage(self, name, fraction):
        """Core setup stage ``name`` starting, ``fraction`` of the setup done: shown inside the
        current step (the UI's progress moves within it; background mode prints one line)."""
        if self.background:
            print(f"liedt: {self.title}: {name} ({self.elapsed():.2f} s)", flush=True)
        elif self.wm is not None:
            self.wm.progress_update(self.done + min(max(float(fraction), 0.0), 1.0))

    def end(self):
        if not self.background and self.wm is not None:
            self.wm.progress_end()

    def __enter__(self):
        return self

    def __exit__(self, *_exc):
        self.end()
        return False
