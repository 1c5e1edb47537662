# SPDX-FileCopyrightText: 2026 liedt contributors
# SPDX-License-Identifier: GPL-3.0-or-later
"""One description of the machine for every benchmark table."""

import os
import platform

import numpy as np


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as info:
            for line in info:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def describe() -> str:
    """CPU, cores, load, OS, and the versions that decide the numbers (bpy only if imported)."""
    import sys

    import scipy

    parts = [(f"{cpu_name()}, {os.cpu_count()} cores (1-minute load average "
              f"{os.getloadavg()[0]:.1f})"), f"{platform.system()} {platform.release()}",
             (f"Python {platform.python_version()}, numpy {np.__version__}, "
              f"scipy {scipy.__version__}")]
    if "bpy" in sys.modules:
        parts[-1] += f", bpy {sys.modules['bpy'].app.version_string}"
    return "; ".join(parts)
