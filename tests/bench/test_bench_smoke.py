# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""Every bench script runs on its smallest case, so that none can silently stop working: each runs
as its own process (as a user runs it) with its smallest size or its --smoke mode, and must exit 0
and print (or write) its table. Nothing here is timed: the benches print their times, they are
not asserted."""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BENCH = ROOT / "bench"

# Script -> (arguments, the table header it must print; "{tmp}" is this test's own folder, a
# "file:NAME" header is looked for in that file of it instead of the output).
SMOKE = {
    "bench_bake.py": (["--runs", "1", "--frames", "4", "--characters", "2",
                       "--character-frames", "2"], ["| phase ", "| bake "]),
    "bench_bake_time.py": (["--runs", "1", "--short", "2", "--long", "3"],
                           ["| body | triangles | Joint-Aware |"]),
    "bench_batch.py": (["--smoke"], ["liedt batch throughput:", "variant"]),
    "bench_blender.py": (["--smoke"], ["| scenario "]),
    "bench_core.py": (["--smoke"], ["| mesh | vertices | triangles | method | setup | per pose |"]),
    "bench_cross_operators.py": (["--runs", "1"], ["| target | vertices | path |"]),
    "bench_joint_aware.py": (["--sizes", "body", "--repeats", "1", "--batches", "0"],
                             ["| mesh | triangles | engine |"]),
    "bench_mask.py": (["--output", "{tmp}/mask.md"], ["file:mask.md"]),
    "bench_preview.py": (["--rounds", "1", "--frames", "3"],
                         ["| what | ms per frame | frames per second |"]),
    "bench_scale.py": (["--smoke"], ["| mesh | triangles | factorisation, solve |"]),
    "bench_solvers.py": (["--smoke"], ["| mesh | triangles | unknowns | factorisation |"]),
    "bench_threads.py": (["--sizes", "27k", "--rounds", "1"], ["| triangles | factorisation |"]),
    "correspondence_quality.py": (["--smoke"], ["| direction | pairs | semantic (mm) |"]),
    "cross_species.py": (["--smoke"], ["| markers | method | correspondence (s) |"]),
    "cross_topology_core.py": (["--smoke"], ["| transfer | cross, default sampling (mm) |"]),
    "cross_topology_sampling.py": (["--smoke"], ["| transfer | binding (mm) | vertices (mm) |",
                                                 "| transfer | sampling | plain (mm) |"]),
    "evaluate.py": (["--smoke", "--out", "{tmp}"], ["standard protocol, poses",
                                                   "file:results.md"]),
    "formats_support.py": (["--probe"], ["JSON"]),  # this venv's row of docs/formats.md
    "joint_aware.py": (["--smoke"], ["| setting | mean (mm) |"]),
    "same_surface_checks.py": (["--smoke"], ["| target, source | one surface | liedt (mm) |"]),
    "in_place_checks.py": (["--smoke"], ["| target, source | liedt fitted (mm) |"]),
    "quality.py": (["--smoke", "--out", "{tmp}/quality.md", "--cache", "{tmp}/cache"],
                   ["file:quality.md"]),
    "weighting.py": (["--smoke"], ["| weighting | method | mean error (mm) |"]),
}
# What some benches need beyond the core's packages: the batch runner's Dask (the 4.5 venv).
NEEDS = {"bench_batch.py": "distributed"}
# Scripts that are not benches of their own but workers another bench starts, with what only that
# bench can give them.
WORKERS = {"cross_topology_peer.py": "cross_topology_eval.py runs it in the public peer's own venv "
           "on the peer's checkout, which is not part of the repository"}


def scripts() -> list[str]:
    """The runnable bench scripts (those with a ``__main__`` block)."""
    return sorted(p.name for p in BENCH.glob("*.py")
                  if re.search(r'^if __name__ == "__main__":', p.read_text(), re.MULTILINE))


def test_every_bench_script_has_a_smoke_run():
    """A new bench script gets a smoke run here, or its own tests/bench/test_<name>_smoke.py."""
    own = {p.name.removeprefix("test_").removesuffix("_smoke.py") + ".py"
           for p in Path(__file__).parent.glob("test_*_smoke.py") if p.name != Path(__file__).name}
    assert [s for s in scripts() if s not in SMOKE and s not in own and s not in WORKERS] == []
    assert sorted(SMOKE) == [s for s in scripts() if s in SMOKE]  # no entry for a gone script


@pytest.mark.parametrize("script", sorted(SMOKE))
def test_bench_script_runs_on_its_smallest_case(script, tmp_path):
    need = NEEDS.get(script)
    if need is not None and importlib.util.find_spec(need) is None:
        pytest.skip(f"{script} needs {need}, which only the development venv has")
    args, headers = SMOKE[script]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = subprocess.run(
        [sys.executable, str(BENCH / script), *(a.replace("{tmp}", str(tmp_path)) for a in args)],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900, check=False)
    output = run.stdout + run.stderr
    assert run.returncode == 0, output[-4000:]
    assert "Traceback" not in output, output[-4000:]
    for header in headers:
        if header.startswith("file:"):
            written = (tmp_path / header[5:]).read_text()
            assert re.search(r"^\| .* \|$", written, re.MULTILINE), written[:2000]
        else:
            assert header in run.stdout, run.stdout[-4000:]
