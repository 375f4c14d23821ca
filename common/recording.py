"""The recording format, a flight as an MCAP file: the recorder (the monitor's) and the reader (replay, the report,
``mavline detect --mcap``). It lives in ``common`` so that each of its users imports it from here, not from another
service's package.

Writing goes through the Foxglove SDK (its own context, so nothing else logged in the process ends up in the file)
with the channels of :mod:`common.foxglove_bridge`: camera frames as ``foxglove.RawImage``, the vehicle's
pose as ``foxglove.PoseInFrame`` and ``foxglove.FrameTransform``, the warehouse as a ``foxglove.SceneUpdate``, and
every message in full as JSON with a JSON schema. Foxglove opens the file as it is.

Reading rebuilds the original mavline messages exactly: a CameraImage from its RawImage (the pixels) and its
``camera/info`` JSON (every other field), every other message from its JSON channel. No Zenoh here, only files.
Every problem with an input file is a :class:`RecordingError` whose message is one line.
"""

from __future__ import annotations

import io
import json
import logging
import struct
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import foxglove
import mcap.exceptions
import mcap.reader
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from google.protobuf.message import DecodeError
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from common import topics
from common.foxglove_bridge import CAMERA_INFO_SUFFIX, FoxgloveChannels
from common.messages import READABLE_VERSIONS, SCHEMA_VERSION, CameraImage, Message, MessageError
from common.topics import Topic
from common.track import Track

log = logging.getLogger(__name__)

FORMAT = "mavline-recording/1"
METADATA_NAME = "mavline"
MCAP_MAGIC = b"\x89MCAP0\r\n"
CHUNK_SIZE_BYTES = 4 * 1024 * 1024
COMPRESSIONS = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}
# zstd's fastest level rather than its default 3: files 4 % larger, a lockstep flight about 10 % faster (BENCHMARKS.md,
# issue 12). The loop uses both cores, and level 3's larger tables cost the other services more than its own CPU.
ZSTD_LEVEL = 1


class RecordingError(Exception):
    """An MCAP file that cannot be read as a mavline recording; the message is one line naming the file."""


# ---------------------------------------------------------------------------------------------------------------
# Writing


@dataclass
class RecorderStats:
    """What a recorder wrote: messages per MCAP channel, camera frames written and skipped, CPU cost per frame."""

    path: Path
    channel_counts: dict[str, int]
    frames_written: int
    frames_skipped: int
    write_ms_per_frame_mean: float | None
    write_ms_per_frame_max: float | None
    size_bytes: int | None = None

    def as_metrics(self) -> dict[str, Any]:
        return {
            "file": self.path.name,
            "channels": dict(sorted(self.channel_counts.items())),
            "frames_written": self.frames_written,
            "frames_skipped": self.frames_skipped,
            "write_ms_per_frame_mean": self.write_ms_per_frame_mean,
            "write_ms_per_frame_max": self.write_ms_per_frame_max,
            "size_bytes": self.size_bytes,
        }


