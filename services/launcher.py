"""``mavline up``: start the four services as separate OS processes joined over Zenoh, fly, and stop.

The services are Zenoh clients of one router, ``mavline router``, started first (all on loopback: no traffic leaves
the machine). The router holds the access policy generated from the topic registry (``common/access.py``) and
listens twice:

    --listen ENDPOINT       plain tcp, default tcp/127.0.0.1:7447: outside tools join here and may watch every topic
                            (view, monitor, recorder, mavline health) but publish nothing (policy "observe")
    --tls-listen ENDPOINT   the services' own endpoint, default tls/127.0.0.1:<a free port>: mutual TLS, each
                            service proven by its certificate, each putting only what the registry says it publishes

The certificates are made for the run, in a private temporary folder removed at the end, unless ``--certs DIR``
(made by ``mavline certs DIR``) names the set to use: then anyone holding one of its roles' folders may run that
service of their own against the live system (``mavline detector --mode client --tls-dir DIR/detector --connect
tls/127.0.0.1:7448``, the default ``--tls-listen`` with ``--certs``). ``--insecure`` turns all of it off (one plain
endpoint, anyone may publish): for comparisons only (``mavline bench``), never on a network.

With ``--view`` a fifth process, ``mavline view``, serves the flight live to Foxglove on ws://127.0.0.1:8765 (see
docs/report.md). Before starting anything the launcher writes ``launch.json`` into the run folder: the command, and
each service's arguments and effective settings, for the flight report.

The run ends by itself when the monitor has written the run folder (the vehicle landed or crashed, or the timeout
passed); then every process is stopped and the exit code says whether the flight completed:
0 completed, 1 not completed (or crashed), 2 bad command line or configuration, 3 a service died.

A detector or navigator that dies is started again (the vehicle hovers meanwhile: see docs/reliability.md), up to
``--restarts`` times per service; one that keeps crashing, or a camera_sim or monitor that dies, ends the run: the
launcher says which service died and why (its exit code or signal and the last line it wrote on stderr), stops the
others and exits 3. A service that refuses its configuration (exit 2) ends the run with exit 2 and its error line.
Every service's stderr passes through the launcher line by line (so it can quote the last one), except the
monitor's when the launcher's stderr is a terminal (its status line updates in place there).

Where each process runs (``--placement``): for one vehicle in real time the detector and navigator get half of the
CPUs this process may use and every other process the other half (``split``); in lockstep, for a fleet and for a
dry run the OS places them all (``shared``). See :func:`place` for why.

With ``--vehicles N`` it flies a fleet: vehicles ``mav0`` .. ``mav{N-1}`` (or ``--id`` as the prefix), each with its
own camera_sim (its own pybullet world, so they all fly the same route without meeting), detector and navigator,
all clients of the one router.
One monitor follows them all: each vehicle's run folder is ``<run folder>/<id>/`` and the fleet's metrics.json, in
the run folder, holds every vehicle's metrics and the totals. The exit code is 0 only if every vehicle completed.

With ``--camera SOURCE`` it is a dry run on real footage: the camera service (``services/camera/``: a video file, a
folder of images, a device, a stream) in camera_sim's place, listening on ``--listen``, and the detector, navigator
and monitor as ever, but no simulator and no vehicle: the navigator's commands go to the monitor's recording only
(so a dry run is not secured: peers on loopback, no router, no access policy; nothing there commands a vehicle).
The camera waits for the three before its first frame. The run ends when the camera's footage ends (it exits 0 and
its token goes: the monitor writes the run folder and the dry-run report), at ``--timeout`` (a live source), or at
Ctrl-C (the monitor is given ``DRY_RUN_REPORT_WAIT_S`` to finish its report); then one summary line. Exit codes: 0 the
footage was played (or the timeout passed), 1 not (interrupted, or the camera gave up on a lost stream), 2 and 3 as
above.
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import dataclasses
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from common import access, config, credentials, topics
from common.footage import FootageError, SourceKind, check_exists, open_reader, parse_source
from common.node import setup_logging
from common.track import TrackError, load_track
from services.launch_info import launch_info
from services.navigator.settings import POLICY_SPEED_MPS, Policy

log = logging.getLogger("mavline.up")

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
CERTS_TLS_LISTEN = "tls/127.0.0.1:7448"  # the services' endpoint with --certs, so that a granted service can find it
ROUTER = "router"
DEFAULT_VIEW_PORT = 8765
STOP_GRACE_S = 5.0
EXIT_COMPLETED, EXIT_NOT_COMPLETED, EXIT_CONFIG, EXIT_SERVICE_DIED = 0, 1, 2, 3
DEFAULT_RESTARTS = 3
RESTARTABLE = ("detector", "navigator")  # the vehicle hovers while they are away; camera_sim is the vehicle itself
STDERR_TAIL_LINES = 20
MAX_VEHICLES = 16
ROUTE_CHOICES = ("left", "straight", "right")
FLEET_ID_PREFIX = "mav"
DRY_RUN_REPORT_WAIT_S = 60.0  # interrupted dry run: how long the monitor may take to finish its report
DRY_RUN_PARTNERS = "detector,navigator,monitor"  # what the camera waits for before its first frame
DRY_RUN_PARTNERS_WAIT_S = 120.0  # ... for as long as this: a file's frames are lost to a monitor not yet up
SIM_ONLY_OPTIONS = ("--world", "--clock", "--laps", "--vehicles")  # meaningless without a simulator
SPLIT, SHARED = "split", "shared"  # --placement
FLIGHT_SOFTWARE = ("detector", "navigator")  # what would run on the vehicle's own computer: its CPUs with a split


@dataclass(frozen=True)
class ServiceSpec:
    """One process to start: its service name and its full argument list after ``python -m services.<name>`` (or
    ``python -m <module>`` when the module is not the service's package)."""

    service: str
    args: tuple[str, ...]
    module: str | None = None
    vehicle_id: str | None = None  # set for a fleet's per-vehicle services: their names carry it
    cpus: tuple[int, ...] | None = None  # the CPUs it may run on (None: any, the OS places it)

    @property
    def name(self) -> str:
        """The process's name in logs and launch.json: ``detector``, or ``detector/mav1`` in a fleet."""
        return self.service if self.vehicle_id is None else f"{self.service}/{self.vehicle_id}"

    @property
    def argv(self) -> list[str]:
        return [sys.executable, "-m", self.module or f"services.{self.service}", *self.args]


def build_parser() -> argparse.ArgumentParser:
    parser = config.CommandLineParser(
        prog="mavline up",
        description="Fly a warehouse: camera_sim, detector, navigator and monitor as four processes over Zenoh.",
    )
    parser.add_argument("--world", default="env1", help="built-in world (env1, env2) or a track file (default env1)")
    parser.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime",
                        help="realtime: paced to the wall clock; lockstep: as fast as the loop goes (default realtime)")
    parser.add_argument("--speed", type=float, default=None, metavar="M_S",
                        help="top speed in m/s (default: the policy's: path 0.5, paper and proportional 0.2; the "
                             "paper flew 0.05; above 1.0 raise camera_sim's clamp, MAVLINE_CAMERA_SIM_MAX_SPEED_MPS)")
    parser.add_argument("--policy", default=None, help="navigator policy: path, paper or proportional (default: path)")
    parser.add_argument("--route-plan", default=None, metavar="CHOICES",
                        help="choices at the branching points in the order met, e.g. left,straight,right (default: "
                             "the track file's own route_plan, else straight where possible, else left)")
    parser.add_argument("--laps", type=int, default=1, help="laps of a closed route (default 1)")
    parser.add_argument("--timeout", type=float, default=None, metavar="S",
                        help="wall-clock seconds after which the vehicle is told to land (default none)")
    parser.add_argument("--out", default="runs", metavar="DIR", help="folder for run folders (default runs)")
    parser.add_argument("--listen", default=DEFAULT_LISTEN, metavar="ENDPOINT",
                        help=f"endpoint for outside tools, who may watch but not publish (default {DEFAULT_LISTEN})")
    parser.add_argument("--tls-listen", default=None, metavar="ENDPOINT",
                        help="the services' own endpoint, mutual TLS (default tls/127.0.0.1:<free port>; "
                             f"{CERTS_TLS_LISTEN} with --certs)")
    parser.add_argument("--certs", default=None, metavar="DIR",
                        help="the credentials to use (made by `mavline certs DIR`), instead of a set made for this "
                             "run: whoever holds DIR/<service> may run that service against the live system")
    parser.add_argument("--insecure", action="store_true",
                        help="no TLS and no access control: anyone who reaches --listen may publish (comparisons only)")
    parser.add_argument("--id", dest="vehicle_id", default=None,
                        help=f"vehicle id (default {topics.DEFAULT_VEHICLE_ID}); with --vehicles, the ids' prefix "
                             f"(default {FLEET_ID_PREFIX}: {FLEET_ID_PREFIX}0, {FLEET_ID_PREFIX}1, ...)")
    parser.add_argument("--vehicles", type=int, default=1, metavar="N",
                        help="fly N vehicles at once, each with its own camera_sim, detector and navigator, and one "
                             f"monitor for all (default 1, at most {MAX_VEHICLES})")
    parser.add_argument("--log-level", type=str.upper, choices=config.LOG_LEVELS, default="INFO")
    parser.add_argument("--view", nargs="?", type=int, const=DEFAULT_VIEW_PORT, default=None, metavar="PORT",
                        help=f"also serve a live view for Foxglove on ws://127.0.0.1:PORT (default {DEFAULT_VIEW_PORT})")
    parser.add_argument("--restarts", type=int, default=DEFAULT_RESTARTS, metavar="N",
                        help=f"times a dead {' or '.join(RESTARTABLE)} is started again before the run is given up "
                             f"(default {DEFAULT_RESTARTS})")
    parser.add_argument("--placement", choices=(SPLIT, SHARED), default=None,
                        help=f"{SPLIT}: the detector and navigator on half of the CPUs, the other services on the "
                             f"other half; {SHARED}: the OS places every process (default {SPLIT} for one vehicle "
                             f"in real time, else {SHARED})")
    parser.add_argument("--camera", metavar="SOURCE", default=None,
                        help="a dry run on real footage instead of a flight: a video file, a folder of images, a "
                             "device (/dev/video0 or 0) or a stream URL; no simulator, commands recorded only")
    parser.add_argument("--camera-config", metavar="FILE", default=None,
                        help="with --camera: a YAML file of camera settings (fps, hfov_deg, pitch_deg, width, ...)")
    return parser


