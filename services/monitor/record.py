"""The run folder: time series as CSV files, streamed row by row, and metrics.json at the end.

At the end also: ``run.json`` (configuration and versions), ``track.json`` (a copy of the world flown, so that the
report never depends on where the track file was), and ``frame.png`` + ``frame.json`` (the camera frame figure 6
shows, with its centroids). The MCAP recording and the report are written by their own modules.

Every CSV row is handed to the operating system as it is written (line-buffered files), so a monitor that is killed
loses at most the rows still waiting to be joined; metrics.json is replaced atomically (write, then rename), so a
reader never sees half a file. Column meanings and units: docs/monitor.md.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
from collections.abc import Iterable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any, TextIO

import cv2

from common.messages import CameraImage, LineDetection, VehicleState
from services.monitor.rates import NS_PER_S
from services.monitor.stats import FrameRecord

STATE_COLUMNS = ("wall_s", "sim_s", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "yaw_rate", "phase",
                 "progress_m", "xte_m")
LINE_COLUMNS = ("wall_s", "sim_s", "frame_seq", "found", "raw_x", "raw_y", "filt_x", "filt_y", "angle_deg",
                "segments", "width", "height", "proc_ms", "command", "cmd_vx", "cmd_vy", "cmd_vz", "cmd_yaw_rate",
                "cmd_latency_ms")


def rates_columns(topic_names: Iterable[str]) -> tuple[str, ...]:
    names = tuple(topic_names)
    return ("wall_s", "sim_s", *(f"{name}_hz" for name in names), *(f"{name}_sim_hz" for name in names))


def auto_run_dir(out_dir: str | Path, world: str, started_utc: datetime) -> Path:
    """``<out_dir>/<UTC time>-<world>/`` (as ``mavline up`` names it), with -2, -3... if that folder exists."""
    base = Path(out_dir) / f"{started_utc.strftime('%Y%m%dT%H%M%SZ')}-{Path(world).stem}"
    candidate, n = base, 1
    while candidate.exists():
        n += 1
        candidate = base.with_name(f"{base.name}-{n}")
    return candidate


def _cell(value: Any) -> Any:
    """A CSV cell: '' for missing, 1/0 for booleans, floats rounded to 1e-6 (um, us) in shortest form."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, float):
        return repr(round(value, 6)) if math.isfinite(value) else ""
    return value


def _json_safe(value: Any) -> Any:
    """NaN and infinities become null, so metrics.json is strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def write_json(folder: Path, name: str, data: dict[str, Any]) -> Path:
    """``folder/name`` as strict JSON, replaced atomically (written beside, then renamed)."""
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / name
    partial = folder / f"{name}.tmp"
    partial.write_text(json.dumps(_json_safe(data), indent=2, allow_nan=False) + "\n")
    os.replace(partial, target)
    return target


class RunFolder:
    """Writes one run folder: state.csv, line.csv, rates.csv and metrics.json.

    ``start_wall_ns`` is the monitor's monotonic clock at its start: every ``wall_s`` column counts from there.
    """

    def __init__(self, path: Path, topic_names: Sequence[str], start_wall_ns: int) -> None:
        self.path = path
        self.start_wall_ns = start_wall_ns
        self.topic_names = tuple(topic_names)
        path.mkdir(parents=True, exist_ok=True)
        self._files: list[TextIO] = []
        self._state = self._open("state.csv", STATE_COLUMNS)
        self._line = self._open("line.csv", LINE_COLUMNS)
        self._rates = self._open("rates.csv", rates_columns(self.topic_names))

    def _open(self, name: str, columns: Sequence[str]) -> Any:
        handle = (self.path / name).open("w", newline="", buffering=1)
        self._files.append(handle)
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        return writer

    def _wall_s(self, wall_ns: int | None) -> float | None:
        return None if wall_ns is None else (wall_ns - self.start_wall_ns) / NS_PER_S

    def write_state(self, wall_ns: int, state: VehicleState, progress_m: float, xte_m: float) -> None:
        row = (self._wall_s(wall_ns), state.stamp_ns / NS_PER_S, *state.position, *state.velocity, *state.rpy,
               state.yaw_rate, state.phase.value, progress_m, xte_m)
        self._state.writerow([_cell(v) for v in row])

    def write_line(self, record: FrameRecord) -> None:
        """One row per LineDetection, joined with the direction and first command for the same frame."""
        line = record.line
        if line is None:
            return
        raw = line.raw or (None, None)
        filtered = line.filtered or (None, None)
        cmd = record.cmd
        command = record.direction.command.value if record.direction is not None else None
        row = (self._wall_s(record.line_wall_ns), line.stamp_ns / NS_PER_S, line.frame_seq, line.found, *raw,
               *filtered, line.angle_deg, line.segments, line.width, line.height, line.proc_ms, command,
               *((cmd.vx, cmd.vy, cmd.vz, cmd.yaw_rate) if cmd is not None else (None,) * 4), record.cmd_latency_ms)
        self._line.writerow([_cell(v) for v in row])

    def write_rates(self, wall_ns: int, sim_ns: int | None, rates_hz: dict[str, float],
                    sim_rates_hz: dict[str, float]) -> None:
        row = (self._wall_s(wall_ns), None if sim_ns is None else sim_ns / NS_PER_S,
               *(rates_hz.get(name) for name in self.topic_names),
               *(sim_rates_hz.get(name) for name in self.topic_names))
        self._rates.writerow([_cell(v) for v in row])

    def write_metrics(self, metrics: dict[str, Any]) -> Path:
        return self.write_json("metrics.json", metrics)

    def write_json(self, name: str, data: dict[str, Any]) -> Path:
        """``name`` as strict JSON, replaced atomically (written beside, then renamed)."""
        return write_json(self.path, name, data)

    def copy_track(self, track_file: Path) -> Path:
        target = self.path / "track.json"
        shutil.copyfile(track_file, target)
        return target

    def write_frame(self, image: CameraImage, line: LineDetection) -> Path:
        """frame.png (lossless) and frame.json: its seq, sim time and the detection's centroids (px)."""
        ok, png = cv2.imencode(".png", image.to_array())
        if not ok:
            raise OSError("cv2.imencode could not encode the frame as PNG")
        target = self.path / "frame.png"
        target.write_bytes(png.tobytes())
        self.write_json("frame.json", {
            "frame_seq": image.seq, "sim_s": image.stamp_ns / NS_PER_S, "width": image.width,
            "height": image.height, "raw": line.raw, "filtered": line.filtered, "angle_deg": line.angle_deg,
            "found": line.found, "segments": line.segments,
        })
        return target

    def close(self) -> None:
        for handle in self._files:
            handle.close()
        self._files.clear()
