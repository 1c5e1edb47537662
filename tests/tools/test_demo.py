# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""The demo runs end to end through the operators and writes a .blend and a PNG."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


DEMO = ROOT / "tools" / "demo.py"


def test_demo_writes_blend_and_png_and_reports_errors(tmp_path):
    # A subprocess: the demo resets the factory settings and ends the interpreter itself. A third
    # of the default width: the render is most of the demo's time (4 s instead of 19 s here).
    proc = subprocess.run([sys.executable, str(DEMO), str(tmp_path), "--width", "600"], cwd=ROOT,
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    blend, png = tmp_path / "liedt_demo.blend", tmp_path / "liedt_demo.png"
    assert blend.stat().st_size > 100_000
    header = png.read_bytes()[:24]
    assert header[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 50_000
    assert int.from_bytes(header[16:20], "big") == 600  # the IHDR chunk's width
    rows = [line.split() for line in proc.stdout.splitlines() if line.startswith("  p0")]
    assert len(rows) == 3
    for _, lie_ja, lie, sumner_ja, sumner, offset in rows:  # each method with and without JA
        # Per-triangle transfers beat copying offsets by far on every pose; Lie stays near Sumner.
        for lie_e, sumner_e in ((lie_ja, sumner_ja), (lie, sumner)):
            assert float(lie_e) < 0.5 * float(offset) and float(lie_e) < 1.3 * float(sumner_e)


def test_a_bad_width_is_one_line_and_writes_nothing(tmp_path):
    proc = subprocess.run([sys.executable, str(DEMO), str(tmp_path / "out"), "--width", "0"],
                          cwd=ROOT, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].endswith(
        "error: --width must be at least 16 pixels, got 0")
    assert not (tmp_path / "out").exists()
