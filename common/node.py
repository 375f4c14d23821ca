"""The thin Zenoh shell every service runs inside: session, liveliness token, inbox, publishers, clean shutdown.

A service's ``shell.py`` looks like this::

    def run(node: Node, settings: DetectorSettings) -> int:
        frames = node.subscribe(topics.CAMERA_IMAGE, latest_only=True)
        line_pub = node.publisher(topics.LINE)
        while node.running:
            item = node.inbox.get(timeout_s=0.1)
            ...

    def main(argv=None) -> int:
        return service_main("detector", DetectorSettings, run, argv, defaults_file=DEFAULTS)

Zenoh calls our subscriber callbacks on its own threads. Those callbacks only store the sample in the
:class:`Inbox`; all decoding and every Zenoh call happen on the service's main thread, as the Zenoh docs require.
"""

from __future__ import annotations

import collections
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import zenoh

from common import config, topics
from common.freshness import Presence, PresenceChange, SequenceGuard
from common.heap import HeapTrimmer
from common.messages import ENCODING, Message, MessageError
from common.topics import Topic
from common.transmit import TransmitBatcher

log = logging.getLogger(__name__)

Settings = TypeVar("Settings")
M = TypeVar("M", bound=Message)

INVALID_LOG_INTERVAL_S = 1.0
CONNECT_POLL_S = 0.05
ALIVE = "alive"  # inbox name of the liveliness changes subscribed by watch_services()


def setup_logging(level: str, service: str) -> None:
    """One line per event on stderr, with the service name."""
    logging.basicConfig(
        level=getattr(logging, level, logging.INFO),
        format=f"%(asctime)s %(levelname).1s {service}: %(message)s",
        datefmt="%H:%M:%S",
        stream=sys.stderr,
        force=True,
    )


@dataclass
class Received:
    """One sample taken from the inbox: which subscription it came from, its key, its payload, and when it arrived
    (``time.monotonic_ns()`` taken in the Zenoh callback, so a backlog in the main loop does not hide latency)."""

    name: str
    key: str
    payload: bytes
    arrived_ns: int
    source: str | None = None  # the publishing entity from the sample's source info ("<zid>/<eid>"), if it has one


FIFO_LIMIT = 1000  # queued samples an Inbox holds by default; beyond it the oldest is dropped (and counted)


class Inbox:
    """Thread-safe mailbox fed by Zenoh callbacks.

    Ordinary subscriptions queue every sample (bounded); ``latest_only`` subscriptions keep just the newest sample,
    like ``zenoh.handlers.RingChannel(1)``, so a slow consumer never works through a backlog of camera frames, or the
    newest ``keep`` of them, oldest first, for a consumer that reads each one and decides itself whether to skip it
    (:meth:`newer_waiting` tells it whether a newer one is there).

    A full queue drops its oldest sample for the new one; ``overflowed`` counts those per subscription name, so that a
    consumer that fell behind can say what it lost.
    """

    def __init__(self, fifo_limit: int = FIFO_LIMIT, before_first_get: Callable[[], None] | None = None) -> None:
        self._cond = threading.Condition()
        self._fifo: collections.deque[tuple[str, Any, int]] = collections.deque(maxlen=fifo_limit)
        self._latest: dict[str, collections.deque[tuple[Any, int]]] = {}
        self._closed = False
        self._before_first_get = before_first_get
        self.overflowed: collections.Counter[str] = collections.Counter()

    def set_fifo_limit(self, limit: int) -> None:
        """Hold up to ``limit`` queued samples (keeps what is queued, up to the newest ``limit``)."""
        if limit < 1:
            raise ValueError(f"fifo_limit {limit}: must be >= 1")
        with self._cond:
            self._fifo = collections.deque(self._fifo, maxlen=limit)

    def queued(self) -> int:
        """How many ordinary (not latest-only) samples wait to be taken."""
        with self._cond:
            return len(self._fifo)

    def put(self, name: str, sample: Any, latest_only: bool, keep: int = 1) -> None:
        arrived_ns = time.monotonic_ns()
        with self._cond:
            if latest_only:
                held = self._latest.get(name)
                if held is None:
                    held = self._latest[name] = collections.deque(maxlen=keep)
                held.append((sample, arrived_ns))
            else:
                if len(self._fifo) == self._fifo.maxlen:
                    self.overflowed[self._fifo[0][0]] += 1
                self._fifo.append((name, sample, arrived_ns))
            self._cond.notify()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def get(self, timeout_s: float | None = None) -> Received | None:
        """The next sample (queued ones first, then the newest of each latest-only stream), or None on timeout."""
        if self._before_first_get is not None:
            hook, self._before_first_get = self._before_first_get, None
            hook()
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cond:
            while not self._fifo and not self._latest and not self._closed:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self._cond.wait(remaining)
            if self._fifo:
                name, sample, arrived_ns = self._fifo.popleft()
            elif self._latest:
                name, held = next(iter(self._latest.items()))
                sample, arrived_ns = held.popleft()
                if not held:
                    del self._latest[name]
            else:
                return None
        return Received(name, str(sample.key_expr), sample.payload.to_bytes(), arrived_ns, source_of(sample))

    def newer_waiting(self, name: str) -> bool:
        """Whether the latest-only stream ``name`` holds a sample not yet taken."""
        with self._cond:
            return name in self._latest


