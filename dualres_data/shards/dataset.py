"""The torch dataloader over an export directory (``dualres-export``): zero-copy from the shards.

>>> ds = ShardDataset("shards/", split="train", columns=["fovea", "action", "is_fast"])
>>> loader = DataLoader(ds, batch_size=64, shuffle=True, num_workers=2)

- Shard files are memory-mapped (copy-on-write, so tensors are writable and the files are never
  changed); an image of a sample is a ``torch.uint8`` tensor *viewing* the mapping, with no copy.
  Only the columns asked for are touched, so a peripheral network's loader never reads a fovea
  byte (``columns=``).
- The small columns (action, labels, gaze, ...) of the split are read once into memory (about
  100 bytes per sample); image bytes stay in the page cache, so the loader's own memory does not
  grow with the shard size.
- Each worker process opens its own mappings (the dataset pickles without them).
- Images are (C, H, W) uint8, left RGB then right RGB; the ``full`` variant's JPEG bytes are
  decoded here into (C, 720, 1280).

torch is imported only here (and in ``train/``).
"""

from __future__ import annotations

import contextlib
import mmap
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc
import torch
from torch.utils.data import Dataset

from ..errors import ContractError, UsageError
from ..vision import network_input as ni
from ..vision.gaze import StereoGaze
from ..vision.image import reduction_for
from . import columns as S
from . import files as sh
from .manifest import load_manifest
from .variants import ColumnSpec, Size

SPLITS = ("train", "val", "all")
Sample = dict[str, Any]  # Any: a Tensor per column, but a str (its name) for "episode" (torch's
# collate takes both; the trainer asks for tensor columns only and reads them as Tensor)


class _Mapped:
    """One process's open shard files: mmaps and Arrow readers (never pickled)."""

    def __init__(self, paths: Sequence[Path], columns: Mapping[str, ColumnSpec]) -> None:
        self.pid = os.getpid()
        self.files: list[BinaryIO] = []
        self.maps: list[mmap.mmap] = []
        self.readers: list[ipc.RecordBatchFileReader] = []
        self.bases: list[int] = []
        for path in paths:
            f = open(path, "rb")  # noqa: SIM115 (closed in close())
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_COPY)
            buf = pa.py_buffer(mm)
            self.files.append(f)
            self.maps.append(mm)
            self.bases.append(buf.address)
            try:
                self.readers.append(ipc.open_file(pa.BufferReader(buf)))
            except (OSError, pa.ArrowException) as exc:  # changed since check_shards read it
                self.close()
                raise ContractError(
                    f"{path}: not a readable Arrow file ({type(exc).__name__}: {exc}); "
                    f"{sh.DAMAGED_FIX}"
                ) from exc
            problem = sh.schema_problem(path, self.readers[-1].schema, columns)
            if problem:  # a damaged column name: the columns the manifest promises are not there
                self.close()
                raise ContractError(f"{problem}; {sh.DAMAGED_FIX}")

    def close(self) -> None:
        self.readers.clear()
        for mm in self.maps:
            # a tensor may still view it: the OS unmaps it with the process then
            with contextlib.suppress(BufferError):
                mm.close()
        for f in self.files:
            f.close()


@dataclass(frozen=True)
class _Index:
    """A split's record batches ((shard, batch) and row count each) and its small columns."""

    chunks: tuple[tuple[int, int], ...]
    rows: np.ndarray  # (batches,) int64
    small: Mapping[str, np.ndarray]  # column -> (rows, ...) read-only


_INDEXES: dict[tuple[object, ...], _Index] = {}
"""The indexes this process has read, by :meth:`ShardDataset._index_key`, of shard files it has
checked: a training opens a split's dataset once per column set and network, and each would
check every shard and read every record batch again
(for shards larger than the page cache, from disk: a pass over the half-resolution export's 63 GB
training split took 54 s here)."""
_MAX_INDEXES = 8


