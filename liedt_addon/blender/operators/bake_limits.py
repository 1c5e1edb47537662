"""What a bake will need, estimated before its first frame: a clearly impossible request (10^6
frames of a 13.7k-vertex body want 165 GB of PC2 or about 500 GB of shape keys) is refused in one
line instead of running for hours and dying half-way."""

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


def check(job):
    """InputError (one line) if the bake cannot fit on the output's disk or in memory."""
    what = f"Baking {len(job.frames)} frames of {job.n_vertices} vertices"
    if job.output == "PC2":
        checks.fits_on_disk(disk_need(job), os.path.dirname(job.path), what)
    elif job.output in cache_export.SUFFIXES:
        checks.fits_on_disk(cache_export.disk_need(len(job.frames), job.inputs.target.data,
                                                   job.path),
                            os.path.dirname(job.path),
                            f"{what} as {cache_export.article(job.output)} "
                            f"{cache_export.FORMAT_NAMES[job.output]} cache")
    else:
        what += " as shape keys"
    checks.fits_in_memory(memory_need(job), what)
