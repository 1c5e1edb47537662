# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Which source shape keys to transfer and on which base: relative keys are transferred onto the
target's transfer of their base (or an existing target key of the same name), bases first."""

import fnmatch
from dataclasses import dataclass

from ..checks import InputError


@dataclass
class KeyJob:
    source_key: object          # source ShapeKey
    base_source: object         # source ShapeKey it is relative to
    base_target: object         # None: the target's rest; str: a job's source key name;
                                # ShapeKey: an existing target key
    depth: int = -1
    replace: object = None      # existing target ShapeKey to overwrite


def plan_jobs(source, target, pattern, overwrite):
    """One KeyJob per source key matching ``pattern`` (fnmatch patterns separated by commas)."""
    keys = source.data.shape_keys
    if keys is None or len(keys.key_blocks) < 2:
        raise InputError(f"Source '{source.name}' has no shape keys to transfer")
    reference = keys.reference_key
    # fnmatchcase: Blender names are case-sensitive on every platform.
    patterns = [p.strip() for p in pattern.split(",") if p.strip()] or ["*"]
    selected = [kb for kb in keys.key_blocks if kb != reference
                and any(fnmatch.fnmatchcase(kb.name, p) for p in patterns)]
    if not selected:
        raise InputError(f"No shape key of '{source.name}' matches the filter '{pattern}'")
    selected_names = {kb.name for kb in selected}
    target_keys = target.data.shape_keys
    target_blocks = {} if target_keys is None else dict(target_keys.key_blocks.items())
    target_reference = None if target_keys is None else target_keys.reference_key

    jobs = {}
    for kb in selected:
        relative = kb.relative_key
        if relative == reference or relative == kb:
            base_target = None
        elif relative.name in selected_names:
            base_target = relative.name
        elif relative.name in target_blocks:
            base_target = target_blocks[relative.name]
        else:
            raise InputError(
                f"Shape key '{kb.name}' is relative to '{relative.name}', which the filter "
                f"'{pattern}' leaves out and the target does not have: include it")
        existing = target_blocks.get(kb.name)
        replace = existing if overwrite and existing not in (None, target_reference) else None
        base_source = reference if base_target is None else relative
        jobs[kb.name] = KeyJob(kb, base_source, base_target, replace=replace)
    for name in jobs:
        _depth(jobs, name, set())
    return list(jobs.values())


def _depth(jobs, name, visiting):
    job = jobs[name]
    if job.depth >= 0:
        return job.depth
    if not isinstance(job.base_target, str):
        job.depth = 0
        return 0
    if name in visiting:
        raise InputError(f"The relative keys of shape key '{name}' form a cycle")
    visiting.add(name)
    job.depth = _depth(jobs, job.base_target, visiting) + 1
    return job.depth


def groups(jobs):
    """Jobs grouped by base key, shallow bases first, so each group's base is solved before it."""
    grouped = {}
    for job in sorted(jobs, key=lambda j: j.depth):
        base = job.base_target
        key = ("rest",) if base is None else (("job", base) if isinstance(base, str)
                                               else ("target", base.name))
        grouped.setdefault((job.depth, key, job.base_source.name), []).append(job)
    return list(grouped.values())