def vehicle_ids(args: argparse.Namespace) -> list[str]:
    """The ids flown: ``--id`` (default mav0) for one vehicle; ``<prefix>0`` .. ``<prefix>{N-1}`` for a fleet."""
    vehicles = getattr(args, "vehicles", 1)
    if vehicles == 1:
        return [args.vehicle_id or topics.DEFAULT_VEHICLE_ID]
    prefix = args.vehicle_id or FLEET_ID_PREFIX
    return [f"{prefix}{i}" for i in range(vehicles)]


def plan_dry_run(args: argparse.Namespace, run_dir: Path) -> list[ServiceSpec]:
    """A dry run's processes: the camera (listening on ``--listen``) in camera_sim's place, the detector, the
    navigator and the monitor in dry-run mode, all on loopback; a view (without a warehouse) with ``--view``."""
    vehicle_id = vehicle_ids(args)[0]
    shared = ("--id", vehicle_id, "--log-level", args.log_level)
    connect = ("--connect", args.listen, "--listen", "tcp/127.0.0.1:0")
    speed = ("--speed-mps", str(args.speed)) if args.speed is not None else ()
    policy = ("--policy", args.policy) if args.policy is not None else ()
    timeout = ("--timeout-s", str(args.timeout)) if args.timeout is not None else ()
    camera_config = ("--config", args.camera_config) if args.camera_config else ()
    specs = [
        ServiceSpec("camera", (*shared, "--listen", args.listen, "--source", args.camera, "--wait-for",
                               DRY_RUN_PARTNERS, "--wait-for-services-s", str(DRY_RUN_PARTNERS_WAIT_S),
                               *camera_config)),
        ServiceSpec("detector", (*shared, *connect)),
        ServiceSpec("navigator", (*shared, *connect, *speed, *policy)),
        ServiceSpec("monitor", (*shared, *connect, "--dry-run", "true", "--run-dir", str(run_dir), *speed, *policy,
                                *timeout)),
    ]
    if getattr(args, "view", None) is not None:
        specs.append(ServiceSpec("view", (*shared, *connect, "--world", "none", "--port", str(args.view))))
    return specs


