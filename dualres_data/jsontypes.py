"""JSON as dualres types it: one recursive alias for a document whose shape is open.

A document whose shape dualres knows has a precise type beside the code that owns it (the
manifest's dataclasses and ``TypedDict`` s in ``shards/manifest.py``, the contract's JSON messages
in ``contract.py``). What is truly open, a configuration echoed into a manifest, a fingerprint,
the value handed to a JSON writer, is a :data:`JsonValue`. Containers are read-only
(``Mapping``/``Sequence``), so that a ``dict[str, int]`` or a tuple is a JSON value too;
:data:`JsonObject` is what a parsed JSON object is.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TypeAlias

JsonScalar: TypeAlias = str | int | float | bool | None
JsonValue: TypeAlias = JsonScalar | Sequence["JsonValue"] | Mapping[str, "JsonValue"]
"""A JSON value of every kind (tuples and read-only mappings included: what ``json.dumps`` accepts)."""
JsonObject: TypeAlias = dict[str, JsonValue]
"""A JSON object as ``json.loads`` gives it."""

__all__ = ["JsonObject", "JsonScalar", "JsonValue"]
