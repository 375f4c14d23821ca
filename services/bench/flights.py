"""Whole-system benchmarks: ``mavline up`` run as it ships, its figures read back from the run folder's
metrics.json (the monitor measures camera FPS, frame -> command latency and the realtime factor already), and the
CPU time of every process it started, read from /proc.

    closed loop, realtime   camera FPS mean/min/max (wall, while following), frame -> command latency median/p99
    closed loop, lockstep   sim seconds per wall second over a whole env1 flight (the serial loop, and the loop with
                            the render process on), alternated with the peer simulator's bare simulation (peer.py)
    fleet                   ``--vehicles N`` in lockstep for a fixed wall time: frames per second per vehicle and in
                            all, and the CPU the fleet used; N = 4 also with TinyRenderer, right after, as the baseline

Any flight may be told to run beside ``busy`` processes that each keep a core busy (the machine made slower).

Each flight listens on a free loopback port of its own (other people's systems may be on 7447).
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from services.bench.stats import load_average
from services.bench.transport import free_port

T = TypeVar("T")
CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK")
CPU_SAMPLE_PERIOD_S = 0.25
FLYING_MARGIN_S = 1.0


def _children(pid: int) -> list[int]:
    """Direct children of ``pid`` (every thread's), from /proc; empty once it has gone."""
    found: list[int] = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            text = Path(f"/proc/{pid}/task/{task}/children").read_text()
            found += [int(child) for child in text.split()]
    except OSError:
        pass
    return found


def _cpu_ticks(pid: int) -> int | None:
    """utime + stime of ``pid`` in clock ticks, or None once it has gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()  # the command name may hold spaces: fields start after its ')'
    return int(fields[11]) + int(fields[12])  # fields 14 and 15 of proc(5), counted from the state field (3)


def _label(pid: int) -> str:
    """``camera_sim/mav1`` for ``python -m services.camera_sim --id mav1 ...``; ``launcher``; else the command."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return str(pid)
    words = [word.decode(errors="replace") for word in argv if word]
    if not words:
        return ""  # a zombie: its command line is gone
    if "-m" in words and words.index("-m") + 1 < len(words):
        module = words[words.index("-m") + 1]
        service = module.removeprefix("services.").split(".")[-1] if module.startswith("services.") else module
        service = {"view_shell": "view", "cli": "launcher"}.get(service, service)
        vehicle = words[words.index("--id") + 1] if "--id" in words[:-1] else None
        return f"{service}/{vehicle}" if vehicle else service
    return " ".join(words[:2])


class ProcessTreeCpu:
    """Samples the CPU time of a process and all its descendants every CPU_SAMPLE_PERIOD_S until stopped.

    A process's last sample stands for its total, so up to one period of its last moments is missed. Every sample
    is also kept with its time (``time.time()``), so :meth:`window` can say how much CPU a stretch of the run used
    (the flight itself, without the start-up and the reports at the end)."""

    def __init__(self, root_pid: int) -> None:
        self.root_pid = root_pid
        self.ticks: dict[int, int] = {}
        self.labels: dict[int, str] = {}
        self.history: list[tuple[float, dict[int, int]]] = []  # (epoch s, {pid: ticks}) per sample
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cpu-sampler", daemon=True)
        self._started = time.monotonic()
        self.wall_s = 0.0

    def __enter__(self) -> ProcessTreeCpu:
        self._thread.start()
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self._stop.set()
        self._thread.join()
        self.wall_s = time.monotonic() - self._started

    def _run(self) -> None:
        while not self._stop.is_set():
            self.sample()
            self._stop.wait(CPU_SAMPLE_PERIOD_S)

    def sample(self) -> None:
        pending = [self.root_pid]
        while pending:
            pid = pending.pop()
            ticks = _cpu_ticks(pid)
            if ticks is None:
                continue
            # Read every time: a child caught between fork and exec still shows its parent's command line. An exited
            # process (a zombie until reaped) has an empty one: it keeps the label it had.
            label = _label(pid)
            if label or pid not in self.labels:
                self.labels[pid] = label or str(pid)
            self.ticks[pid] = ticks
            pending += _children(pid)
        self.history.append((time.time(), dict(self.ticks)))

    def window(self, start_epoch_s: float, end_epoch_s: float) -> dict[str, Any] | None:
        """Cores used per service and in all between two wall-clock times (the samples nearest inside them)."""
        inside = [(t, ticks) for t, ticks in self.history if start_epoch_s <= t <= end_epoch_s]
        if len(inside) < 2:
            return None
        (t0, first), (t1, last) = inside[0], inside[-1]
        span = t1 - t0
        by_service: dict[str, float] = collections.defaultdict(float)
        for pid, ticks in last.items():
            by_service[self.labels[pid].split("/")[0]] += (ticks - first.get(pid, 0)) / CLOCK_TICKS_PER_S / span
        return {"span_s": span, "cores_used": sum(by_service.values()),
                "cores_by_service": dict(sorted(by_service.items()))}

    def result(self) -> dict[str, Any]:
        """CPU seconds per process (by label; a restarted service adds up) and in all, and cores used on average."""
        per_label: dict[str, float] = collections.defaultdict(float)
        for pid, ticks in self.ticks.items():
            per_label[self.labels[pid]] += ticks / CLOCK_TICKS_PER_S
        total = sum(per_label.values())
        by_service: dict[str, float] = collections.defaultdict(float)
        for label, seconds in per_label.items():
            by_service[label.split("/")[0]] += seconds
        wall = max(self.wall_s, 1e-9)
        return {
            "wall_s": self.wall_s,
            "processes": len(self.ticks),
            "cpu_s_total": total,
            "cores_used": total / wall,
            "machine_pct": 100.0 * total / wall / (os.cpu_count() or 1),
            "cpu_s_by_service": dict(sorted(by_service.items())),
            "cpu_s_by_process": dict(sorted(per_label.items())),
        }


@dataclass(frozen=True)
class FlightResult:
    """One ``mavline up``: its exit code, the run folder's metrics.json, the CPU it used, the load around it."""

    exit_code: int
    metrics: dict[str, Any]
    cpu: dict[str, Any]
    wall_s: float
    load_before: list[float]
    load_after: list[float]
    log_tail: list[str]
    run_dir: Path | None = None  # the run folder the monitor wrote (None: it wrote none)


def fly(up_args: list[str], runs_dir: Path, name: str, env: dict[str, str] | None = None) -> FlightResult:
    """Run ``mavline up UP_ARGS --out RUNS_DIR/NAME --listen <free port>`` (with ``env`` added to the environment its
    services inherit, e.g. ``MAVLINE_CAMERA_SIM_RENDERER``) and read what it left."""
    out = runs_dir / name
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    argv = [sys.executable, "-m", "services.cli", "up", *up_args, "--out", str(out),
            "--listen", f"tcp/127.0.0.1:{free_port()}"]
    log_file = out / "up.log"
    load_before = load_average()
    started = time.monotonic()
    with log_file.open("wb") as log_handle:
        process = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log_handle, stderr=subprocess.STDOUT,
                                   env={**os.environ, **(env or {})})
        with ProcessTreeCpu(process.pid) as cpu:
            exit_code = process.wait()
    wall_s = time.monotonic() - started
    metrics: dict[str, Any] = {}
    folders = [path for path in out.iterdir() if path.is_dir()]
    cpu_figures = cpu.result()
    if folders:
        try:
            metrics = json.loads((folders[0] / "metrics.json").read_text())
        except (OSError, json.JSONDecodeError):
            metrics = {}
        span = flying_span(folders[0], metrics)
        cpu_figures["while_flying"] = None if span is None else cpu.window(*span)
    tail = log_file.read_text(errors="replace").splitlines()[-5:]
    return FlightResult(exit_code, metrics, cpu_figures, wall_s, load_before, load_average(), tail,
                        folders[0] if folders else None)


