"""What a log holds, from its summary section, or from a linear read when it has none.

:class:`LogSummary` is built from the summary section without reading a message
(:func:`from_index`); a file cut off before its summary (a crashed recording) is read linearly
as far as it goes (:func:`recover`). Used by :class:`dualres.data.io.reader.LogReader`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from mcap.decoder import DecoderFactory
from mcap.records import Metadata
from mcap.summary import Summary

from . import _chunks
from ._chunks import RecoveredMessage
from ._decoders import DecodedMessage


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

    def truncated_line(self) -> str:
        """The one line every command prints for a truncated log: where it ends, what is
        readable, the fix. No percentage: the size of the original is not in what is left (an
        MCAP file records it nowhere but in the summary and footer that were cut off)."""
        return (
            f"{self.path}: truncated: ends at byte {self.file_bytes} with no summary section "
            f"or footer (the recording was cut off; {self.message_count} messages readable up "
            f"to t={self.end_time_ns} ns in its first {self.readable_bytes} bytes); re-copy "
            "the whole file from the recorder, or leave the log out"
        )


def from_index(path: Path, summary: Summary, size: int) -> LogSummary:
    """The summary of a complete file (``summary.statistics`` must be set)."""
    stats = summary.statistics
    assert stats is not None
    counts = stats.channel_message_counts
    topics = {}
    for cid, ch in summary.channels.items():
        schema = summary.schemas.get(ch.schema_id)
        topics[ch.topic] = TopicInfo(
            ch.topic,
            schema.name if schema else "",
            ch.message_encoding,
            counts.get(cid, 0),
            cid,
        )
    return LogSummary(
        path,
        topics,
        stats.message_start_time,
        stats.message_end_time,
        stats.message_count,
        stats.chunk_count,
        file_bytes=size,
        readable_bytes=size,
    )


@dataclass
class Recovered:
    """A linear read of a file without a usable summary section."""

    summary: LogSummary
    messages: list[RecoveredMessage]  # in log-time order
    file_order: list[RecoveredMessage]  # as written
    metadata: list[Metadata]


def recover(path: Path, stream: BinaryIO, size: int) -> Recovered:
    """Read linearly as far as possible (the recording was cut off).

    Chunks are read whole; ``readable_bytes`` is where the last complete record ends.
    """
    recovered, metadata, readable, problem = _chunks.scan_linear(stream)
    file_order = list(recovered)
    recovered.sort(key=lambda m: m[2].log_time)
    topics: dict[str, TopicInfo] = {}
    for schema, channel, _ in recovered:
        info = topics.get(channel.topic)
        n = info.message_count + 1 if info else 1
        topics[channel.topic] = TopicInfo(
            channel.topic,
            schema.name if schema else "",
            channel.message_encoding,
            n,
            channel.id,
        )
    times = [m[2].log_time for m in recovered]
    note = (
        f"truncated: no summary section; recovered {len(recovered)} messages from the "
        f"first {readable} of {size} bytes"
    )
    if problem:
        note += f" (reading stopped at: {problem})"
    summary = LogSummary(
        path,
        topics,
        min(times, default=0),
        max(times, default=0),
        len(recovered),
        0,
        truncated=True,
        readable_bytes=readable,
        file_bytes=size,
        problems=(note,),
    )
    return Recovered(summary, recovered, file_order, metadata)


def iter_recovered(
    messages: list[RecoveredMessage],
    topics: list[str],
    start_ns: int | None,
    end_ns: int | None,
    factories: list[DecoderFactory],
) -> Iterator[tuple[str, str, int, DecodedMessage]]:
    """(topic, schema name, log_time_ns, decoded message) of the recovered messages of
    ``topics`` in ``[start_ns, end_ns)``, in the order given (log time)."""
    wanted = set(topics)
    decoders: dict[int, Callable[[bytes], DecodedMessage] | None] = {}
    for schema, channel, message in messages:
        t = message.log_time
        if (
            channel.topic not in wanted
            or (start_ns is not None and t < start_ns)
            or (end_ns is not None and t >= end_ns)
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
