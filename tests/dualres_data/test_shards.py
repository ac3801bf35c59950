"""The shard format: schema per variant, writer, manifest checks, atomic publication."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc
import pytest

from dualres.data.errors import ContractError, UsageError
from dualres.data.protocol import atomic
from dualres.data.shards import columns as S
from dualres.data.shards import files as sh
from dualres.data.shards import manifest as mf
from dualres.data.shards import variants
from dualres.data.shards.manifest import ShardInfo


def columns(v: variants.Variant, n: int) -> dict[str, object]:
    rng = np.random.default_rng(0)
    cols: dict[str, object] = {}
    for name, _ in v.images:
        cols[name] = rng.integers(0, 255, (n, *v.image_shape(name)), dtype=np.uint8)
    if v.jpeg:
        for name in S.FULL_JPEG:
            cols[name] = [b"\xff\xd8jpeg" + bytes([i]) for i in range(n)]
    for name, (shape, dtype) in S.VECTOR_COLUMNS.items():
        cols[name] = np.zeros((n, *shape), dtype)
    if v.has_fovea:
        cols[S.FOVEA_ORIGIN] = np.zeros((n, 2 * len(v.cameras)), np.int32)
    cols[S.EPISODE] = ["ep"] * n
    return cols


@pytest.mark.parametrize("name", list(variants.VARIANTS))
def test_schema_and_batch_of_each_variant(name: str) -> None:
    v = variants.variant(name)
    schema = variants.arrow_schema(v)
    batch = sh.record_batch(schema, columns(v, 3))
    assert batch.num_rows == 3 and batch.schema == schema
    specs = variants.column_specs(v)
    for column, _ in v.images:
        assert schema.field(column).type == pa.binary(int(np.prod(specs[column]["shape"])))
        assert json.loads(schema.field(column).metadata[b"dualres.shape"]) == specs[column]["shape"]
    assert schema.field(S.ACTION).type == pa.list_(pa.float32(), 6)
    assert (S.FOVEA_ORIGIN in specs) == (name in ("dual", "mono"))
    assert (S.FULL_JPEG[0] in specs) == (name in ("full", "half"))  # the JPEG variants


def test_image_bytes_are_wrapped_without_reordering() -> None:
    v = variants.variant("dual")
    cols = columns(v, 2)
    batch = sh.record_batch(variants.arrow_schema(v), cols)
    fovea = np.frombuffer(batch.column(S.FOVEA)[1].as_py(), np.uint8).reshape(6, 120, 142)
    assert np.array_equal(fovea, cols[S.FOVEA][1])  # type: ignore[index]


def test_writer_rolls_over_and_checksums(tmp_path: Path) -> None:
    v = variants.variant("periphery")
    schema = variants.arrow_schema(v)
    writer = sh.ShardWriter(tmp_path, "ep", schema, max_shard_bytes=200_000)
    for _ in range(5):
        writer.write(sh.record_batch(schema, columns(v, 2)))  # ~110 kB per batch
    infos = writer.close()
    assert [i.rows for i in infos] == [2, 2, 2, 2, 2]
    assert [i.path for i in infos][:2] == ["data/ep-00000.arrow", "data/ep-00001.arrow"]
    for info in infos:
        path = tmp_path / info.path
        assert atomic.sha256_file(path) == info.sha256 and path.stat().st_size == info.bytes
        assert ipc.open_file(pa.memory_map(str(path))).read_all().num_rows == info.rows
    assert not list(tmp_path.glob("data/*.partial"))


def test_writer_abort_leaves_no_partial_file(tmp_path: Path) -> None:
    v = variants.variant("periphery")
    schema = variants.arrow_schema(v)
    writer = sh.ShardWriter(tmp_path, "ep", schema, max_shard_bytes=1 << 30)
    writer.write(sh.record_batch(schema, columns(v, 1)))
    writer.abort()
    assert list((tmp_path / "data").iterdir()) == []


def _manifest(root: Path, shards: list[ShardInfo]) -> None:
    entries = [mf.ShardEntry(**s.to_json(), split="train", episode="ep") for s in shards]
    atomic.write_json(root / mf.MANIFEST_NAME, mf.Manifest(shards=entries).to_json())


def test_verify_finds_changed_and_missing_shards(tmp_path: Path) -> None:
    v = variants.variant("periphery")
    schema = variants.arrow_schema(v)
    writer = sh.ShardWriter(tmp_path, "ep", schema, max_shard_bytes=200_000)
    for _ in range(2):
        writer.write(sh.record_batch(schema, columns(v, 2)))
    infos = writer.close()
    _manifest(tmp_path, infos)
    assert sh.verify(tmp_path) == []
    first = tmp_path / infos[0].path
    data = bytearray(first.read_bytes())
    data[100] ^= 0xFF
    first.write_bytes(bytes(data))
    (tmp_path / infos[1].path).unlink()
    problems = sh.verify(tmp_path)
    assert any("sha256 differs" in p for p in problems)
    assert any("listed in the manifest but missing" in p for p in problems)


def test_load_manifest_errors(tmp_path: Path) -> None:
    with pytest.raises(
        UsageError,
        match=r"no manifest.json, so this is not a finished dualres "
        r"export; make one with `dualres-export LOG... -o",
    ):
        mf.load_manifest(tmp_path)
    (tmp_path / mf.MANIFEST_NAME).write_text("{broken")
    with pytest.raises(ContractError, match="unreadable manifest"):
        mf.load_manifest(tmp_path)
    (tmp_path / mf.MANIFEST_NAME).write_text(json.dumps({"format": "other", "format_version": 9}))
    with pytest.raises(ContractError, match="format 'other' version 9, expected 'dualres-shards'"):
        mf.load_manifest(tmp_path)


def test_publish_replaces_the_previous_export(tmp_path: Path) -> None:
    out, partial = tmp_path / "out", tmp_path / "out.partial"
    out.mkdir()
    (out / "old").write_text("old")
    partial.mkdir()
    (partial / "new").write_text("new")
    atomic.publish_dir(partial, out)
    assert [p.name for p in out.iterdir()] == ["new"]
    assert not partial.exists() and not (tmp_path / "out.old").exists()
