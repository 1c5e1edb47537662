# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""PC2 point-cache files (the format Blender's Mesh Cache modifier reads), pure numpy.

Layout (little-endian): 12-byte signature b"POINTCACHE2\\0", int32 version (1), int32 number of
points, float32 start frame, float32 sample rate, int32 number of samples, then
num_samples * num_points * 3 float32 positions, sample after sample.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import struct
import tempfile
from typing import NamedTuple

import numpy as np

from .errors import LiedtError

SIGNATURE = b"POINTCACHE2\0"
VERSION = 1
_HEADER = struct.Struct("<12siiffi")
HEADER_SIZE = _HEADER.size  # 32 bytes


class PC2Error(LiedtError):
    """A PC2 file cannot be written or read (bad path, bad header, truncated data, bad shape)."""


class PC2Header(NamedTuple):
    num_points: int
    start_frame: float
    sample_rate: float
    num_samples: int


def check_writable(path: str | os.PathLike) -> str:
    """Raise PC2Error unless a file can be created at ``path``; return the absolute path.

    Called before any expensive work so that a bake never runs only to fail at the end. It
    really creates (and removes) a temporary file in the target directory, because permission
    bits alone do not tell about read-only mounts or ACLs.
    """
    if not str(path):
        raise PC2Error("PC2 file path is empty")
    path = os.path.abspath(os.fspath(path))
    if os.path.isdir(path):
        raise PC2Error(f"PC2 file path is a directory: {path}")
    directory = os.path.dirname(path)
    if not os.path.isdir(directory):
        raise PC2Error(f"PC2 output folder does not exist: {directory}")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise PC2Error(f"PC2 file exists and is not writable: {path}")
    try:
        fd, probe = tempfile.mkstemp(prefix=".liedt_probe_", suffix=".pc2", dir=directory)
    except OSError as exc:
        raise PC2Error(f"PC2 output folder is not writable: {directory} ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)
    return path


def missing_folders(path: str | os.PathLike) -> list[str]:
    """The folders of ``path`` that do not exist yet, outermost first (a cache path may name a
    folder to create, as Blender's own caches do). PC2Error unless they can be created: the
    nearest existing one is probed by really creating (and removing) a folder in it."""
    missing = []
    folder = os.path.dirname(os.path.abspath(os.fspath(path)))
    while not os.path.isdir(folder):
        if os.path.exists(folder):
            raise PC2Error(f"PC2 output folder is a file: {folder}")
        missing.append(folder)
        if os.path.dirname(folder) == folder:
            break
        folder = os.path.dirname(folder)
    if missing:
        try:
            os.rmdir(tempfile.mkdtemp(prefix=".liedt_probe_", dir=folder))
        except OSError as exc:
            raise PC2Error(f"PC2 output folder {missing[-1]} cannot be created in {folder} "
                           f"({exc.strerror})") from None
    return missing[::-1]


def _new_temporary(directory: str) -> tuple[int, str]:
    """Create a new temporary file in ``directory`` with mode 0o666 less the umask, the mode every
    other written file gets (``tempfile.mkstemp`` makes 0o600, which the rename would keep)."""
    for _ in range(100):
        path = os.path.join(directory, f".liedt_{secrets.token_hex(8)}.pc2.tmp")
        try:
            return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), path
        except FileExistsError:
            continue
    raise PC2Error(f"could not create a temporary file in {directory}")