def flying_span(run_dir: Path, metrics: dict[str, Any]) -> tuple[float, float] | None:
    """(start, end) epoch seconds during which every vehicle of the run flew, from each vehicle's metrics.json: it is
    written shortly after its flight ended (the monitor's END_SETTLE_NS of listening, then the recording is closed)
    and ``wall_time_s`` after its first state. FLYING_MARGIN_S more is cut from both ends so that neither start-up
    nor the landed vehicle leaks in."""
    from services.monitor.shell import END_SETTLE_NS  # the monitor's own figure, should it change again

    settle_s = END_SETTLE_NS / 1e9
    vehicles = metrics.get("vehicles") if "vehicles" in metrics else {None: metrics}
    spans = []
    for vehicle_id, vehicle_metrics in (vehicles or {}).items():
        folder = run_dir if vehicle_id is None else run_dir / vehicle_id
        wall = vehicle_metrics.get("wall_time_s")
        try:
            written = (folder / "metrics.json").stat().st_mtime
        except OSError:
            return None
        if wall is None:
            return None
        flight_end = written - settle_s
        spans.append((flight_end - wall + FLYING_MARGIN_S, flight_end - FLYING_MARGIN_S))
    if not spans:
        return None
    start, end = max(s for s, _ in spans), min(e for _, e in spans)
    return (start, end) if end > start else None


