# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""PC2 point-cache reader/writer: exact byte layout, round trip, atomic writes, bad input."""

import os
import stat
import struct

import numpy as np
import pytest
from disk_faults import fill_buffered_disk_after, fill_disk_after

from liedt_addon.core import pc2


def test_byte_layout_matches_the_pc2_specification(tmp_path):
    samples = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3) * 0.5 - 1.0
    path = tmp_path / "a.pc2"
    pc2.write_pc2(path, samples, start_frame=7.0, sample_rate=1.0)
    raw = path.read_bytes()
    # Header written out by hand from the format description, not with the module's struct.
    expected_header = (
        b"POINTCACHE2\x00"
        + (1).to_bytes(4, "little")
        + (3).to_bytes(4, "little")
        + struct.pack("<f", 7.0)
        + struct.pack("<f", 1.0)
        + (2).to_bytes(4, "little")
    )
    assert raw[:32] == expected_header
    assert len(raw) == 32 + 2 * 3 * 3 * 4
    body = struct.unpack("<18f", raw[32:])
    assert body == tuple(float(v) for v in samples.ravel())


def test_round_trip_float32_exact_and_header(tmp_path):
    rng = np.random.default_rng(0)
    samples = rng.normal(size=(5, 11, 3))  # float64 in: stored as float32
    path = pc2.write_pc2(tmp_path / "r.pc2", samples, start_frame=-3.0, sample_rate=0.5)
    read, header = pc2.read_pc2(path)
    assert read.dtype == np.float32 and read.shape == (5, 11, 3)
    np.testing.assert_array_equal(read, samples.astype(np.float32))
    assert header == pc2.PC2Header(11, -3.0, 0.5, 5)
    assert pc2.read_pc2_header(path) == header


def test_single_sample_2d_input(tmp_path):
    one = np.ones((4, 3))
    read, header = pc2.read_pc2(pc2.write_pc2(tmp_path / "one.pc2", one))
    assert header.num_samples == 1
    np.testing.assert_array_equal(read[0], one)


def test_streaming_writer_appends_batches_and_counts_samples(tmp_path):
    rng = np.random.default_rng(1)
    batches = [rng.normal(size=(k, 6, 3)).astype(np.float32) for k in (3, 1, 4)]
    path = tmp_path / "s.pc2"
    with pc2.PC2Writer(path, 6, start_frame=1.0) as writer:
        for batch in batches:
            assert not path.exists()  # nothing visible until the file is complete
            writer.write(batch)
    read, header = pc2.read_pc2(path)
    assert header.num_samples == 8
    np.testing.assert_array_equal(read, np.concatenate(batches))


def test_failed_write_leaves_existing_file_untouched_and_no_temp_files(tmp_path):
    path = tmp_path / "keep.pc2"
    path.write_bytes(b"old content")
    with pytest.raises(pc2.PC2Error, match="NaN"):
        pc2.write_pc2(path, np.full((2, 3, 3), np.nan))
    with pytest.raises(pc2.PC2Error, match="shape"), pc2.PC2Writer(path, 3) as writer:
        writer.write(np.zeros((2, 4, 3)))
    with pytest.raises(RuntimeError), pc2.PC2Writer(path, 3) as writer:
        writer.write(np.zeros((2, 3, 3)))
        raise RuntimeError("interrupted")
    assert path.read_bytes() == b"old content"
    assert sorted(os.listdir(tmp_path)) == ["keep.pc2"]


def test_overwrites_existing_file_on_success(tmp_path):
    path = tmp_path / "over.pc2"
    path.write_bytes(b"old")
    pc2.write_pc2(path, np.zeros((1, 2, 3)))
    assert pc2.read_pc2_header(path).num_points == 2


