"""Reading logs through the MCAP index.

Topic- and time-window-filtered reads; images are decoded lazily, one at a time; image timestamps
and message counts come from the summary and the message indexes without decompressing a chunk.
A truncated file (a recording cut off by a crash) is read as far as it goes and flagged.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel, Message, MessageIndex, Metadata, Schema
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from . import _convert
from ._convert import (
    EncodedImage,
    GazeSample,
    GripperSample,
    JointSample,
    PoseSample,
    TaskEvent,
)
from ._json_decoder import JsonDecoderFactory
from .contract import EPISODE_METADATA_NAME, CameraCalibration, EpisodeMetadata
from .errors import ContractError, LogReadError
from .topic_map import NATIVE, Role, TopicMap

MCAP_MAGIC = b"\x89MCAP0\r\n"


def _decoder_factories() -> list[Any]:
    factories: list[Any] = [ProtobufDecoderFactory(), JsonDecoderFactory()]
    try:
        from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

        from . import ros2  # noqa: F401  (registers the ROS 2 converters)

        factories.append(Ros2DecoderFactory())
    except ImportError:  # pragma: no cover - mcap-ros2-support is a hard dependency
        pass
    return factories


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    schema_name: str
    message_encoding: str
    message_count: int
    channel_id: int


@dataclass(frozen=True)
class LogSummary:
    """What the summary section says, without reading any message."""

    path: Path
    topics: dict[str, TopicInfo]
    start_time_ns: int
    end_time_ns: int
    message_count: int
    chunk_count: int
    truncated: bool = False  # no summary section: read linearly as far as the data goes
    readable_bytes: int = 0  # for truncated files: how far the linear read got
    file_bytes: int = 0
    problems: tuple[str, ...] = field(default=())

    @property
    def duration_s(self) -> float:
        return max(0, self.end_time_ns - self.start_time_ns) / 1e9


class LogReader:
    """Reads one log. Use as a context manager (it holds the file open)."""

    def __init__(self, path: str | os.PathLike[str], topic_map: TopicMap | None = None) -> None:
        self.path = Path(path)
        self.topic_map = topic_map or NATIVE
        try:
            self._stream: BinaryIO = open(self.path, "rb")  # noqa: SIM115 (closed in close())
        except OSError as exc:
            raise LogReadError(f"{self.path}: cannot open ({exc.strerror})") from exc
        self._check_header()
        self._reader = SeekingReader(self._stream, validate_crcs=True,
                                     decoder_factories=_decoder_factories())
        self._recovered: list[tuple[Schema | None, Channel, Message]] | None = None
        self._metadata_records: list[Metadata] = []
        self.summary = self._read_summary()

    # -- opening --------------------------------------------------------------------------------
    def _check_header(self) -> None:
        size = self.path.stat().st_size
        if size == 0:
            raise LogReadError(f"{self.path}: the file is empty (0 bytes); re-record or re-copy it")
        head = self._stream.read(len(MCAP_MAGIC))
        self._stream.seek(0)
        if head != MCAP_MAGIC:
            raise LogReadError(
                f"{self.path}: not an MCAP file (starts with {head[:8]!r}); dualres reads MCAP "
                "logs (ros2 bag record -s mcap, or dualres-sim record)"
            )

    def _read_summary(self) -> LogSummary:
        size = self.path.stat().st_size
        try:
            summary = self._reader.get_summary()
        except (McapError, ValueError, OSError, EOFError):
            summary = None
        if summary is None or summary.statistics is None:
            return self._recover(size)
        channels = summary.channels
        counts = summary.statistics.channel_message_counts
        topics = {}
        for cid, ch in channels.items():
            schema = summary.schemas.get(ch.schema_id)
            topics[ch.topic] = TopicInfo(ch.topic, schema.name if schema else "",
                                         ch.message_encoding, counts.get(cid, 0), cid)
        self._metadata_records = self._read_metadata_indexed()
        stats = summary.statistics
        return LogSummary(self.path, topics, stats.message_start_time, stats.message_end_time,
                          stats.message_count, stats.chunk_count, file_bytes=size,
                          readable_bytes=size)

    def _read_metadata_indexed(self) -> list[Metadata]:
        try:
            return list(self._reader.iter_metadata())
        except (McapError, ValueError, EOFError):
            return []

    def _recover(self, size: int) -> LogSummary:
        """No usable summary (the recording was cut off): read linearly as far as possible."""
        self._stream.seek(0)
        recovered: list[tuple[Schema | None, Channel, Message]] = []
        problem = ""
        reader = NonSeekingReader(self._stream, decoder_factories=_decoder_factories())
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                recovered.append((schema, channel, message))
        except Exception as exc:  # noqa: BLE001 - any decode failure ends the readable part
            problem = f"{type(exc).__name__}: {exc}"
        readable = self._stream.tell()
        self._stream.seek(0)
        try:
            self._metadata_records = list(NonSeekingReader(self._stream).iter_metadata())
        except Exception:  # noqa: BLE001
            self._metadata_records = []
        recovered.sort(key=lambda m: m[2].log_time)
        self._recovered = recovered
        topics: dict[str, TopicInfo] = {}
        for schema, channel, _ in recovered:
            info = topics.get(channel.topic)
            n = info.message_count + 1 if info else 1
            topics[channel.topic] = TopicInfo(channel.topic, schema.name if schema else "",
                                              channel.message_encoding, n, channel.id)
        times = [m[2].log_time for m in recovered]
        note = (f"truncated: no summary section; recovered {len(recovered)} messages from the "
                f"first {readable} of {size} bytes")
        if problem:
            note += f" (reading stopped at: {problem})"
        return LogSummary(self.path, topics, min(times, default=0), max(times, default=0),
                          len(recovered), 0, truncated=True, readable_bytes=readable,
                          file_bytes=size, problems=(note,))

    # -- plumbing -------------------------------------------------------------------------------
    def close(self) -> None:
        self._stream.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def topic(self, role: Role) -> str | None:
        """The topic of a role, if the log has it."""
        name = self.topic_map.topic(role)
        return name if name is not None and name in self.summary.topics else None

    def has(self, role: Role) -> bool:
        return self.topic(role) is not None

    def schema_name(self, topic: str) -> str:
        info = self.summary.topics.get(topic)
        return info.schema_name if info else ""

    def iter_decoded(
        self, topics: Iterable[str], start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[tuple[str, str, int, Any]]:
        """Yield (topic, schema name, log_time_ns, decoded message) in log-time order.

        ``start_ns`` is inclusive, ``end_ns`` exclusive. Errors name the file, topic and time.
        """
        topics = list(topics)
        if not topics:
            return
        last_t = self.summary.start_time_ns
        if self._recovered is not None:
            yield from self._iter_recovered(topics, start_ns, end_ns)
            return
        try:
            for schema, channel, message, decoded in self._reader.iter_decoded_messages(
                topics=topics, starting_at=start_ns, ending_before=end_ns
            ):
                last_t = message.log_time
                yield channel.topic, schema.name if schema else "", message.log_time, decoded
        except (McapError, ValueError, EOFError, OSError) as exc:
            raise LogReadError(
                f"{self.path}: corrupt data while reading {', '.join(topics)} after "
                f"t={last_t} ns ({type(exc).__name__}: {exc}); the file is damaged — re-copy it "
                "from the recorder, or run dualres-validate to see what is readable"
            ) from exc

    def _iter_recovered(self, topics: list[str], start_ns: int | None,
                        end_ns: int | None) -> Iterator[tuple[str, str, int, Any]]:
        assert self._recovered is not None
        wanted = set(topics)
        decoders: dict[int, Any] = {}
        factories = _decoder_factories()
        for schema, channel, message in self._recovered:
            t = message.log_time
            if channel.topic not in wanted or (start_ns is not None and t < start_ns) or (
                end_ns is not None and t >= end_ns
            ):
                continue
            decoder = decoders.get(channel.id)
            if decoder is None:
                for factory in factories:
                    decoder = factory.decoder_for(channel.message_encoding, schema)
                    if decoder is not None:
                        break
                decoders[channel.id] = decoder
            if decoder is None:
                continue
            yield channel.topic, schema.name if schema else "", t, decoder(message.data)

    def iter_records(self, role: Role, start_ns: int | None = None,
                     end_ns: int | None = None) -> Iterator[Any]:
        """Plain contract records (PoseSample, GazeSample, ...) of one role, in log-time order."""
        topic = self.topic(role)
        if topic is None:
            return
        yield from self._convert(self.iter_decoded([topic], start_ns, end_ns))

    def _convert(self, decoded: Iterable[tuple[str, str, int, Any]]) -> Iterator[Any]:
        for topic, schema_name, t, msg in decoded:
            converter = _convert.CONVERTERS.get(schema_name)
            if converter is None:
                raise ContractError(
                    f"{self.path}: topic {topic!r} has schema {schema_name!r}, which dualres "
                    "cannot read; expected one of the contract's schemas (docs/log-contract.md)"
                    + ("" if self.topic_map is NATIVE else f" given topic map {self.topic_map.source}")
                )
            try:
                records = converter(msg, t, **self._options_for(topic))
            except (KeyError, TypeError, ValueError, AttributeError) as exc:
                raise ContractError(
                    f"{self.path}: topic {topic!r} at t={t} ns: malformed {schema_name} message "
                    f"({type(exc).__name__}: {exc})"
                ) from exc
            yield from records

    def _options_for(self, topic: str) -> dict[str, Any]:
        role = self.topic_map.role_of(topic)
        opts = self.topic_map.options.get(str(role)) if role else None
        return dict(opts) if isinstance(opts, dict) else {}

    # -- typed helpers --------------------------------------------------------------------------
    @property
    def metadata(self) -> EpisodeMetadata | None:
        for record in self._metadata_records:
            if record.name == EPISODE_METADATA_NAME:
                return EpisodeMetadata.from_record(dict(record.metadata))
        return None

    def metadata_record(self, name: str) -> dict[str, str] | None:
        for record in self._metadata_records:
            if record.name == name:
                return dict(record.metadata)
        return None

    def poses(self) -> list[PoseSample]:
        return list(self.iter_records(Role.EE_POSE))

    def gaze(self) -> list[GazeSample]:
        samples: list[GazeSample] = []
        for role in (Role.GAZE, Role.GAZE_LEFT, Role.GAZE_RIGHT):
            samples.extend(self.iter_records(role))
        samples.sort(key=lambda s: s.log_time_ns)
        return samples

    def joints(self) -> list[JointSample]:
        return list(self.iter_records(Role.JOINT_STATES))

    def gripper(self) -> list[GripperSample]:
        return list(self.iter_records(Role.GRIPPER))

    def events(self) -> list[TaskEvent]:
        return list(self.iter_records(Role.TASK_EVENTS))

    def calibration(self, camera: str) -> CameraCalibration | None:
        role = Role.LEFT_CALIBRATION if camera == "left" else Role.RIGHT_CALIBRATION
        for record in self.iter_records(role):
            return record  # type: ignore[no-any-return]
        return None

    # -- images ---------------------------------------------------------------------------------
    def image_topic(self, camera: str) -> str | None:
        return self.topic(Role.LEFT_IMAGE if camera == "left" else Role.RIGHT_IMAGE)

    def image_times(self, camera: str) -> np.ndarray:
        """Log times (int64 ns, sorted) of one camera's frames, from the message indexes only."""
        topic = self.image_topic(camera)
        if topic is None:
            return np.zeros(0, np.int64)
        if self._recovered is not None:
            return np.array([m.log_time for _, ch, m in self._recovered if ch.topic == topic],
                            np.int64)
        channel_id = self.summary.topics[topic].channel_id
        summary = self._reader.get_summary()
        assert summary is not None
        times: list[int] = []
        for chunk_index in summary.chunk_indexes:
            offset = chunk_index.message_index_offsets.get(channel_id)
            if offset is None:
                continue
            self._stream.seek(offset + 1 + 8, io.SEEK_SET)  # opcode byte + record length
            index = MessageIndex.read(ReadDataStream(self._stream))
            times.extend(t for t, _ in index.records)
        return np.sort(np.array(times, np.int64))

    def iter_encoded_images(self, cameras: Iterable[str] = ("left", "right"),
                            start_ns: int | None = None,
                            end_ns: int | None = None) -> Iterator[tuple[str, EncodedImage]]:
        """(camera, EncodedImage) in log-time order; one chunk in memory at a time."""
        by_topic = {}
        for camera in cameras:
            topic = self.image_topic(camera)
            if topic is not None:
                by_topic[topic] = camera
        for record_topic, image in self._iter_images_with_topic(list(by_topic), start_ns, end_ns):
            yield by_topic[record_topic], image

    def _iter_images_with_topic(self, topics: list[str], start_ns: int | None,
                                end_ns: int | None) -> Iterator[tuple[str, EncodedImage]]:
        for topic, schema_name, t, msg in self.iter_decoded(topics, start_ns, end_ns):
            for record in self._convert([(topic, schema_name, t, msg)]):
                yield topic, record

    def read_encoded_image(self, camera: str, log_time_ns: int) -> EncodedImage:
        """The frame of ``camera`` logged exactly at ``log_time_ns``."""
        for _, image in self.iter_encoded_images([camera], log_time_ns, log_time_ns + 1):
            return image
        topic = self.image_topic(camera)
        raise ContractError(f"{self.path}: topic {topic!r} has no frame at t={log_time_ns} ns")

    def read_image(self, camera: str, log_time_ns: int) -> np.ndarray:
        """Decode one frame to HxWx3 uint8 RGB."""
        image = self.read_encoded_image(camera, log_time_ns)
        try:
            return image.decode()
        except ValueError as exc:
            raise ContractError(
                f"{self.path}: topic {self.image_topic(camera)!r} at t={log_time_ns} ns: {exc} "
                "(corrupt JPEG); drop the frame or re-export it from the recorder"
            ) from exc
