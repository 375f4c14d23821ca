"""The flight report built from a run folder alone: every figure, a self-contained page whose metrics table holds the
exact numbers of metrics.json, one-line errors for bad input, and a progress line only on a terminal.

The run folder here is synthetic (written with the monitor's own RunFolder, so its format is the real one); the
report of a real flight is checked in test_flight_evidence.py.
"""

from __future__ import annotations

import base64
import io
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from common import topics
from common.messages import (CameraImage, Command, Direction, LineDetection, Phase, VehicleState,
                             VelocityCommand)
from common.track import load_track
from services.monitor.figures import FIGURES
from services.monitor.progress import ProgressLine, bar
from services.monitor.record import RunFolder
from services.monitor.report import REPORT_FILE, build_report, format_value, unit_of
from services.monitor.run_data import RunDataError, load_run
from services.monitor.stats import FrameRecord

from report_checks import assert_metrics_table_matches, assert_png, parse_report

REPO = Path(__file__).resolve().parents[3]
FRAME_NS = 1_000_000_000 // 30


def write_synthetic_run(run_dir: Path, world: str = "env1", frames: int = 240, with_frame: bool = True) -> dict:
    """A run folder of a vehicle flying the first metres of ``world``'s route with a small sideways wobble."""
    route = load_track(world).route
    folder = RunFolder(run_dir, [topic.name for topic in topics.TOPICS], start_wall_ns=0)
    for i in range(frames):
        stamp = i * FRAME_NS
        s = 0.02 * i
        x, y = route.point_at(s)
        phase = Phase.TAKEOFF if i < 20 else Phase.LANDING if i > frames - 20 else Phase.FOLLOW
        z = 0.05 + 0.95 * min(1.0, i / 20) if i <= frames - 20 else 1.0 - (i - frames + 20) / 25
        state = VehicleState(i, stamp, (float(x), float(y) + 0.03 * math.sin(i / 10), z), (0.2, 0.0, 0.0),
                             (0.0, 0.0, 0.01 * i), 0.0, phase)
        folder.write_state(stamp + 1000, state, s, abs(0.03 * math.sin(i / 10)))
        raw = (160.0 + 10 * math.sin(i / 7), 120.0 + 5 * math.cos(i / 5))
        line = LineDetection(i, i, stamp, True, raw, (160.0, 120.0), 2.5, 4, 320, 240, 0.7)
        record = FrameRecord(i, stamp, camera_wall_ns=stamp, line=line, line_wall_ns=stamp + 10**6,
                             direction=Direction(i, i, stamp, Command.FORWARD),
                             cmd=VelocityCommand(i, i, stamp, 0.2, 0.0, 0.0, 0.0), cmd_wall_ns=stamp + 2 * 10**6)
        folder.write_line(record)
        if i % 30 == 0:
            rates = {name: 30.0 for name in folder.topic_names}
            folder.write_rates(stamp, stamp, rates, rates)
    metrics = {"format": "mavline-metrics/1", "world": world, "track_name": load_track(world).name,
               "route_length_m": route.length_m, "laps": 1, "target_m": route.length_m, "policy": "paper",
               "speed_mps": 0.2, "target_altitude_m": 1.0, "started_utc": "2026-12-14T00:00:00+00:00",
               "end_reason": "landed", "completed": False, "completion_pct": 21.85, "crashed": False,
               "xte_rms_m": 0.0212, "camera_fps_mean": 29.5, "rates_mean_hz": {"camera": 29.5, "line": 29.4},
               "invalid": {}, "land_requests": [{"sim_s": 7.5, "reason": "timeout"}], "timeout_s": None,
               "latency_frame_to_cmd_ms_median": 4.4379335, "camera_frames": frames}
    folder.write_metrics(metrics)
    if with_frame:
        image = np.full((240, 320, 3), 178, np.uint8)
        cv2.line(image, (160, 0), (165, 239), (0, 215, 255), 18)
        folder.write_frame(CameraImage.from_array(100, 100 * FRAME_NS, image, 70.0, 70.0),
                           LineDetection(100, 100, 100 * FRAME_NS, True, (162.0, 120.0), (158.0, 118.0), 1.2, 3,
                                         320, 240, 0.7))
    folder.close()
    return metrics


