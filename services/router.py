"""``mavline router``: a Zenoh router for running the services by hand, on one machine or several.

Compose runs the ``eclipse/zenoh`` image (zenohd) as its router; where Docker is not wanted, this command hosts the
same router in a Python session in router mode, with the same configuration file (``config/zenoh/router.json5``)::

    mavline router                                   # listens on tcp/127.0.0.1:7447 only
    mavline router --listen tcp/192.168.1.10:7447    # reachable from a ground station on that network

The services then connect to it as peers (``--connect tcp/127.0.0.1:7447``) or, from another machine, as clients
(``--mode client --zenoh-config config/zenoh/client.json5 --connect tcp/192.168.1.10:7447``); see
docs/deployment.md. It runs until Ctrl-C or SIGTERM (exit 0). A port already in use, a bad endpoint or a bad
configuration file is one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import zenoh

from common import config
from common.node import setup_logging

log = logging.getLogger("mavline.router")

REPO_CONFIG_DIR = Path(__file__).resolve().parents[1] / "config" / "zenoh"
DEFAULT_CONFIG_FILE = REPO_CONFIG_DIR / "router.json5"
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"  # loopback: outside a container, listen wider only when asked to
EXIT_OK, EXIT_CONFIG = 0, 2
PEERS_POLL_S = 1.0
STOP_POLL_S = 0.1


def build_parser() -> argparse.ArgumentParser:
    parser = config.CommandLineParser(
        prog="mavline router",
        description="A Zenoh router (a Python session in router mode) for services run by hand.",
    )
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help=f"endpoint to listen on, repeatable (env MAVLINE_ZENOH_LISTEN; default {DEFAULT_LISTEN})")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="another router to connect to, repeatable (env MAVLINE_ZENOH_CONNECT)")
    parser.add_argument("--zenoh-config", metavar="FILE",
                        help="Zenoh JSON5 config file (env MAVLINE_ZENOH_CONFIG; default the repository's "
                             "config/zenoh/router.json5); --listen and --connect are applied over it")
    parser.add_argument("--log-level", type=str.upper, choices=config.LOG_LEVELS,
                        help="log level (env MAVLINE_LOG_LEVEL, default INFO)")
    return parser


def router_settings(args: argparse.Namespace, env: Mapping[str, str] = os.environ) -> config.CommonSettings:
    """The router's connection settings, through the one config loader: CLI over environment over defaults.

    The mode is always ``router``. The listen endpoints always replace the file's (which are meant for the
    container), so without --listen the router is on loopback only.
    """
    config_file = args.zenoh_config or env.get("MAVLINE_ZENOH_CONFIG")
    if config_file is None and DEFAULT_CONFIG_FILE.is_file():
        config_file = str(DEFAULT_CONFIG_FILE)
    namespace = argparse.Namespace(mode="router", connect=args.connect, listen=args.listen,
                                   zenoh_config=config_file, log_level=args.log_level)
    common = config.load_common(namespace, env)
    if not common.zenoh.listen:
        zenoh_settings = config.ZenohSettings(
            mode="router", connect=common.zenoh.connect, listen=(DEFAULT_LISTEN,),
            config_file=common.zenoh.config_file, multicast_scouting=common.zenoh.multicast_scouting,
        )
        common = config.CommonSettings(vehicle_id=common.vehicle_id, zenoh=zenoh_settings,
                                       log_level=common.log_level)
    return common


def watch_neighbours(session: zenoh.Session, stop: threading.Event) -> None:
    """Log whenever the set of connected peers or routers changes (clients are not listed by Zenoh)."""
    known: tuple[frozenset[str], frozenset[str]] = (frozenset(), frozenset())
    while not stop.wait(PEERS_POLL_S):
        try:
            current = (frozenset(str(z) for z in session.info.peers_zid()),
                       frozenset(str(z) for z in session.info.routers_zid()))
        except zenoh.ZError:  # the session is closing
            return
        if current != known:
            log.info("connected: %d peer(s), %d other router(s)", len(current[0]), len(current[1]))
            known = current


class StopRequest:
    """Signal handler that only records the request: Ctrl-C or SIGTERM during ``zenoh.open`` (which Zenoh may take
    on any of its threads) then stops the router cleanly once the session exists, instead of raising mid-open."""

    def __init__(self) -> None:
        self.requested = False
        self.signal_name = ""

    def __call__(self, signum: int, frame: object) -> None:
        self.requested = True
        self.signal_name = signal.Signals(signum).name


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        common = router_settings(args)
        zenoh_config = config.build_zenoh_config(common.zenoh)
    except config.ConfigError as exc:
        print(f"mavline router: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    setup_logging(common.log_level, "router")
    stop_request = StopRequest()
    signal.signal(signal.SIGINT, stop_request)
    signal.signal(signal.SIGTERM, stop_request)
    try:
        session = zenoh.open(zenoh_config)
    except zenoh.ZError as exc:
        reason = config.describe_open_error(exc, common.zenoh)
        if reason.endswith("address already in use"):
            reason += " (is another router running?)"
        print(f"mavline router: error: {reason}", file=sys.stderr)
        return EXIT_CONFIG
    watcher_stop = threading.Event()
    try:
        log.info("router %s listening on %s (config %s)%s", session.info.zid(), ", ".join(common.zenoh.listen),
                 common.zenoh.config_file or "built-in defaults",
                 f"; connecting to {', '.join(common.zenoh.connect)}" if common.zenoh.connect else "")
        watcher = threading.Thread(target=watch_neighbours, args=(session, watcher_stop), name="neighbours",
                                   daemon=True)
        watcher.start()
        while not stop_request.requested:
            time.sleep(STOP_POLL_S)
        log.info("signal %s: stopping", stop_request.signal_name)
    finally:
        watcher_stop.set()
        session.close()
    log.info("stopped")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
