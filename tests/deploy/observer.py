"""A passive Zenoh peer that times the flight from outside: when each camera frame and each command arrived.

Run by the deployment tests inside the stack's network namespace (``ip netns exec``), next to the services::

    python tests/deploy/observer.py --connect tcp/127.0.0.1:7447 --out observation.json

It writes ``observation.json`` once the vehicle has landed or crashed (or on SIGTERM):
``frames`` [[seq, t], ...] for every camera frame, ``commands`` [[frame_seq, t], ...] for the first cmd_vel answering
each frame, ``phases`` [[phase, t], ...] for every phase change, with t in seconds of this process's monotonic clock
taken in the Zenoh callback, i.e. at arrival. The frame -> command latency of frame N is then the arrival of the first
command with frame_seq N minus the arrival of frame N: both cross the same kind of link to this peer, so what is left
is the detector's and navigator's work plus the links between them.
"""

from __future__ import annotations

import argparse
import collections
import json
import signal
import sys
import threading
import time
from pathlib import Path

import zenoh

from common import config, topics
from common.messages import CameraImage, MessageError, Phase, VehicleState, VelocityCommand

END_PHASES = (Phase.LANDED, Phase.CRASHED)
LINGER_S = 1.0  # after the end phase, so the last commands are in


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", action="append", required=True)
    parser.add_argument("--listen", action="append", default=None)
    parser.add_argument("--zenoh-config", default=None)
    parser.add_argument("--id", default=topics.DEFAULT_VEHICLE_ID)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--max-wall-s", type=float, default=600.0)
    args = parser.parse_args()

    arrivals: collections.deque[tuple[str, float, bytes]] = collections.deque()
    wake = threading.Event()

    def on(name: str):
        def callback(sample: zenoh.Sample) -> None:
            arrivals.append((name, time.monotonic(), sample.payload.to_bytes()))
            wake.set()
        return callback

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    settings = config.ZenohSettings(connect=tuple(args.connect), listen=tuple(args.listen or ()),
                                    config_file=args.zenoh_config)
    frames: list[tuple[int, float]] = []
    commands: dict[int, float] = {}
    phases: list[tuple[str, float]] = []
    ended_at: float | None = None
    started = time.monotonic()
    with zenoh.open(config.build_zenoh_config(settings)) as session:
        subscribers = [session.declare_subscriber(topic.key(args.id), on(topic.name))
                       for topic in (topics.CAMERA_IMAGE, topics.CMD_VEL, topics.STATE)]
        while not stop.is_set():
            wake.wait(0.2)
            wake.clear()
            while arrivals:
                name, arrived, payload = arrivals.popleft()
                try:
                    if name == topics.CAMERA_IMAGE.name:
                        frames.append((CameraImage.decode(payload).seq, arrived))
                    elif name == topics.CMD_VEL.name:
                        commands.setdefault(VelocityCommand.decode(payload).frame_seq, arrived)
                    else:
                        phase = VehicleState.decode(payload).phase
                        if not phases or phases[-1][0] != phase:
                            phases.append((str(phase), arrived))
                            if phase in END_PHASES and ended_at is None:
                                ended_at = arrived
                except MessageError as exc:
                    print(f"observer: invalid {name}: {exc}", file=sys.stderr)
            now = time.monotonic()
            if (ended_at is not None and now - ended_at > LINGER_S) or now - started > args.max_wall_s:
                break
        for subscriber in subscribers:
            subscriber.undeclare()
    args.out.write_text(json.dumps({"frames": frames, "commands": sorted(commands.items()), "phases": phases}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
