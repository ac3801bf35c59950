"""Chunk-level MCAP reading: lean message iteration, message-index times, linear recovery.

``mcap``'s reader builds a record object per message and pushes every message through a heap;
for the thousands of small messages of an episode that costs more than decoding them.
:func:`iter_messages` reads only the chunks that hold the wanted channels (from the chunk
indexes), decompresses each once, checks its CRC, slices the Message records out of it and yields
them in log-time order, holding only the chunks that overlap in time. :func:`index_times` reads
log times from the message indexes alone; :func:`scan_linear` reads a file without a summary;
:func:`verify_chunks` checks every chunk's CRC.
"""

from __future__ import annotations

import heapq
import io
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, ChunkIndex, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

_MESSAGE = 0x05
_U64 = struct.Struct("<Q")
_U32 = struct.Struct("<I")
_U16 = struct.Struct("<H")
_CHUNK_HEAD = struct.Struct("<QQQI")  # message start, message end, uncompressed size, crc


class ChunkError(ValueError):
    """A chunk cannot be read or decompressed; ``index`` says where it is (None: unknown)."""

    def __init__(self, message: str, index: ChunkIndex | None = None, reason: str = "") -> None:
        super().__init__(message)
        self.index = index
        self.reason = reason or message  # what is wrong, without where


class ChunkCRCError(ChunkError):
    """A chunk's decompressed records do not match its CRC."""


# Chunks whose CRC passed in this process, by file (device, inode, size, mtime_ns): a log's
# chunks are each decompressed once per process, by a read or by :func:`first_damaged`.
_VERIFIED: dict[tuple[int, int, int, int], set[int]] = {}


def verified_chunks(stream: BinaryIO) -> set[int]:
    """The start offsets of the chunks of ``stream``'s file already verified in this process."""
    st = os.fstat(stream.fileno())
    return _VERIFIED.setdefault((st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns), set())


def damaged_chunk_line(path: Path, error: ChunkError, topic_of: dict[int, str]) -> str:
    """The one line every command prints for a damaged chunk: where it is, its times and
    topics (``topic_of``: channel id -> topic), what is wrong, and the fix."""
    index = error.index
    if index is None:
        return f"{path}: damaged chunk ({error}); re-copy the file from the recorder"
    topics = sorted({topic_of.get(c, f"channel {c}") for c in index.message_index_offsets})
    return (
        f"{path}: damaged chunk at offset {index.chunk_start_offset} "
        f"(t={index.message_start_time}..{index.message_end_time} ns, topics "
        f"{', '.join(topics)}: {error.reason}); re-copy the file from the recorder"
    )


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "zstd":
        import zstandard

        return zstandard.decompress(data, size)
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    if compression == "":
        return data
    raise ValueError(f"unsupported chunk compression {compression!r}")


def read_chunk(
    stream: BinaryIO, index: ChunkIndex, validate_crc: bool = True, verified: set[int] | None = None
) -> bytes:
    """The decompressed records of one chunk; a chunk whose CRC passes is added to ``verified``."""
    where = f"chunk at byte {index.chunk_start_offset}"
    stream.seek(index.chunk_start_offset + 9, io.SEEK_SET)  # after opcode (1), length (8)
    head = stream.read(_CHUNK_HEAD.size + 4)
    if len(head) != _CHUNK_HEAD.size + 4:
        raise ChunkError(f"{where} is cut off", index, "cut off")
    _, _, size, crc = _CHUNK_HEAD.unpack_from(head)
    (name_len,) = _U32.unpack_from(head, _CHUNK_HEAD.size)
    compression = stream.read(name_len).decode(errors="replace")
    (records_len,) = _U64.unpack(stream.read(8).ljust(8, b"\0"))
    data = stream.read(records_len)  # read once, straight into the buffer zstd reads
    if len(data) != records_len or 9 + _CHUNK_HEAD.size + 4 + name_len + 8 + records_len != (
        index.chunk_length
    ):
        raise ChunkError(f"{where} is cut off or malformed", index, "cut off or malformed")
    try:
        buf = _decompress(compression, data, size)
    except Exception as exc:  # noqa: BLE001 - zstd/lz4 raise their own types
        reason = f"cannot be decompressed ({type(exc).__name__}: {exc})"
        raise ChunkError(f"{where} {reason}", index, reason) from exc
    if validate_crc and crc != 0 and zlib.crc32(buf) != crc:
        raise ChunkCRCError(
            f"{where} (t={index.message_start_time}..{index.message_end_time} ns) fails its "
            "CRC check",
            index,
            "fails its CRC check",
        )
    if validate_crc and verified is not None:
        verified.add(index.chunk_start_offset)
    return buf


def _messages(
    buf: bytes, rank: int, channels: set[int], start_ns: int | None, end_ns: int | None
) -> list[tuple[int, int, int, int, memoryview]]:
    view = memoryview(buf)
    out = []
    offset, size, seq = 0, len(buf), 0
    while offset < size:
        opcode = buf[offset]
        (length,) = _U64.unpack_from(buf, offset + 1)
        body = offset + 9
        if opcode == _MESSAGE:
            (channel_id,) = _U16.unpack_from(buf, body)
            if channel_id in channels:
                (log_time,) = _U64.unpack_from(buf, body + 6)  # after channel id, sequence
                if (start_ns is None or log_time >= start_ns) and (
                    end_ns is None or log_time < end_ns
                ):
                    out.append((log_time, rank, seq, channel_id, view[body + 22 : body + length]))
                    seq += 1
        offset = body + length
    return out