LOOP_KEYS = ("completed", "completion_pct", "crashed", "end_reason", "flight_time_s", "sim_time_s", "wall_time_s",
             "realtime_factor", "camera_fps_mean", "camera_fps_min", "camera_fps_max", "camera_sim_fps_mean",
             "camera_frames", "camera_frames_missed", "frames_without_cmd", "cmd_late_frames",
             "latency_frame_to_cmd_ms_median", "latency_frame_to_cmd_ms_p99", "latency_frame_to_line_ms_median",
             "latency_frame_to_line_ms_p99", "xte_rms_m")


def _flight_summary(result: FlightResult, up_args: list[str], env: dict[str, str] | None = None) -> dict[str, Any]:
    return {
        "command": [*(f"{k}={v}" for k, v in (env or {}).items()), "mavline", "up", *up_args],
        "exit_code": result.exit_code,
        **{key: result.metrics.get(key) for key in LOOP_KEYS},
        "cpu": result.cpu,
        "load": {"before": result.load_before, "after": result.load_after},
        **({"log_tail": result.log_tail} if not result.metrics else {}),
    }


def frame_latencies_ms(run_dir: Path | None) -> list[float]:
    """Frame -> command latency (ms) of every frame the monitor saw answered, from the run folder's line.csv (the
    figures its metrics.json summarises); empty without a readable one."""
    from services.monitor.run_data import RunDataError, read_table

    if run_dir is None:
        return []
    try:
        column = read_table(run_dir / "line.csv", ("cmd_latency_ms",))["cmd_latency_ms"]
    except RunDataError:
        return []
    return [float(value) for value in column if value == value]  # NaN: a frame without an answer


def round_name(base: str, round_number: int) -> str:
    """The run folder's name of round ``round_number`` (from 1) of a repeated flight: ``base``, ``base-2``, ..."""
    return base if round_number == 1 else f"{base}-{round_number}"


def round_order(items: Sequence[T], round_number: int) -> list[T]:
    """``items`` in the order round ``round_number`` (from 1) flies them: as given, then reversed, and so on, so that
    a machine that drifts within the sitting weighs on each alike."""
    return list(items) if round_number % 2 else list(reversed(items))


def _pooled_latencies_ms(flights: Sequence[FlightResult]) -> list[float]:
    """The frame -> command latencies of every answered frame of every flight, in flight order."""
    return [value for flight in flights for value in frame_latencies_ms(flight.run_dir)]


def _across(summaries: Sequence[dict[str, Any]], key: str, pick: Callable[[list[Any]], Any]) -> Any:
    """``pick`` of the flights' ``key``, or None if a flight lacks it."""
    values = [summary.get(key) for summary in summaries]
    return None if any(value is None for value in values) else pick(values)


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def _outcome(summaries: list[dict[str, Any]]) -> dict[str, Any]:
    """What every summary of several flights says of them alike: the first failing exit code, completed only if
    every flight did, the load before the first and after the last, and each flight's own summary."""
    return {
        "exit_code": next((summary["exit_code"] for summary in summaries if summary["exit_code"]), 0),
        "completed": all(summary.get("completed") is True for summary in summaries),
        "load": {"before": summaries[0]["load"]["before"], "after": summaries[-1]["load"]["after"]},
        "flights": summaries,
    }