def dry_run_problem(args: argparse.Namespace, argv: Sequence[str]) -> str | None:
    """Why ``--camera`` cannot run as asked (a simulator-only option, a source that is not there or not footage),
    or None. A file is opened and its first frame read here, so a bad one is one line before anything starts."""
    given = {word.split("=", 1)[0] for word in argv if word.startswith("--")}
    extra = [option for option in SIM_ONLY_OPTIONS if option in given]
    if extra:
        return f"--camera: {extra[0]} does not apply to a dry run (no simulator)"
    if args.camera_config is not None and not Path(args.camera_config).is_file():
        return f"--camera-config {args.camera_config}: no such file"
    try:
        source = parse_source(args.camera)
        check_exists(source)
        if source.kind is SourceKind.FILE:
            reader = open_reader(source)
            try:
                if reader.read() is None:
                    return f"--camera {args.camera}: no frame could be read (empty, or not a video OpenCV can decode)"
            finally:
                reader.close()
    except FootageError as exc:
        return f"--camera {exc}"
    return None


def plan_services(args: argparse.Namespace, run_dir: Path, credentials_dir: Path | None = None,
                  tls_listen: str | None = None) -> list[ServiceSpec]:
    """The router, the processes of every vehicle and the one monitor, wired to each other over loopback.

    The router first; then, one vehicle: camera_sim, detector, navigator, monitor (names without an id, as ever). A
    fleet: per vehicle a camera_sim, detector and navigator named ``<service>/<id>``; one monitor follows every id.
    Every service is a client of the router: over ``tls_listen`` with its own certificate from ``credentials_dir``
    (``<dir>/<service>``), or, when either is None (``--insecure``), over ``--listen``. With ``--camera``:
    :func:`plan_dry_run` (no vehicle to command: the camera listens on ``--listen``, unsecured)."""
    if getattr(args, "camera", None) is not None:
        return plan_dry_run(args, run_dir)
    ids = vehicle_ids(args)
    fleet = len(ids) > 1
    secured = credentials_dir is not None and tls_listen is not None
    log_level = ("--log-level", args.log_level)
    router_args: tuple[str, ...] = ("--listen", args.listen, *log_level)
    if secured:
        router_args += ("--listen", tls_listen, "--tls-dir", str(credentials_dir / ROUTER), "--access",
                        access.OBSERVE)

    def connect(service: str) -> tuple[str, ...]:
        if not secured:
            return ("--mode", "client", "--connect", args.listen)
        return ("--mode", "client", "--connect", tls_listen, "--tls-dir", str(credentials_dir / service))

    speed = ("--speed-mps", str(args.speed)) if args.speed is not None else ()
    policy = ("--policy", args.policy) if args.policy is not None else ()
    timeout = ("--timeout-s", str(args.timeout)) if args.timeout is not None else ()
    plan = route_plan_of(args)
    route_plan = ("--route-plan", ",".join(plan)) if plan else ()
    # The monitor records what the navigator flies: the policy and its speed, resolved the navigator's way.
    flown_policy = args.policy or Policy.PATH.value
    flown_speed = args.speed
    if flown_speed is None and flown_policy in tuple(Policy):
        flown_speed = POLICY_SPEED_MPS[Policy(flown_policy)]
    monitor_flight = ("--policy", flown_policy, *(("--speed-mps", str(flown_speed)) if flown_speed else ()))
    specs = [ServiceSpec(ROUTER, router_args, module="services.router")]
    for vehicle_id in ids:
        shared = ("--id", vehicle_id, *log_level)
        tag = vehicle_id if fleet else None
        specs += [
            ServiceSpec("camera_sim", (*shared, *connect("camera_sim"), "--world", args.world, "--clock", args.clock),
                        vehicle_id=tag),
            ServiceSpec("detector", (*shared, *connect("detector"), *route_plan), vehicle_id=tag),
            ServiceSpec("navigator", (*shared, *connect("navigator"), *speed, *policy), vehicle_id=tag),
        ]
    fleet_ids = ("--vehicles", ",".join(ids)) if fleet else ()
    specs.append(ServiceSpec("monitor", ("--id", ids[0], *log_level, *connect("monitor"), "--world",
                                         args.world, "--laps", str(args.laps), "--run-dir", str(run_dir),
                                         *monitor_flight, *timeout, *fleet_ids)))
    if getattr(args, "view", None) is not None:  # a fleet's view shows its first vehicle; it only watches
        specs.append(ServiceSpec("view", ("--id", ids[0], *log_level, "--mode", "client", "--connect", args.listen,
                                          "--world", args.world, "--port", str(args.view))))
    return specs


