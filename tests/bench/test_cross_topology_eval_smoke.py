# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""bench/cross_topology_eval.py --quick runs end to end: one pair, one pose, low-res -> full, the
liedt and Surface Deform rows and the same-topology reference; its table and report come out
consistent. Times are printed by the script, never asserted."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ROW = re.compile(r"^\| (?P<label>[^|]+) \| (?P<mean>[\d.]+) \| (?P<ratio>[\d.]*) \| "
                 r"(?P<worst>[\d.]+) \| (?P<max>[\d.]+) \|")


def table_rows(text):
    return {m["label"].strip(): m for m in map(ROW.match, text.splitlines()) if m}


def test_quick_run_prints_and_writes_its_table(tmp_path):
    # A subprocess: the script resets bpy's factory settings and ends the interpreter itself.
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / "cross_topology_eval.py"),
                           "--quick", "--write", "--out", str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    rows = table_rows(proc.stdout)
    liedt, blender = rows["liedt Lie"], rows["Blender Surface Deform"]
    reference = rows["same topology (full -> full), liedt Lie"]
    for row in (liedt, blender, reference):
        mean, worst, largest = float(row["mean"]), float(row["worst"]), float(row["max"])
        # One transfer: its mean is the worst transfer's; a body moved by a pose is never exact,
        # and a result that lost the body would be metres off.
        assert 0.0 < mean < 1000.0 and abs(worst - mean) <= 0.05 + 1e-9 and largest >= mean - 0.5
    for row in (liedt, blender):  # compared with the same-topology transfer on the same pair
        assert abs(float(row["ratio"]) - float(row["mean"]) / float(reference["mean"])) < 0.01
    assert reference["ratio"] == ""
    assert "load average" in proc.stdout
    report = (tmp_path / "cross-topology-results.md").read_text()
    assert report.startswith("# Across topologies")
    assert "bench/cross_topology_eval.py" in report and "--quick" in report
    assert set(table_rows(report)) == set(rows)
    assert not (tmp_path / "figures").exists()  # no figure in the quick run