def pooled_summary(flights: list[FlightResult], up_args: list[str]) -> dict[str, Any]:
    """One summary of several flights of the same command, with the keys of one flight's: the camera figures of the
    worst flight (lowest mean, lowest min, highest max), completed only if every flight did, the first failing exit
    code, and the frame -> command median and p99 over every frame of every flight (for one flight, its monitor's
    own figures). ``frames_over_ms`` is the share of the pooled frames later than the real-time target's
    REALTIME_P99_MS; ``flights`` keeps each flight's summary (the only place for figures that do not pool, such as the
    frame -> line latency)."""
    from services.bench.suite import REALTIME_P99_MS
    from services.monitor.stats import summarize

    summaries = [_flight_summary(flight, up_args) for flight in flights]
    latencies = _pooled_latencies_ms(flights)
    pooled = summarize(latencies)
    late = sum(value > REALTIME_P99_MS for value in latencies)
    first = summaries[0] if len(summaries) == 1 else {"command": summaries[0]["command"]}
    return {
        **first,
        **_outcome(summaries),
        "camera_fps_mean": _across(summaries, "camera_fps_mean", min),
        "camera_fps_min": _across(summaries, "camera_fps_min", min),
        "camera_fps_max": _across(summaries, "camera_fps_max", max),
        "latency_frame_to_cmd_ms_median": pooled.median,
        "latency_frame_to_cmd_ms_p99": pooled.p99,
        "frames_pooled": pooled.count,
        "frames_over_ms": {"limit_ms": REALTIME_P99_MS, "pct": 100.0 * late / len(latencies) if latencies else None},
    }


def p99_vs_quiet(busy: dict[str, Any], quiet: dict[str, Any]) -> float | None:
    """The busy flights' frame -> command p99 over the quiet real-time flight's of the same run (None if either is
    missing). The spinners leave the flight software half the CPU, so about 2 means a tail that slows as the CPU does;
    an absolute p99 target then holds only on an hour whose quiet p99 is under half of it."""
    busy_p99, quiet_p99 = busy.get("latency_frame_to_cmd_ms_p99"), quiet.get("latency_frame_to_cmd_ms_p99")
    return None if busy_p99 is None or not quiet_p99 else busy_p99 / quiet_p99


@contextlib.contextmanager
def busy_processes(count: int) -> Iterator[list[int]]:
    """``count`` processes that each keep one core busy (a spinning Python loop) while the block runs: the machine
    made slower for everything else; stopped (by their pids) when the block ends."""
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL)
                for _ in range(count)]
    try:
        yield [spinner.pid for spinner in spinners]
    finally:
        for spinner in spinners:
            spinner.kill()
            spinner.wait()


RENDER_PROCESS_ENV = {"MAVLINE_CAMERA_SIM_RENDER_PROCESS": "true"}
TINY_ENV = {"MAVLINE_CAMERA_SIM_RENDERER": "tiny"}


