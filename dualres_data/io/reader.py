"""Reading logs through the MCAP index.

Topic- and time-window-filtered reads; images are decoded lazily, one at a time; image timestamps
and message counts come from the summary and the message indexes without decompressing a chunk.
A truncated file (a recording cut off by a crash) is read as far as it goes and flagged.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import Channel, ChunkIndex, Message, Metadata, Schema

from ..contract import EPISODE_METADATA_NAME, CameraCalibration, EpisodeMetadata
from ..errors import ContractError, DamagedLogError, DualresError, LogReadError
from ..records import (
    EncodedImage,
    GazeSample,
    GripperSample,
    JointSample,
    PoseSample,
    Record,
    TaskEvent,
)
from . import _chunks, _small, _summary
from ._convert import converters
from ._decoders import DecodedMessage, Decoder, channel_decoder, decoder_factories
from ._small import SMALL_ROLES, SmallRecords, only
from ._summary import LogSummary, TopicInfo
from .magic import MCAP_MAGIC, not_mcap
from .topic_map import NATIVE, ROLE_SCHEMAS, Role, TopicMap, log_cameras, require_topic_map

STEP_RATE_HZ_MAX = 1000.0  # a higher step rate in a log's metadata is a damaged record


class LogReader:
    """Reads one log. Use as a context manager (it holds the file open)."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        topic_map: TopicMap | None = None,
        *,
        read_damaged: bool = False,
    ) -> None:
        """``read_damaged``: read a truncated file as far as it goes (validate, which reports
        it); else a truncated file raises :class:`DamagedLogError` here, as a damaged chunk does
        when it is read or at :meth:`require_intact`."""
        self.path = Path(path)
        self.topic_map = topic_map or NATIVE
        self.read_damaged = read_damaged
        try:
            self._stream: BinaryIO = open(self.path, "rb")  # noqa: SIM115 (closed in close())
        except OSError as exc:
            raise LogReadError(f"{self.path}: cannot open ({exc.strerror})") from exc
        self._check_header()
        self._factories = decoder_factories()
        self._decoders: dict[int, Decoder] = {}
        self._reader = SeekingReader(
            self._stream, validate_crcs=True, decoder_factories=self._factories
        )
        self._recovered: list[tuple[Schema | None, Channel, Message]] | None = None
        self._recovered_file_order: list[tuple[Schema | None, Channel, Message]] = []
        self._metadata_records: list[Metadata] = []
        self._verified = _chunks.verified_chunks(self._stream)  # chunks whose CRC passed
        try:
            self.summary = self._read_summary()
            if self.summary.truncated and not read_damaged:
                raise DamagedLogError(self.summary.truncated_line())
            require_topic_map(
                self.path,
                {t: i.schema_name for t, i in self.summary.topics.items()},
                self.topic_map,
            )
        except BaseException:
            self._stream.close()
            raise

    # -- opening --------------------------------------------------------------------------------
    def _check_header(self) -> None:
        size = self.path.stat().st_size
        if size == 0:
            raise LogReadError(f"{self.path}: the file is empty (0 bytes); re-record or re-copy it")
        head = self._stream.read(len(MCAP_MAGIC))
        self._stream.seek(0)
        if head != MCAP_MAGIC:
            raise LogReadError(not_mcap(self.path, head))

    def _read_summary(self) -> LogSummary:
        size = self.path.stat().st_size
        try:
            summary = self._reader.get_summary()
        except Exception:  # noqa: BLE001 - a damaged summary: read linearly instead
            summary = None
        if summary is None or summary.statistics is None:
            recovered = _summary.recover(self.path, self._stream, size)
            self._metadata_records = recovered.metadata
            self._recovered_file_order = recovered.file_order
            self._recovered = recovered.messages
            return recovered.summary
        self._metadata_records = self._read_metadata_indexed()
        return _summary.from_index(self.path, summary, size)

    def _read_metadata_indexed(self) -> list[Metadata]:
        try:
            return list(self._reader.iter_metadata())
        except Exception:  # noqa: BLE001 - a damaged metadata index: no metadata
            return []

    # -- plumbing -------------------------------------------------------------------------------
    def close(self) -> None:
        self._stream.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def topic(self, role: Role) -> str | None:
        """The topic of a role, if the log has it."""
        name = self.topic_map.topic(role)
        return name if name is not None and name in self.summary.topics else None

    def schema_name(self, topic: str) -> str:
        info = self.summary.topics.get(topic)
        return info.schema_name if info else ""

    def iter_decoded(
        self, topics: Iterable[str], start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[tuple[str, str, int, DecodedMessage]]:
        """Yield (topic, schema name, log_time_ns, decoded message) in log-time order.

        ``start_ns`` is inclusive, ``end_ns`` exclusive. Errors name the file, topic and time.
        """
        topics = list(topics)
        if not topics:
            return
        last_t = self.summary.start_time_ns
        summary = None if self._recovered is not None else self._reader.get_summary()
        if self._recovered is not None:
            messages: Iterator[tuple[str, str, int, DecodedMessage]] = _summary.iter_recovered(
                self._recovered, topics, start_ns, end_ns, decoder_factories()
            )
        elif summary is None or not summary.chunk_indexes:  # unchunked: mcap's own reader
            messages = (
                (channel.topic, schema.name if schema else "", message.log_time, decoded)
                for schema, channel, message, decoded in self._reader.iter_decoded_messages(
                    topics=topics, starting_at=start_ns, ending_before=end_ns
                )
            )
        else:
            assert summary is not None
            messages = self._iter_chunks(summary.chunk_indexes, topics, start_ns, end_ns)
        try:
            for item in messages:
                last_t = item[2]
                yield item
        except DualresError:
            raise
        except Exception as exc:  # noqa: BLE001 - corrupt bytes surface as many exception types
            raise self._corrupt(topics, last_t, exc) from exc

    def _corrupt(self, topics: list[str], last_t: int, exc: Exception) -> LogReadError:
        if isinstance(exc, _chunks.ChunkError):
            return DamagedLogError(_chunks.damaged_chunk_line(self.path, exc, self._topic_of()))
        return LogReadError(
            f"{self.path}: corrupt data while reading {', '.join(topics)} after "
            f"t={last_t} ns ({_describe(exc)}); the file is damaged: re-copy it "
            "from the recorder, or run dualres-validate to see what is readable"
        )

    def _iter_chunks(
        self,
        chunk_indexes: list[ChunkIndex],
        topics: list[str],
        start_ns: int | None,
        end_ns: int | None,
    ) -> Iterator[tuple[str, str, int, DecodedMessage]]:
        decoders = {}
        for topic in topics:
            info = self.summary.topics.get(topic)
            if info is not None:
                decoders[info.channel_id] = (topic, info.schema_name, self._decoder(info))
        for t, channel_id, data in _chunks.iter_messages(
            self._stream, chunk_indexes, set(decoders), start_ns, end_ns, verified=self._verified
        ):
            topic, schema_name, decode = decoders[channel_id]
            yield topic, schema_name, t, decode(data)

    def _decoder(self, info: TopicInfo) -> Decoder:
        """The decoder of one channel (protobuf parses a memoryview, the others want bytes)."""
        cached = self._decoders.get(info.channel_id)
        if cached is None:
            summary = self._reader.get_summary()
            assert summary is not None
            channel = summary.channels[info.channel_id]
            schema = summary.schemas.get(channel.schema_id)
            cached = channel_decoder(self.path, channel, schema, self._factories)
            self._decoders[info.channel_id] = cached
        return cached

    def iter_records(
        self, role: Role, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[Record]:
        """Plain contract records (PoseSample, GazeSample, ...) of one role, in log-time order."""
        topic = self.topic(role)
        if topic is None:
            return
        self.check_schema(role)
        options = self._options_for(role)
        for name, schema_name, t, msg in self.iter_decoded([topic], start_ns, end_ns):
            yield from self._convert(name, schema_name, t, msg, options)

    def read_records(self, roles: Iterable[Role]) -> dict[Role, list[Record]]:
        """The records of several roles in ONE pass over the small chunks (log-time order each).

        Roles the log lacks get an empty list. A topic may serve several roles (e.g. one
        JointState topic for ``joint_states`` and ``gripper``).
        """
        out: dict[Role, list[Record]] = {role: [] for role in roles}
        by_topic: dict[str, list[tuple[Role, dict[str, object]]]] = {}
        for role in out:
            topic = self.topic(role)
            if topic is not None:
                self.check_schema(role)
                by_topic.setdefault(topic, []).append((role, self._options_for(role)))
        for topic, schema_name, t, msg in self._iter_decoded_batched(list(by_topic)):
            for role, options in by_topic[topic]:
                out[role].extend(self._convert(topic, schema_name, t, msg, options))
        return out

    def _iter_decoded_batched(
        self, topics: list[str]
    ) -> Iterator[tuple[str, str, int, DecodedMessage]]:
        """Like :meth:`iter_decoded` (log-time order within each topic, not across topics), but
        JSON messages are parsed in one ``json.loads`` per topic: 5-10x less per message."""
        summary = None if self._recovered is not None else self._reader.get_summary()
        if summary is None or not summary.chunk_indexes or not topics:
            yield from self.iter_decoded(topics)
            return
        infos = {
            self.summary.topics[t].channel_id: self.summary.topics[t]
            for t in topics
            if t in self.summary.topics
        }
        raw: dict[int, tuple[list[int], list[memoryview]]] = {cid: ([], []) for cid in infos}
        last_t = self.summary.start_time_ns
        try:
            for t, channel_id, data in _chunks.iter_messages(
                self._stream, summary.chunk_indexes, set(infos), verified=self._verified
            ):
                times, datas = raw[channel_id]
                times.append(t)
                datas.append(data)
                last_t = t
        except Exception as exc:  # noqa: BLE001 - corrupt bytes surface as many exception types
            raise self._corrupt(topics, last_t, exc) from exc
        for channel_id, (times, datas) in raw.items():
            info = infos[channel_id]
            for t, msg in zip(times, self._decode_all(info, times, datas), strict=True):
                yield info.topic, info.schema_name, t, msg

    def _decode_all(
        self, info: TopicInfo, times: list[int], datas: list[memoryview]
    ) -> list[DecodedMessage]:
        """Decode one channel's messages (:func:`._small.decode_batch`)."""
        return _small.decode_batch(self.path, info, times, datas, lambda: self._decoder(info))

    def check_schema(self, role: Role) -> None:
        """Raise ContractError when the topic of ``role`` has a schema the role does not accept."""
        topic = self.topic(role)
        if topic is None:
            return
        schema_name = self.schema_name(topic)
        expected = ROLE_SCHEMAS.get(role, ())
        if schema_name in expected and schema_name in converters():
            return
        where = "" if self.topic_map.is_native else f" (topic map {self.topic_map.source})"
        raise ContractError(
            f"{self.path}: topic {topic!r} ({role.value}{where}) has unexpected schema "
            f"{schema_name!r}; expected {' or '.join(expected)} — fix the recorder or map "
            "another topic with --topics FILE (docs/log-contract.md)"
        )

    def _convert(
        self,
        topic: str,
        schema_name: str,
        t: int,
        msg: DecodedMessage,
        options: Mapping[str, object],
    ) -> list[Record]:
        converter = converters()[schema_name]
        try:
            return converter(msg, t, **options)
        except (KeyError, IndexError, TypeError, ValueError, AttributeError) as exc:
            raise ContractError(
                f"{self.path}: topic {topic!r} at t={t} ns: malformed {schema_name} message "
                f"({type(exc).__name__}: {exc}); fix the recorder or the topic map options"
            ) from exc

    def _options_for(self, role: Role) -> dict[str, object]:
        options = self.topic_map.options_for(role)
        options["role"] = role.value
        return options

    # -- typed helpers --------------------------------------------------------------------------
    @property
    def metadata(self) -> EpisodeMetadata | None:
        for record in self._metadata_records:
            if record.name == EPISODE_METADATA_NAME:
                try:
                    metadata = EpisodeMetadata.from_record(dict(record.metadata))
                except (ValueError, TypeError) as exc:
                    raise ContractError(
                        f"{self.path}: metadata record {EPISODE_METADATA_NAME!r} has a bad value "
                        f"({exc}); rewrite it (see docs/log-contract.md, metadata record)"
                    ) from exc
                rate = metadata.step_rate_hz
                if not math.isfinite(rate) or rate > STEP_RATE_HZ_MAX:
                    raise ContractError(
                        f"{self.path}: metadata record {EPISODE_METADATA_NAME!r} has "
                        f"step_rate_hz = {rate:g}, not a step rate (at most {STEP_RATE_HZ_MAX:g} "
                        "Hz); rewrite it (see docs/log-contract.md, metadata record)"
                    )
                return metadata
        return None

    def metadata_record(self, name: str) -> dict[str, str] | None:
        for record in self._metadata_records:
            if record.name == name:
                return dict(record.metadata)
        return None

    def small_records(self) -> SmallRecords:
        """Every small-topic role (pose, gaze, joints, gripper, events, calibration), one pass."""
        records = self.read_records(SMALL_ROLES)
        gaze = records[Role.GAZE] + records[Role.GAZE_LEFT] + records[Role.GAZE_RIGHT]
        return SmallRecords(
            poses=only(records[Role.EE_POSE], PoseSample),
            gaze=only(gaze, GazeSample),
            joints=only(records[Role.JOINT_STATES], JointSample),
            gripper=only(records[Role.GRIPPER], GripperSample),
            events=only(records[Role.TASK_EVENTS], TaskEvent),
            left_calibration=only(records[Role.LEFT_CALIBRATION], CameraCalibration),
            right_calibration=only(records[Role.RIGHT_CALIBRATION], CameraCalibration),
        )

    def poses(self) -> list[PoseSample]:
        return only(self.iter_records(Role.EE_POSE), PoseSample)

    def gaze(self) -> list[GazeSample]:
        samples: list[GazeSample] = []
        for role in (Role.GAZE, Role.GAZE_LEFT, Role.GAZE_RIGHT):
            samples.extend(only(self.iter_records(role), GazeSample))
        samples.sort(key=lambda s: s.log_time_ns)
        return samples

    def joints(self) -> list[JointSample]:
        return only(self.iter_records(Role.JOINT_STATES), JointSample)

    def gripper(self) -> list[GripperSample]:
        return only(self.iter_records(Role.GRIPPER), GripperSample)

    def events(self) -> list[TaskEvent]:
        return only(self.iter_records(Role.TASK_EVENTS), TaskEvent)

    def calibration(self, camera: str) -> CameraCalibration | None:
        role = Role.LEFT_CALIBRATION if camera == "left" else Role.RIGHT_CALIBRATION
        for record in only(self.iter_records(role), CameraCalibration):
            return record
        return None

    # -- images ---------------------------------------------------------------------------------
    @property
    def cameras(self) -> tuple[str, ...]:
        """The log's cameras (:func:`dualres.data.io.topic_map.log_cameras`)."""
        left, right = (self.image_topic(c) is not None for c in ("left", "right"))
        return log_cameras(self.topic_map, has_left=left, has_right=right)

    def image_topic(self, camera: str) -> str | None:
        return self.topic(Role.LEFT_IMAGE if camera == "left" else Role.RIGHT_IMAGE)

    def image_times(self, camera: str) -> np.ndarray:
        """Log times (int64 ns, sorted) of one camera's frames, from the message indexes only."""
        topic = self.image_topic(camera)
        if topic is None:
            return np.zeros(0, np.int64)
        return self.message_times(topic)

    def message_times(self, topic: str, *, file_order: bool = False) -> np.ndarray:
        """Log times (int64 ns) of one topic's messages from the message indexes (no chunk is
        decompressed): sorted, or in the order the messages were written (``file_order``)."""
        info = self.summary.topics.get(topic)
        if info is None:
            return np.zeros(0, np.int64)
        if self._recovered is not None:
            source = self._recovered_file_order if file_order else self._recovered
            return np.array([m.log_time for _, ch, m in source if ch.topic == topic], np.int64)
        summary = self._reader.get_summary()
        assert summary is not None
        try:
            times = _chunks.index_times(
                self._stream, summary.chunk_indexes, info.channel_id, file_order
            )
            arr = np.array(times, np.int64)
        except Exception as exc:  # noqa: BLE001 - a damaged index surfaces as many types
            raise LogReadError(
                f"{self.path}: damaged message index of topic {topic!r} ({type(exc).__name__}: "
                f"{exc}); re-copy the file from the recorder"
            ) from exc
        return arr if file_order else np.sort(arr)

    def verify_chunks(self) -> list[str]:
        """Decompress every chunk and check its CRC; one line per bad chunk (empty: all good).

        Messages are not parsed, so this costs about one zstd pass over the file.
        """
        summary = None if self._recovered is not None else self._reader.get_summary()
        if summary is None:
            return []
        return _chunks.verify_chunks(
            self._stream, summary.chunk_indexes, self._topic_of(), self.path
        )

    def require_intact(self) -> None:
        """Raise :class:`DamagedLogError` for the first chunk that fails its CRC among those not
        yet read in this process (a chunk read by any reader of this file was checked then), so
        each chunk is decompressed once: a command that read only some topics pays for the rest.
        """
        summary = None if self._recovered is not None else self._reader.get_summary()
        error = _chunks.first_damaged(self._stream, summary.chunk_indexes) if summary else None
        if error is not None:
            raise DamagedLogError(_chunks.damaged_chunk_line(self.path, error, self._topic_of()))

    def _topic_of(self) -> dict[int, str]:
        return {info.channel_id: topic for topic, info in self.summary.topics.items()}

    def iter_encoded_images(
        self,
        cameras: Iterable[str] = ("left", "right"),
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[tuple[str, EncodedImage]]:
        """(camera, EncodedImage) in log-time order; one chunk in memory at a time."""
        by_topic: dict[str, tuple[str, dict[str, object]]] = {}
        for camera in cameras:
            role = Role.LEFT_IMAGE if camera == "left" else Role.RIGHT_IMAGE
            topic = self.topic(role)
            if topic is not None:
                self.check_schema(role)
                by_topic[topic] = (camera, self._options_for(role))
        for topic, schema_name, t, msg in self.iter_decoded(list(by_topic), start_ns, end_ns):
            camera, options = by_topic[topic]
            for record in only(self._convert(topic, schema_name, t, msg, options), EncodedImage):
                yield camera, record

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


def _describe(exc: Exception) -> str:
    """An exception for a message: our own chunk errors read as they are."""
    return str(exc) if isinstance(exc, _chunks.ChunkError) else f"{type(exc).__name__}: {exc}"


__all__ = ["MCAP_MAGIC", "SMALL_ROLES", "DecodedMessage", "LogReader", "SmallRecords"]
