"""An mcap DecoderFactory for JSON-encoded channels (mcap ships none)."""

from __future__ import annotations

import json
from collections.abc import Callable

from mcap.decoder import DecoderFactory
from mcap.records import Schema
from mcap.well_known import MessageEncoding


class JsonDecoderFactory(DecoderFactory):
    def decoder_for(
        self, message_encoding: str, schema: Schema | None
    ) -> Callable[[bytes], object] | None:
        if message_encoding != MessageEncoding.JSON:
            return None
        return json.loads
