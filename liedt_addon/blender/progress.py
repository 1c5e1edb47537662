"""Progress of a long operator: the window manager's progress in the UI, numbered lines on stdout
in background mode. A context manager, so the UI progress ends on every path out."""

import bpy


class Progress:
    def __init__(self, context, total, title, background=None):
        self.total = max(int(total), 1)
        self.title = title
        self.background = bpy.app.background if background is None else background
        self.wm = context.window_manager if context.window is not None else None
        if self.background:
            print(f"liedt: {title}: 0/{self.total}", flush=True)
        elif self.wm is not None:
            self.wm.progress_begin(0, self.total)

    def update(self, done, detail=""):
        if self.background:
            suffix = f" {detail}" if detail else ""
            print(f"liedt: {self.title}: {done}/{self.total}{suffix}", flush=True)
        elif self.wm is not None:
            self.wm.progress_update(done)

    def end(self):
        if not self.background and self.wm is not None:
            self.wm.progress_end()

    def __enter__(self):
        return self

    def __exit__(self, *_exc):
        self.end()
        return False