@dataclass
class _Views:
    """One record batch's image columns as arrays viewing the mapping, and a JPEG variant's
    (``full``, ``half``) JPEG columns (one per camera), as far as the dataset's columns ask."""

    images: dict[str, np.ndarray] = field(default_factory=dict)  # (rows, C, H, W) uint8
    jpeg: list[pa.Array] | None = None


def previous_in_episode(values: np.ndarray, episode: np.ndarray) -> np.ndarray:
    """Each row's value at the row before it in its episode (rows in step order), 0 at an
    episode's first row: the gripper command in force when a step's frames were taken."""
    previous = np.zeros_like(values)
    if values.size:
        previous[1:] = values[:-1]
        previous[np.flatnonzero(np.diff(episode) != 0) + 1] = 0
    return previous


class ShardDataset(Dataset[Sample]):
    """Samples of one split of an export, as ``dict[str, Tensor]`` keyed by column name.

    ``columns`` defaults to every tensor column of the variant (not the ``episode`` string; ask for
    it by name to get the episode's name as a ``str``; nor ``fovea_position``, made on read from
    the gaze and the crop's displacement, nor ``gripper_state``, the previous step's gripper
    command: ask for them by name). ``exclude_failure`` leaves failure steps
    out (policy training); the recovery classifier keeps them.
    """

    def __init__(
        self,
        shard_dir: str | os.PathLike[str],
        split: str = "train",
        columns: Sequence[str] | None = None,
        *,
        exclude_failure: bool = False,
    ) -> None:
        if split not in SPLITS:
            raise UsageError(f"split must be one of {SPLITS}, got {split!r}")
        self.root = Path(shard_dir)
        self.manifest = load_manifest(self.root)
        self.split = split
        self.exclude_failure = exclude_failure
        self.variant = self.manifest.variant_spec
        self.specs: dict[str, ColumnSpec] = self.manifest.columns
        self.episodes = {e.episode_index: e.episode for e in self.manifest.episodes}
        self.image_columns = [name for name, _ in self.variant.images]
        jpeg_columns = S.FULL_JPEG[: len(self.variant.cameras)]
        if self.variant.jpeg and not set(jpeg_columns) <= set(self.specs):
            raise ContractError(
                f"{self.root}: a {self.variant.name} export without the frames' JPEG columns "
                f"(an older layout, which stored {self.variant.decoded!r} as pixels); export the "
                f"logs again with dualres-export --variant {self.variant.name}"
            )
        # an export with a fovea margin stores the context; the fovea is cut from it on access,
        # around the recorded gaze moved by ``fovea_displacement(index)`` (px per eye, or None)
        self.fovea_margin = self.variant.fovea_margin
        self.fovea_displacement: Callable[[int], np.ndarray] | None = None
        self.frame_size = self.manifest.frame_size
        # the half variant exported with --reduced-decode decodes at 1/2 size (libjpeg's DCT
        # scaling) before the resize, as the export of its pixels did: about half the CPU of an
        # exact decode and INTER_AREA (bench/bench_half_reads.py), pixels a few grey levels off
        self.jpeg_reduce = 1
        if self.variant.decoded_size is not None and self.manifest.config.get("reduced_decode"):
            self.jpeg_reduce = reduction_for(self.frame_size, self.variant.decoded_size)
        available = self.available_columns()
        self.columns = (
            list(columns)
            if columns is not None
            else [c for c in available if c not in (S.EPISODE, S.FOVEA_POSITION, S.GRIPPER_STATE)]
        )
        # a read cuts the fovea from the context, or gives its position: one gaze draw for both
        self._wants_gaze = S.FOVEA_POSITION in self.columns or bool(
            self.fovea_margin and S.FOVEA in self.columns
        )
        unknown = [c for c in self.columns if c not in available]
        if unknown:
            raise UsageError(
                f"{self.root}: no column {', '.join(map(repr, unknown))} in this "
                f"{self.variant.name} export; available: {', '.join(available)}"
                + (
                    " (sim_state: export logs of dualres-sim record --state with --state)"
                    if S.SIM_STATE in unknown
                    else ""
                )
            )
        self.shard_entries = self.manifest.shards_in(split)
        self._paths = [self.root / s.path for s in self.shard_entries]
        self._mapped: _Mapped | None = None
        key = self._index_key()
        if key not in _INDEXES:  # files unchanged since this process checked them: not again
            sh.check_shards(self.root, self.shard_entries, columns=self.specs)  # sha256: --verify
        self._build_index(key)

    # -- structure ------------------------------------------------------------------------------
    def available_columns(self) -> list[str]:
        names = list(self.image_columns)
        if self.fovea_margin:
            names.insert(0, S.FOVEA)
        if self.variant.jpeg:
            names.append(self.variant.decoded)
        names += [c for c in self.specs if c not in names and c not in S.FULL_JPEG]
        if S.GRIPPER in self.specs:
            names.append(S.GRIPPER_STATE)  # made from the gripper column: the previous command
        if self.variant.has_fovea and S.GAZE_PX in self.specs:
            names.append(S.FOVEA_POSITION)  # made on read, where the fovea was cut
        return names

    def _small_names(self) -> list[str]:
        return [
            c for c, spec in self.specs.items() if spec["dtype"] not in ("uint8", "jpeg", "string")
        ]

    def _read_index(self) -> _Index:
        """Every record batch's row count and small columns, read once from the shards."""
        mapped = self._open()
        chunk_rows, chunk_ids = [], []
        small: dict[str, list[np.ndarray]] = {name: [] for name in self._small_names()}
        for shard, reader in enumerate(mapped.readers):
            for b in range(reader.num_record_batches):
                batch = self._read_batch(reader, shard, b)
                chunk_ids.append((shard, b))
                chunk_rows.append(batch.num_rows)
                for name in small:
                    small[name].append(_column_numpy(batch.column(name), self.specs[name]))
        columns = {
            name: (np.concatenate(parts) if parts else np.zeros((0, *self.specs[name]["shape"])))
            for name, parts in small.items()
        }
        for array in columns.values():
            array.setflags(write=False)  # shared by every dataset of this split in the process
        return _Index(tuple(chunk_ids), np.asarray(chunk_rows, np.int64), columns)

    def _index_key(self) -> tuple[object, ...]:
        """What the index of this split depends on: its shard files as they are now (path, size,
        modification time; a missing one is left to the shard check) and the manifest's
        digest."""
        files: list[tuple[str, int, int]] = []
        for path in self._paths:
            try:
                st = path.stat()
            except OSError:
                files.append((str(path), -1, -1))
                continue
            files.append((str(path.resolve()), st.st_size, st.st_mtime_ns))
        return (self.manifest.digest, self.split, tuple(files))

    def _build_index(self, key: tuple[object, ...]) -> None:
        index = _INDEXES.get(key)
        if index is None:
            index = self._read_index()
            if len(_INDEXES) >= _MAX_INDEXES:
                _INDEXES.pop(next(iter(_INDEXES)))
            _INDEXES[key] = index
        else:
            self._open()
        counts = index.rows
        self._chunks = list(index.chunks)
        self._chunk_of = np.repeat(np.arange(counts.size, dtype=np.int32), counts)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if counts.size else counts
        self._local = (
            np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(starts, counts)
        ).astype(np.int32)
        self.small = dict(index.small)
        if S.GRIPPER in self.small:
            self.small[S.GRIPPER_STATE] = previous_in_episode(
                self.small[S.GRIPPER], self.small[S.EPISODE_INDEX]
            )
        rows = np.arange(self._chunk_of.size, dtype=np.int64)
        if self.exclude_failure and rows.size:
            rows = rows[~self.small[S.IS_FAILURE].astype(bool)]
        self._rows = rows
        self._views: dict[int, _Views] = {}

    def _read_batch(self, reader: ipc.RecordBatchFileReader, shard: int, b: int) -> pa.RecordBatch:
        """Record batch ``b`` of a shard, every one read once when the dataset opens: a damaged
        batch header (a flipped byte the size check cannot see) is one line naming the shard."""
        try:
            return reader.get_batch(b)
        except (pa.ArrowException, OSError) as err:
            detail = (str(err).splitlines() or ["unreadable"])[0][:120]
            raise ContractError(
                f"{self._paths[shard]}: record batch {b} is damaged ({detail}); {sh.DAMAGED_FIX}"
            ) from err

    def _open(self) -> _Mapped:
        if self._mapped is None or self._mapped.pid != os.getpid():
            self._mapped = _Mapped(self._paths, self.specs)
            self._views = {}
        return self._mapped

    def _chunk_views(self, chunk: int) -> _Views:
        views = self._views.get(chunk)
        if views is None:
            mapped = self._open()
            shard, b = self._chunks[chunk]
            batch = mapped.readers[shard].get_batch(b)
            views = _Views()
            wanted = set(self.columns)
            if self.fovea_margin and S.FOVEA in wanted:
                wanted.add(S.FOVEA_CONTEXT)
            for name in self.image_columns:
                if name in wanted:
                    views.images[name] = self._image_view(mapped, shard, batch.column(name), name)
            if self.variant.jpeg:  # the columns only: nothing is read before a decode
                views.jpeg = [batch.column(c) for c in S.FULL_JPEG[: len(self.variant.cameras)]]
            self._views[chunk] = views
        return views

    def _image_view(self, mapped: _Mapped, shard: int, column: pa.Array, name: str) -> np.ndarray:
        width = column.type.byte_width
        data = column.buffers()[1]
        offset = data.address - mapped.bases[shard] + column.offset * width
        flat = np.frombuffer(mapped.maps[shard], np.uint8, count=len(column) * width, offset=offset)
        return flat.reshape(len(column), *self.specs[name]["shape"])

    # -- access ---------------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self._rows.size)

    def labels(self, name: str) -> np.ndarray:
        """A small column (action, is_fast, ...) for every sample of the dataset, in order."""
        if name not in self.small:
            raise UsageError(
                f"{name!r} is not a small column; choose one of {', '.join(self.small)}"
            )
        return self.small[name][self._rows]

    def _locate(self, index: int) -> tuple[int, int, _Views]:
        """(row, row within its record batch, the batch's views) of sample ``index``."""
        if not -len(self) <= index < len(self):
            raise IndexError(f"sample {index} out of range for {len(self)} samples")
        row = int(self._rows[index])
        chunk, local = int(self._chunk_of[row]), int(self._local[row])
        return row, local, self._chunk_views(chunk)

    def frames(self, index: int) -> list[np.ndarray]:
        """Sample ``index``'s frames in a JPEG variant (``full``, ``half``): one contiguous
        HxWx3 RGB array per camera, decoded and resized as its ``decoded`` column is (which
        stacks them), for a reader that makes its own inputs from them without the stack."""
        if not self.variant.jpeg:
            raise UsageError(
                f"{self.root}: a {self.variant.name} export keeps no frames, only "
                f"{', '.join(self.image_columns)}; read those columns instead"
            )
        _, local, views = self._locate(index)
        assert views.jpeg is not None
        return _decode_frames(views.jpeg, local, self.variant.decoded_size, self.jpeg_reduce)

    def __getitem__(self, index: int) -> Sample:
        row, local, views = self._locate(index)
        sample: Sample = {}
        gaze = self._fovea_gaze(row, index) if self._wants_gaze else None
        for name in self.columns:
            if name == S.FOVEA and self.fovea_margin:
                assert gaze is not None
                sample[name] = torch.from_numpy(self._fovea_from_context(views, local, row, gaze))
            elif name == S.FOVEA_POSITION:
                assert gaze is not None
                sample[name] = torch.from_numpy(self._fovea_position(row, gaze))
            elif name == self.variant.decoded and views.jpeg is not None:
                frames = _decode_frames(
                    views.jpeg, local, self.variant.decoded_size, self.jpeg_reduce
                )
                sample[name] = torch.from_numpy(ni.chw(frames))
            elif name in views.images:
                sample[name] = torch.from_numpy(views.images[name][local])
            elif name == S.EPISODE:
                sample[name] = self.episodes[int(self.small[S.EPISODE_INDEX][row])]
            else:  # a copy: the index's arrays are shared and read-only
                sample[name] = torch.tensor(self.small[name][row])
        return sample

    def _fovea_gaze(self, row: int, index: int) -> StereoGaze:
        """Where sample ``index`` (row ``row``) is foveated: its recorded gaze, moved by
        ``fovea_displacement(index)`` when one is set and the export kept a context to move in
        (one draw per read, shared by the fovea and its position)."""
        gaze = StereoGaze.from_packed(self.small[S.GAZE_PX][row], self.frame_size)
        if self.fovea_displacement is not None and self.fovea_margin:
            gaze = gaze.shifted(self.fovea_displacement(index))
        return gaze

    def _fovea_position(self, row: int, gaze: StereoGaze) -> np.ndarray:
        """network_input.fovea_position of the window this sample's fovea was cut from."""
        if not self.fovea_margin:
            return ni.fovea_position(gaze)
        return ni.fovea_position(
            gaze, context_origins=self.small[S.FOVEA_CONTEXT_ORIGIN][row], margin=self.fovea_margin
        )

    def _fovea_from_context(
        self, views: _Views, local: int, row: int, gaze: StereoGaze
    ) -> np.ndarray:
        """The fovea of one sample cut from its stored context (network_input.fovea_from_context)
        around ``gaze`` (:meth:`_fovea_gaze`)."""
        return ni.fovea_from_context(
            views.images[S.FOVEA_CONTEXT][local],
            self.small[S.FOVEA_CONTEXT_ORIGIN][row],
            gaze,
            self.fovea_margin,
        )

    def __getstate__(self) -> dict[str, object]:
        state = dict(self.__dict__)
        state["_mapped"] = None
        state["_views"] = {}
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)

    def close(self) -> None:
        if self._mapped is not None:
            self._views = {}
            self._mapped.close()
            self._mapped = None


