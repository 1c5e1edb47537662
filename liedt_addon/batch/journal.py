# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The job journal: one JSON record per finished or failed task, in the output folder.

Records are appended one line at a time (flushed and fsynced), so a crash loses at most the line
being written, and a torn last line is ignored on reading; at the start of a run the journal is
compacted (last record per task) into a temporary file renamed over it. A lock file keeps two runs
from sharing an output folder. Only the runner (the Dask client) writes here: workers return their
records as task results, so each task has exactly one record per run however often Dask ran it.
"""

from __future__ import annotations

import fcntl
import json
import os
import tempfile

JOURNAL_NAME = "liedt_batch_journal.jsonl"
LOCK_NAME = ".liedt_batch.lock"
TEMP_PREFIX = ".liedt_"  # temporary outputs (pc2.PC2Writer, scene_io) start with this


class JournalBusy(Exception):
    """Another run holds the output folder's lock."""


class Journal:
    def __init__(self, folder):
        self.folder = folder
        self.path = os.path.join(folder, JOURNAL_NAME)
        self._lock = None
        self._file = None

    def __enter__(self):
        os.makedirs(self.folder, exist_ok=True)
        self._lock = open(os.path.join(self.folder, LOCK_NAME), "a")
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            self._lock = None
            raise JournalBusy(f"another liedt batch is running on '{self.folder}'") from None
        self.records = self._read()
        self._compact()
        self._file = open(self.path, "a", encoding="utf-8")
        return self

    def __exit__(self, *exc):
        if self._file is not None:
            self._file.close()
        if self._lock is not None:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
        return False

    def _read(self):
        records = {}
        if not os.path.exists(self.path):
            return records
        with open(self.path, encoding="utf-8") as f:
            for line in f:
                try:
                    record = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a line torn by a crash
                if isinstance(record, dict) and "task" in record:
                    records[record["task"]] = record
        return records

    def _compact(self):
        fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, suffix=".jsonl.tmp", dir=self.folder)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            for record in self.records.values():
                f.write(json.dumps(record, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)

    def append(self, record):
        self.records[record["task"]] = record
        self._file.write(json.dumps(record, sort_keys=True) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def is_done(self, task):
        """True when the last record of ``task`` is a success for the same inputs and its output
        is still the file that run wrote (same size and modification time)."""
        record = self.records.get(task.id)
        if not record or record.get("status") != "done" or record.get("key") != task.input_key:
            return False
        try:
            st = os.stat(task.output)
        except OSError:
            return False
        return st.st_size == record.get("size") and st.st_mtime_ns == record.get("mtime_ns")


def remove_stale_temporaries(folders):
    """Temporary outputs left by a killed worker (only while this run holds the lock)."""
    removed = 0
    for folder in folders:
        if not os.path.isdir(folder):
            continue
        for name in os.listdir(folder):
            if name.startswith(TEMP_PREFIX) and ".tmp" in name:
                try:
                    os.unlink(os.path.join(folder, name))
                    removed += 1
                except OSError:
                    pass
    return removed
