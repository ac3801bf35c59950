"""Which images a training sample holds (the paper's Table I ablations) and its Arrow schema.

A :class:`Variant` names the image columns of a sample; :func:`column_specs` is what the manifest
records about every column and :func:`arrow_schema` the schema each shard file carries. Column
names come from :mod:`dualres.data.shards.columns`.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from enum import StrEnum
from typing import NotRequired, TypedDict

import numpy as np
import pyarrow as pa

from ..contract import SIM_STATE_DIM, SIM_STATE_FIELDS
from ..errors import ContractError, UsageError
from ..vision.network_input import context_size
from . import columns as S
from .columns import FORMAT

Size = tuple[int, int]


class VariantName(StrEnum):
    """The variants an export is written as, spelt as ``--variant`` and the manifest spell them."""

    DUAL = "dual"
    PERIPHERY = "periphery"
    FULL = "full"
    HALF = "half"
    MONO = "mono"


class ColumnSpec(TypedDict):
    """What the manifest records about one column (its ``columns`` field)."""

    shape: list[int]  # per sample
    dtype: str  # a numpy dtype name, or "jpeg" (encoded bytes) or "string"
    layout: NotRequired[str]  # what the values are, in order (images, packed vectors)
    arrow: NotRequired[str]  # the Arrow type (every column of a written manifest has it)


@dataclass(frozen=True)
class Variant:
    """Which images a sample holds (the paper's Table I ablations)."""

    name: VariantName
    cameras: tuple[str, ...]  # ("left", "right") or ("left",)
    images: tuple[tuple[str, Size], ...]  # (column, (width, height)) of raw uint8 image columns
    jpeg: bool = False  # keep the log's JPEG bytes (S.FULL_JPEG) instead of pixels
    decoded: str = S.FULL  # with jpeg: the column a read decodes the JPEG bytes to
    decoded_size: Size | None = None  # with jpeg: resized to it on read (INTER_AREA); None: as is
    description: str = ""
    fovea_margin: int = 0  # > 0: the fovea column holds the crop grown by this many px per side
    sim_state: bool = False  # the rows also carry the simulator's state (S.SIM_STATE)

    def with_fovea_margin(self, margin: int) -> Variant:
        """This variant with the fovea stored with ``margin`` px of context (``S.FOVEA_CONTEXT``)."""
        if margin == 0 or not self.has_fovea:
            return self
        images = tuple(
            (S.FOVEA_CONTEXT, context_size(size, margin)) if name == S.FOVEA else (name, size)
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
        return any(name in (S.FOVEA, S.FOVEA_CONTEXT) for name, _ in self.images)

    def image_shape(self, column: str) -> tuple[int, int, int]:
        for name, (width, height) in self.images:
            if name == column:
                return (self.channels, height, width)
        raise KeyError(column)


VARIANTS: dict[str, Variant] = {
    VariantName.DUAL: Variant(
        VariantName.DUAL,
        ("left", "right"),
        ((S.PERIPHERY, S.PERIPHERY_SIZE), (S.FOVEA, S.FOVEA_SIZE)),
        description="stereo periphery 128x72 + stereo fovea 142x120 (the paper)",
    ),
    VariantName.PERIPHERY: Variant(
        VariantName.PERIPHERY,
        ("left", "right"),
        ((S.PERIPHERY, S.PERIPHERY_SIZE),),
        description="stereo periphery 128x72 only (Table I b, without gaze)",
    ),
    VariantName.FULL: Variant(
        VariantName.FULL,
        ("left", "right"),
        (),
        jpeg=True,
        description="stereo 1280x720 kept as JPEG bytes (Table I b, without gaze)",
    ),
    VariantName.HALF: Variant(  # pixels would take 1.38 MB a row, the JPEG bytes about 60 kB
        VariantName.HALF,
        ("left", "right"),
        (),
        jpeg=True,
        decoded=S.HALF,
        decoded_size=S.HALF_SIZE,
        description="stereo whole frame kept as JPEG bytes, decoded to 640x360 on read",
    ),
    VariantName.MONO: Variant(
        VariantName.MONO,
        ("left",),
        ((S.PERIPHERY, S.PERIPHERY_SIZE), (S.FOVEA, S.FOVEA_SIZE)),
        description="left camera only: periphery + fovea, 3 channels",
    ),
}


def variant(name: str) -> Variant:
    try:
        return VARIANTS[name]
    except KeyError:
        raise UsageError(f"unknown variant {name!r}; choose one of {', '.join(VARIANTS)}") from None


def require_cameras(v: Variant, cameras: tuple[str, ...], log: object) -> None:
    """ContractError, one line naming the log and the fix, when ``v`` needs a camera the log
    lacks (``cameras``: the log's, ``LogReader.cameras``): a one-camera log exports as mono."""
    missing = [camera for camera in v.cameras if camera not in cameras]
    if missing:
        raise ContractError(
            f"{log}: a one-camera log (no {' or '.join(missing)} camera), and --variant {v.name} "
            f"needs both cameras; export it with --variant {VariantName.MONO} (the left image "
            "alone)"
        )


def _arrow_scalar(dtype: str) -> pa.DataType:
    return {"float32": pa.float32(), "bool": pa.bool_(), "int32": pa.int32(), "int64": pa.int64()}[
        dtype
    ]


def column_specs(v: Variant) -> dict[str, ColumnSpec]:
    """Column name -> {"shape", "dtype", "arrow"} for a variant (what the manifest records)."""
    specs: dict[str, ColumnSpec] = {}
    for name, _ in v.images:
        specs[name] = {
            "shape": list(v.image_shape(name)),
            "dtype": "uint8",
            "layout": "CHW, left RGB then right RGB" if v.channels == 6 else "CHW RGB",
        }
    if v.jpeg:
        for camera, name in zip(("left", "right"), S.FULL_JPEG, strict=True):
            specs[name] = {"shape": [], "dtype": "jpeg", "layout": f"{camera} frame, JPEG bytes"}
    for name, (shape, dtype) in S.VECTOR_COLUMNS.items():
        specs[name] = {"shape": list(shape), "dtype": dtype}
    if v.sim_state:
        specs[S.SIM_STATE] = {
            "shape": [SIM_STATE_DIM],
            "dtype": "float32",
            "layout": ", ".join(f"{name} ({width})" for name, width in SIM_STATE_FIELDS),
        }
    if v.has_fovea:
        specs[S.FOVEA_ORIGIN] = {
            "shape": [2 * len(v.cameras)],
            "dtype": "int32",
            "layout": "x0, y0 per camera",
        }
    if v.fovea_margin:
        specs[S.FOVEA_CONTEXT_ORIGIN] = {
            "shape": [2 * len(v.cameras)],
            "dtype": "int32",
            "layout": "x0, y0 per camera, full-resolution px",
        }
    specs[S.EPISODE] = {"shape": [], "dtype": "string"}
    for name, spec in specs.items():
        spec["arrow"] = str(arrow_type(name, spec))
    return specs


def arrow_type(name: str, spec: ColumnSpec) -> pa.DataType:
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
