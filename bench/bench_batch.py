# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Throughput of `liedt batch` (bakes per minute) against today's shell loop of `liedt bake`.

The job: 3 clips (frame ranges of the animated low-res Anny body 'Src') x 4 targets (T1..T4), all
in one .blend so that the shell loop's `python -m liedt_addon bake --blend ...` can run each pair.
Variants, run interleaved for --rounds rounds, medians reported, every run end to end (Python and
bpy start-up, pre-flight and cluster start included):

  shell loop      one `python -m liedt_addon bake` process per (clip, target), one after another
  batch 1 worker  `python -m liedt_addon batch --workers 1 --force`
  batch 2 workers `... --workers 2 --force` (tasks of a target placed on one worker)
  no affinity     `... --workers 2 --force --no-affinity` (the scheduler places tasks freely)

Run with the batch environment:
    .venv-bpy45/bin/python bench/bench_batch.py [--rounds 3] [--bodies low|full]
    .venv-bpy45/bin/python bench/bench_batch.py --smoke   # 1 clip, 1 target, 2 variants (tests)
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "batch"))

import batch_job

CLIPS = {"c1": (1, 24), "c2": (25, 48), "c3": (49, 72)}
TARGETS = {"t1": "T1", "t2": "T2", "t3": "T3", "t4": "T4"}


BODIES = {"low": "anny_lowres_1229v.npz", "full": "anny_full_13718v.npz"}


def build(folder, bodies):
    verts, faces = batch_job.anny(batch_job.DATA.parent / BODIES[bodies])
    batch_job.new_scene(72)
    batch_job._animated_source(verts, faces, 72)
    for i, name in enumerate(TARGETS.values(), 1):
        batch_job._mesh_object(name, verts[i, 0], faces)
    batch_job.save_blend(folder / "all.blend")
    batch_job.new_scene()
    lines = ["[output]", 'folder = "out"', 'name = "{target}/{clip}.pc2"', ""]
    for clip, (first, last) in CLIPS.items():
        lines += ["[[clip]]", f'name = "{clip}"', 'blend = "all.blend"', 'object = "Src"',
                  f"frames = [{first}, {last}]", ""]
    for target, obj in TARGETS.items():
        lines += ["[[target]]", f'name = "{target}"', 'blend = "all.blend"',
                  f'object = "{obj}"', ""]
    (folder / "job.toml").write_text("\n".join(lines))


def env():
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT)
    return e


def shell_loop(folder):
    out = folder / "loop"
    out.mkdir(exist_ok=True)
    for clip, (first, last) in CLIPS.items():
        for target, obj in TARGETS.items():
            subprocess.run([sys.executable, "-m", "liedt_addon", "bake", "--blend",
                            str(folder / "all.blend"), "--source", "Src", "--target", obj,
                            "--frame-start", str(first), "--frame-end", str(last), "--output",
                            str(out / f"{target}_{clip}.pc2"), "--overwrite"],
                           cwd=ROOT, env=env(), check=True, capture_output=True)


def batch(folder, *args):
    result = subprocess.run([sys.executable, "-m", "liedt_addon", "batch",
                             str(folder / "job.toml"), "--force", *args],
                            cwd=ROOT, env=env(), check=True, capture_output=True, text=True)
    records = [json.loads(line) for line in
               (folder / "out" / "liedt_batch_journal.jsonl").read_text().splitlines()
               ][-len(CLIPS) * len(TARGETS):]
    match = re.search(r"tasks ran in ([0-9.]+) s", result.stdout)
    return sum(r["factorised"] for r in records), float(match.group(1))


VARIANTS = {
    "shell loop (1 process per bake)": shell_loop,
    "batch, 1 worker": lambda f: batch(f, "--workers", "1"),
    "batch, 2 workers": lambda f: batch(f, "--workers", "2"),
    "batch, 2 workers, no affinity": lambda f: batch(f, "--workers", "2", "--no-affinity"),
}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--bodies", choices=sorted(BODIES), default="low",
                        help="low: the 1229-vertex bodies (default); full: 13718 vertices")
    parser.add_argument("--smoke", action="store_true",
                        help="one clip onto one target, one round, the shell loop and one worker "
                             "(the test suite's run)")
    args = parser.parse_args()
    if args.smoke:
        global CLIPS, TARGETS, VARIANTS
        args.rounds = 1
        CLIPS, TARGETS = {"c1": CLIPS["c1"]}, {"t1": TARGETS["t1"]}
        VARIANTS = {k: v for k, v in VARIANTS.items() if k in (
            "shell loop (1 process per bake)", "batch, 1 worker")}
    n_bakes = len(CLIPS) * len(TARGETS)
    times, factorised = collections.defaultdict(list), collections.defaultdict(list)
    task_times = collections.defaultdict(list)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        build(folder, args.bodies)
        load_before = os.getloadavg()
        for _ in range(args.rounds):
            for name, run in VARIANTS.items():
                tic = time.perf_counter()
                count = run(folder)
                times[name].append(time.perf_counter() - tic)
                if count is not None:
                    factorised[name].append(count[0])
                    task_times[name].append(count[1])
        load_after = os.getloadavg()
    loop = statistics.median(times["shell loop (1 process per bake)"])
    print(f"liedt batch throughput: {len(CLIPS)} clips x {len(TARGETS)} targets = {n_bakes} bakes "
          f"of 24 frames, {BODIES[args.bodies]} bodies; median of {args.rounds} interleaved "
          "rounds, end to end")
    print(f"{'variant':32} {'wall s':>7} {'bakes/min':>10} {'vs loop':>8} {'factorised':>11} "
          f"{'tasks s':>8} {'bakes/min':>10}")
    print(f"{'':32} {'(end to end)':>26} {'':>11} {'(after start-up)':>19}")
    for name in VARIANTS:
        wall = statistics.median(times[name])
        fact = (f"{statistics.median(factorised[name]):.0f}" if factorised[name]
                else f"{n_bakes}")
        steady = ""
        if task_times[name]:
            t = statistics.median(task_times[name])
            steady = f"{t:8.2f} {n_bakes / t * 60:10.1f}"
        print(f"{name:32} {wall:7.2f} {n_bakes / wall * 60:10.1f} {loop / wall:7.2f}x "
              f"{fact:>11} {steady}")
    print("all runs (s): " + "; ".join(f"{k}: {', '.join(f'{t:.1f}' for t in v)}"
                                        for k, v in times.items()))
    print(f"load average before {load_before[0]:.2f} / after {load_after[0]:.2f} (1 min), "
          f"{os.cpu_count()} cores; BLAS threads: Dask workers 1 (the nanny sets "
          f"OPENBLAS/OMP_NUM_THREADS=1), shell loop "
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'OpenBLAS default')}")


if __name__ == "__main__":
    main()
