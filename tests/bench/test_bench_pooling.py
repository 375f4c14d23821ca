"""``mavline bench --busy N --busy-flights K``: the busy flights' frames pooled from the monitor's own files; and
``--lockstep-flights K``: the serial lockstep flights alternated with the peer, and their means compared. Where a test
needs flights in a given order, ``fly`` is replaced by synthetic run folders: flying is test_bench_quick's."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from services.bench import flights as bench_flights
from services.bench.flights import FlightResult, frame_latencies_ms, lockstep_summary, peer_section, pooled_summary
from services.bench.suite import REALTIME_P99_MS, BenchPlan, format_table, main, run_suite
from support.bench_flights import synthetic_flight

UP_ARGS = ["--world", "env1", "--clock", "realtime"]


def table_with(part: str, section: dict) -> str:
    """The bench's table of a run that measured nothing but ``section`` (as the ``part`` section)."""
    nothing = BenchPlan(micro=False, transport_frames=0, realtime_flight=False, lockstep_flight=False,
                        fleet_counts=(), equivalence_poses_per_world=0)
    results = run_suite(nothing, progress=lambda text: None)
    results[part] = section
    return format_table(results)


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
    table = table_with("closed_loop", {"realtime_busy": busy})
    assert "2 flights pooled" in table
    assert "0.5 % of 200 frames over 20 ms" in table


