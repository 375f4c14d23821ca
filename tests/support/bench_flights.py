"""Flights as the bench reads them back, without flying: run folders whose line.csv has the monitor's own columns."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from services.bench.flights import FlightResult
from services.monitor.record import LINE_COLUMNS


def synthetic_flight(folder: Path, latencies: list[float | None], fps_mean: float, fps_min: float,
                     completed: bool = True, exit_code: int = 0,
                     realtime_factor: float | None = None) -> FlightResult:
    """A flight whose frames were answered after ``latencies`` ms (None: not answered), with those camera figures."""
    folder.mkdir(parents=True)
    with (folder / "line.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(LINE_COLUMNS)
        for seq, latency in enumerate(latencies):
            answered = "" if latency is None else latency  # "": no command came (0.0 is an answer)
            row = {name: "" for name in LINE_COLUMNS} | {"frame_seq": seq, "cmd_latency_ms": answered}
            writer.writerow([row[name] for name in LINE_COLUMNS])
    metrics = {"completed": completed, "camera_fps_mean": fps_mean, "camera_fps_min": fps_min,
               "camera_fps_max": 30.0, "latency_frame_to_cmd_ms_p99": float(np.percentile(
                   [v for v in latencies if v is not None], 99)), "latency_frame_to_line_ms_p99": 9.0}
    if realtime_factor is not None:
        metrics["realtime_factor"] = realtime_factor
    (folder / "metrics.json").write_text(json.dumps(metrics))
    return FlightResult(exit_code, metrics, {}, 60.0, [1.0, 1.0, 1.0], [2.0, 2.0, 2.0], [], folder)
