# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""``liedt batch JOBS``: pre-flight, journal, Dask submission, progress and summary."""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import os
import sys
import time
import uuid

from ..core import threads as core_threads
from ..core.errors import ParameterError
from . import jobfile, scene_io, worker_setup
from .journal import Journal, JournalBusy, remove_stale_temporaries
from .tasks import FileHasher, expand, place

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
DISTRIBUTED_PIN = "distributed==2026.8.0"
INSTALL_HINT = (f"liedt batch needs Dask distributed, which is not installed: "
                f"pip install -r requirements-batch.txt (or pip install {DISTRIBUTED_PIN})")


# Installed with the package (pip install .) and in the repository: bodies and a job file.
EXAMPLE_JOB = os.path.join(os.path.dirname(os.path.abspath(__file__)), "example_job", "job.toml")


class UsageError(Exception):
    pass


class SchedulerUnreachable(Exception):
    """--scheduler cannot be reached, or no worker joined it in time."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")


def build_parser():
    parser = _Parser(
        prog="liedt batch", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Bake every clip of a job file onto every target on Dask distributed "
        "(the job file: docs/cli.md, and the example below).",
        epilog=f"example job file, which runs as is (the format: docs/cli.md):\n  {EXAMPLE_JOB}"
        f"\n  python -m liedt_addon batch {EXAMPLE_JOB} --workers 1\n\n"
        "exit codes: 0 every task done or skipped, 1 some tasks failed (listed), "
        "2 bad usage or bad job file (one line on stderr)")
    parser.add_argument("jobs", metavar="JOBS", help="job file (.toml)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="submit to this Dask scheduler (tcp://host:8786); default: start a "
                        "local cluster on this machine")
    parser.add_argument("--workers", type=int, metavar="N",
                        help="local cluster size (default: one worker per CPU core)")
    parser.add_argument("--retries", type=int, default=2, metavar="N",
                        help="re-run a failed task up to N more times (default 2)")
    parser.add_argument("--force", action="store_true",
                        help="re-run every task, even those the journal records as done")
    parser.add_argument("--no-affinity", action="store_true",
                        help="let the scheduler place tasks freely (each worker then factorises "
                        "whatever targets it meets; for comparison)")
    parser.add_argument("--wait-workers", type=float, default=60.0, metavar="SECONDS",
                        help="with --scheduler: how long to wait for the scheduler and for a first "
                        "worker (default 60)")
    return parser


def main(argv) -> int:
    try:
        args = build_parser().parse_args(list(argv))
    except UsageError as err:
        print(err, file=sys.stderr)
        return EXIT_USAGE
    except SystemExit as done:  # --help
        return done.code if isinstance(done.code, int) else EXIT_USAGE
    if args.workers is not None and args.workers < 1:
        return _usage("--workers must be at least 1")
    if args.retries < 0:
        return _usage("--retries must be 0 or more")
    try:
        core_threads.work_threads()  # a bad LIEDT_THREADS fails here, not in every task
    except ParameterError as err:
        return _usage(str(err))
    if importlib.util.find_spec("distributed") is None:
        return _usage(INSTALL_HINT, prefix=False)
    try:
        job = jobfile.load(args.jobs)
        tasks = preflight(job)
    except jobfile.JobFileError as err:
        return _usage(str(err))
    try:
        with Journal(job.output.folder) as journal:
            return run(job, tasks, journal, args)
    except JournalBusy as err:
        return _usage(str(err))
    except SchedulerUnreachable as err:
        return _usage(f"cannot reach the scheduler {args.scheduler}: {err}")
    except OSError as err:  # the output folder cannot be created or written
        return _usage(f"[output] folder '{job.output.folder}': {err.strerror or err}")


def _usage(message, prefix=True):
    line = " ".join(str(message).split())
    print(f"liedt batch: {line}" if prefix else line, file=sys.stderr)
    return EXIT_USAGE


def preflight(job):
    """Open every input once (grouped by file) and check it before anything is scheduled:
    objects exist and are meshes, shape-key filters match, each clip's frames share its rest's
    connectivity, targets have faces. A target of another mesh than a clip's is transferred
    through a correspondence (fitted on the worker). Returns the tasks."""
    resolved = {}
    for clip in sorted(job.clips, key=lambda c: c.blend):  # each .blend opened once
        resolved[clip.name], _topology = scene_io.resolve_clip(clip)
    for target in sorted(job.targets, key=lambda t: t.blend):
        scene_io.read_target(target)
    scene_io.empty_scene()
    return expand(job, [resolved[c.name] for c in job.clips], FileHasher())


def run(job, tasks, journal, args) -> int:
    started = time.perf_counter()
    todo = [t for t in tasks if args.force or not journal.is_done(t)]
    skipped = len(tasks) - len(todo)
    folders = sorted({os.path.dirname(t.output) for t in tasks})
    remove_stale_temporaries(folders)
    print(f"liedt batch: {len(tasks)} tasks ({len(job.clips)} clips x {len(job.targets)} "
          f"targets), {skipped} already done, {len(todo)} to run")
    done, failed, workers_used, task_seconds = [], {}, 0, 0.0
    if todo:
        done, failed, workers_used, task_seconds = _submit(todo, journal, args)
    remove_stale_temporaries(folders)
    _summary(len(tasks), done, skipped, failed, time.perf_counter() - started, workers_used,
             task_seconds, journal.path)
    return EXIT_FAILED if failed else EXIT_OK


def _submit(todo, journal, args):
    from distributed import Client, LocalCluster, as_completed

    from .worker import EVENT_TOPIC, error_line, run_task

    cluster = None
    if args.scheduler:
        try:
            client = Client(args.scheduler, timeout=f"{args.wait_workers}s")
        except (OSError, TimeoutError, ValueError) as err:
            raise SchedulerUnreachable(" ".join(str(err).split()[:20])) from None
        try:
            client.wait_for_workers(1, timeout=args.wait_workers)
        except TimeoutError:
            client.close()
            raise SchedulerUnreachable(f"no worker joined within {args.wait_workers:g} s") from None
        services = client.scheduler_info().get("services", {})
        dashboard = (client.dashboard_link if "dashboard" in services else
                     "not served by this scheduler (it needs bokeh installed where it runs)")
    else:
        has_bokeh = importlib.util.find_spec("bokeh") is not None
        n_workers = args.workers or os.cpu_count() or 1
        # One bpy per process, one thread per worker: bpy is not thread-safe.
        os.environ[worker_setup.ENV] = json.dumps(worker_setup.clean_sys_path())
        # The processes fill the cores: the engine's work threads only use the cores left over,
        # unless the user set their number.
        work_threads = os.environ.get(core_threads.THREADS_VARIABLE) or str(
            max(1, min(2, (os.cpu_count() or 1) // n_workers)))
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=":0" if has_bokeh else None,
                               preload=[worker_setup.__name__],
                               env={core_threads.THREADS_VARIABLE: work_threads},
                               # Failed attempts are reported in the summary, not as log spam.
                               silence_logs=logging.CRITICAL)
        client = Client(cluster)
        dashboard = (client.dashboard_link if has_bokeh else
                     "not available (pip install bokeh to get Dask's dashboard)")
    print(f"liedt batch: scheduler {client.scheduler.address}, dashboard {dashboard}")
    try:
        workers = sorted(client.scheduler_info()["workers"])
        placement = {} if args.no_affinity else place(todo, workers)
        submitted = time.perf_counter()
        run_id = uuid.uuid4().hex[:8]
        by_key, futures = {}, []
        for task in todo:  # target-major: a worker's queue runs one target's clips together
            options = {}
            if task.id in placement:
                options = {"workers": [placement[task.id]], "allow_other_workers": True}
            future = client.submit(run_task, task, run_id,
                                   key=f"liedt-{task.id}-{task.input_key[:12]}-{run_id}",
                                   retries=args.retries, pure=False, **options)
            by_key[future.key] = task
            futures.append(future)
        done, failed = [], {}
        progress = _Progress(len(todo))
        for future in as_completed(futures):
            task = by_key[future.key]
            if future.status == "finished":
                record = future.result()
                journal.append(record)
                done.append(record)
            else:
                failed[task.id] = ("cancelled by the scheduler" if future.status == "cancelled"
                                   else error_line(future.exception()))
                journal.append({"task": task.id, "status": "failed", "key": task.input_key,
                                "output": task.output, "error": failed[task.id]})
            future.release()
            progress.update(len(done), len(failed), time.perf_counter() - submitted)
        progress.end()
        task_seconds = time.perf_counter() - submitted
        attempts = {}
        for _, event in client.get_events(EVENT_TOPIC):
            if (isinstance(event, dict) and event.get("run") == run_id
                    and event.get("task") in failed):
                attempts[event["task"]] = attempts.get(event["task"], 0) + 1
        for task_id, count in attempts.items():
            failed[task_id] += f" ({count} attempt{'s' if count != 1 else ''})"
        return (done, failed, len(client.scheduler_info()["workers"]) or len(workers),
                task_seconds)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


class _Progress:
    """One line on stderr: rewritten in place on a terminal, every 2 s (and at the end) in logs."""

    def __init__(self, total):
        self.total, self.tty, self.last = total, sys.stderr.isatty(), 0.0

    def update(self, done, failed, elapsed):
        finished = done + failed
        if not self.tty and finished < self.total and elapsed - self.last < 2.0:
            return
        self.last = elapsed
        rate = done / elapsed * 60 if elapsed > 0 else 0.0
        eta = (self.total - finished) * elapsed / finished if finished else 0.0
        line = (f"liedt batch: {finished}/{self.total} ({done} done, {failed} failed) "
                f"{rate:.0f} bakes/min, {eta:.0f} s left")
        print(("\r" + line) if self.tty else line, end="" if self.tty else "\n", file=sys.stderr,
              flush=True)

    def end(self):
        if self.tty:
            print(file=sys.stderr)


def _summary(total, done, skipped, failed, wall, n_workers, task_seconds, journal_path):
    frames = sum(r["frames"] for r in done)
    rate = len(done) / wall * 60 if wall > 0 else 0.0
    print(f"liedt batch: {len(done)} done, {skipped} skipped, {len(failed)} failed of {total} "
          f"tasks in {wall:.1f} s ({rate:.1f} bakes/min, {frames} frames"
          f"{f', {n_workers} workers' if n_workers else ''})")
    if task_seconds > 0:
        # Without the start-up (pre-flight, cluster start): what a longer job would sustain.
        print(f"liedt batch: tasks ran in {task_seconds:.2f} s after {wall - task_seconds:.1f} s "
              f"of start-up ({len(done) / task_seconds * 60:.1f} bakes/min)")
    for task_id, reason in sorted(failed.items()):
        print(f"  failed {task_id}: {reason}")
    print(f"liedt batch: journal {journal_path}")