def run_closed_loop(runs_dir: Path, world: str, realtime: bool, lockstep_timeout_s: float | None,
                    busy: int = 0, render_process_too: bool = True, peer: Any = None,
                    busy_flights: int = 1, lockstep_flights: int = 1) -> dict[str, Any]:
    """The ``closed_loop`` section: a whole flight in real time (if asked; beside ``busy`` spinning processes too,
    if any, as shipped and then with ``--placement shared``, ``busy_flights`` times each, alternated, each kind
    pooled by :func:`pooled_summary`), then lockstep (cut short by the monitor's land request after
    ``lockstep_timeout_s`` wall seconds, if given), the serial loop ``lockstep_flights`` times (summarised by
    :func:`lockstep_summary`) and, if asked, the render process once; ``peer()`` (if given) runs the peer simulator
    before the first serial lockstep flight and after each, and the section records the ratio."""
    section: dict[str, Any] = {}
    if realtime:
        args = ["--world", world, "--clock", "realtime"]
        section["realtime"] = _flight_summary(fly(args, runs_dir, "realtime"), args)
        if busy:
            # Right after the default (the flight software on CPUs of its own), the same beside the same busy
            # processes with every process placed by the OS: what the split buys on a machine made slower. One
            # flight's p99 spreads by a few ms, so ``busy_flights`` pairs alternate and their frames are pooled.
            shared_args = [*args, "--placement", "shared"]
            split_flights: list[FlightResult] = []
            shared_flights: list[FlightResult] = []
            with busy_processes(busy):
                for round_number in range(1, busy_flights + 1):
                    split_flights.append(fly(args, runs_dir, round_name("realtime_busy", round_number)))
                    shared_flights.append(fly(shared_args, runs_dir, round_name("realtime_busy_shared", round_number)))
            for key, pool, flown in (("realtime_busy", split_flights, args),
                                     ("realtime_busy_shared", shared_flights, shared_args)):
                summary = {**pooled_summary(pool, flown), "busy_processes": busy}
                summary["p99_vs_quiet"] = p99_vs_quiet(summary, section["realtime"])
                section[key] = summary
    else:
        section["realtime"] = {"skipped": "--quick: a whole real-time flight takes about two minutes"}
    args = ["--world", world, "--clock", "lockstep"]
    if lockstep_timeout_s is not None:
        args += ["--timeout", f"{lockstep_timeout_s:g}"]
    # The machine's speed drifts by a quarter within minutes, ours and the peer's alike: the peer runs before our
    # first flight and after each one, so that every flight of ours has a peer reading on either side.
    peer_runs = [peer()] if peer is not None else []
    serial_flights: list[FlightResult] = []
    for round_number in range(1, lockstep_flights + 1):
        serial_flights.append(fly(args, runs_dir, round_name("lockstep", round_number)))
        if peer is not None:
            peer_runs.append(peer())
    summary = lockstep_summary(serial_flights, args)
    summary["whole_flight"] = lockstep_timeout_s is None
    section["lockstep"] = summary
    if render_process_too:
        rp = _flight_summary(fly(args, runs_dir, "lockstep_rp", RENDER_PROCESS_ENV), args, RENDER_PROCESS_ENV)
        rp["whole_flight"] = lockstep_timeout_s is None
        section["lockstep_render_process"] = rp
    if peer is not None:
        ours = [flight.get("realtime_factor") for flight in summary.get("flights", [summary])]
        section["peer"] = peer_section(peer_runs, ours)
    return section


def lockstep_summary(flights: list[FlightResult], up_args: list[str]) -> dict[str, Any]:
    """One summary of several lockstep flights of the same command: ``realtime_factor`` and the camera's mean frame
    rate are the flights' means, the frame -> command median is over every frame of every flight, completed only if
    every flight did, the first failing exit code; ``flights`` keeps each flight's summary (its CPU among them). For
    one flight, its own summary."""
    from services.monitor.stats import summarize

    summaries = [_flight_summary(flight, up_args) for flight in flights]
    if len(summaries) == 1:
        return summaries[0]
    return {
        "command": summaries[0]["command"],
        **_outcome(summaries),
        "realtime_factor": _across(summaries, "realtime_factor", _mean),
        "camera_fps_mean": _across(summaries, "camera_fps_mean", _mean),
        "latency_frame_to_cmd_ms_median": summarize(_pooled_latencies_ms(flights)).median,
    }


def peer_section(runs: list[dict[str, Any]], ours: Sequence[float | None]) -> dict[str, Any]:
    """The peer runs (one before our first lockstep flight and one after each) against our flights' sim s per wall
    s: ``ours_vs_peer`` is the mean of ours over the mean of the peer's; ``ours_vs_peer_each`` is each flight of ours
    over the mean of the two peer runs on either side of it (None where one of them did not run)."""
    factors = [run["sim_s_per_wall_s"] for run in runs if "sim_s_per_wall_s" in run]
    if not factors:
        return {"runs": runs, "skipped": runs[0].get("skipped") if runs else "no peer run"}
    each: list[float | None] = []
    for k, factor in enumerate(ours):
        around = [run["sim_s_per_wall_s"] for run in runs[k:k + 2] if "sim_s_per_wall_s" in run]
        each.append(factor / _mean(around) if factor is not None and len(around) == 2 else None)
    # A skipped peer run leaves the mean to the others; every flight of ours must have its figure.
    return {"runs": runs, "sim_s_per_wall_s_mean": _mean(factors), "ours_vs_peer": ratio_of_means(ours, factors),
            "ours_vs_peer_each": each}


