# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Expanding a job into (clip x target) tasks, their input hashes, and their placement on workers.

Placement is what makes a batch faster than a loop of bakes: the solve's factorisation depends on
the target only, so every task of one target is sent to the same worker (a loose restriction:
if that worker dies or is overloaded the scheduler may still run them elsewhere), where the
prepared transfer is cached (worker.py). Each task stays a separate Dask task, so retries,
progress and the journal are per bake, and a killed worker costs only the task it was running.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass

from .jobfile import OUTPUT_FORMATS, Clip, Job, Target

# Bump when the meaning of an output changes, so re-runs redo everything.
SCHEMA = "liedt-batch-1"


@dataclass(frozen=True)
class Task:
    id: str  # "<clip>@<target>"
    clip: Clip
    target: Target
    output: str  # absolute path
    method: str
    strength: float
    key_prefix: str
    joint_aware: bool
    clip_key: str  # worker cache key of the evaluated clip (its spec and file contents)
    target_key: str  # worker cache key of the prepared transfer (target, method, joint-aware)
    input_key: str  # everything the output depends on: the journal's skip test

    @property
    def format(self):
        return OUTPUT_FORMATS[os.path.splitext(self.output)[1].lower()]


class FileHasher:
    """Content hashes of input files, each file read once per run."""

    def __init__(self):
        self._memo = {}

    def __call__(self, path):
        st = os.stat(path)
        stamp = (path, st.st_size, st.st_mtime_ns)
        if stamp not in self._memo:
            h = hashlib.blake2b(digest_size=16)
            with open(path, "rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    h.update(block)
            self._memo[stamp] = h.hexdigest()
        return self._memo[stamp]


def _digest(*parts):
    return hashlib.blake2b(json.dumps(parts, sort_keys=True).encode(), digest_size=16).hexdigest()


def _spec(entry, hasher):
    fields = dataclasses.asdict(entry)
    # Paths and contents: moving the whole job folder changes the paths, and so re-runs; an edited
    # file changes its hash.
    return fields, [hasher(p) for p in entry.files]


def expand(job: Job, clips, hasher=None) -> list[Task]:
    """Tasks in target-major order for the (resolved) clips and the job's targets."""
    hasher = hasher or FileHasher()
    out = job.output
    clip_keys = {c.name: _digest(SCHEMA, *_spec(c, hasher)) for c in clips}
    tasks = []
    for target in job.targets:
        target_key = _digest(SCHEMA, *_spec(target, hasher), out.method, out.joint_aware)
        for clip in clips:
            path = out.path(clip.name, target.name)
            options = [out.method, out.strength, out.joint_aware,
                       out.key_prefix if path.endswith(".blend") else ""]
            input_key = _digest(SCHEMA, clip_keys[clip.name], target_key, options, path)
            tasks.append(Task(f"{clip.name}@{target.name}", clip, target, path, out.method,
                              out.strength, out.key_prefix, out.joint_aware, clip_keys[clip.name],
                              target_key,
                              input_key))
    return tasks


def place(tasks: list[Task], workers: list[str]) -> dict[str, str]:
    """Preferred worker of each task id: all tasks of a target on one worker, targets spread so
    that workers get about the same number of tasks. With fewer targets than workers a target's
    clips are split over several workers (each then factorises it: parallelism needs that)."""
    if not workers:
        return {}
    by_target = {}
    for task in tasks:
        by_target.setdefault(task.target_key, []).append(task)
    parts_per_target = max(1, len(workers) // max(1, len(by_target)))
    groups = []
    for group in by_target.values():
        parts = min(parts_per_target, len(group))
        size = -(-len(group) // parts)
        groups += [group[i:i + size] for i in range(0, len(group), size)]
    load = dict.fromkeys(workers, 0)
    placement = {}
    for group in sorted(groups, key=len, reverse=True):  # largest first onto the least loaded
        worker = min(workers, key=lambda w: (load[w], workers.index(w)))
        load[worker] += len(group)
        for task in group:
            placement[task.id] = worker
    return placement