def source_of(sample: Any) -> str | None:
    """``<zid>/<eid>`` of the entity that published ``sample`` (its source info), or None if it carries none."""
    info = getattr(sample, "source_info", None)
    if info is None:
        return None
    source_id = info.source_id
    return f"{source_id.zid}/{source_id.eid}"


class Publisher:
    """Publishes messages of one topic."""

    def __init__(self, session: zenoh.Session, topic: Topic, vehicle_id: str, reliable: bool,
                 after_first_put: Callable[[], None] | None = None) -> None:
        self.topic = topic
        congestion = zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP
        self._publisher = session.declare_publisher(
            topic.key(vehicle_id), encoding=zenoh.Encoding(ENCODING), congestion_control=congestion
        )
        self._source_id = self._publisher.id
        self._source_sn = 0
        self._after_first_put = after_first_put

    def put(self, message: Message) -> None:
        if not isinstance(message, self.topic.message):
            raise TypeError(f"{self.topic.name} carries {self.topic.message.__name__}, not {type(message).__name__}")
        # The source info lets each consumer guard this publisher's seq on its own (common/freshness.py).
        self._publisher.put(message.encode(), source_info=zenoh.SourceInfo(self._source_id, self._source_sn))
        self._source_sn += 1
        if self._after_first_put is not None:
            hook, self._after_first_put = self._after_first_put, None
            hook()

    @property
    def has_subscribers(self) -> bool:
        return self._publisher.matching_status.matching

    def undeclare(self) -> None:
        self._publisher.undeclare()


