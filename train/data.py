"""Where the trainer's samples come from, and which samples each network trains on.

The trainer talks to a :class:`SampleSource`: a :class:`~dualres.data.shards.manifest.Manifest` and,
per split, a torch Dataset
whose items are ``dict[str, Tensor]`` keyed by :mod:`dualres.data.shards.columns` column names.
:class:`ShardSource` wraps the exported shards; :class:`InMemorySource` holds tensors (tests).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from dualres.data.errors import ContractError
from dualres.data.jsontypes import JsonObject
from dualres.data.shards import columns as S
from dualres.data.shards.manifest import Manifest, load_manifest
from dualres.data.vision import network_input as ni
from dualres.data.vision.gaze import StereoGaze

from .choices import Classifier
from .config import BOTH, NetSpec, TrainConfig, network_specs
from .phases import missed_attempt_rows

LABEL_COLUMNS = (S.IS_FAST, S.IS_FAILURE, S.IS_RECOVERY, S.RECOVERY_STEPS_LEFT, S.GRIPPER)
ROW_COLUMNS = (S.EPISODE_INDEX, S.STEP, S.PROPRIO, S.GAZE)  # where a row is and where the
# operator looked: the phases, the onsets, the off-target crops (dualres.train.offtarget)


class SampleSource(Protocol):
    manifest: Manifest
    origin: str  # a path or a description, for messages

    def dataset(self, split: str, columns: Sequence[str]) -> Dataset[dict[str, Tensor]]: ...


class DictDataset(Dataset[dict[str, Tensor]]):
    """Rows of equally long tensors."""

    def __init__(self, columns: dict[str, Tensor]) -> None:
        lengths = {len(v) for v in columns.values()}
        if len(lengths) != 1:
            raise ValueError(
                f"columns differ in length: { {k: len(v) for k, v in columns.items()} }"
            )
        self.columns = columns
        self.length = lengths.pop()

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        return {k: v[i] for k, v in self.columns.items()}


class OverriddenColumn(Dataset[dict[str, Tensor]]):
    """A dataset whose ``column`` reads ``values[i]`` instead of the stored value (the gripper
    network's grasp-window targets); every other column and attribute is the base dataset's."""

    base: Dataset[dict[str, Tensor]]  # held in __dict__: every other attribute is the base's
    column: str
    values: Tensor

    def __init__(self, base: Dataset[dict[str, Tensor]], column: str, values: np.ndarray) -> None:
        if len(values) != len(base):  # type: ignore[arg-type]
            raise ValueError(f"{len(values)} values for {len(base)} rows")  # type: ignore[arg-type]
        self.__dict__["base"] = base
        self.__dict__["column"] = column
        self.__dict__["values"] = torch.as_tensor(values)

    def __len__(self) -> int:
        return len(self.values)

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        row = dict(self.base[i])
        row[self.column] = self.values[i]
        return row

    def __getattr__(self, name: str) -> object:  # e.g. fovea_displacement, labels
        return getattr(self.__dict__["base"], name)

    def __setattr__(self, name: str, value: object) -> None:  # attach_jitter sets the base's
        setattr(self.base, name, value)


class InMemorySource:
    """A source over in-memory tensors, one dict of columns per split. ``manifest`` may be a
    partial manifest document (e.g. ``{"variant": "dual"}``): missing fields take defaults."""

    def __init__(
        self, splits: dict[str, dict[str, Tensor]], manifest: Manifest | JsonObject
    ) -> None:
        self.splits = splits
        self.origin = "<in-memory samples>"
        self.manifest = (
            manifest
            if isinstance(manifest, Manifest)
            else Manifest.from_json(manifest, self.origin, complete=False)
        )

    def dataset(self, split: str, columns: Sequence[str]) -> Dataset[dict[str, Tensor]]:
        data = self.splits[split]
        missing = [c for c in columns if c not in data]
        if missing:
            raise ContractError(f"{self.origin}: split {split!r} has no column(s) {missing}")
        return DictDataset({c: data[c] for c in columns})


class ShardSource:
    """The shards written by ``dualres-export`` (read with dualres.data.shards.dataset.ShardDataset)."""

    def __init__(self, shard_dir: str | Path) -> None:
        self.shard_dir = Path(shard_dir)
        self.origin = str(self.shard_dir)
        self.manifest = load_manifest(self.shard_dir)

    def dataset(self, split: str, columns: Sequence[str]) -> Dataset[dict[str, Tensor]]:
        from dualres.data.shards.dataset import ShardDataset

        if self.manifest.variant == "half" and {S.PERIPHERY, S.FOVEA} & set(columns):
            base_columns = sorted({*columns, S.GAZE} - {S.PERIPHERY, S.FOVEA})
            base = ShardDataset(self.shard_dir, split=split, columns=base_columns)
            return HalfResolutionDataset(
                base, columns, frames=base.frames, frame_size=self.manifest.frame_size
            )
        return ShardDataset(self.shard_dir, split=split, columns=list(columns))


class HalfResolutionDataset(Dataset[dict[str, Tensor]]):
    """The half-resolution ablation: periphery and a 71x60 fovea made from 640x360 frames
    (dualres.data.vision.network_input, as the evaluator does)."""

    def __init__(
        self,
        base: Dataset[dict[str, Tensor]],
        columns: Sequence[str],
        frames: Callable[[int], list[np.ndarray]] | None = None,
        frame_size: tuple[int, int] = S.FULL_SIZE,
    ) -> None:
        self.base = base
        self.columns = list(columns)
        # the shards' own frames (ShardDataset.frames, no stacked copy); None: base's S.HALF
        self.frames = frames
        self.frame_size = frame_size  # the logs' (width, height): the unit of a displacement
        # the fovea jitter (as ShardDataset's): read i's crop displaced by fovea_displacement(i),
        # packed [ldx, ldy, rdx, rdy] px of the logs' frames; the whole frame is there to move in
        self.fovea_displacement: Callable[[int], np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self.base)  # type: ignore[arg-type]

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        row = self.base[i]
        # each camera's 360x640x3: from the shards, or from a (C, 360, 640) half column
        frames = self.frames(i) if self.frames is not None else ni.hwc(row[S.HALF].numpy())
        out = {k: v for k, v in row.items() if k in self.columns}
        if S.PERIPHERY in self.columns:
            out[S.PERIPHERY] = torch.from_numpy(ni.periphery_stack(frames))
        if S.FOVEA in self.columns:
            gaze = row[S.GAZE].numpy()  # normalised [-1, 1]: independent of the frame size
            if self.fovea_displacement is not None:
                moved = StereoGaze.from_normalised(gaze, self.frame_size).shifted(
                    self.fovea_displacement(i)
                )
                gaze = moved.normalised()
            out[S.FOVEA] = torch.from_numpy(ni.crop_frames(frames, gaze, S.HALF_FOVEA_SIZE))
        return out


def input_columns(spec: NetSpec) -> list[str]:
    if spec.input == BOTH:
        return [S.PERIPHERY, S.FOVEA]
    return [spec.input]  # FULL, PERIPHERY and FOVEA are the columns that hold those inputs


def target_column(spec: NetSpec) -> str:
    if spec.target in ("mdn", "offset"):  # offset: with where the fovea was cut (gaze_refine)
        return S.GAZE
    if spec.target == "action":
        return S.ACTION
    if spec.target == "steps":
        return S.RECOVERY_STEPS_LEFT
    if spec.decision is None:
        raise ValueError(f"{spec.name}: a binary network without a decision")
    return DECISION_LABEL[spec.decision]


DECISION_LABEL = {  # a classifier's decision -> its label column
    Classifier.GRIPPER_CLOSE: S.GRIPPER,
    Classifier.RECOVERY_FIRE: S.IS_FAILURE,
    Classifier.FAST: S.IS_FAST,
}


def columns_for(
    spec: NetSpec,
    use_proprio: bool,
    aux_state: bool = False,
    fovea_position: bool = False,
    gripper_state: bool = False,
) -> list[str]:
    """The columns a network's batches hold: its inputs, its target, the pose, where the fovea
    was cut and the gripper command in force when its head sees them, the simulator state when
    its auxiliary head learns from it."""
    cols = input_columns(spec) + [target_column(spec)]
    if use_proprio:
        cols.append(S.PROPRIO)
    if fovea_position or spec.target == "offset":
        cols.append(S.FOVEA_POSITION)
    if gripper_state:
        cols.append(S.GRIPPER_STATE)
    if aux_state and S.SIM_STATE not in cols:
        cols.append(S.SIM_STATE)
    return cols


def read_columns(dataset: Dataset[dict[str, Tensor]]) -> dict[str, np.ndarray]:
    """Every row of a (small-column) dataset stacked into numpy arrays."""
    labels = getattr(dataset, "labels", None)
    if callable(labels):  # ShardDataset keeps the small columns in memory
        return {c: np.asarray(labels(c)) for c in dataset.columns}  # type: ignore[attr-defined]
    loader = torch.utils.data.DataLoader(dataset, batch_size=4096, shuffle=False)
    parts: dict[str, list[np.ndarray]] = {}
    for batch in loader:
        for k, v in batch.items():
            parts.setdefault(k, []).append(torch.as_tensor(v).numpy())
    return {k: np.concatenate(v) for k, v in parts.items()}


def sample_mask(rows: str, labels: dict[str, np.ndarray]) -> np.ndarray:
    """Which rows a network trains on.

    Failure steps never train a policy (the paper removes failure actions), but they are the
    positives of the recovery classifier and the inputs of the recovery step predictor.
    """
    fast = labels[S.IS_FAST].astype(bool)
    failure = labels[S.IS_FAILURE].astype(bool)
    recovery = labels[S.IS_RECOVERY].astype(bool) & ~failure
    standard = ~failure & ~recovery
    masks: dict[str, np.ndarray] = {
        "all": np.ones_like(fast),
        "not_failure": ~failure,
        "failure": failure,
        "standard": standard,
        "fast": fast & ~failure,  # Algorithm 1 runs pi_fast whenever phi says fast
        "slow_standard": standard & ~fast,
        "recovery_slow": recovery & ~fast,
        "recovery_all": recovery,
        "slow_standard_and_recovery": ~failure & ~fast,
    }
    if rows not in masks:
        raise ValueError(f"unknown sample selection {rows!r}")
    return masks[rows]


MISSED_ATTEMPT_SAMPLES = ("standard", "slow_standard", "slow_standard_and_recovery")


def policy_rows(config: TrainConfig, spec: NetSpec, labels: dict[str, np.ndarray]) -> np.ndarray:
    """:func:`sample_mask` of the network, less the missed attempts' align/insert rows for the
    slow policies when ``config.exclude_missed_attempts``."""
    mask = sample_mask(spec.samples, labels)
    if config.exclude_missed_attempts and spec.samples in MISSED_ATTEMPT_SAMPLES:
        mask = mask & ~missed_attempt_rows(
            labels[S.EPISODE_INDEX],
            labels[S.STEP],
            labels[S.IS_FAST],
            labels[S.IS_FAILURE],
            labels[S.IS_RECOVERY],
        )
    return mask


def input_shapes(
    source: SampleSource, config: TrainConfig
) -> tuple[int, dict[str, tuple[int, int]]]:
    """The channels and the (height, width) of every image input the config's networks read,
    from the first training row of each column."""
    specs = network_specs(config)
    columns = {c for spec in specs.values() for c in input_columns(spec) if c != S.SIM_STATE}
    shapes = {c: image_shape(source, c) for c in sorted(columns)}
    hw = {c: (s[1], s[2]) for c, s in shapes.items()}
    channels = next(iter(shapes.values()))[0] if shapes else (source.manifest.channels or 6)
    return channels, hw


def image_shape(source: SampleSource, column: str) -> tuple[int, int, int]:
    """(C, H, W) of an image column, from the first training row."""
    ds = source.dataset("train", [column])
    if len(ds) == 0:  # type: ignore[arg-type]
        raise ContractError(f"{source.origin}: the training split has no rows")
    return tuple(int(s) for s in ds[0][column].shape)  # type: ignore[return-value]