def usable_cpus() -> tuple[int, ...]:
    """The CPUs this process may run on (its affinity), in order."""
    return tuple(sorted(os.sched_getaffinity(0)))


def placement_of(args: argparse.Namespace) -> str:
    """``--placement``, or its default: split for one vehicle flying in real time, shared otherwise."""
    if args.placement is not None:
        return args.placement
    one_vehicle_flight = args.camera is None and args.vehicles == 1
    return SPLIT if one_vehicle_flight and args.clock == "realtime" else SHARED


def place(specs: Sequence[ServiceSpec], placement: str, cpus: Sequence[int]) -> list[ServiceSpec]:
    """The specs with their CPUs set for ``placement``.

    ``split``: the flight software (detector and navigator: what would run on the vehicle's computer) on the upper
    half of ``cpus``, everything else (the simulator or camera, the monitor, the router, the view) on the
    lower half. In real time each frame must be answered before the next: the simulator's next render and the
    monitor's recording then run beside the detector instead of taking turns with it on one core, so a busy
    machine stretches the detector's frame less. ``shared``: the OS places every process anywhere (the specs as
    they are). A split needs at least 2 CPUs (ValueError)."""
    if placement == SHARED:
        return list(specs)
    if (problem := split_problem(cpus)) is not None:
        raise ValueError(problem)
    world, vehicle = tuple(cpus[:len(cpus) - len(cpus) // 2]), tuple(cpus[len(cpus) - len(cpus) // 2:])
    return [dataclasses.replace(spec, cpus=vehicle if spec.service in FLIGHT_SOFTWARE else world) for spec in specs]


def split_problem(cpus: Sequence[int]) -> str | None:
    """Why ``cpus`` cannot be split (fewer than 2), or None."""
    return None if len(cpus) >= 2 else f"--placement {SPLIT}: needs at least 2 CPUs, this process may use {len(cpus)}"


def describe_placement(specs: Sequence[ServiceSpec]) -> str:
    """"detector, navigator on CPU 1; router, camera_sim, monitor on CPU 0" (the log line of a split)."""
    groups: dict[tuple[int, ...], list[str]] = {}
    for spec in specs:
        if spec.cpus is not None:
            groups.setdefault(spec.cpus, []).append(spec.name)
    if not groups:
        return "every service on any CPU (the OS places them)"
    return "; ".join(f"{', '.join(names)} on CPU{'s' if len(cpus) > 1 else ''} {','.join(map(str, cpus))}"
                     for cpus, names in sorted(groups.items(), key=lambda item: -item[0][0]))


def route_plan_of(args: argparse.Namespace) -> tuple[str, ...]:
    """The route plan flown: ``--route-plan``, else the track file's own ``route_plan`` (empty: none)."""
    given = getattr(args, "route_plan", None)
    if given is not None:
        return tuple(choice.strip().lower() for choice in given.split(",") if choice.strip())
    try:
        return tuple(getattr(load_track(args.world), "route_plan", ()) or ())
    except TrackError:
        return ()


def free_tls_endpoint() -> str:
    """``tls/127.0.0.1:<a port free now>`` for the services' endpoint (other runs may be on this machine)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tls/127.0.0.1:{sock.getsockname()[1]}"


def run_credentials(args: argparse.Namespace) -> tuple[Path, Path | None]:
    """The credentials folder of the run (``--certs``, checked role by role), or a new private one made for it
    (returned second, to be removed at the end). Raises CredentialError for unusable ``--certs``."""
    roles = (ROUTER, *topics.SERVICES)
    if args.certs is not None:
        folder = Path(args.certs)
        if not folder.is_dir():
            raise credentials.CredentialError(f"--certs {folder}: no such folder (`mavline certs {folder}` makes one)")
        for role in roles:
            credentials.check_identity(credentials.Identity.in_folder(folder / role), role)
        return folder, None
    folder = Path(tempfile.mkdtemp(prefix="mavline-credentials-"))  # mode 0700: this user's only
    credentials.make_credentials(folder, roles, valid_days=2)
    return folder, folder


def write_launch_file(run_dir: Path, argv: Sequence[str], specs: Sequence[ServiceSpec]) -> None:
    """launch.json in the run folder (which the monitor then fills); a failure costs the report its settings only."""
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        info = launch_info(["mavline", "up", *argv], {spec.name: spec.args for spec in specs}, os.environ)
        for spec in specs:
            if spec.cpus is not None:
                info["services"][spec.name]["cpus"] = list(spec.cpus)
        (run_dir / "launch.json").write_text(json.dumps(info, indent=2) + "\n")
    except (OSError, TypeError, ValueError) as exc:
        log.warning("could not write %s: %s", run_dir / "launch.json", exc)


def _die_with_parent() -> None:
    """Runs in each child before exec: the kernel sends it SIGTERM if the launcher dies, so no orphans remain."""
    PR_SET_PDEATHSIG = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def _child_setup(cpus: tuple[int, ...] | None) -> Callable[[], None]:
    """What each child runs before exec: :func:`_die_with_parent`, and its CPUs (before it starts any thread, so
    that Zenoh's threads and OpenCV's pool keep to them too)."""
    def setup() -> None:
        _die_with_parent()
        if cpus is not None:
            try:
                os.sched_setaffinity(0, cpus)
            except OSError:  # a CPU gone offline since the plan: run anywhere rather than not at all
                pass
    return setup


def describe_exit(returncode: int) -> str:
    """"exited with code 1", "was killed by SIGKILL"."""
    if returncode < 0:
        try:
            return f"was killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"was killed by signal {-returncode}"
    return f"exited with code {returncode}"


def last_words(lines: Sequence[str]) -> str | None:
    """The line of a service's stderr that says why it stopped: the last one that is not empty."""
    for line in reversed(lines):
        if line.strip():
            return line.strip()
    return None


class StderrTail:
    """Forwards a child's stderr to ours line by line and keeps the last lines, to quote when the child dies."""

    def __init__(self, stream: Any) -> None:
        self.lines: collections.deque[str] = collections.deque(maxlen=STDERR_TAIL_LINES)
        self._stream = stream
        self._thread = threading.Thread(target=self._pump, name="stderr", daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        out = sys.stderr.buffer
        for raw in iter(self._stream.readline, b""):
            self.lines.append(raw.decode(errors="replace").rstrip("\n"))
            try:
                out.write(raw)
                out.flush()
            except (OSError, ValueError):  # our stderr is gone: keep collecting the tail
                pass
        self._stream.close()

    def join(self, timeout_s: float = 1.0) -> None:
        """Wait (briefly) until everything the child wrote has been read."""
        self._thread.join(timeout_s)


class ProcessGroup:
    """The running services: start, watch, stop."""

    def __init__(self, pass_through: Sequence[str] = ()) -> None:
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        self.tails: dict[str, StderrTail] = {}
        self.starts: collections.Counter[str] = collections.Counter()
        self._pass_through = set(pass_through)  # services whose stderr stays ours (not piped)

    def start(self, spec: ServiceSpec, env: dict[str, str] | None = None) -> None:
        log.debug("starting %s: %s", spec.name, " ".join(spec.argv))
        piped = spec.name not in self._pass_through
        proc = subprocess.Popen(spec.argv, preexec_fn=_child_setup(spec.cpus), env=env, stdin=subprocess.DEVNULL,
                                stderr=subprocess.PIPE if piped else None)
        self.processes[spec.name] = proc
        self.starts[spec.name] += 1
        if piped:
            self.tails[spec.name] = StderrTail(proc.stderr)
        else:
            self.tails.pop(spec.name, None)

    def why(self, service: str) -> str:
        """How ``service`` ended and, if it said one, the last line it wrote."""
        proc = self.processes[service]
        text = describe_exit(proc.returncode) if proc.returncode is not None else "is running"
        tail = self.tails.get(service)
        if tail is not None:
            tail.join()
            words = last_words(tail.lines)
            if words:
                text += f"; its last words: {words}"
        return text

    def exited(self) -> dict[str, int]:
        return {name: proc.returncode for name, proc in self.processes.items() if proc.poll() is not None}

    def stop(self) -> None:
        """SIGTERM everything still running, then SIGKILL what has not gone after a grace period."""
        for proc in self.processes.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for name, proc in self.processes.items():
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop within %.0f s: killing it", name, STOP_GRACE_S)
                proc.kill()
                proc.wait()
        for tail in self.tails.values():
            tail.join()


def listen_problem(endpoint: str) -> str | None:
    """Why camera_sim could not listen on a ``tcp/HOST:PORT`` endpoint (the port is taken), or None.

    Checked before anything starts, so a port in use is one line and exit 2 rather than a camera_sim that dies
    among three services that have already started."""
    proto, _, address = endpoint.partition("/")
    host, _, port_text = address.rpartition(":")
    if proto != "tcp" or not port_text.isdigit() or int(port_text) == 0:
        return None
    host = host.strip("[]")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as Zenoh's listener does
        try:
            sock.bind((host, int(port_text)))
        except OSError as exc:
            return f"--listen {endpoint}: {exc.strerror.lower() if exc.strerror else exc}"
    return None


def summarise(metrics: dict) -> str:
    def fmt(key: str, unit: str = "", digits: int = 3) -> str:
        value = metrics.get(key)
        return "n/a" if value is None else f"{value:.{digits}f}{unit}" if isinstance(value, float) else f"{value}{unit}"

    return (
        f"{metrics.get('world')}: completed={metrics.get('completed')} ({fmt('completion_pct', '%', 1)}) "
        f"crashed={metrics.get('crashed')} flight={fmt('flight_time_s', ' s', 1)} wall={fmt('wall_time_s', ' s', 1)} "
        f"xte rms/max={fmt('xte_rms_m')}/{fmt('xte_max_m')} m alt={fmt('alt_min_m')}..{fmt('alt_max_m')} m "
        f"camera fps mean/min/max={fmt('camera_fps_mean', '', 1)}/{fmt('camera_fps_min', '', 1)}/"
        f"{fmt('camera_fps_max', '', 1)}"
    )


def summarise_dry_run(metrics: dict, source: str) -> str:
    """The one line a dry run ends with: what came in, what was made of it, how fast, why it ended."""
    def fmt(key: str, digits: int = 1) -> str:
        value = metrics.get(key)
        return "n/a" if value is None else f"{value:.{digits}f}" if isinstance(value, float) else str(value)

    return (f"dry run of {source}: {fmt('camera_frames')} frames, {fmt('frames_answered')} answered, line found in "
            f"{fmt('frames_found')} ({fmt('found_pct')} %), {fmt('frames_commanded')} commands (recorded, not sent); "
            f"{fmt('footage_time_s')} s of footage in {fmt('frames_wall_time_s')} s; camera {fmt('camera_fps_mean')} "
            f"fps; frame to command {fmt('latency_frame_to_cmd_ms_median')} ms median, "
            f"{fmt('latency_frame_to_cmd_ms_p99')} ms p99; ended: {metrics.get('end_reason')}")


def _let_the_monitor_finish(group: ProcessGroup) -> None:
    """An interrupted dry run: give the monitor (told to stop) time to write its run folder and report."""
    monitor = group.processes.get("monitor")
    if monitor is None or monitor.poll() is not None:
        return
    monitor.send_signal(signal.SIGTERM)
    try:
        monitor.wait(DRY_RUN_REPORT_WAIT_S)
    except subprocess.TimeoutExpired:
        log.warning("the monitor did not finish its report within %.0f s", DRY_RUN_REPORT_WAIT_S)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    dry_run = args.camera is not None
    setup_logging(args.log_level, "up")
    problems = []
    if not 1 <= args.vehicles <= MAX_VEHICLES:
        problems.append(f"--vehicles {args.vehicles}: expected 1..{MAX_VEHICLES}")
    try:
        load_track(args.world)
        for vehicle_id in vehicle_ids(args) if not problems else ():
            topics.check_vehicle_id(vehicle_id)
    except (TrackError, ValueError) as exc:
        problems.append(str(exc))
    if args.route_plan is not None:
        bad = [c for c in args.route_plan.split(",") if c.strip() and c.strip().lower() not in ROUTE_CHOICES]
        if bad:
            problems.append(f"--route-plan: {bad[0].strip()!r} is not one of {', '.join(ROUTE_CHOICES)}")
    if args.speed is not None and not 0 < args.speed <= 2.0:
        problems.append(f"--speed {args.speed}: expected 0 < speed <= 2 m/s")
    if args.laps < 1:
        problems.append(f"--laps {args.laps}: expected at least 1")
    if args.timeout is not None and args.timeout <= 0:
        problems.append(f"--timeout {args.timeout}: expected > 0 seconds")
    if args.view is not None and not 0 < args.view <= 65535:
        problems.append(f"--view {args.view}: expected a port 1..65535")
    if args.restarts < 0:
        problems.append(f"--restarts {args.restarts}: expected 0 or more")
    if not problems and dry_run and (problem := dry_run_problem(args, list(sys.argv[1:] if argv is None else argv))):
        problems.append(problem)
    if args.camera_config is not None and not dry_run:
        problems.append("--camera-config: only with --camera")
    tls_listen = None if args.insecure or dry_run else (args.tls_listen or (CERTS_TLS_LISTEN if args.certs else None))
    if args.insecure and (args.certs or args.tls_listen):
        problems.append("--insecure: no --certs or --tls-listen with it")
    if tls_listen is not None and not tls_listen.startswith("tls/"):
        problems.append(f"--tls-listen {tls_listen}: expected a tls/HOST:PORT endpoint")
    for endpoint in (args.listen, tls_listen):
        if not problems and endpoint is not None and (problem := listen_problem(endpoint)) is not None:
            problems.append(problem)
    credentials_dir = made_dir = None
    if not problems and not args.insecure and not dry_run:
        try:
            credentials_dir, made_dir = run_credentials(args)
        except credentials.CredentialError as exc:
            problems.append(str(exc))
        tls_listen = tls_listen or free_tls_endpoint()
    placement, cpus = placement_of(args), usable_cpus()
    if placement == SPLIT and (problem := split_problem(cpus)) is not None:
        if args.placement == SPLIT:
            problems.append(problem)
        placement = SHARED  # the default: one CPU has nothing to split
    if problems:
        print(f"mavline up: error: {problems[0]}", file=sys.stderr)
        return EXIT_CONFIG

    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    world_name = "dry-run" if dry_run else Path(args.world).stem
    run_dir = Path(args.out) / f"{stamp}-{world_name}"
    # The monitor's status line is updated in place on a terminal: leave it the terminal.
    group = ProcessGroup(pass_through=("monitor",) if sys.stderr.isatty() else ())
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    started = time.monotonic()
    hard_deadline = None if args.timeout is None else (started + args.timeout + 120.0
                                                        + (DRY_RUN_PARTNERS_WAIT_S if dry_run else 0.0))
    specs = place(plan_services(args, run_dir, credentials_dir, tls_listen), placement, cpus)
    write_launch_file(run_dir, list(sys.argv[1:] if argv is None else argv), specs)
    incomplete = False  # a dry run that did not play its footage to the end, whatever metrics.json says
    try:
        for spec in specs:
            group.start(spec)
        if dry_run:
            log.info("dry run on %s (no simulator: commands recorded, not sent); run folder %s; live system on %s",
                     args.camera, run_dir, args.listen)
        else:
            log.info("flying %s (%s clock)%s; run folder %s; live system on %s (%s)", args.world, args.clock,
                     f" with {args.vehicles} vehicles" if args.vehicles > 1 else "", run_dir, args.listen,
                     "INSECURE: anyone may publish" if args.insecure else
                     f"watch only; the services on {tls_listen}" + (f" with {args.certs}" if args.certs else ""))
        if placement == SPLIT:
            log.info("placement: %s", describe_placement(specs))
        if args.view is not None:
            log.info("live view on ws://127.0.0.1:%d (Foxglove: Open connection -> Foxglove WebSocket)", args.view)
        by_name = {spec.name: spec for spec in specs}
        camera_ended: float | None = None
        while True:
            exited = group.exited()
            if dry_run and "camera" in exited and exited["camera"] in (0, 1):
                # The end of its footage (0), or it gave up on a lost stream (1): the monitor ends the run itself.
                if camera_ended is None:
                    camera_ended = time.monotonic()
                    if exited["camera"] == 1:
                        log.warning("the camera gave up: %s", group.why("camera"))
                incomplete = incomplete or exited["camera"] == 1
                del exited["camera"]
                if "monitor" not in exited and time.monotonic() - camera_ended > DRY_RUN_REPORT_WAIT_S + 30.0:
                    log.error("the monitor did not end the dry run within %.0f s of the camera's end: stopping "
                              "everything", DRY_RUN_REPORT_WAIT_S + 30.0)
                    return EXIT_NOT_COMPLETED
            refused = [name for name, code in exited.items() if code == EXIT_CONFIG]
            if refused:
                log.error("%s refused its configuration (%s): stopping the others", refused[0], group.why(refused[0]))
                return EXIT_CONFIG
            if "monitor" in exited:
                break
            for name, code in exited.items():
                restarts_done = group.starts[name] - 1
                restartable = by_name[name].service in RESTARTABLE
                if restartable and restarts_done < args.restarts:
                    log.warning("%s %s: starting it again (restart %d of %d)", name, group.why(name),
                                restarts_done + 1, args.restarts)
                    group.start(by_name[name])
                    continue
                if restartable:
                    log.error("%s keeps crashing: it died %d times, the last time it %s; stopping the others", name,
                              group.starts[name], group.why(name))
                else:
                    log.error("%s %s before the run ended: stopping the others", name, group.why(name))
                return EXIT_SERVICE_DIED
            if hard_deadline is not None and time.monotonic() > hard_deadline:
                log.error("the monitor did not end the run within --timeout + 120 s: stopping everything")
                return EXIT_NOT_COMPLETED
            time.sleep(0.2)
    except KeyboardInterrupt:
        log.info("interrupted: stopping every service")
        if not dry_run:
            return EXIT_NOT_COMPLETED
        incomplete = True  # not completed, whatever the monitor says: but still its report and the summary
        _let_the_monitor_finish(group)
    finally:
        group.stop()
        if made_dir is not None:
            shutil.rmtree(made_dir, ignore_errors=True)

    metrics_file = run_dir / "metrics.json"
    try:
        metrics = json.loads(metrics_file.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        log.error("no readable %s (%s): the monitor %s", metrics_file, exc, group.why("monitor"))
        return EXIT_SERVICE_DIED
    if dry_run:
        log.info("%s", summarise_dry_run(metrics, args.camera))
        log.info("run folder: %s%s", run_dir, " (report.html)" if (run_dir / "report.html").is_file() else "")
        return EXIT_COMPLETED if metrics.get("completed") and not incomplete else EXIT_NOT_COMPLETED
    for vehicle_id, vehicle_metrics in metrics.get("vehicles", {}).items():  # a fleet: one line per vehicle
        log.info("%s: %s", vehicle_id, summarise(vehicle_metrics))
    if "vehicles" in metrics:
        totals = metrics.get("totals", {})
        log.info("fleet: %s of %s vehicles completed; camera fps in all %.1f", metrics.get("completed_count"),
                 metrics.get("vehicle_count"), totals.get("camera_fps_mean") or 0.0)
    else:
        log.info("%s", summarise(metrics))
    log.info("run folder: %s", run_dir)
    return EXIT_COMPLETED if metrics.get("completed") and not metrics.get("crashed") else EXIT_NOT_COMPLETED


if __name__ == "__main__":
    sys.exit(main())
