"""The one "is this output up to date" rule: source stamps and hashes, digests, the check."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest

from dualres.data.protocol import freshness
from dualres.data.protocol.freshness import HashCache, SourceHash, Stamp


def test_stamp_and_source_hash(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    path.write_bytes(b"abc" * 1000)
    st = os.stat(path)
    assert freshness.stamp(path) == Stamp(3000, st.st_mtime_ns)
    h = freshness.source_hash(path)
    assert h == SourceHash(3000, st.st_mtime_ns, hashlib.sha256(b"abc" * 1000).hexdigest())


def test_a_known_hash_is_reused_while_the_stamp_matches(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "log.mcap"
    path.write_bytes(b"abc")
    first = freshness.source_hash(path)
    hashed: list[Path] = []
    monkeypatch.setattr(freshness, "sha256_file", lambda p: hashed.append(Path(p)) or "x" * 64)
    assert freshness.source_hash(path, first) == first  # not read again
    assert hashed == []
    os.utime(path, ns=(first.mtime_ns, first.mtime_ns + 1))  # touched: hashed again
    assert freshness.source_hash(path, first).sha256 == "x" * 64
    assert hashed == [path]


def test_digest_is_sha256_of_canonical_json() -> None:
    doc = {"b": [1, 2.5, None], "a": "é"}
    canonical = json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()
    assert freshness.digest(doc) == hashlib.sha256(canonical).hexdigest()
    assert freshness.digest({"a": "é", "b": [1, 2.5, None]}) == freshness.digest(doc)


def test_is_current() -> None:
    assert freshness.is_current({"a": 1}, {"a": 1})
    assert not freshness.is_current({"a": 1}, {"a": 2})
    assert not freshness.is_current(None, None)  # no record: never current


def test_hash_cache_round_trip_and_bad_files(tmp_path: Path) -> None:
    log, cache_file = tmp_path / "log.mcap", tmp_path / "cache.json"
    log.write_bytes(b"abc")
    h = freshness.source_hash(log)
    HashCache(cache_file).save([(log, h)])
    assert json.loads(cache_file.read_text()) == {str(log.resolve()): list(h)}
    assert cache_file.read_text().startswith('{\n  "')  # indent 2, as earlier runs wrote it
    assert HashCache(cache_file).get(log) == h
    assert HashCache(cache_file, empty=True).get(log) is None  # --force
    for bad in ("not json", "[1, 2]", '{"x": [1]}'):
        cache_file.write_text(bad)
        assert HashCache(cache_file).known == {}
    assert HashCache(tmp_path / "missing.json").known == {}
