"""The message decoders of a log's channels: protobuf, JSON and ROS 2 cdr (for :mod:`reader`)."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.records import Channel, Schema
from mcap.well_known import MessageEncoding
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from ..errors import ContractError, LogReadError
from ._json_decoder import JsonDecoderFactory
from ._summary import TopicInfo


def decoder_factories() -> list[Any]:
    factories: list[Any] = [ProtobufDecoderFactory(), JsonDecoderFactory()]
    try:
        from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

        factories.append(Ros2DecoderFactory())
    except ImportError:  # pragma: no cover - mcap-ros2-support is a hard dependency
        pass
    return factories


def channel_decoder(
    path: Path, info: TopicInfo, channel: Channel, schema: Schema | None, factories: list[Any]
) -> Callable[[Any], Any]:
    """The decoder of one channel of the log at ``path`` (protobuf parses a memoryview, the
    others want bytes). Raises LogReadError for a damaged schema, ContractError for an encoding
    dualres does not read."""
    for factory in factories:
        try:
            # mcap_ros2's message-definition parser prints its complaints: keep them quiet
            with contextlib.redirect_stdout(io.StringIO()):
                decode = factory.decoder_for(channel.message_encoding, schema)
        except Exception as exc:  # noqa: BLE001 - a damaged schema record
            raise LogReadError(
                f"{path}: topic {info.topic!r}: its schema {info.schema_name!r} cannot be "
                f"parsed ({type(exc).__name__}: {exc}); the file is damaged: re-copy it"
            ) from exc
        if decode is not None:
            break
    else:
        raise ContractError(
            f"{path}: topic {info.topic!r} has message encoding "
            f"{channel.message_encoding!r} (schema {info.schema_name!r}) that dualres cannot "
            "decode; dualres reads protobuf, json and ROS 2 cdr messages"
        )
    if channel.message_encoding == MessageEncoding.Protobuf:
        return decode  # type: ignore[no-any-return]

    def from_bytes(data: Any, _decode: Callable[[bytes], Any] = decode) -> Any:
        return _decode(bytes(data))

    return from_bytes
