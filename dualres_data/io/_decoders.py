"""The message decoders of a log's channels: protobuf, JSON and ROS 2 cdr (for :mod:`reader`)."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeAlias

from mcap.decoder import DecoderFactory
from mcap.records import Channel, Schema
from mcap.well_known import MessageEncoding
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from ..errors import ContractError, LogReadError
from ._json_decoder import JsonDecoderFactory

DecodedMessage: TypeAlias = Any  # what mcap's decoder factories return: a protobuf message, a
# parsed JSON value, or an instance of a class mcap_ros2 builds at run time from a bag's msgdef
# text. No static type covers the three; the converter of the message's schema knows its fields
# (dualres.data.io._convert, dualres.data.io.ros2).
Decoder = Callable[[bytes | memoryview], DecodedMessage]
"""One channel's decoder: a message's bytes (as the chunk reader gives them) -> the message."""


def decoder_factories() -> list[DecoderFactory]:
    factories: list[DecoderFactory] = [ProtobufDecoderFactory(), JsonDecoderFactory()]
    try:
        from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

        factories.append(Ros2DecoderFactory())
    except ImportError:  # pragma: no cover - mcap-ros2-support is a hard dependency
        pass
    return factories


def channel_decoder(
    path: Path, channel: Channel, schema: Schema | None, factories: list[DecoderFactory]
) -> Decoder:
    """The decoder of one channel of the log at ``path`` (protobuf parses a memoryview, the
    others want bytes). Raises LogReadError for a damaged schema, ContractError for an encoding
    dualres does not read."""
    schema_name = schema.name if schema else ""
    for factory in factories:
        try:
            # mcap_ros2's message-definition parser prints its complaints: keep them quiet
            with contextlib.redirect_stdout(io.StringIO()):
                decode = factory.decoder_for(channel.message_encoding, schema)
        except Exception as exc:  # noqa: BLE001 - a damaged schema record
            raise LogReadError(
                f"{path}: topic {channel.topic!r}: its schema {schema_name!r} cannot be "
                f"parsed ({type(exc).__name__}: {exc}); the file is damaged: re-copy it"
            ) from exc
        if decode is not None:
            break
    else:
        raise ContractError(
            f"{path}: topic {channel.topic!r} has message encoding "
            f"{channel.message_encoding!r} (schema {schema_name!r}) that dualres cannot "
            "decode; dualres reads protobuf, json and ROS 2 cdr messages"
        )
    if channel.message_encoding == MessageEncoding.Protobuf:
        return decode  # type: ignore[return-value]  # protobuf's parser takes a memoryview too

    def from_bytes(
        data: bytes | memoryview, _decode: Callable[[bytes], DecodedMessage] = decode
    ) -> DecodedMessage:
        return _decode(bytes(data))

    return from_bytes