class PC2Writer:
    """Stream samples into a PC2 file; the file appears (atomically) only on successful close.

    Samples go to a temporary file in the destination folder, which is renamed over ``path`` by
    ``close()``. On error (or ``abort()``, or leaving a ``with`` block by an exception) the
    temporary file is removed and any existing file at ``path`` is left untouched.
    """

    def __init__(self, path, num_points: int, start_frame: float = 0.0, sample_rate: float = 1.0):
        num_points = int(num_points)
        if num_points <= 0:
            raise PC2Error(f"PC2 needs at least one point, got {num_points}")
        if not np.isfinite(start_frame) or not np.isfinite(sample_rate) or sample_rate <= 0:
            raise PC2Error(
                f"PC2 start frame and sample rate must be finite (rate > 0), "
                f"got {start_frame}, {sample_rate}"
            )
        self.path = check_writable(path)
        self.num_points = num_points
        self.start_frame = float(start_frame)
        self.sample_rate = float(sample_rate)
        self.num_samples = 0
        fd, self._tmp_path = _new_temporary(os.path.dirname(self.path))
        self._file = os.fdopen(fd, "wb")
        self._file.write(self._header())

    def _header(self) -> bytes:
        return _HEADER.pack(
            SIGNATURE, VERSION, self.num_points, self.start_frame, self.sample_rate,
            self.num_samples,
        )

    def write(self, samples) -> None:
        """Append one sample (V,3) or several (K,V,3); values must be finite."""
        if self._file is None:
            raise PC2Error("PC2 writer is already closed")
        arr = np.asarray(samples)
        if arr.ndim == 2:
            arr = arr[None]
        if arr.ndim != 3 or arr.shape[1:] != (self.num_points, 3):
            self.abort()
            raise PC2Error(
                f"PC2 samples must have shape (K, {self.num_points}, 3), got {np.shape(samples)}"
            )
        arr = np.ascontiguousarray(arr, dtype="<f4")
        if not np.isfinite(arr).all():
            self.abort()
            raise PC2Error("PC2 samples contain NaN or infinite values")
        try:
            self._file.write(arr.tobytes())
        except OSError as exc:  # a full disk, a lost network share: no partial file is left
            self.abort()
            raise PC2Error(f"could not write PC2 file {self.path}: {exc.strerror or exc}") from None
        self.num_samples += arr.shape[0]

    def close(self) -> str:
        """Finish the header, flush to disk and rename into place; return the final path."""
        if self._file is None:
            raise PC2Error("PC2 writer is already closed")
        try:
            self._file.seek(0)
            self._file.write(self._header())
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            self._file = None
            os.replace(self._tmp_path, self.path)
        except OSError as exc:
            self.abort()
            raise PC2Error(f"could not write PC2 file {self.path}: {exc.strerror or exc}") from None
        return self.path

    def abort(self) -> None:
        """Drop the temporary file; leave ``path`` as it was. Never raises for the file itself:
        closing a buffered file flushes it, which fails again on the disk that filled up."""
        file, self._file = self._file, None
        if file is not None:
            try:
                file.close()
            except OSError:
                pass  # the data is being dropped anyway
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self._tmp_path)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def write_pc2(path, samples, start_frame: float = 0.0, sample_rate: float = 1.0) -> str:
    """Write samples (K,V,3) (or one (V,3)) as a PC2 file, atomically; return the path."""
    arr = np.asarray(samples)
    if arr.ndim not in (2, 3) or arr.shape[-1] != 3:
        raise PC2Error(f"PC2 samples must have shape (K, V, 3) or (V, 3), got {arr.shape}")
    with PC2Writer(path, arr.shape[-2], start_frame, sample_rate) as writer:
        writer.write(arr)
    return writer.path


def read_pc2_header(path) -> PC2Header:
    with open(path, "rb") as f:
        raw = f.read(HEADER_SIZE)
    return _parse_header(raw, path, os.path.getsize(path))


def _parse_header(raw: bytes, path, file_size: int) -> PC2Header:
    if len(raw) < HEADER_SIZE:
        raise PC2Error(f"not a PC2 file (shorter than its header): {path}")
    signature, version, num_points, start, rate, num_samples = _HEADER.unpack(raw[:HEADER_SIZE])
    if signature != SIGNATURE:
        raise PC2Error(f"not a PC2 file (bad signature {signature!r}): {path}")
    if version != VERSION:
        raise PC2Error(f"unsupported PC2 version {version} (expected {VERSION}): {path}")
    if num_points <= 0 or num_samples < 0:
        raise PC2Error(f"corrupt PC2 header ({num_points} points, {num_samples} samples): {path}")
    expected = HEADER_SIZE + num_samples * num_points * 12
    if file_size < expected:
        raise PC2Error(
            f"truncated PC2 file: {file_size} bytes, header announces {expected}: {path}"
        )
    return PC2Header(int(num_points), float(start), float(rate), int(num_samples))


def read_pc2(path) -> tuple[np.ndarray, PC2Header]:
    """Read a PC2 file: (samples float32 (S,V,3), header)."""
    with open(path, "rb") as f:
        data = f.read()
    header = _parse_header(data, path, len(data))
    count = header.num_samples * header.num_points * 3
    samples = np.frombuffer(data, dtype="<f4", count=count, offset=HEADER_SIZE)
    return samples.reshape(header.num_samples, header.num_points, 3).astype(np.float32), header