def test_report_has_every_figure_and_the_exact_metrics(tmp_path: Path) -> None:
    metrics = write_synthetic_run(tmp_path)
    result = build_report(tmp_path)
    assert [p.name for p in result.figure_paths] == [f"{spec.name}.png" for spec in FIGURES]
    assert len(FIGURES) == 7
    for path in result.figure_paths:
        assert_png(path.read_bytes(), path.name)
    page = (tmp_path / REPORT_FILE).read_text()
    parsed = parse_report(page)
    assert len(parsed.images) == len(FIGURES)
    for src in parsed.images:
        assert src.startswith("data:image/png;base64,")
        assert_png(base64.b64decode(src.split(",", 1)[1]), "an embedded figure")
    assert parsed.external == [], f"the page loads outside resources: {parsed.external}"
    assert_metrics_table_matches(page, metrics)
    for section in ("Metrics", "Figures", "Configuration", "Versions"):
        assert f">{section}</h2>" in page


def test_report_without_a_track_or_a_frame_still_has_every_figure(tmp_path: Path) -> None:
    write_synthetic_run(tmp_path, with_frame=False)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    (tmp_path / "metrics.json").write_text(json.dumps({**metrics, "world": "/gone/track.json"}))
    data = load_run(tmp_path)
    assert data.track is None and "no such track file" in (data.track_problem or "")
    result = build_report(tmp_path)
    assert len(result.figure_paths) == len(FIGURES)


@pytest.mark.parametrize("problem", ["missing", "a file", "no metrics", "bad csv"])
def test_bad_run_folder_is_a_one_line_error(tmp_path: Path, problem: str) -> None:
    run_dir = tmp_path / "run"
    if problem == "a file":
        run_dir.write_text("not a folder")
    elif problem == "no metrics":
        write_synthetic_run(run_dir, frames=40)
        (run_dir / "metrics.json").unlink()
    elif problem == "bad csv":
        write_synthetic_run(run_dir, frames=40)
        (run_dir / "state.csv").write_text("wall_s,sim_s\n1,2\n")
    with pytest.raises(RunDataError) as caught:
        build_report(run_dir)
    assert "\n" not in str(caught.value) and str(run_dir) in str(caught.value)
    result = subprocess.run([sys.executable, "-m", "services.cli", "report", str(run_dir)], cwd=REPO,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mavline report: error: "), result.stderr
    expected = {"missing": "no such run folder", "a file": "not a folder", "no metrics": "missing metrics.json",
                "bad csv": "missing column(s)"}[problem]
    assert expected in lines[0]


def test_command_prints_no_progress_when_not_a_terminal(tmp_path: Path) -> None:
    write_synthetic_run(tmp_path, frames=60)
    result = subprocess.run([sys.executable, "-m", "services.cli", "report", str(tmp_path)], cwd=REPO,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "\r" not in result.stderr + result.stdout
    assert result.stdout.strip().startswith(str(tmp_path / REPORT_FILE))


class FakeTerminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_line_is_drawn_on_a_terminal_only(tmp_path: Path) -> None:
    write_synthetic_run(tmp_path, frames=60)
    terminal = FakeTerminal()
    build_report(tmp_path, progress_stream=terminal)
    drawn = terminal.getvalue()
    assert drawn.count("\r") >= len(FIGURES) and bar(1.0) in drawn and drawn.endswith("\n")
    pipe = io.StringIO()
    line = ProgressLine("x", 3, pipe)
    line.update(1, "one")
    line.close()
    assert pipe.getvalue() == ""


def test_units_and_formatting() -> None:
    assert unit_of("xte_rms_m") == "m" and unit_of("flight_time_s") == "s" and unit_of("speed_mps") == "m/s"
    assert unit_of("camera_fps_mean") == "Hz" and unit_of("rates_mean_hz.camera") == "Hz"
    assert unit_of("latency_frame_to_cmd_ms_median") == "ms" and unit_of("completion_pct") == "%"
    assert unit_of("states") == "" and unit_of("recording.size_bytes") == "bytes"
    assert format_value(None) == "n/a" and format_value(True) == "yes" and format_value(0.087472788) == "0.08747"
    assert re.fullmatch(r"146\.2", format_value(146.228)) and format_value(12345.678) == "12345.7"
    assert format_value([{"sim_s": 1.5, "reason": "timeout"}]) == "sim_s 1.5, reason timeout"
