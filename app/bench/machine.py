"""The machine a benchmark ran on: every benchmark names it beside its figures."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def machine() -> dict:
    """Python, the CPU's model name and its logical cores (from /proc/cpuinfo: `platform.processor()` is often
    empty on Linux)."""
    cpu, cores = platform.processor() or platform.machine(), os.cpu_count() or 0
    try:
        text = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
    except OSError:
        text = ""
    names = [line.split(":", 1)[1].strip() for line in text.splitlines() if line.lower().startswith("model name")]
    if names:
        cpu, cores = names[0], len(names)
    return {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
            "cpu": cpu, "cores": cores}
