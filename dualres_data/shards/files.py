"""The training-shard format: Arrow IPC files plus a ``manifest.json``, readable without dualres.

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
import dataclasses
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc

from . import atomic
from . import sample_schema as S
from .contract import SIM_STATE_DIM, SIM_STATE_FIELDS
from .errors import ContractError, UsageError
from .manifest import FORMAT, ShardEntry, load_manifest
from .network_input import context_size

DATA_DIR = "data"
PARTIAL_SUFFIX = ".partial"
SHARD_SUFFIX = ".arrow"

# Columns beyond dualres.data.sample_schema that the shards also carry.
FOVEA_ORIGIN = "fovea_origin_px"  # (2 per camera,) int32: top-left corner of each crop, full-res px
FOVEA_CONTEXT = "fovea_context"  # (C, 120+2m, 142+2m) uint8: the fovea with a margin m around it
FOVEA_CONTEXT_ORIGIN = "fovea_context_origin_px"  # (2 per camera,) int32: its top-left corners
GAZE_HELD = "gaze_held"  # bool: the gaze of this step was held from an earlier step (blink)
HALF = "half"  # (C, 360, 640) uint8: the whole frame at half resolution (variant "half")
FULL = "full"  # (C, 720, 1280) uint8, decoded by the dataloader from the two JPEG columns
FULL_JPEG = ("full_left_jpeg", "full_right_jpeg")  # binary: the log's JPEG bytes (variant "full")

Size = tuple[int, int]


@dataclass(frozen=True)
class Variant:
    """Which images a sample holds (the paper's Table I ablations)."""

    name: str
    cameras: tuple[str, ...]  # ("left", "right") or ("left",)
    images: tuple[tuple[str, Size], ...]  # (column, (width, height)) of raw uint8 image columns
    jpeg: bool = False  # keep the log's full-resolution JPEG bytes instead of pixels
    description: str = ""
    fovea_margin: int = 0  # > 0: the fovea column holds the crop grown by this many px per side
    sim_state: bool = False  # the rows also carry the simulator's state (S.SIM_STATE)

    def with_fovea_margin(self, margin: int) -> Variant:
        """This variant with the fovea stored with ``margin`` px of context (``FOVEA_CONTEXT``)."""
        if margin == 0 or not self.has_fovea:
            return self
        images = tuple(
            (FOVEA_CONTEXT, context_size(size, margin)) if name == S.FOVEA else (name, size)
            for name, size in self.images
        )
        return dataclasses.replace(self, images=images, fovea_margin=margin)

    def with_sim_state(self, on: bool = True) -> Variant:
        """This variant with (or without) the simulator-state column."""
        return dataclasses.replace(self, sim_state=on)

    @property
    def channels(self) -> int:
        return 3 * len(self.cameras)

    @property
    def has_fovea(self) -> bool:
        return any(name in (S.FOVEA, FOVEA_CONTEXT) for name, _ in self.images)

    def image_shape(self, column: str) -> tuple[int, int, int]:
        for name, (width, height) in self.images:
            if name == column:
                return (self.channels, height, width)
        raise KeyError(column)


VARIANTS: dict[str, Variant] = {
    "dual": Variant(
        "dual",
        ("left", "right"),
        ((S.PERIPHERY, S.PERIPHERY_SIZE), (S.FOVEA, S.FOVEA_SIZE)),
        description="stereo periphery 128x72 + stereo fovea 142x120 (the paper)",
    ),
    "periphery": Variant(
        "periphery",
        ("left", "right"),
        ((S.PERIPHERY, S.PERIPHERY_SIZE),),
        description="stereo periphery 128x72 only (Table I b, without gaze)",
    ),
    "full": Variant(
        "full",
        ("left", "right"),
        (),
        jpeg=True,
        description="stereo 1280x720 kept as JPEG bytes (Table I b, without gaze)",
    ),
    "half": Variant(
        "half",
        ("left", "right"),
        ((HALF, S.HALF_SIZE),),
        description="stereo whole frame at 640x360, raw pixels",
    ),
    "mono": Variant(
        "mono",
        ("left",),
        ((S.PERIPHERY, S.PERIPHERY_SIZE), (S.FOVEA, S.FOVEA_SIZE)),
        description="left camera only: periphery + fovea, 3 channels",
    ),
}

# Non-image columns: name -> (per-sample shape, numpy dtype).
VECTOR_COLUMNS: dict[str, tuple[tuple[int, ...], str]] = {
    S.ACTION: ((6,), "float32"),
    S.GRIPPER: ((), "float32"),
    S.GAZE: ((4,), "float32"),
    S.GAZE_PX: ((4,), "float32"),
    S.PROPRIO: ((7,), "float32"),
    S.IS_FAST: ((), "bool"),
    S.IS_FAILURE: ((), "bool"),
    S.IS_RECOVERY: ((), "bool"),
    S.RECOVERY_STEPS_LEFT: ((), "int32"),
    S.EPISODE_INDEX: ((), "int32"),
    S.STEP: ((), "int32"),
    S.LOG_TIME_NS: ((), "int64"),
    GAZE_HELD: ((), "bool"),
}


def variant(name: str) -> Variant:
    try:
        return VARIANTS[name]
    except KeyError:
        raise UsageError(f"unknown variant {name!r}; choose one of {', '.join(VARIANTS)}") from None


def _arrow_scalar(dtype: str) -> pa.DataType:
    return {"float32": pa.float32(), "bool": pa.bool_(), "int32": pa.int32(), "int64": pa.int64()}[
        dtype
    ]


def column_specs(v: Variant) -> dict[str, dict[str, Any]]:
    """Column name -> {"shape", "dtype", "arrow"} for a variant (what the manifest records)."""
    specs: dict[str, dict[str, Any]] = {}
    for name, _ in v.images:
        specs[name] = {
            "shape": list(v.image_shape(name)),
            "dtype": "uint8",
            "layout": "CHW, left RGB then right RGB" if v.channels == 6 else "CHW RGB",
        }
    if v.jpeg:
        for camera, name in zip(("left", "right"), FULL_JPEG, strict=True):
            specs[name] = {"shape": [], "dtype": "jpeg", "layout": f"{camera} frame, JPEG bytes"}
    for name, (shape, dtype) in VECTOR_COLUMNS.items():
        specs[name] = {"shape": list(shape), "dtype": dtype}
    if v.sim_state:
        specs[S.SIM_STATE] = {
            "shape": [SIM_STATE_DIM],
            "dtype": "float32",
            "layout": ", ".join(f"{name} ({width})" for name, width in SIM_STATE_FIELDS),
        }
    if v.has_fovea:
        specs[FOVEA_ORIGIN] = {
            "shape": [2 * len(v.cameras)],
            "dtype": "int32",
            "layout": "x0, y0 per camera",
        }
    if v.fovea_margin:
        specs[FOVEA_CONTEXT_ORIGIN] = {
            "shape": [2 * len(v.cameras)],
            "dtype": "int32",
            "layout": "x0, y0 per camera, full-resolution px",
        }
    specs[S.EPISODE] = {"shape": [], "dtype": "string"}
    for name, spec in specs.items():
        spec["arrow"] = str(arrow_type(name, spec))
    return specs


def arrow_type(name: str, spec: dict[str, Any]) -> pa.DataType:
    dtype, shape = spec["dtype"], spec["shape"]
    if dtype == "uint8":
        return pa.binary(int(np.prod(shape)))
    if dtype == "jpeg":
        return pa.binary()
    if dtype == "string":
        return pa.string()
    if shape:
        return pa.list_(_arrow_scalar(dtype), int(np.prod(shape)))
    return _arrow_scalar(dtype)


def arrow_schema(v: Variant) -> pa.Schema:
    fields = []
    for name, spec in column_specs(v).items():
        meta = {"dualres.shape": json.dumps(spec["shape"]), "dualres.dtype": spec["dtype"]}
        fields.append(pa.field(name, arrow_type(name, spec), nullable=False, metadata=meta))
    return pa.schema(fields, metadata={"dualres.format": FORMAT, "dualres.variant": v.name})


def record_batch(schema: pa.Schema, columns: dict[str, Any]) -> pa.RecordBatch:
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


@dataclass
class ShardInfo:
    path: str  # relative to the export directory
    rows: int
    bytes: int
    sha256: str

    def to_json(self) -> dict[str, Any]:
        return {"path": self.path, "rows": self.rows, "bytes": self.bytes, "sha256": self.sha256}


class ShardWriter:
    """Writes record batches of one episode into ``<root>/data/<prefix>-NNNNN.arrow`` files.

    A new shard starts when the current one would exceed ``max_shard_bytes`` (a shard always holds
    at least one batch). Each file is written under a temporary name unique to the run
    (:class:`dualres.data.atomic.AtomicFile`), fsynced and renamed when closed.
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
    shards: Sequence[ShardEntry | ShardInfo],
    *,
    checksums: bool,
) -> list[str]:
    """Shards that are missing, whose size (and, with ``checksums``, SHA-256) differs from the
    manifest, that do not open as Arrow files or hold other row counts than it says; one line
    each (empty when they all match). Without ``checksums`` this reads each shard's footer and
    record-batch headers only (a few KB), not its data."""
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
            problem = _rows_problem(path, shard.rows)
            if problem:
                problems.append(problem)
    return problems


def _rows_problem(path: Path, rows: int) -> str:
    """Why the Arrow file at ``path`` does not hold ``rows`` rows ("" when it does)."""
    try:
        with pa.memory_map(str(path)) as source:
            held = ipc.open_file(source).count_rows()
    except (OSError, pa.ArrowException) as exc:
        return f"{path}: not a readable Arrow file ({type(exc).__name__}: {exc})"
    return "" if held == rows else f"{path}: {held} rows, manifest says {rows}"


def check_shards(
    shard_dir: str | os.PathLike[str], shards: Sequence[ShardEntry], *, checksums: bool = False
) -> None:
    """Raise ContractError listing every shard that does not match the manifest."""
    problems = shard_problems(shard_dir, shards, checksums=checksums)
    fix = "the export is damaged: re-run dualres-export with --force"
    if len(problems) == 1:
        raise ContractError(f"{problems[0]}; {fix}")
    if problems:
        raise ContractError("\n".join(problems) + f"\n{shard_dir}: {fix}")


def verify(shard_dir: str | os.PathLike[str], *, checksums: bool = True) -> list[str]:
    """Problems found comparing the manifest with the shard files (empty when consistent)."""
    root = Path(shard_dir)
    return shard_problems(root, load_manifest(root).shards, checksums=checksums)


# -- atomic publication -----------------------------------------------------------------------
def partial_dir(out_dir: Path) -> Path:
    """Where an export is built before :func:`dualres.data.atomic.publish_dir` moves it."""
    return out_dir.with_name(out_dir.name + PARTIAL_SUFFIX)