def test_the_busy_tail_is_compared_with_the_quiet_flight_of_the_same_run(tmp_path: Path,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    order: list[str] = []
    tails = {"realtime": 10.0, "realtime_busy": 18.0, "realtime_busy_shared": 25.0}

    def fly(up_args: list[str], runs_dir: Path, name: str, env: dict[str, str] | None = None) -> FlightResult:
        order.append(name)
        kind = name.split("-")[0]
        return synthetic_flight(runs_dir / name, [5.0] * 98 + [tails.get(kind, 5.0)] * 2, 30.0, 30.0,
                                realtime_factor=4.0)

    @contextlib.contextmanager
    def no_spinners(count: int) -> Iterator[list[int]]:
        order.append(f"spinners {count}")
        yield []

    monkeypatch.setattr(bench_flights, "fly", fly)
    monkeypatch.setattr(bench_flights, "busy_processes", no_spinners)
    section = bench_flights.run_closed_loop(tmp_path, "env1", True, None, busy=2, render_process_too=False,
                                            busy_flights=2)
    assert order == ["realtime", "spinners 2", "realtime_busy", "realtime_busy_shared", "realtime_busy-2",
                     "realtime_busy_shared-2", "lockstep"]
    assert section["realtime_busy"]["p99_vs_quiet"] == pytest.approx(1.8)
    assert section["realtime_busy_shared"]["p99_vs_quiet"] == pytest.approx(2.5)
    assert "p99 against the quiet flight above: 1.80 x" in table_with("closed_loop", section)


def test_the_tail_ratio_needs_both_flights() -> None:
    assert bench_flights.p99_vs_quiet({"latency_frame_to_cmd_ms_p99": 30.0}, {"latency_frame_to_cmd_ms_p99": 12.0}) \
        == pytest.approx(2.5)
    assert bench_flights.p99_vs_quiet({"latency_frame_to_cmd_ms_p99": 30.0}, {"skipped": "--quick"}) is None
    assert bench_flights.p99_vs_quiet({}, {"latency_frame_to_cmd_ms_p99": 12.0}) is None
    assert bench_flights.p99_vs_quiet({"latency_frame_to_cmd_ms_p99": 30.0}, {"latency_frame_to_cmd_ms_p99": 0.0}) \
        is None


@pytest.mark.parametrize("argv, problem", [(["--busy-flights", "0", "--busy", "2"], "must be >= 1"),
                                           (["--busy-flights", "3"], "needs --busy N")])
def test_bad_busy_flights_exit_2_with_one_line(argv: list[str], problem: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and problem in err, err


LOCKSTEP_ARGS = ["--world", "env1", "--clock", "lockstep"]


def test_several_lockstep_flights_give_their_mean_and_keep_each(tmp_path: Path) -> None:
    flights = [synthetic_flight(tmp_path / name, [4.0, 6.0], 110.0 + k, 100.0, realtime_factor=factor)
               for k, (name, factor) in enumerate((("a", 3.0), ("b", 4.5), ("c", 4.2)))]
    summary = lockstep_summary(flights, LOCKSTEP_ARGS)
    assert summary["realtime_factor"] == pytest.approx(3.9)
    assert summary["camera_fps_mean"] == pytest.approx(111.0)
    assert summary["latency_frame_to_cmd_ms_median"] == pytest.approx(5.0)
    assert [f["realtime_factor"] for f in summary["flights"]] == [3.0, 4.5, 4.2]
    assert summary["completed"] is True and summary["exit_code"] == 0
    failed = synthetic_flight(tmp_path / "d", [5.0], 100.0, 90.0, completed=False, exit_code=3, realtime_factor=2.0)
    assert lockstep_summary([*flights, failed], LOCKSTEP_ARGS)["completed"] is False
    assert lockstep_summary([*flights, failed], LOCKSTEP_ARGS)["exit_code"] == 3
    one = lockstep_summary(flights[:1], LOCKSTEP_ARGS)
    assert one["realtime_factor"] == 3.0 and "flights" not in one  # one flight: its own summary, as before


def test_the_ratio_to_the_peer_is_of_the_means_and_each_flight_sees_its_neighbours() -> None:
    runs = [{"sim_s_per_wall_s": value} for value in (2.0, 1.6, 2.4, 2.0)]
    section = peer_section(runs, [4.0, 4.4, 3.6])
    assert section["sim_s_per_wall_s_mean"] == pytest.approx(2.0)
    assert section["ours_vs_peer"] == pytest.approx(4.0 / 2.0)
    assert section["ours_vs_peer_each"] == pytest.approx([4.0 / 1.8, 4.4 / 2.0, 3.6 / 2.2])
    # A peer run that failed leaves the mean to the others and no ratio for the flights beside it.
    runs[1] = {"skipped": "it crashed"}
    section = peer_section(runs, [4.0, 4.4, 3.6])
    assert section["sim_s_per_wall_s_mean"] == pytest.approx(6.4 / 3)
    assert section["ours_vs_peer_each"][:2] == [None, None] and section["ours_vs_peer_each"][2] == pytest.approx(
        3.6 / 2.2)
    assert peer_section(runs, [4.0, None, 3.6])["ours_vs_peer"] is None  # a flight of ours without a figure


def test_the_peer_runs_before_our_first_lockstep_flight_and_after_each(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    order: list[str] = []
    factors = iter([3.0, 5.0, 4.0])

    def fly(up_args: list[str], runs_dir: Path, name: str, env: dict[str, str] | None = None) -> FlightResult:
        order.append(name)
        return synthetic_flight(runs_dir / name, [5.0, 7.0], 100.0, 90.0, realtime_factor=next(factors))

    def peer() -> dict[str, float]:
        order.append("peer")
        return {"sim_s_per_wall_s": 2.0}

    monkeypatch.setattr(bench_flights, "fly", fly)
    section = bench_flights.run_closed_loop(tmp_path, "env1", False, None, render_process_too=False, peer=peer,
                                            lockstep_flights=3)
    assert order == ["peer", "lockstep", "peer", "lockstep-2", "peer", "lockstep-3", "peer"]
    assert section["lockstep"]["realtime_factor"] == pytest.approx(4.0)
    assert section["lockstep"]["whole_flight"] is True
    assert section["peer"]["ours_vs_peer"] == pytest.approx(2.0)
    assert section["peer"]["ours_vs_peer_each"] == pytest.approx([1.5, 2.5, 2.0])
    table = table_with("closed_loop", section)
    assert "lockstep (whole flight), 3 flights: 4.00 sim s per wall s on average (3.00, 5.00, 4.00)" in table
    assert "before our first lockstep flight and after each of the 3: 2.00, 2.00, 2.00, 2.00" in table
    assert "each flight of ours against the peer runs on either side: 1.50, 2.50, 2.00" in table


def test_bad_lockstep_flights_exit_2_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--lockstep-flights", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--lockstep-flights 0: must be >= 1" in err, err


def test_the_fleet_pairs_alternate_and_compare_their_means(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    order: list[str] = []
    fps = {"fleet2": 100.0, "fleet4": 160.0, "fleet4_tiny": 80.0, "fleet4_tiny-2": 70.0, "fleet4-2": 140.0}

    def fly(up_args: list[str], runs_dir: Path, name: str, env: dict[str, str] | None = None) -> FlightResult:
        order.append(name)
        assert (env == bench_flights.TINY_ENV) == ("tiny" in name)
        count = int(up_args[up_args.index("--vehicles") + 1])
        per_vehicle = {f"mav{k}": {"camera_fps_mean": fps[name] / count} for k in range(count)}
        return FlightResult(0, {"vehicles": per_vehicle}, {}, 40.0, [1.0] * 3, [1.0] * 3, [], None)

    monkeypatch.setattr(bench_flights, "fly", fly)
    fleet = bench_flights.run_fleet(tmp_path, "env1", [2, 4], 40.0, baseline_count=4, baseline_pairs=2)
    assert order == ["fleet2", "fleet4", "fleet4_tiny", "fleet4_tiny-2", "fleet4-2"]
    assert fleet["4"]["fps_total"] == pytest.approx(160.0) and fleet["4_tiny"]["fps_total"] == pytest.approx(80.0)
    assert fleet["4"]["vs_tiny"] == pytest.approx(150.0 / 75.0)
    assert fleet["4_pairs"] == {"fps_total": pytest.approx([160.0, 140.0]), "fps_total_tiny": pytest.approx([80.0, 70.0])}
    assert "vs_tiny" not in fleet["2"]
    table = table_with("fleet", fleet)
    assert "4 against tiny, 2 alternated pairs (ours, tiny, tiny, ours, ...): 160.0, 140.0 against 80.0, 70.0" in table
    assert "(2.00 x tiny)" in table
    # One pair, as before: no pairs entry, the ratio of the two flights.
    order.clear()
    one = bench_flights.run_fleet(tmp_path, "env1", [4], 40.0, baseline_count=4, baseline_pairs=1)
    assert order == ["fleet4", "fleet4_tiny"] and "4_pairs" not in one and one["4"]["vs_tiny"] == pytest.approx(2.0)


def test_a_ratio_of_means_needs_every_figure() -> None:
    assert bench_flights.ratio_of_means([4.0, 2.0], [1.0, 2.0]) == pytest.approx(2.0)
    assert bench_flights.ratio_of_means([4.0, None], [1.0]) is None
    assert bench_flights.ratio_of_means([4.0], []) is None
    assert bench_flights.ratio_of_means([4.0], [0.0]) is None