@pytest.mark.parametrize("umask", [0o022, 0o027, 0o002])
def test_written_file_gets_the_umask_mode_like_every_other_output(tmp_path, umask):
    previous = os.umask(umask)
    try:
        path = pc2.write_pc2(tmp_path / f"mode{umask:o}.pc2", np.zeros((1, 2, 3)))
        plain = tmp_path / "plain.txt"
        plain.write_text("reference")  # what open() gives any other written file
    finally:
        os.umask(previous)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o666 & ~umask
    assert stat.S_IMODE(os.stat(path).st_mode) == stat.S_IMODE(os.stat(plain).st_mode)


@pytest.mark.parametrize("kind", ["missing_folder", "folder_is_file", "path_is_folder", "empty"])
def test_unwritable_paths_are_rejected_before_anything_is_created(tmp_path, kind):
    blocker = tmp_path / "plain_file"
    blocker.write_bytes(b"")
    path = {
        "missing_folder": tmp_path / "no" / "such" / "dir" / "x.pc2",
        "folder_is_file": blocker / "x.pc2",
        "path_is_folder": tmp_path,
        "empty": "",
    }[kind]
    with pytest.raises(pc2.PC2Error):
        pc2.check_writable(path)
    with pytest.raises(pc2.PC2Error):
        pc2.PC2Writer(path, 3)
    assert sorted(os.listdir(tmp_path)) == ["plain_file"]


def test_errors_are_liedt_errors(tmp_path):
    from liedt_addon.core.errors import LiedtError

    assert issubclass(pc2.PC2Error, LiedtError)
    with pytest.raises(ValueError):
        pc2.check_writable(tmp_path / "missing" / "x.pc2")


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda raw: b"POINTCACHE3\x00" + raw[12:], "signature"),
        (lambda raw: raw[:12] + (2).to_bytes(4, "little") + raw[16:], "version"),
        (lambda raw: raw[:-4], "truncated"),
        (lambda raw: raw[:20], "header"),
    ],
)
def test_reader_rejects_corrupt_files(tmp_path, mutate, message):
    good = pc2.write_pc2(tmp_path / "good.pc2", np.zeros((2, 3, 3)))
    bad = tmp_path / "bad.pc2"
    with open(good, "rb") as f:
        bad.write_bytes(mutate(f.read()))
    with pytest.raises(pc2.PC2Error, match=message):
        pc2.read_pc2(bad)


def test_writer_rejects_bad_parameters(tmp_path):
    with pytest.raises(pc2.PC2Error):
        pc2.PC2Writer(tmp_path / "x.pc2", 0)
    with pytest.raises(pc2.PC2Error):
        pc2.PC2Writer(tmp_path / "x.pc2", 3, sample_rate=0.0)
    with pytest.raises(pc2.PC2Error):
        pc2.write_pc2(tmp_path / "x.pc2", np.zeros((2, 3, 2)))
    assert os.listdir(tmp_path) == []


def test_full_disk_is_a_pc2_error_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    path = tmp_path / "keep.pc2"
    path.write_bytes(b"old content")
    fill_disk_after(monkeypatch, 100)
    writer = pc2.PC2Writer(path, 3)
    writer.write(np.zeros((1, 3, 3)))  # 36 bytes after the 32-byte header still fit
    with pytest.raises(pc2.PC2Error, match="could not write PC2 file .*No space left on device"):
        writer.write(np.zeros((2, 3, 3)))
    assert path.read_bytes() == b"old content"
    assert sorted(os.listdir(tmp_path)) == ["keep.pc2"]


def test_a_full_disk_under_a_buffered_file_is_one_pc2_error(tmp_path, monkeypatch):
    # The buffer holds what the disk refused: closing the file in abort() fails the same way, and
    # must not replace the one PC2Error by a second OSError.
    fill_buffered_disk_after(monkeypatch, 100)
    writer = pc2.PC2Writer(tmp_path / "b.pc2", 3)
    with pytest.raises(pc2.PC2Error, match="could not write PC2 file .*No space left on device"):
        for _ in range(10):
            writer.write(np.zeros((1, 3, 3)))
        writer.close()
    assert os.listdir(tmp_path) == []
    writer.abort()  # again: nothing left to do, nothing raised
