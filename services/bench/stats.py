"""Small helpers shared by the benchmarks: timing summaries, the machine and its load, software versions."""

from __future__ import annotations

import os
import platform
import subprocess
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def summary_ms(samples_s: Sequence[float]) -> dict[str, float | int | None]:
    """Median, p99, mean, min and max of durations given in seconds, as milliseconds (None when empty)."""
    data = np.asarray(samples_s, dtype=float) * 1e3
    if data.size == 0:
        return {"n": 0, "median_ms": None, "p99_ms": None, "mean_ms": None, "min_ms": None, "max_ms": None}
    return {
        "n": int(data.size),
        "median_ms": float(np.median(data)),
        "p99_ms": float(np.percentile(data, 99)),
        "mean_ms": float(np.mean(data)),
        "min_ms": float(np.min(data)),
        "max_ms": float(np.max(data)),
    }


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages, rounded."""
    return [round(value, 2) for value in os.getloadavg()]


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def git_revision() -> str | None:
    """The repository's commit (with ``+dirty`` when the work tree differs from it), or None outside a checkout."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "")


def machine() -> dict[str, Any]:
    """Where the figures were taken: cores, CPU model, OS, versions, commit, date, load average at the start."""
    from services.monitor.run_info import versions  # the same version list the flight report shows

    return {
        "cores": os.cpu_count(),
        "cpu_model": cpu_model(),
        "platform": platform.platform(),
        "versions": versions(),
        "git": git_revision(),
        "date_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "load_start": load_average(),
    }
