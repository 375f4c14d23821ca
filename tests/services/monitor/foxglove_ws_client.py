"""A minimal Foxglove WebSocket client for the tests: what the Foxglove app does when it connects to a live view.

It speaks the Foxglove WebSocket protocol (text frames: serverInfo, advertise, subscribe; binary frames: opcode 1
message data = u32 subscription id, u64 log time, payload), offering both subprotocol names: ``foxglove.websocket.v1``
(the protocol's original name) and ``foxglove.sdk.v1`` (what the Foxglove SDK's server accepts). Protobuf payloads are
decoded with the FileDescriptorSet the server advertises, JSON payloads with ``json``.
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

import websockets
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA = 1


@dataclass
class Received:
    """What a client got: the advertised channels by topic, and decoded messages by topic (in arrival order)."""

    subprotocol: str | None = None
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)
    messages: dict[str, list[Any]] = field(default_factory=dict)
    log_times_ns: dict[str, list[int]] = field(default_factory=dict)


def _decoder(channel: dict[str, Any]) -> Any:
    if channel["encoding"] == "json":
        return json.loads
    if channel["encoding"] == "protobuf":
        schema = Schema(id=channel["id"], name=channel["schemaName"], encoding="protobuf",
                        data=base64.b64decode(channel["schema"]))
        decode = DecoderFactory().decoder_for("protobuf", schema)
        assert decode is not None, f"cannot decode {channel['schemaName']}"
        return decode
    raise AssertionError(f"unexpected encoding {channel['encoding']!r} on {channel['topic']}")


async def _collect(url: str, wanted: dict[str, int], timeout_s: float) -> Received:
    received = Received()
    deadline = time.monotonic() + timeout_s
    subscribed: dict[int, str] = {}
    decoders: dict[int, Any] = {}
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None) as ws:
        received.subprotocol = ws.subprotocol
        next_id = 1
        while time.monotonic() < deadline:
            if all(len(received.messages.get(topic, [])) >= count for topic, count in wanted.items()):
                break
            try:
                frame = await asyncio.wait_for(ws.recv(), max(0.01, deadline - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(frame, str):
                message = json.loads(frame)
                if message["op"] == "serverInfo":
                    received.server_info = message
                elif message["op"] == "advertise":
                    new = []
                    for channel in message["channels"]:
                        received.channels[channel["topic"]] = channel
                        if channel["topic"] in wanted and channel["topic"] not in subscribed.values():
                            subscribed[next_id] = channel["topic"]
                            decoders[next_id] = _decoder(channel)
                            new.append({"id": next_id, "channelId": channel["id"]})
                            next_id += 1
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if frame[0] != MESSAGE_DATA:
                continue
            subscription_id, log_time_ns = struct.unpack_from("<IQ", frame, 1)
            topic = subscribed.get(subscription_id)
            if topic is None:
                continue
            received.messages.setdefault(topic, []).append(decoders[subscription_id](frame[13:]))
            received.log_times_ns.setdefault(topic, []).append(log_time_ns)
    return received


def collect(url: str, wanted: dict[str, int], timeout_s: float) -> Received:
    """Connect, subscribe to the ``wanted`` topics as they are advertised, and keep up to ``wanted[topic]``
    messages of each (or until ``timeout_s``)."""
    return asyncio.run(_collect(url, wanted, timeout_s))
