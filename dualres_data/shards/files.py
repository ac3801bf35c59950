"""The training-shard files: Arrow IPC files plus a ``manifest.json``, readable without dualres.

Layout of an export directory::

    SHARDS/manifest.json            written last: shards, rows, checksums, schema, geometry, ...
    SHARDS/data/<episode>-00000.arrow   Arrow IPC *file* format (random access, memory-mappable)

Every shard holds whole steps of one episode, so a shard belongs to exactly one split. Image
columns are ``fixed_size_binary`` (C*H*W uint8 bytes, channels first, left RGB then right RGB;
the shape is in the field metadata and the manifest); vectors are ``fixed_size_list<float32>``;
the full-resolution variant keeps the original JPEG bytes (``binary``). pyarrow, pandas and Ray
Data (``ray.data.from_arrow``) read the files as they are (tested; polars should too, untested).

An export is built in ``SHARDS.partial/`` and renamed into place when complete (see
:func:`publish`); a killed run leaves the previous export untouched.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc

from ..errors import ContractError
from ..protocol import atomic
from .manifest import ShardInfo, load_manifest
from .variants import ColumnSpec, arrow_type

DATA_DIR = "data"
SHARD_SUFFIX = ".arrow"


ColumnValues = np.ndarray | Sequence[bytes] | Sequence[str]
"""One column of a record batch: a numpy array (one row per sample), or bytes / strings per row."""


def record_batch(schema: pa.Schema, columns: Mapping[str, ColumnValues]) -> pa.RecordBatch:
    """Build a record batch from numpy columns (images (n, C, H, W) uint8 are wrapped zero-copy)."""
    arrays = []
    for field in schema:
        value = columns[field.name]
        t = field.type
        if pa.types.is_fixed_size_binary(t):
            data = np.ascontiguousarray(value, np.uint8)
            arrays.append(pa.Array.from_buffers(t, len(data), [None, pa.py_buffer(data)]))
        elif pa.types.is_fixed_size_list(t):
            flat = np.ascontiguousarray(value).reshape(-1)
            arrays.append(
                pa.FixedSizeListArray.from_arrays(pa.array(flat, t.value_type), t.list_size)
            )
        else:
            arrays.append(pa.array(value, t))
    return pa.RecordBatch.from_arrays(arrays, schema=schema)


class ShardWriter:
    """Writes record batches of one episode into ``<root>/data/<prefix>-NNNNN.arrow`` files.

    A new shard starts when the current one would exceed ``max_shard_bytes`` (a shard always holds
    at least one batch). Each file is written under a temporary name unique to the run
    (:class:`dualres.data.protocol.atomic.AtomicFile`), fsynced and renamed when closed.
    """

    def __init__(self, root: Path, prefix: str, schema: pa.Schema, max_shard_bytes: int) -> None:
        self.root = Path(root)
        self.prefix = prefix
        self.schema = schema
        self.max_shard_bytes = max_shard_bytes
        (self.root / DATA_DIR).mkdir(parents=True, exist_ok=True)
        self.shards: list[ShardInfo] = []
        self._writer: ipc.RecordBatchFileWriter | None = None
        self._path: Path | None = None
        self._temp: atomic.AtomicFile | None = None
        self._rows = 0
        self._bytes = 0

    def _open(self) -> None:
        name = f"{self.prefix}-{len(self.shards):05d}{SHARD_SUFFIX}"
        self._path = self.root / DATA_DIR / name
        self._temp = atomic.AtomicFile(self._path, mode=None)
        self._writer = ipc.new_file(str(self._temp.temp), self.schema)
        self._rows = self._bytes = 0

    def write(self, batch: pa.RecordBatch) -> None:
        size = batch.nbytes
        if self._writer is not None and self._rows and self._bytes + size > self.max_shard_bytes:
            self._finish_shard()
        if self._writer is None:
            self._open()
        assert self._writer is not None
        self._writer.write_batch(batch)
        self._rows += batch.num_rows
        self._bytes += size

    def _finish_shard(self) -> None:
        assert self._writer is not None and self._path is not None and self._temp is not None
        try:
            self._writer.close()
        except BaseException:
            self._temp.discard()
            raise
        self._temp.commit()
        self.shards.append(
            ShardInfo(
                f"{DATA_DIR}/{self._path.name}",
                self._rows,
                self._path.stat().st_size,
                atomic.sha256_file(self._path),
            )
        )
        self._writer = None

    def close(self) -> list[ShardInfo]:
        if self._writer is not None:
            self._finish_shard()
        return self.shards

    def abort(self) -> None:
        if self._writer is not None:
            with contextlib.suppress(OSError, pa.ArrowException):
                self._writer.close()
            if self._temp is not None:
                self._temp.discard()
            self._writer = None


# -- the shards against the manifest --------------------------------------------------------------


def shard_problems(
    shard_dir: str | os.PathLike[str],
    shards: Sequence[ShardInfo],
    *,
    checksums: bool,
    columns: Mapping[str, ColumnSpec] | None = None,
) -> list[str]:
    """Shards that are missing, whose size (and, with ``checksums``, SHA-256) differs from the
    manifest, that do not open as Arrow files, hold other row counts than it says or (given the
    manifest's ``columns``) other columns; one line each (empty when they all match). Without
    ``checksums`` this reads each shard's footer and record-batch headers only (a few KB), not
    its data."""
    root = Path(shard_dir)
    problems = []
    for shard in shards:
        path = root / shard.path
        if not path.is_file():
            problems.append(f"{path}: listed in the manifest but missing")
            continue
        if path.stat().st_size != shard.bytes:
            problems.append(f"{path}: {path.stat().st_size} bytes, manifest says {shard.bytes}")
        elif checksums and atomic.sha256_file(path) != shard.sha256:
            problems.append(f"{path}: sha256 differs from the manifest (the file changed)")
        else:
            problem = _footer_problem(path, shard.rows, columns)
            if problem:
                problems.append(problem)
    return problems


def _footer_problem(path: Path, rows: int, columns: Mapping[str, ColumnSpec] | None) -> str:
    """Why the Arrow file at ``path`` does not hold ``rows`` rows of ``columns`` ("" when it
    does)."""
    try:
        with pa.memory_map(str(path)) as source:
            reader = ipc.open_file(source)
            held = reader.count_rows()
    except (OSError, pa.ArrowException) as exc:
        return f"{path}: not a readable Arrow file ({type(exc).__name__}: {exc})"
    if columns and (problem := schema_problem(path, reader.schema, columns)):
        return problem
    return "" if held == rows else f"{path}: {held} rows, manifest says {rows}"


def schema_problem(path: Path, schema: pa.Schema, columns: Mapping[str, ColumnSpec]) -> str:
    """Why a shard's Arrow schema is not the manifest's ``columns`` ("" when it is): a column
    missing, one the manifest does not list (a damaged name in the footer), another type. No
    ``columns`` (an in-memory manifest) checks nothing."""
    if not columns:
        return ""
    try:
        have = {f.name: f.type for f in schema}
    except UnicodeDecodeError as exc:  # a flipped byte made a name that is not UTF-8
        return f"{path}: a column name in its Arrow footer is not UTF-8 ({exc.reason})"
    missing = [name for name in columns if name not in have]
    unlisted = [name for name in have if name not in columns]
    retyped = [  # the type the writer gives a column of this spec (not a pyarrow version's text)
        f"{name} is {have[name]}, manifest says {arrow_type(name, spec)}"
        for name, spec in columns.items()
        if name in have and not have[name].equals(arrow_type(name, spec))
    ]
    parts = []
    if missing:
        parts.append(f"no column {', '.join(map(repr, missing))}")
    if unlisted:
        parts.append(f"column {', '.join(map(repr, unlisted))} not in the manifest")
    parts += retyped
    if not parts:
        return ""
    return f"{path}: its columns differ from the manifest's ({'; '.join(parts)})"


def check_shards(
    shard_dir: str | os.PathLike[str],
    shards: Sequence[ShardInfo],
    *,
    checksums: bool = False,
    columns: Mapping[str, ColumnSpec] | None = None,
) -> None:
    """Raise ContractError listing every shard that does not match the manifest (its
    ``columns`` too when given)."""
    problems = shard_problems(shard_dir, shards, checksums=checksums, columns=columns)
    if len(problems) == 1:
        raise ContractError(f"{problems[0]}; {DAMAGED_FIX}")
    if problems:
        raise ContractError("\n".join(problems) + f"\n{shard_dir}: {DAMAGED_FIX}")


DAMAGED_FIX = "the export is damaged: re-run dualres-export with --force"


def verify(shard_dir: str | os.PathLike[str], *, checksums: bool = True) -> list[str]:
    """Problems found comparing the manifest with the shard files (empty when consistent)."""
    root = Path(shard_dir)
    manifest = load_manifest(root)
    return shard_problems(root, manifest.shards, checksums=checksums, columns=manifest.columns)


# -- atomic publication -----------------------------------------------------------------------
def partial_dir(out_dir: Path) -> Path:
    """Where an export is built before :func:`dualres.data.protocol.atomic.publish_dir` moves it."""
    return out_dir.with_name(out_dir.name + atomic.PARTIAL_SUFFIX)