def peer_runner(python: str, sim_s: float) -> Any:
    """A function that runs services/bench/peer.py under ``python`` once and returns its figures (or
    ``{"skipped": why}``), with the load around it."""
    script = Path(__file__).with_name("peer.py")

    def run() -> dict[str, Any]:
        load_before = load_average()
        done = subprocess.run([python, str(script), "--sim-s", f"{sim_s:g}"], capture_output=True, text=True,
                              stdin=subprocess.DEVNULL)
        if done.returncode != 0:
            why = (done.stderr.strip().splitlines() or [f"exit code {done.returncode}"])[-1]
            return {"skipped": why}
        return {**json.loads(done.stdout.strip().splitlines()[-1]), "python": python,
                "load": {"before": load_before, "after": load_average()}}

    return run


def find_peer_python(explicit: str | None = None) -> str | None:
    """The Python to run the peer with: ``explicit`` (--peer-python or MAVLINE_BENCH_PEER_PYTHON), else the
    project's ``.venv-peer`` (``./dev.sh peer`` makes it), else this interpreter if it has PyFlyt; None if none."""
    import importlib.util

    chosen = explicit or os.environ.get("MAVLINE_BENCH_PEER_PYTHON")
    if chosen:
        return chosen
    local = Path(__file__).resolve().parents[2] / ".venv-peer" / "bin" / "python"
    if local.exists():
        return str(local)
    return sys.executable if importlib.util.find_spec("PyFlyt") is not None else None


def _fleet_figures(args: list[str], result: FlightResult, count: int, env: dict[str, str] | None) -> dict[str, Any]:
    metrics = result.metrics
    per_vehicle_metrics = metrics.get("vehicles") if count > 1 else ({"mav0": metrics} if metrics else None)
    per_vehicle = {
        vehicle_id: {"camera_fps_mean": m.get("camera_fps_mean"), "camera_fps_min": m.get("camera_fps_min"),
                     "line_hz_mean": m.get("rates_mean_hz", {}).get("line"),
                     "realtime_factor": m.get("realtime_factor"), "camera_frames": m.get("camera_frames"),
                     "crashed": m.get("crashed")}
        for vehicle_id, m in (per_vehicle_metrics or {}).items()
    }
    fps = [v["camera_fps_mean"] for v in per_vehicle.values()]
    processed = [v["line_hz_mean"] for v in per_vehicle.values()]
    return {
        "command": [*(f"{k}={v}" for k, v in (env or {}).items()), "mavline", "up", *args],
        "exit_code": result.exit_code,
        "vehicles": per_vehicle,
        "fps_per_vehicle_mean": _mean(fps) if fps and None not in fps else None,
        "fps_total": sum(fps) if fps and None not in fps else None,
        "processed_fps_total": sum(processed) if processed and None not in processed else None,
        "cpu": result.cpu,
        "load": {"before": result.load_before, "after": result.load_after},
        **({"log_tail": result.log_tail} if not metrics else {}),
    }