class McapRecorder:
    """Writes every message of one vehicle to an MCAP file as it arrives (``track`` None: no warehouse channel).

    ``every_nth_frame``: keep the pixels of camera frames whose seq is a multiple of it (every frame's
    ``camera/info`` is kept), for worlds whose frames compress badly; ``compression``: zstd, lz4 or none (chunks).
    The time base (epoch ns of sim time 0) is taken from the first message: its arrival minus its stamp.
    """

    def __init__(self, path: Path, vehicle_id: str, track: Track | None, every_nth_frame: int = 1,
                 compression: str = "zstd") -> None:
        if every_nth_frame < 1:
            raise ValueError(f"every_nth_frame {every_nth_frame}: must be >= 1")
        self.path = path
        self.track = track
        self.every_nth_frame = every_nth_frame
        self._context = foxglove.Context()
        # One compression thread: the machine is shared with the loop, and frames of flat colour compress fast.
        # 4 MB chunks (the SDK's default is 1 MB, four 320x240 frames): the writer keeps an index entry per chunk
        # in memory for the summary, about 240 bytes each, so 1 MB chunks grew the monitor by ~60 bytes a frame.
        options = MCAPWriteOptions(compression=COMPRESSIONS[compression], compression_threads=0,
                                   compression_level=ZSTD_LEVEL if compression == "zstd" else 0,
                                   chunk_size=CHUNK_SIZE_BYTES)
        try:
            self._writer = foxglove.open_mcap(path, allow_overwrite=True, context=self._context,
                                              writer_options=options)
        except Exception as exc:  # the SDK raises its own error types for I/O problems
            raise OSError(f"cannot create {path}: {exc}") from None
        self._channels = FoxgloveChannels(self._context, vehicle_id)
        self._frames_written = 0
        self._frames_skipped = 0
        # A running sum and maximum rather than every frame's time: the recorder may run for hours.
        self._frame_writes = 0
        self._frame_write_total_s = 0.0
        self._frame_write_max_s = 0.0
        self._closed = False

    @property
    def time_base_ns(self) -> int | None:
        return self._channels.time_base_ns

    def write(self, message: Message, arrival_epoch_ns: int) -> None:
        """Record one message that arrived at ``arrival_epoch_ns`` (wall clock, ns since the epoch)."""
        if self._closed:
            return
        if self._channels.time_base_ns is None:
            self._channels.time_base_ns = arrival_epoch_ns - message.stamp_ns
            if self.track is not None:  # a dry run (real footage) has no warehouse to draw
                self._channels.log_world(self.track, self._channels.time_base_ns)
        if isinstance(message, CameraImage):
            keep_pixels = message.seq % self.every_nth_frame == 0
            started = time.perf_counter()
            self._channels.log(message, with_image=keep_pixels)
            took_s = time.perf_counter() - started
            self._frame_writes += 1
            self._frame_write_total_s += took_s
            self._frame_write_max_s = max(self._frame_write_max_s, took_s)
            if keep_pixels:
                self._frames_written += 1
            else:
                self._frames_skipped += 1
        else:
            self._channels.log(message)

    def close(self, metadata: dict[str, str] | None = None) -> RecorderStats:
        """Write the metadata record and the summary; returns what was written."""
        if not self._closed:
            self._closed = True
            record = {"format": FORMAT, "schema_version": str(SCHEMA_VERSION),
                      "vehicle_id": self._channels.vehicle_id,
                      "track_name": self.track.name if self.track is not None else "",
                      "time_base_ns": str(self._channels.time_base_ns or 0),
                      "every_nth_frame": str(self.every_nth_frame), **(metadata or {})}
            self._writer.write_metadata(METADATA_NAME, record)
            self._writer.close()
        writes = self._frame_writes
        return RecorderStats(
            path=self.path,
            channel_counts=dict(self._channels.counts),
            frames_written=self._frames_written,
            frames_skipped=self._frames_skipped,
            write_ms_per_frame_mean=self._frame_write_total_s * 1e3 / writes if writes else None,
            write_ms_per_frame_max=self._frame_write_max_s * 1e3 if writes else None,
            size_bytes=self.path.stat().st_size if self.path.exists() else None,
        )


# ---------------------------------------------------------------------------------------------------------------
# Reading


@dataclass(frozen=True)
class ChannelInfo:
    topic: str
    schema_name: str
    message_encoding: str
    message_count: int


@dataclass(frozen=True)
class RecordedMessage:
    """One mavline message read back, with the MCAP log time it was recorded at (ns since the epoch)."""

    log_time_ns: int
    topic: Topic
    message: Message


@dataclass
class Recording:
    """An opened recording: its channels, metadata and vehicle id; iterate with :meth:`messages`."""

    path: Path
    channels: dict[str, ChannelInfo]
    metadata: dict[str, dict[str, str]]
    vehicle_id: str
    message_count: int
    start_ns: int
    end_ns: int
    _decoder: ProtobufDecoderFactory = field(default_factory=ProtobufDecoderFactory, repr=False)

    @property
    def schema_version(self) -> int:
        """The message schema version the recording was written with (its metadata; the current one if absent):
        the JSON payloads are decoded as that version, so recordings of earlier versions still replay."""
        text = self.metadata.get(METADATA_NAME, {}).get("schema_version", str(SCHEMA_VERSION))
        return int(text) if text.isdigit() and int(text) in READABLE_VERSIONS else SCHEMA_VERSION

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def count(self, suffix: str) -> int:
        """Messages on the channel ``mav/<id>/<suffix>`` (0 if there is none)."""
        channel = self.channels.get(f"mav/{self.vehicle_id}/{suffix}")
        return channel.message_count if channel is not None else 0

    def messages(self, names: Iterable[str] | None = None) -> Iterator[RecordedMessage]:
        """The recorded mavline messages of the registry topics ``names`` (all if None), in log-time order.

        Camera frames whose pixels were not recorded (``every_nth_frame`` > 1) are left out.
        """
        wanted = [topics.BY_NAME[name] for name in (names if names is not None else topics.BY_NAME)]
        mcap_topics = {topic.key(self.vehicle_id): topic for topic in wanted}
        info_topic = f"mav/{self.vehicle_id}/{CAMERA_INFO_SUFFIX}"
        image_topic = topics.CAMERA_IMAGE.key(self.vehicle_id)
        reading = [*mcap_topics, info_topic] if image_topic in mcap_topics else list(mcap_topics)
        # A frame is two MCAP messages with the same log time (pixels and info): join them on it. Messages come in
        # log-time order, so a half whose partner has not come by a later log time has none (pixels not recorded).
        pixels: dict[int, Any] = {}
        infos: dict[int, dict[str, Any]] = {}
        with _open(self.path) as stream:
            reader = mcap.reader.make_reader(stream, decoder_factories=[self._decoder])
            try:
                for schema, channel, record in reader.iter_messages(topics=reading, log_time_order=True):
                    if channel.topic not in (image_topic, info_topic):
                        topic = mcap_topics[channel.topic]
                        payload = _json(self.path, channel.topic, record.data)
                        yield RecordedMessage(record.log_time, topic,
                                              _rebuild(self.path, topic, payload, self.schema_version))
                        continue
                    for pending in (pixels, infos):
                        for stale in [t for t in pending if t < record.log_time]:
                            del pending[stale]
                    if channel.topic == image_topic:
                        decode = self._decoder.decoder_for(channel.message_encoding, schema)
                        if decode is None:
                            raise RecordingError(f"{self.path}: {image_topic} is not a protobuf RawImage")
                        pixels[record.log_time] = decode(record.data)
                    else:
                        infos[record.log_time] = _json(self.path, channel.topic, record.data)
                    if record.log_time in pixels and record.log_time in infos:
                        image = _camera_image(self.path, pixels.pop(record.log_time), infos.pop(record.log_time),
                                              self.schema_version)
                        yield RecordedMessage(record.log_time, topics.CAMERA_IMAGE, image)
            except (mcap.exceptions.McapError, struct.error, EOFError, DecodeError, ValueError, OSError) as exc:
                raise RecordingError(f"{self.path}: corrupt MCAP ({_describe(exc)})") from None

    def camera_frames(self) -> Iterator[CameraImage]:
        for recorded in self.messages([topics.CAMERA_IMAGE.name]):
            assert isinstance(recorded.message, CameraImage)
            yield recorded.message