class InvalidCounter:
    """Counts invalid messages per topic and logs them at most once a second per topic."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = collections.defaultdict(int)
        self._last_log: dict[str, float] = {}
        self._unlogged: dict[str, int] = collections.defaultdict(int)

    def record(self, topic_name: str, error: Exception) -> None:
        self.counts[topic_name] += 1
        self._unlogged[topic_name] += 1
        now = time.monotonic()
        if now - self._last_log.get(topic_name, -1e9) >= INVALID_LOG_INTERVAL_S:
            log.warning("dropped %d invalid %s message(s): %s", self._unlogged[topic_name], topic_name, error)
            self._last_log[topic_name] = now
            self._unlogged[topic_name] = 0


class Node:
    """A service's connection to the mavline network (use as a context manager).

    ``service`` None makes a tool's node (``mavline replay``, ``mavline view``): the same connection, inbox and
    publishers, but no liveliness token, since nothing waits for a tool and the four flying services stay the registry.
    ``batch_transmit``: Zenoh's transmit threads send only once the service's loop blocks (common/transmit.py), for
    a loop that blocks on its inbox right after it publishes.
    """

    def __init__(self, service: str | None, common: config.CommonSettings, announce_on_enter: bool = True,
                 batch_transmit: bool = False) -> None:
        if service is not None and service not in topics.SERVICES:
            raise ValueError(f"unknown service {service!r}")
        self.service = service
        self.vehicle_id = common.vehicle_id
        self.common = common
        # A service started by service_main raises its liveliness token when it first waits for input, i.e. after
        # it has declared its subscribers: a partner that starts publishing when it sees the token loses nothing.
        self._announce_on_enter = announce_on_enter
        self.inbox = Inbox(before_first_get=self.announce)
        self.invalid = InvalidCounter()
        self.sequences = SequenceGuard()  # replayed or duplicated messages: see decode_new
        self.presence = Presence(service)  # the other services, from their liveliness tokens
        self.session: zenoh.Session | None = None
        self._stop = threading.Event()
        self._subscribers: list[Any] = []
        self._token: Any = None
        self._transmit = TransmitBatcher() if batch_transmit else None

    # -- lifecycle -------------------------------------------------------------------------------------------
    def __enter__(self) -> Node:
        config.check_credentials(self.common.zenoh, self.service)
        zenoh_config = config.build_zenoh_config(self.common.zenoh)
        try:
            self.session = zenoh.open(zenoh_config)
        except zenoh.ZError as exc:
            raise config.ConfigError(config.describe_open_error(exc, self.common.zenoh)) from None
        try:
            self._wait_for_connection()
        except BaseException:  # __exit__ does not run when __enter__ raises
            self.session.close()
            self.session = None
            raise
        if self._announce_on_enter:
            self.announce()
        log.info("joined Zenoh as %s (zid %s), vehicle %s", self.common.zenoh.mode, self.session.info.zid(),
                 self.vehicle_id)
        self._batch_transmit_threads()
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.stop()
        self.inbox.close()
        if self.session is not None:
            try:
                if self._token is not None:
                    self._token.undeclare()
                for subscriber in self._subscribers:
                    subscriber.undeclare()
            except zenoh.ZError:
                pass
            self.session.close()
            self.session = None
        if self.invalid.counts:
            log.info("invalid messages dropped, per topic: %s",
                     ", ".join(f"{name} {count}" for name, count in sorted(self.invalid.counts.items())))
        log.info("stopped")

    def _wait_for_connection(self) -> None:
        """With connect endpoints, wait (bounded by ``connect_wait_s``) until some peer or router is connected."""
        settings = self.common.zenoh
        if not settings.connect or self.session is None:
            return
        deadline = None if settings.connect_wait_s <= 0 else time.monotonic() + settings.connect_wait_s
        info = self.session.info
        while not (list(info.peers_zid()) or list(info.routers_zid())):
            if deadline is not None and time.monotonic() >= deadline:
                raise config.ConfigError(
                    f"cannot reach {', '.join(settings.connect)}: nothing answered within {settings.connect_wait_s:g} s"
                    " (--connect-timeout S waits longer)")
            time.sleep(CONNECT_POLL_S)

    def _batch_transmit_threads(self) -> None:
        """Zenoh's transmit threads started so far under SCHED_BATCH: called on connecting and after each publisher's
        first put, since a link's transmit thread may start only after the connection shows."""
        if self._transmit is not None and self._transmit.apply():
            log.info("Zenoh transmit threads %s send once this loop blocks (SCHED_BATCH)",
                     ", ".join(map(str, sorted(self._transmit.batched))))

    def announce(self) -> None:
        """Declare this service's liveliness token (once); called on the first ``inbox.get`` unless called before."""
        if self._token is None and self.session is not None and self.service is not None:
            self._token = self.session.liveliness().declare_token(topics.alive_key(self.vehicle_id, self.service))

    @property
    def running(self) -> bool:
        return not self._stop.is_set()

    def stop(self) -> None:
        self._stop.set()
        self.inbox.close()

    def wait(self, seconds: float) -> bool:
        """Sleep up to ``seconds``; returns False as soon as the node is stopping."""
        return not self._stop.wait(seconds)

    # -- I/O -----------------------------------------------------------------------------------------------
    def publisher(self, topic: Topic, reliable: bool = True) -> Publisher:
        assert self.session is not None, "use Node as a context manager"
        after_first_put = self._batch_transmit_threads if self._transmit is not None else None
        return Publisher(self.session, topic, self.vehicle_id, reliable, after_first_put)

    def subscribe(self, topic: Topic, latest_only: bool = False, vehicle_id: str | None = None, keep: int = 1) -> str:
        """Deliver ``topic`` into the inbox under the topic's name (latest-only: the newest ``keep`` samples, see
        :class:`Inbox`); returns that name."""
        return self.subscribe_key(topic.name, topic.key(vehicle_id or self.vehicle_id), latest_only, keep)

    def subscribe_key(self, name: str, key_expr: str, latest_only: bool = False, keep: int = 1) -> str:
        assert self.session is not None, "use Node as a context manager"
        inbox = self.inbox
        subscriber = self.session.declare_subscriber(
            key_expr, lambda sample: inbox.put(name, sample, latest_only, keep)
        )
        self._subscribers.append(subscriber)
        return name

    def subscribe_liveliness(self, name: str, key_expr: str) -> str:
        """Liveliness changes (PUT = appeared, DELETE = gone) into the inbox, existing tokens included."""
        assert self.session is not None, "use Node as a context manager"
        inbox = self.inbox
        subscriber = self.session.liveliness().declare_subscriber(
            key_expr, lambda sample: inbox.put(name, _LivelinessSample(sample), False), history=True
        )
        self._subscribers.append(subscriber)
        return name

    def service_alive(self, service: str, timeout_s: float) -> bool:
        """Whether ``service``'s liveliness token for this vehicle answers within ``timeout_s`` (a query, not the inbox)."""
        assert self.session is not None, "use Node as a context manager"
        replies = self.session.liveliness().get(topics.alive_key(self.vehicle_id, service), timeout=timeout_s)
        return any(reply.ok is not None for reply in replies)

    def wait_for_service(self, service: str, timeout_s: float) -> bool:
        """Poll for ``service``'s token until it is there or ``timeout_s`` passed."""
        deadline = time.monotonic() + timeout_s
        while True:
            if self.service_alive(service, timeout_s=1.0):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.2)

    def decode(self, topic: Topic, received: Received) -> Message | None:
        """The message in ``received``, or None (counted and logged) if it is invalid."""
        try:
            return topic.message.decode(received.payload)
        except MessageError as exc:
            self.invalid.record(topic.name, exc)
            return None

    def decode_new(self, topic: Topic, received: Received) -> Message | None:
        """As :meth:`decode`, and None (counted and logged as invalid too) for a message whose ``seq`` is not above
        the last one accepted on its topic: a replay or a duplicate (see ``common.freshness``)."""
        message = self.decode(topic, received)
        if message is None:
            return None
        reason = self.sequences.stale_reason(topic, getattr(message, "seq", 0), received.source)
        if reason is not None:
            self.invalid.record(topic.name, MessageError(f"{topic.message.__name__}: {reason}"))
            return None
        return message

    def watch_services(self) -> str:
        """Deliver the vehicle's liveliness changes into the inbox (name ``ALIVE``); see :meth:`presence_change`."""
        return self.subscribe_liveliness(ALIVE, topics.alive_pattern(self.vehicle_id))

    def presence_change(self, received: Received) -> PresenceChange | None:
        """Feed a liveliness sample; a service that (re)appears has its streams accepted from seq 0 again."""
        change = self.presence.update(received.key, received.payload == b"+")
        if change is not None and change.up:
            self.sequences.forget_publisher(change.service)
        return change


