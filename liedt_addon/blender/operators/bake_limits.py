# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""What a bake will need, estimated before its first frame: a clearly impossible request (10^6
frames of a 13.7k-vertex body want 165 GB of PC2 or about 500 GB of shape keys) is refused in one
line instead of running for hours and dying half-way; one that fits but will run for minutes is
announced with its time and the setting that makes it faster."""

import os

from ...core import pc2
from .. import cache_export, checks
from .bake_job import WORKERS

BYTES_PER_POSITION = 12  # float32 x, y, z, in a PC2 sample as in a shape key
# A shape-key frame is held three times: the baked array, the key block, and the undo step's copy.
SHAPE_KEY_COPIES = 3
# Per frame beyond the positions: the key block, its F-curve and three keyframes.
SHAPE_KEY_FRAME_OVERHEAD = 4096


def disk_need(job):
    """Bytes of the PC2 file (its temporary file is the same size until it replaces the old one)."""
    return pc2.HEADER_SIZE + len(job.frames) * job.n_vertices * BYTES_PER_POSITION


def memory_need(job):
    """Peak bytes of the bake's own arrays: the batches in flight (float32 input, float64 result and
    the solve's right-hand side), plus every frame for a shape-key bake."""
    in_flight = (WORKERS + 1) * job.batch_size * job.n_vertices * 3 * (4 + 8 + 8)
    if job.output != "SHAPE_KEYS":
        return in_flight
    per_frame = SHAPE_KEY_COPIES * job.n_vertices * BYTES_PER_POSITION + SHAPE_KEY_FRAME_OVERHEAD
    return in_flight + len(job.frames) * per_frame


def existing_folder(path):
    """The nearest folder of ``path`` that exists (the cache's own may still have to be made)."""
    folder = os.path.dirname(path)
    while not os.path.isdir(folder) and os.path.dirname(folder) != folder:
        folder = os.path.dirname(folder)
    return folder


def check(job):
    """InputError (one line) if the bake cannot fit on the output's disk or in memory."""
    what = f"Baking {len(job.frames)} frames of {job.n_vertices} vertices"
    if job.output == "PC2":
        checks.fits_on_disk(file_need(job), existing_folder(job.path), what)
    elif job.output in cache_export.SUFFIXES:
        checks.fits_on_disk(file_need(job), existing_folder(job.path),
                            f"{what} as {cache_export.article(job.output)} "
                            f"{cache_export.FORMAT_NAMES[job.output]} cache")
    else:
        what += " as shape keys"
    checks.fits_in_memory(memory_need(job), what)


def file_need(job) -> int:
    """Bytes the job's cache file takes (PC2, or an Alembic / USD cache)."""
    if job.output == "PC2":
        return disk_need(job)
    return cache_export.disk_need(len(job.frames), job.inputs.target.data, job.path)


def check_disk_together(jobs):
    """InputError if the cache files of several targets do not fit together: their sizes summed
    per file system (each one may fit alone)."""
    by_device = {}
    for job in jobs:
        if job.output == "PC2" or job.output in cache_export.SUFFIXES:
            folder = existing_folder(job.path)
            need = by_device.setdefault(os.stat(folder).st_dev, [folder, 0, 0])
            need[1] += file_need(job)
            need[2] += 1
    for folder, need, count in by_device.values():
        if count > 1:
            checks.fits_on_disk(need, folder, f"Baking {len(jobs[0].frames)} frames onto "
                                              f"{count} targets")


# Seconds per frame and target triangle of a bake (frame evaluation, transfer and writing; the
# factorisation excluded), Joint-Aware on and off, on the 2-core project machine: a 10,000-frame
# shape-key bake of the 13.7k-vertex body took 198 s with Joint-Aware (bench/bench_bake.py, load
# 2), 0.72 us per triangle; without, about two thirds of that (docs/bake-time.md). Joint-Aware
# adds a second back-substitution and the crease repair to every frame, on the same factor.
SECONDS_PER_TRIANGLE = {True: 0.75e-6, False: 0.5e-6}
# From this estimate on, a bake is announced before its first frame (asked in the panel).
LONG_BAKE_SECONDS = 60.0


def time_need(n_frames, targets):
    """Estimated seconds of a bake of ``n_frames`` onto ``targets``: (triangles, Joint-Aware on)
    per target."""
    return n_frames * sum(n * SECONDS_PER_TRIANGLE[bool(joint)] for n, joint in targets)


def _duration(seconds):
    return f"{seconds / 60:.0f} min" if seconds >= 90 else f"{seconds:.0f} s"


def time_warning(n_frames, targets):
    """The announcement of a bake estimated to run for minutes (None for a shorter one), naming
    the faster setting (Joint-Aware off) when it applies."""
    seconds = time_need(n_frames, targets)
    if seconds < LONG_BAKE_SECONDS:
        return None
    text = f"Baking {n_frames} frames will take about {_duration(seconds)}"
    if any(joint for _n, joint in targets):
        faster = time_need(n_frames, [(n, False) for n, _joint in targets])
        return (f"{text}: with Joint-Aware off (faster, with more creased joints) about "
                f"{_duration(faster)}")
    return f"{text}: bake a shorter frame range to make it faster"


# Blender reads every key of a Key to show a frame and finds each animated key's curve by its name
# among all of them: a frame change with n keyed shape keys on the 13.7k body took 0.16 s at
# n = 2,000 and 0.68 s at 4,000 (bench/bench_bake_time.py --playback, bpy 4.5.17, load 1.7; 5.2 s
# at 10,000 under more load), this times n^2. A shape-key bake whose result would show slower than
# SLOW_FRAME_SECONDS (from about 1,000 frames) says so first.
KEY_PLAYBACK_SECONDS = 4.0e-8
SLOW_FRAME_SECONDS = 1.0 / 24.0


def playback_warning(n_frames, output):
    """The announcement of a shape-key bake whose result will play slowly (None otherwise), with
    the outputs that do not."""
    seconds = KEY_PLAYBACK_SECONDS * n_frames ** 2
    if output != "SHAPE_KEYS" or seconds < SLOW_FRAME_SECONDS:
        return None
    shown = f"{seconds:.1f} s" if seconds >= 0.95 else f"{1000 * seconds:.0f} ms"
    return (f"{n_frames} frames as shape keys will play back slowly (Blender reads every key to "
            f"show a frame: about {shown} per frame); a PC2, Alembic or USD cache plays any "
            f"length at full speed")


def job_time_targets(jobs):
    """(triangles, Joint-Aware per frame) of each job, for :func:`time_warning`."""
    return [(job.inputs.topology.n_triangles,
             job.inputs.joint_aware and job.inputs.method != "offset") for job in jobs]
