"""``mavline bench --busy N --busy-flights K``: the busy flights' frames pooled from the monitor's own files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from services.bench.flights import frame_latencies_ms, pooled_summary
from services.bench.suite import REALTIME_P99_MS, BenchPlan, format_table, main, run_suite
from support.bench_flights import synthetic_flight

UP_ARGS = ["--world", "env1", "--clock", "realtime"]


def test_latencies_come_from_line_csv_without_the_unanswered_frames(tmp_path: Path) -> None:
    flight = synthetic_flight(tmp_path / "a", [5.0, None, 7.5], 30.0, 30.0)
    assert frame_latencies_ms(flight.run_dir) == [5.0, 7.5]
    assert frame_latencies_ms(tmp_path / "missing") == []
    assert frame_latencies_ms(None) == []


def test_several_flights_pool_every_frame_and_keep_the_worst_camera(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    first = list(rng.uniform(5.0, 19.0, 500))
    second = list(rng.uniform(8.0, 24.0, 400))
    flights = [synthetic_flight(tmp_path / "a", first, 30.0, 29.0),
               synthetic_flight(tmp_path / "b", second, 29.6, 27.0)]
    pooled = pooled_summary(flights, UP_ARGS)
    everything = first + second
    assert pooled["frames_pooled"] == 900
    assert pooled["latency_frame_to_cmd_ms_p99"] == pytest.approx(np.percentile(everything, 99))
    assert pooled["latency_frame_to_cmd_ms_median"] == pytest.approx(np.median(everything))
    # Neither flight's own p99 is the pooled one: that is the point of pooling.
    assert pooled["latency_frame_to_cmd_ms_p99"] not in [f["latency_frame_to_cmd_ms_p99"] for f in pooled["flights"]]
    late = 100.0 * sum(value > REALTIME_P99_MS for value in everything) / 900
    assert pooled["frames_over_ms"] == {"limit_ms": REALTIME_P99_MS, "pct": pytest.approx(late)}
    assert (pooled["camera_fps_mean"], pooled["camera_fps_min"]) == (29.6, 27.0)
    assert pooled["completed"] is True and pooled["exit_code"] == 0
    assert "latency_frame_to_line_ms_p99" not in pooled  # it does not pool: each flight keeps its own
    assert [f["latency_frame_to_line_ms_p99"] for f in pooled["flights"]] == [9.0, 9.0]
    assert pooled["load"] == {"before": [1.0, 1.0, 1.0], "after": [2.0, 2.0, 2.0]}


def test_one_failed_flight_fails_the_pool(tmp_path: Path) -> None:
    flights = [synthetic_flight(tmp_path / "a", [5.0, 6.0], 30.0, 30.0),
               synthetic_flight(tmp_path / "b", [5.0, 6.0], 30.0, 30.0, completed=False, exit_code=1)]
    pooled = pooled_summary(flights, UP_ARGS)
    assert pooled["completed"] is False and pooled["exit_code"] == 1


def test_one_flight_keeps_its_own_summary(tmp_path: Path) -> None:
    latencies = [float(v) for v in range(1, 101)]
    pooled = pooled_summary([synthetic_flight(tmp_path / "a", latencies, 30.0, 30.0)], UP_ARGS)
    assert pooled["latency_frame_to_cmd_ms_p99"] == pytest.approx(np.percentile(latencies, 99))
    assert pooled["latency_frame_to_line_ms_p99"] == 9.0 and len(pooled["flights"]) == 1


def test_the_table_gives_each_flight_and_the_late_share(tmp_path: Path) -> None:
    flights = [synthetic_flight(tmp_path / "a", [10.0] * 99 + [30.0], 30.0, 30.0),
               synthetic_flight(tmp_path / "b", [12.0] * 100, 30.0, 30.0)]
    busy = {**pooled_summary(flights, UP_ARGS), "busy_processes": 2}
    nothing = BenchPlan(micro=False, transport_frames=0, realtime_flight=False, lockstep_flight=False,
                        fleet_counts=(), equivalence_poses_per_world=0)
    results = run_suite(nothing, progress=lambda text: None)
    results["closed_loop"] = {"realtime_busy": busy}
    table = format_table(results)
    assert "2 flights pooled" in table
    assert "0.5 % of 200 frames over 20 ms" in table


@pytest.mark.parametrize("argv, problem", [(["--busy-flights", "0", "--busy", "2"], "must be >= 1"),
                                           (["--busy-flights", "3"], "needs --busy N")])
def test_bad_busy_flights_exit_2_with_one_line(argv: list[str], problem: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and problem in err, err