def _describe(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _open(path: Path) -> BinaryIO:
    try:
        return path.open("rb")
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise RecordingError(f"{path}: is a directory, not an MCAP file") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read ({exc.strerror})") from None


def _json(path: Path, topic: str, data: bytes) -> dict[str, Any]:
    try:
        payload = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise RecordingError(f"{path}: a message on {topic} is not JSON") from None
    if not isinstance(payload, dict):
        raise RecordingError(f"{path}: a message on {topic} is not a JSON object")
    return payload


def _rebuild(path: Path, topic: Topic, payload: dict[str, Any], version: int) -> Message:
    try:
        return topic.message.from_wire({**payload, "v": version})
    except MessageError as exc:
        raise RecordingError(f"{path}: invalid message on {topic.name}: {exc}") from None


def _camera_image(path: Path, raw: Any, info: dict[str, Any], version: int) -> CameraImage:
    try:
        image = CameraImage.from_wire({**info, "data": bytes(raw.data), "v": version})
    except MessageError as exc:
        raise RecordingError(f"{path}: invalid camera frame: {exc}") from None
    if (raw.width, raw.height, raw.encoding) != (image.width, image.height, image.encoding):
        raise RecordingError(f"{path}: frame {image.seq}: RawImage {raw.width}x{raw.height} {raw.encoding} does not "
                             f"match its info {image.width}x{image.height} {image.encoding}")
    return image


def open_recording(path: str | Path) -> Recording:
    """Open and check a recording: an MCAP file, complete (closed by its writer), with mavline channels.

    Raises RecordingError with one line: no such file, not an MCAP file, truncated, corrupt, or no mavline data.
    """
    path = Path(path)
    with _open(path) as stream:
        head = stream.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise RecordingError(f"{path}: not an MCAP file")
        stream.seek(0, io.SEEK_END)
        size = stream.tell()
        stream.seek(size - len(MCAP_MAGIC))
        if size < 2 * len(MCAP_MAGIC) or stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise RecordingError(f"{path}: truncated MCAP (no footer: the recorder did not close it, {size} bytes)")
        stream.seek(0)
        try:
            reader = mcap.reader.make_reader(stream)
            summary = reader.get_summary()
            metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
        except (mcap.exceptions.McapError, struct.error, EOFError, ValueError) as exc:
            raise RecordingError(f"{path}: corrupt MCAP ({_describe(exc)})") from None
    if summary is None or summary.statistics is None:
        raise RecordingError(f"{path}: MCAP without a summary section (not written by the mavline recorder)")
    counts = summary.statistics.channel_message_counts
    channels = {
        channel.topic: ChannelInfo(channel.topic, summary.schemas[channel.schema_id].name if channel.schema_id else "",
                                   channel.message_encoding, counts.get(channel.id, 0))
        for channel in summary.channels.values()
    }
    vehicle_id = metadata.get(METADATA_NAME, {}).get("vehicle_id") or _vehicle_from(channels)
    if vehicle_id is None:
        raise RecordingError(f"{path}: no mavline channels (mav/<id>/...) in this MCAP file")
    return Recording(path=path, channels=channels, metadata=metadata, vehicle_id=vehicle_id,
                     message_count=summary.statistics.message_count,
                     start_ns=summary.statistics.message_start_time, end_ns=summary.statistics.message_end_time)


def _vehicle_from(channels: dict[str, ChannelInfo]) -> str | None:
    for topic in channels:
        vehicle = topics.vehicle_of(topic)
        if vehicle is not None:
            return vehicle
    return None
