"""Is this output up to date? The one rule every command uses to skip or resume work.

An output records what it was made from, its *inputs*: the identities of its source files, the
settings that shape it and the tool version, as a JSON document (or that document's
:func:`digest`). A later run builds the same record for the output it would make; the output is
current when the two are equal (:func:`is_current`), and is then left alone or reused.

- A source file is identified by its **stamp** (:func:`stamp`: size and modification time in ns,
  the check make and rsync use; cheap) or by its **content** (:func:`source_hash`: SHA-256 of its
  bytes, reused from an earlier hash while the stamp is unchanged, so a big unchanged file is not
  read again; :class:`HashCache` keeps such hashes in a JSON file between runs).
- :func:`digest` is SHA-256 over a document's canonical JSON (sorted keys, compact: the encoding
  of :func:`dualres.data.protocol.atomic.encode_json`), for an output that records a digest rather than
  the whole document.

Who records what (docs/architecture.md, "Is this output up to date?"): a sidecar its
``inputs_digest`` (:func:`dualres.data.labels.sidecar.sidecar_is_current`); an export its manifest's
``fingerprint``, and, while it is being built, ``export.json`` and one ``done/<episode>.json``
per finished episode (:mod:`dualres.export.export`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

from . import atomic
from .atomic import encode_json, sha256_file


class Stamp(NamedTuple):
    """What ``stat`` says of a file: enough to tell that it has not changed since."""

    size: int  # bytes
    mtime_ns: int  # modification time, ns since the epoch


class SourceHash(NamedTuple):
    """A file's content hash with the stamp it had when it was hashed."""

    size: int  # bytes
    mtime_ns: int  # modification time, ns since the epoch
    sha256: str  # hex SHA-256 of the file's bytes


def stamp(path: str | os.PathLike[str]) -> Stamp:
    """The size and modification time of ``path`` (raises OSError when it cannot be read)."""
    st = os.stat(path)
    return Stamp(st.st_size, st.st_mtime_ns)


def source_hash(path: str | os.PathLike[str], known: SourceHash | None = None) -> SourceHash:
    """The SHA-256 of ``path``'s bytes, with its stamp.

    ``known`` is a hash from an earlier run: while the file's size and modification time still
    match it, its hash is reused and the file is not read; else the file is hashed.
    """
    now = stamp(path)
    if known is not None and (known.size, known.mtime_ns) == now:
        return SourceHash(now.size, now.mtime_ns, known.sha256)
    return SourceHash(now.size, now.mtime_ns, sha256_file(path))


def digest(doc: object) -> str:
    """Hex SHA-256 of ``doc``'s canonical JSON (sorted keys, no spaces)."""
    return atomic.sha256_bytes(encode_json(doc))


def is_current(recorded: object, expected: object) -> bool:
    """True when an output's recorded inputs (a document or a digest; None: the output has no
    readable record) equal the inputs it would be made from now."""
    return recorded is not None and recorded == expected


class HashCache:
    """Content hashes of source files by resolved path, kept in a JSON file between runs
    (``{path: [size, mtime_ns, sha256]}``), for :func:`source_hash`.

    A missing or unreadable file is an empty cache (a hint, never a requirement); ``empty=True``
    ignores the file (``--force``: every source is hashed again).
    """

    def __init__(self, path: Path, *, empty: bool = False) -> None:
        self.path = path
        self.known: dict[str, SourceHash] = {} if empty else _read_hashes(path)

    def get(self, source: Path) -> SourceHash | None:
        """The hash an earlier run recorded for ``source``, if any."""
        return self.known.get(str(source.resolve()))

    def save(self, hashes: Iterable[tuple[Path, SourceHash]]) -> None:
        """Record ``hashes`` (beside those of earlier runs) and write the file atomically."""
        self.known.update({str(p.resolve()): h for p, h in hashes})
        atomic.write_json(self.path, {k: list(v) for k, v in sorted(self.known.items())}, indent=2)


def _read_hashes(path: Path) -> dict[str, SourceHash]:
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
        return {str(k): SourceHash(int(v[0]), int(v[1]), str(v[2])) for k, v in raw.items()}
    except (OSError, ValueError, TypeError, KeyError, IndexError, AttributeError):
        return {}