def iter_messages(
    stream: BinaryIO,
    chunk_indexes: Iterable[ChunkIndex],
    channels: set[int],
    start_ns: int | None = None,
    end_ns: int | None = None,
    validate_crc: bool = True,
    *,
    verified: set[int] | None = None,
) -> Iterator[tuple[int, int, memoryview]]:
    """(log_time_ns, channel_id, data) of the wanted channels in log-time order (ties: file order).

    ``start_ns`` is inclusive, ``end_ns`` exclusive. Raises ChunkError for a damaged chunk.
    """
    wanted = _chunks_to_read(chunk_indexes, channels, start_ns, end_ns)
    pending: list[tuple[int, int, int, int, memoryview]] = []
    for rank, index in enumerate(wanted):
        # nothing in this or a later chunk precedes this chunk's first message
        while pending and pending[0][0] < index.message_start_time:
            t, _, _, channel_id, data = heapq.heappop(pending)
            yield t, channel_id, data
        messages = _messages(
            read_chunk(stream, index, validate_crc, verified), rank, channels, start_ns, end_ns
        )
        next_start = wanted[rank + 1].message_start_time if rank + 1 < len(wanted) else None
        if not pending and (next_start is None or next_start >= index.message_end_time):
            # overlaps no later chunk (ties go to this one): yield it in order without the heap
            messages.sort()
            for t, _, _, channel_id, data in messages:
                yield t, channel_id, data
            continue
        for item in messages:
            heapq.heappush(pending, item)
    while pending:
        t, _, _, channel_id, data = heapq.heappop(pending)
        yield t, channel_id, data


def _chunks_to_read(
    chunk_indexes: Iterable[ChunkIndex],
    channels: set[int],
    start_ns: int | None,
    end_ns: int | None,
) -> list[ChunkIndex]:
    """The chunks that may hold a wanted message in the time window, by first message time."""
    wanted = []
    for index in chunk_indexes:
        if start_ns is not None and index.message_end_time < start_ns:
            continue
        if end_ns is not None and index.message_start_time >= end_ns:
            continue
        offsets = index.message_index_offsets
        if offsets and not any(c in channels for c in offsets):
            continue
        wanted.append(index)
    wanted.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
    return wanted


def verify_chunks(
    stream: BinaryIO, chunk_indexes: Iterable[ChunkIndex], topic_of: dict[int, str], path: Path
) -> list[str]:
    """Decompress every chunk and check its CRC; one line per bad chunk naming its place, times
    and topics (``topic_of``: channel id -> topic), and the fix (:func:`damaged_chunk_line`)."""
    problems: list[str] = []
    verified = verified_chunks(stream)
    for chunk_index in sorted(chunk_indexes, key=lambda c: c.chunk_start_offset):
        error = _check(stream, chunk_index, verified)
        if error is not None:
            problems.append(damaged_chunk_line(path, error, topic_of))
    return problems


def first_damaged(stream: BinaryIO, chunk_indexes: Iterable[ChunkIndex]) -> ChunkError | None:
    """The first damaged chunk (in file order) of those not yet verified in this process, or
    None; each chunk checked here is decompressed once and remembered."""
    verified = verified_chunks(stream)
    for chunk_index in sorted(chunk_indexes, key=lambda c: c.chunk_start_offset):
        error = (
            None
            if chunk_index.chunk_start_offset in verified
            else _check(stream, chunk_index, verified)
        )
        if error is not None:
            return error
    return None


def _check(stream: BinaryIO, index: ChunkIndex, verified: set[int]) -> ChunkError | None:
    try:
        read_chunk(stream, index, validate_crc=True, verified=verified)
    except ChunkError as exc:
        return exc
    except Exception as exc:  # noqa: BLE001 - corrupt bytes surface as many types
        reason = f"cannot be read ({type(exc).__name__}: {exc})"
        return ChunkError(f"chunk at byte {index.chunk_start_offset} {reason}", index, reason)
    return None


def index_times(
    stream: BinaryIO, chunk_indexes: Iterable[ChunkIndex], channel_id: int, file_order: bool = False
) -> list[int]:
    """Log times of one channel from the chunks' message indexes (no chunk is decompressed), in
    file order (``file_order``) or as the indexes list them."""
    times: list[int] = []
    for index in sorted(chunk_indexes, key=lambda c: c.chunk_start_offset):
        offset = index.message_index_offsets.get(channel_id)
        if offset is None:
            continue
        stream.seek(offset + 1 + 8, io.SEEK_SET)  # opcode byte + record length
        records = MessageIndex.read(ReadDataStream(stream)).records
        if file_order:
            records = sorted(records, key=lambda r: r[1])  # by offset in the chunk
        times.extend(t for t, _ in records)
    return times


RecoveredMessage = tuple[Schema | None, Channel, Message]


def scan_linear(stream: BinaryIO) -> tuple[list[RecoveredMessage], list[Metadata], int, str]:
    """Read an MCAP file without its summary (a recording cut off by a crash) as far as it goes.

    Returns the messages in file order, the metadata records, the byte offset where the last
    complete record ends, and why reading stopped ("" at a clean end). Chunks are read whole.
    """
    stream.seek(0)
    recovered: list[RecoveredMessage] = []
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    metadata: list[Metadata] = []
    problem = ""
    readable = 8  # the magic
    try:
        for record in StreamReader(stream, skip_magic=False, emit_chunks=True).records:
            records = (
                breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            )
            for r in records:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    channels[r.id] = r
                elif isinstance(r, Metadata):
                    metadata.append(r)
                elif isinstance(r, Message) and r.channel_id in channels:
                    channel = channels[r.channel_id]
                    recovered.append((schemas.get(channel.schema_id), channel, r))
            readable = stream.tell()
    except Exception as exc:  # noqa: BLE001 - any decode failure ends the readable part
        problem = f"{type(exc).__name__}: {exc}"
    return recovered, metadata, readable, problem
