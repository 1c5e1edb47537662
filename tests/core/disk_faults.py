"""A disk that fills up, for the PC2 tests of the core and the bake tests of the Blender layer."""

import errno
import os


class DiskWithRoom:
    """A file object whose disk fills up after ``room`` bytes (ENOSPC, as a full disk raises)."""

    def __init__(self, file, room):
        self._file, self._room = file, room

    def write(self, data):
        if len(data) > self._room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._room -= len(data)
        return self._file.write(data)

    def __getattr__(self, name):
        return getattr(self._file, name)


def fill_disk_after(monkeypatch, room):
    """Files opened by ``os.fdopen`` (as the PC2 writer opens its own) fill the disk after
    ``room`` bytes."""
    real_fdopen = os.fdopen
    monkeypatch.setattr(os, "fdopen", lambda fd, mode: DiskWithRoom(real_fdopen(fd, mode), room))
