# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""bench/evaluate.py --quick end to end (in this process, with figures): a development tool, run
with the development venv (`make evaluate`) and so tested in its run only; the driver of Blender's
built-in Transfer Shape Key it uses is tested on every Blender in
tests/blender/operators/test_compare_reference.py."""

import math
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, os.fspath(ROOT / "tests" / "blender"))  # bpy_helpers
from bpy_helpers import read_png


def table_rows(markdown, title):
    """{first cell: [other cells]} of the markdown table that follows the line ``title``."""
    lines = markdown.splitlines()
    start = lines.index(title) + 2
    rows = {}
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = cells[1:]
    return rows


def test_evaluate_quick_writes_report_and_figures(tmp_path):
    """bench/evaluate.py --quick end to end on the low-res body: every method in the tables,
    Blender's Offset mode scoring exactly like liedt's offset method, figures rendered."""
    sys.path.insert(0, os.fspath(ROOT / "bench"))
    try:
        import evaluate
    finally:
        sys.path.remove(os.fspath(ROOT / "bench"))
    data = ROOT / "tests" / "data" / "anny_lowres_1229v.npz"
    assert evaluate.main(["--quick", "--data", os.fspath(data), "--out", os.fspath(tmp_path)]) == 0
    report = (tmp_path / "results.md").read_text()
    standard = next(line for line in report.splitlines() if line.startswith("Standard protocol ("))
    rows = table_rows(report, standard)
    assert set(rows) == set(evaluate.LABELS.values())
    offset = rows[evaluate.LABELS["offset"]]
    blender_offset = rows[evaluate.LABELS["blender_OFFSET"]]
    assert offset[:6] == blender_offset[:6]  # same errors; only the time differs
    mean = {name: float(cells[0]) for name, cells in rows.items()}
    assert all(math.isfinite(v) and v > 0 for v in mean.values())
    assert mean[evaluate.LABELS["lie"]] < mean[evaluate.LABELS["offset"]]
    for name in ("grid_shaded", "grid_error", "grid_detail", "error_per_pose"):
        assert f"figures/{name}.png" in report
        pixels = read_png(tmp_path / "figures" / f"{name}.png")[..., :3]
        assert (pixels < 0.9).any(axis=2).mean() > 0.02  # drawn on, not a blank page