def run_fleet(runs_dir: Path, world: str, counts: list[int], wall_s: float,
              baseline_count: int | None = 4, baseline_pairs: int = 1) -> dict[str, Any]:
    """The ``fleet`` section: ``--vehicles N`` in lockstep for each N, landed by the monitor after ``wall_s``; for
    N = ``baseline_count`` also with TinyRenderer right after (key ``"<N>_tiny"``) and the ratio of the two. With
    ``baseline_pairs`` K > 1 that pair is flown K times, the order reversed on every second one (ours, tiny, tiny,
    ours, ...): ``vs_tiny`` is then the ratio of the means of the frames per second in all, each pair's flights are
    under ``"<N>_pairs"``, and the ``"<N>"`` and ``"<N>_tiny"`` entries stay the first pair's."""
    results: dict[str, Any] = {}
    for count in counts:
        args = ["--world", world, "--clock", "lockstep", "--vehicles", str(count), "--timeout", f"{wall_s:g}"]
        results[str(count)] = _fleet_figures(args, fly(args, runs_dir, f"fleet{count}"), count, None)
        if count != baseline_count:
            continue
        # The machine's speed drifts within minutes: the pairs alternate so that a drift weighs on both renderers.
        ours_fps, tiny_fps = [results[str(count)]["fps_total"]], []
        for pair in range(1, baseline_pairs + 1):
            for kind in round_order(("ours", "tiny"), pair):
                if pair == 1 and kind == "ours":
                    continue  # the counts' own flight above
                env = TINY_ENV if kind == "tiny" else None
                name = round_name(f"fleet{count}_tiny" if kind == "tiny" else f"fleet{count}", pair)
                figures = _fleet_figures(args, fly(args, runs_dir, name, env), count, env)
                if pair == 1:
                    results[f"{count}_tiny"] = figures
                (tiny_fps if kind == "tiny" else ours_fps).append(figures["fps_total"])
        results[str(count)]["vs_tiny"] = ratio_of_means(ours_fps, tiny_fps)
        if baseline_pairs > 1:
            results[f"{count}_pairs"] = {"fps_total": ours_fps, "fps_total_tiny": tiny_fps}
    return results


def ratio_of_means(ours: Sequence[float | None], theirs: Sequence[float | None]) -> float | None:
    """mean(ours) / mean(theirs), or None if either is empty or holds a None or theirs averages 0."""
    ours_known = [value for value in ours if value is not None]
    theirs_known = [value for value in theirs if value is not None]
    if not ours_known or not theirs_known or len(ours_known) < len(ours) or len(theirs_known) < len(theirs):
        return None
    mean_theirs = _mean(theirs_known)
    return None if not mean_theirs else _mean(ours_known) / mean_theirs


def temporary_runs_dir() -> Path:
    return Path(tempfile.mkdtemp(prefix="mavline-bench-"))


SECURITY_KEYS = ("camera_fps_mean", "latency_frame_to_cmd_ms_median", "latency_frame_to_cmd_ms_p99", "completed")


def run_security_cost(runs_dir: Path, world: str, pairs: int, wall_s: float) -> dict[str, Any]:
    """The ``security`` section: ``mavline up`` as shipped (mutual TLS and the access policy) against ``--insecure``
    (the same router and clients over plain TCP, no policy), lockstep for ``wall_s`` wall seconds each, in
    alternation (secured first in odd pairs, insecure first in even ones), so that the machine's drift falls on both;
    the medians over the pairs and their ratio."""
    import statistics

    flown: dict[str, list[dict[str, Any]]] = {"tls": [], "insecure": []}
    for pair in range(pairs):
        order = ("tls", "insecure") if pair % 2 == 0 else ("insecure", "tls")
        for kind in order:
            args = ["--world", world, "--clock", "lockstep", "--timeout", f"{wall_s:g}"]
            if kind == "insecure":
                args.append("--insecure")
            result = fly(args, runs_dir, f"security-{kind}-{pair}")
            flown[kind].append({"command": ["mavline", "up", *args], "exit_code": result.exit_code,
                                **{key: result.metrics.get(key) for key in SECURITY_KEYS},
                                "load": {"before": result.load_before, "after": result.load_after}})

    def median(kind: str, key: str) -> float | None:
        values = [f[key] for f in flown[kind] if isinstance(f.get(key), (int, float))]
        return statistics.median(values) if values else None

    medians = {kind: {key: median(kind, key) for key in SECURITY_KEYS[:3]} for kind in flown}
    ratios = {key: (medians["tls"][key] / medians["insecure"][key]
                    if medians["tls"][key] and medians["insecure"][key] else None) for key in SECURITY_KEYS[:3]}
    return {"pairs": pairs, "wall_s_each": wall_s, "flights": flown, "median": medians, "tls_over_insecure": ratios}