class _LivelinessSample:
    """Adapts a liveliness sample to the inbox: payload is b"+" when a token appears and b"-" when it goes."""

    def __init__(self, sample: zenoh.Sample) -> None:
        self.key_expr = sample.key_expr
        self.payload = zenoh.ZBytes(b"+" if sample.kind == zenoh.SampleKind.PUT else b"-")


def service_main(
    service: str,
    settings_cls: type[Settings],
    run: Callable[[Node, Settings], int | None],
    argv: Sequence[str] | None = None,
    defaults_file: Path | None = None,
    description: str | None = None,
    batch_transmit: bool = False,
) -> int:
    """Parse the command line, load the settings, join Zenoh and call ``run``; returns the exit code.

    Configuration errors print one line and return 2; Ctrl-C and SIGTERM stop the service cleanly (exit 0).
    ``batch_transmit``: see :class:`Node`.
    """
    parser = config.CommandLineParser(prog=f"mavline {service.replace('_', '-')}", description=description)
    config.add_common_arguments(parser)
    config.add_settings_arguments(parser, settings_cls)
    args = parser.parse_args(argv)
    try:
        common = config.load_common(args)
        config.check_identity(common.zenoh, service)  # bad credentials: the one line, before any log line
        settings = config.load_settings(settings_cls, service, args, defaults_file=defaults_file)
    except config.ConfigError as exc:
        print(f"mavline {service}: error: {exc}", file=sys.stderr)
        return 2
    setup_logging(common.log_level, service)
    log.info("settings: %s", config.describe(settings))
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        with Node(service, common, announce_on_enter=False, batch_transmit=batch_transmit) as node, HeapTrimmer():
            try:
                return run(node, settings) or 0
            except KeyboardInterrupt:
                return 0
    except KeyboardInterrupt:
        return 0
    except config.ConfigError as exc:  # one line, no log line besides: the user reads it as the command's answer
        print(f"mavline {service}: error: {exc}", file=sys.stderr)
        return 2
