"""Alternated flights of a few settings, side by side in one sitting, each one's frames pooled (not part of CI).

    python tools/ab_flights.py ARM ARM... [--rounds N] [--busy N] [--world W] [--clock realtime|lockstep]
                               [--runs-dir DIR] [-- MORE_UP_ARGS...]

An ARM is ``NAME`` (as shipped) or ``NAME:VAR=VALUE[,VAR=VALUE...]``: environment variables for that arm's
``mavline up`` and the services it starts, e.g. ``settle0:MAVLINE_CAMERA_SIM_REALTIME_SETTLE_S=0``. Each round
flies every arm once (``mavline up --world W --clock C``), in the order given on odd rounds and reversed on even
ones, so that a machine that gets slower within the sitting weighs on every arm alike; ``--busy N`` keeps N
spinning processes beside every flight (the machine made slower, as ``mavline bench --busy``).

Why: one flight's frame -> command p99 beside busy processes spreads by several ms from flight to flight and the
machine drifts by the hour, so a lever worth a millisecond or two is only seen in several alternated flights
(BENCHMARKS.md, issue 12). One line per flight as it lands; at the end, per arm: each flight's p99, the median and
p99 over every frame of its flights (each run folder's line.csv, pooled as ``mavline bench --busy-flights`` pools),
the share of frames over 20 ms, the worst flight's camera figures; in lockstep, sim seconds per wall second. For
each arm after the first: in how many rounds it beat the first arm.
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.bench.flights import (  # noqa: E402
    FlightResult,
    busy_processes,
    fly,
    pooled_summary,
    round_order,
    temporary_runs_dir,
)
from services.bench.suite import _f  # noqa: E402  (the bench table's number format: "-" for None)

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,40}$")
_VARIABLE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class UsageError(ValueError):
    """A bad command line: one line for the user, exit code 2."""


@dataclass(frozen=True)
class Arm:
    """One setting: its name and the environment its flights add."""

    name: str
    env: dict[str, str] = field(default_factory=dict)


def parse_arm(text: str) -> Arm:
    """``NAME`` or ``NAME:VAR=VALUE[,VAR=VALUE...]`` -> Arm; UsageError says what is wrong."""
    name, _, assignments = text.partition(":")
    if not _NAME.match(name):
        raise UsageError(f"arm {text!r}: its name must be 1-40 letters, digits, '_', '-' or '.'")
    env: dict[str, str] = {}
    for assignment in filter(None, assignments.split(",")):
        variable, equals, value = assignment.partition("=")
        if not equals or not _VARIABLE.match(variable):
            raise UsageError(f"arm {text!r}: {assignment!r} is not VAR=VALUE")
        env[variable] = value
    if assignments and not env:
        raise UsageError(f"arm {text!r}: nothing after ':' (give VAR=VALUE, or the name alone)")
    return Arm(name, env)


def parse_arms(texts: Sequence[str]) -> list[Arm]:
    arms = [parse_arm(text) for text in texts]
    names = [arm.name for arm in arms]
    if len(set(names)) != len(names):
        raise UsageError(f"arm names repeat: {', '.join(names)}")
    return arms


def figure(result: FlightResult, clock: str) -> float | None:
    """The flight's figure: frame -> command p99 (ms, lower is better) in real time; sim s per wall s (higher is
    better) in lockstep. None for a flight that left no metrics."""
    key = "latency_frame_to_cmd_ms_p99" if clock == "realtime" else "realtime_factor"
    value = result.metrics.get(key)
    return float(value) if isinstance(value, (int, float)) else None


def wins(first: Sequence[float | None], other: Sequence[float | None], clock: str) -> tuple[int, int]:
    """(rounds ``other`` beat ``first``, rounds with both figures) over the rounds both flew."""
    pairs = [(a, b) for a, b in zip(first, other) if a is not None and b is not None]
    better = sum((b < a) if clock == "realtime" else (b > a) for a, b in pairs)
    return better, len(pairs)


def arm_line(arm: Arm, flights: list[FlightResult], up_args: list[str], clock: str) -> str:
    """The arm's line of the final table."""
    figures = [figure(flight, clock) for flight in flights]
    digits = 1 if clock == "realtime" else 2
    each = ", ".join(_f(value, digits) for value in figures)
    if clock == "lockstep":
        known = [value for value in figures if value is not None]
        return f"{arm.name:>12}  sim s per wall s {each}  (mean {_f(statistics.fmean(known) if known else None)})"
    pooled = pooled_summary(flights, up_args)
    late = pooled["frames_over_ms"]
    return (f"{arm.name:>12}  p99 each {each} | pooled median {_f(pooled['latency_frame_to_cmd_ms_median'], 1)} p99 "
            f"{_f(pooled['latency_frame_to_cmd_ms_p99'], 1)} ms over {pooled['frames_pooled']} frames, "
            f"{_f(late['pct'], 1)} % over {late['limit_ms']:g} ms | camera worst mean "
            f"{_f(pooled['camera_fps_mean'], 1)} min {_f(pooled['camera_fps_min'], 0)} | "
            f"completed {'all' if pooled['completed'] else 'NOT all'}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tools/ab_flights.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("arms", nargs="+", metavar="ARM", help="NAME or NAME:VAR=VALUE[,VAR=VALUE...]")
    parser.add_argument("--rounds", type=int, default=4, help="flights of each arm (default 4)")
    parser.add_argument("--busy", type=int, default=0, metavar="N", help="spinning processes beside every flight")
    parser.add_argument("--world", default="env1", help="world to fly (default env1)")
    parser.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime")
    parser.add_argument("--runs-dir", metavar="DIR", help="keep the run folders here (default: a temporary folder)")
    return parser


def split_up_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(this tool's arguments, those after the first ``--``, for mavline up)."""
    argv = list(argv)
    if "--" not in argv:
        return argv, []
    cut = argv.index("--")
    return argv[:cut], argv[cut + 1:]


def main(argv: Sequence[str] | None = None) -> int:
    own, extra = split_up_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    try:
        arms = parse_arms(args.arms)
        if args.rounds < 1:
            raise UsageError(f"--rounds {args.rounds}: must be at least 1")
        if args.busy < 0:
            raise UsageError(f"--busy {args.busy}: must be 0 or more")
    except UsageError as exc:
        print(f"tools/ab_flights.py: {exc}", file=sys.stderr)
        return EXIT_USAGE
    up_args = ["--world", args.world, "--clock", args.clock, *extra]
    runs_dir = Path(args.runs_dir) if args.runs_dir else temporary_runs_dir()
    flights: dict[str, list[FlightResult]] = {arm.name: [] for arm in arms}
    total = args.rounds * len(arms)
    print(f"{total} flights ({len(arms)} arms x {args.rounds} rounds) beside {args.busy} busy process(es); run "
          f"folders in {runs_dir}", flush=True)
    interrupted = False
    try:
        with busy_processes(args.busy):
            for round_number in range(1, args.rounds + 1):
                for arm in round_order(arms, round_number):
                    result = fly(up_args, runs_dir, f"{arm.name}-{round_number}", arm.env)
                    flights[arm.name].append(result)
                    value = figure(result, args.clock)
                    shown = "no metrics" if value is None else (f"p99 {value:.1f} ms" if args.clock == "realtime"
                                                                else f"{value:.2f} sim s per wall s")
                    done = sum(len(kept) for kept in flights.values())
                    print(f"[{done}/{total}] round {round_number} {arm.name}: {shown}, exit {result.exit_code}",
                          flush=True)
                    if result.exit_code == EXIT_USAGE:  # mavline up refused its arguments: so would every flight
                        print("mavline up refused its arguments:\n  " + "\n  ".join(result.log_tail),
                              file=sys.stderr)
                        return EXIT_USAGE
    except KeyboardInterrupt:  # Ctrl-C also stopped the flight under way: sum up the flights that landed
        interrupted = True
        print(f"\nstopped after {sum(len(kept) for kept in flights.values())} of {total} flights", flush=True)
    print()
    for arm in arms:
        if flights[arm.name]:
            print(arm_line(arm, flights[arm.name], up_args, args.clock))
    baseline = [figure(flight, args.clock) for flight in flights[arms[0].name]]
    for arm in arms[1:]:
        better, rounds = wins(baseline, [figure(flight, args.clock) for flight in flights[arm.name]], args.clock)
        print(f"{arm.name} beat {arms[0].name} in {better} of {rounds} rounds")
    if interrupted:
        return EXIT_INTERRUPTED
    failed = any(result.exit_code != 0 for kept in flights.values() for result in kept)
    return EXIT_FAILED if failed else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
