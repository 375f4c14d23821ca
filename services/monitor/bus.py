"""A Zenoh session for the tools that are not one of the four services (``mavline replay``, ``mavline view``).

They join the network exactly like a service (``common.config``'s connection flags and environment, the same
``Inbox`` and ``Publisher`` as ``common.node``) but declare no liveliness token: nothing waits for them, and the
registry of services (``common.topics.SERVICES``) stays the four that fly.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import zenoh

from common import config, topics
from common.messages import Message, MessageError
from common.node import Inbox, InvalidCounter, Publisher, Received
from common.topics import Topic

log = logging.getLogger(__name__)


class ToolSession:
    """A Zenoh session with an inbox, for one vehicle (use as a context manager)."""

    def __init__(self, common: config.CommonSettings) -> None:
        self.common = common
        self.vehicle_id = common.vehicle_id
        self.inbox = Inbox()
        self.invalid = InvalidCounter()
        self.session: zenoh.Session | None = None
        self._subscribers: list[Any] = []

    def __enter__(self) -> ToolSession:
        try:
            self.session = zenoh.open(config.build_zenoh_config(self.common.zenoh))
        except zenoh.ZError as exc:
            raise config.ConfigError(f"cannot open the Zenoh session: {exc}") from None
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.inbox.close()
        if self.session is not None:
            try:
                for subscriber in self._subscribers:
                    subscriber.undeclare()
            except zenoh.ZError:
                pass
            self.session.close()
            self.session = None

    def subscribe(self, topic: Topic, latest_only: bool = False) -> str:
        """Deliver ``topic`` of this vehicle into the inbox under the topic's name (callbacks only store)."""
        assert self.session is not None, "use ToolSession as a context manager"
        inbox, name = self.inbox, topic.name
        self._subscribers.append(self.session.declare_subscriber(
            topic.key(self.vehicle_id), lambda sample: inbox.put(name, sample, latest_only)))
        return name

    def publisher(self, topic: Topic, reliable: bool = True) -> Publisher:
        assert self.session is not None, "use ToolSession as a context manager"
        return Publisher(self.session, topic, self.vehicle_id, reliable)

    def decode(self, topic: Topic, received: Received) -> Message | None:
        try:
            return topic.message.decode(received.payload)
        except MessageError as exc:
            self.invalid.record(topic.name, exc)
            return None

    def service_alive(self, service: str, timeout_s: float) -> bool:
        """Whether ``service``'s liveliness token for this vehicle answers within ``timeout_s``."""
        assert self.session is not None, "use ToolSession as a context manager"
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