def _column_numpy(column: pa.Array, spec: ColumnSpec) -> np.ndarray:
    shape = spec["shape"]
    dtype = np.dtype(spec["dtype"])
    if pa.types.is_fixed_size_list(column.type):
        values = column.flatten().to_numpy(zero_copy_only=False)
        return np.asarray(values, dtype).reshape(len(column), *shape)
    return np.asarray(column.to_numpy(zero_copy_only=False), dtype)


def _decode_frames(
    columns: list[pa.Array], local: int, size: Size | None, reduce: int = 1
) -> list[np.ndarray]:
    """Row ``local``'s JPEG frames, one contiguous HxWx3 RGB array per camera: decoded (at
    1/``reduce`` size), each resized to ``size`` with INTER_AREA where one is given (the half
    variant: the pixels an export of them would store). Decoded and resized in OpenCV's BGR,
    then swapped: the same pixels, and the resize reads a contiguous image."""
    import cv2

    from ..vision.image import decode_jpeg, periphery

    frames = []
    for column in columns:
        image = decode_jpeg(column[local].as_buffer().to_pybytes(), reduce, bgr=True)
        if size is not None:
            image = periphery(image, size)
        frames.append(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
    return frames


def normalise_action(
    action: torch.Tensor, mean: torch.Tensor | Sequence[float], std: torch.Tensor | Sequence[float]
) -> torch.Tensor:
    """(action - mean) / std: the 6-D action as the action networks see it. ``mean`` and ``std``
    are (6,) tensors or lists, e.g. a manifest's ``action_mean`` and ``action_std`` (floored at
    :data:`~dualres.data.shards.columns.ACTION_STD_FLOOR` by export) or a network's own."""
    mean_t = torch.as_tensor(mean, dtype=torch.float32, device=action.device)
    std_t = torch.as_tensor(std, dtype=torch.float32, device=action.device)
    return (action.float() - mean_t) / std_t


__all__ = ["ShardDataset", "normalise_action"]
