# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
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


class _RawDiskWithRoom:
    """The raw side of a buffered file on a disk that fills up after ``room`` bytes: the buffer
    keeps what the disk refused, so closing the file fails again (as a real full disk does)."""

    def __init__(self, fd, room, buffer_size):
        import io

        class Raw(io.RawIOBase):
            def writable(self):
                return True

            def seekable(self):
                return True

            def seek(self, offset, whence=0):
                return os.lseek(fd, offset, whence)

            def fileno(self):
                return fd

            def write(self, data):
                nonlocal room
                if len(data) > room:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                room -= len(data)
                return os.write(fd, data)

            def close(self):
                if not self.closed:
                    os.close(fd)
                super().close()

        self.file = io.BufferedWriter(Raw(), buffer_size=buffer_size)


def fill_buffered_disk_after(monkeypatch, room, buffer_size=64):
    """Files opened by ``os.fdopen`` are buffered (``buffer_size`` bytes) and their disk fills
    after ``room`` bytes."""
    monkeypatch.setattr(os, "fdopen",
                        lambda fd, mode: _RawDiskWithRoom(fd, room, buffer_size).file)
