"""A local LeRobot dataset (v2.1 or v3.0) -> one contract MCAP log per episode (docs/lerobot.md).

The feature map says which feature is which camera, gaze, pose, joints and gripper; a dataset
dualres exported is read without one (its ``meta/dualres.json`` also gives back the calibration,
events and metadata of the source logs). A dataset without gaze imports with its gaze absent:
the logs have no ``/gaze`` topic and the tag ``gaze = absent``, so validate and export say that
gaze is missing. Frames are re-encoded as JPEG (``jpeg_quality``), the contract's image format.
A map with ``[kinematics]`` gives the pose by forward kinematics of the joint values; a map's
``action`` feature is kept as it is on :data:`ACTION_TOPIC`. A one-camera dataset imports its
camera as the left one, with no right camera (:data:`ONE_CAMERA`; docs/lerobot.md).

Output protocol: the run locks ``LOGS``, writes every log into ``LOGS.partial/`` and renames the
folder into place when all are written: nothing half-written is left under ``LOGS``.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from tqdm import tqdm

from dualres.data import __version__
from dualres.data.contract import CameraCalibration, EpisodeMetadata
from dualres.data.errors import ContractError, LogReadError, UsageError
from dualres.data.io.writer import LogWriter
from dualres.data.protocol import atomic

from . import layout as L
from ._import_provenance import episode_provenance, load_meta, log_names
from ._reading import EpisodeRef, Rows, camera_frames, check_video_spans, read_episodes
from ._signals import Signals, gaze_of, gaze_px, pose_of, read_signals
from .carried import carried_provenance
from .feature_map import FeatureMap, Role, check_against
from .features import is_native, native_feature_map

__all__ = ["ImportSummary", "gaze_px", "pose_of", "run_lerobot_import"]

IMPORT_MARKER = "lerobot-import.json"  # in LOGS: what was imported from where
ACTION_TOPIC = "/lerobot/action"  # the dataset's own action at each step (optional topic)
SCHEMA_ACTION = "dualres.LeRobotAction"
ACTION_SCHEMA = json.dumps(
    {
        "title": SCHEMA_ACTION,
        "type": "object",
        "properties": {
            "feature": {"type": "string"},  # the dataset's feature name (LeRobot's "action")
            "name": {"type": "array", "items": {"type": "string"}},
            "value": {"type": "array", "items": {"type": "number"}},  # the dataset's units
        },
        "required": ["feature", "name", "value"],
    },
    sort_keys=True,
).encode()
ONE_CAMERA = (
    "{dataset}: one camera ({key}), imported as the left camera with no right one: "
    "dualres-validate, dualres-annotate and dualres-viz read these logs; dualres-export needs "
    '--variant mono (the left image alone) for them (docs/lerobot.md, "One camera")'
)


@dataclass
class ImportSummary:
    out_dir: Path
    logs: list[Path]
    frames: int
    gaze: bool
    codebase_version: str
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)  # one line each, for the user


def run_lerobot_import(
    dataset: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    feature_map: FeatureMap | None = None,
    *,
    force: bool = False,
    progress: bool = True,
    wait: bool = False,
    jpeg_quality: int = 95,
) -> ImportSummary:
    started = time.perf_counter()
    root, out = Path(dataset), atomic.resolve_output(out_dir)
    _check_options(root, jpeg_quality)
    info = L.load_info(root)
    meta = load_meta(root)
    fmap = feature_map or _default_map(root, info, meta)
    check_against(fmap, info.features, root)
    refs = read_episodes(root, info)
    if not refs:
        raise ContractError(f"{root}: the dataset has no episodes; nothing to import")
    provenance = _checked_provenance(root, info, meta, fmap, refs)
    names = log_names(root, refs, provenance)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a directory; choose another -o")
    with atomic.OutputLock(out, wait=wait):
        partial = out.with_name(out.name + atomic.PARTIAL_SUFFIX)
        try:
            _recover(out)
            _check_out_dir(out, force, names)
            atomic.clear_partial(partial)
            partial.mkdir(parents=True)
            source = _Source(root, info, provenance, fmap, jpeg_quality)
            logs, frames = _import_all(source, refs, names, partial, progress)
            atomic.write_json(
                partial / IMPORT_MARKER,
                {
                    "dataset": str(root.resolve()),
                    "codebase_version": info.codebase_version,
                    "feature_map": fmap.source,
                    "episodes": len(logs),
                    "logs": names,
                    "tool_version": __version__,
                },
            )
            _publish(partial, out)
        except OSError as exc:
            what = f"nothing was written to {out}"
            if not partial.exists():  # published: what the earlier import kept is in <out>.old
                what = f"the import is in {out}; the rerun moves in the rest of the earlier folder"
            shutil.rmtree(partial, ignore_errors=True)
            raise atomic.write_error(exc, exc.filename or partial, what) from exc
        except BaseException:
            shutil.rmtree(partial, ignore_errors=True)
            raise
    notes = []
    if not fmap.stereo:
        notes.append(ONE_CAMERA.format(dataset=root, key=fmap.features[Role.LEFT_IMAGE]))
    return ImportSummary(
        out,
        [out / p.name for p in logs],
        frames,
        fmap.has_gaze,
        info.codebase_version,
        time.perf_counter() - started,
        notes,
    )


def _checked_provenance(
    root: Path,
    info: L.DatasetInfo,
    meta: dict[str, Any] | None,
    fmap: FeatureMap,
    refs: list[EpisodeRef],
) -> dict[int, dict[str, Any]]:
    """What each episode's source log was (``meta/dualres.json``, else what the frames carry),
    after every episode's videos and signals are checked: nothing is written before."""
    provenance = episode_provenance(root, meta, refs)
    rows = Rows()
    for ref in refs:  # an export LeRobot's tools edited: what the frames carry
        if ref.index not in provenance:
            carried = carried_provenance(ref, rows.episode(ref), info.features)
            if carried:
                provenance[ref.index] = carried
    for ref in refs:  # the signals first: they check fps against the timestamps
        read_signals(rows.episode(ref), fmap, ref, info, provenance.get(ref.index))
        check_video_spans(ref, _camera_keys(fmap), float(info.fps))
    return provenance


JPEG_QUALITY = (1, 100)  # the range OpenCV's JPEG encoder takes


def _check_options(root: Path, jpeg_quality: int) -> None:
    lo, hi = JPEG_QUALITY
    if (
        isinstance(jpeg_quality, bool)
        or not isinstance(jpeg_quality, int)
        or not lo <= jpeg_quality <= hi
    ):
        raise UsageError(f"--jpeg-quality must be in [{lo}, {hi}], got {jpeg_quality}")
    name = os.fsdecode(root.absolute())
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        shown = os.fsencode(name).decode("utf-8", "backslashreplace")
        raise LogReadError(
            f"{shown}: the folder name is not UTF-8; dualres writes the dataset's path into each "
            "log as UTF-8: rename the folder"
        ) from None


def _default_map(root: Path, info: L.DatasetInfo, meta: dict[str, Any] | None) -> FeatureMap:
    if meta is None and not is_native(info.features):  # an edited dualres export needs no map
        names = ", ".join(sorted(info.features))
        raise UsageError(
            f"{root}: not a dataset dualres exported, so its features need a map: write a "
            f"feature map TOML and pass --map FILE (example: docs/lerobot-av-aloha.toml); its "
            f"features: {names}"
        )
    return native_feature_map(info.features)


def _check_out_dir(out: Path, force: bool, names: list[str]) -> None:
    if not out.exists() or not any(out.iterdir()):
        return
    if not (out / IMPORT_MARKER).is_file():
        raise UsageError(
            f"{out}: is not empty and holds no dualres-import output (no {IMPORT_MARKER}); "
            "choose an empty or new directory for -o"
        )
    if not force:
        raise UsageError(
            f"{out}: holds an earlier import; pass --force to replace it, or choose another -o"
        )
    clash = sorted({p.name for p in _not_imported(out)} & set(names))
    if clash:
        raise UsageError(
            f"{out / clash[0]}: not written by an import, and this import would write a log of "
            "that name; move the file away or choose another -o"
        )


def _written(folder: Path) -> set[str]:
    """The names in ``folder`` that an import wrote: its marker and the logs the marker lists
    (every top-level ``.mcap`` for a marker that lists none)."""
    try:
        doc = json.loads((folder / IMPORT_MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        doc = None
    logs = doc.get("logs") if isinstance(doc, dict) else None
    if isinstance(logs, list) and all(isinstance(n, str) for n in logs):
        return {IMPORT_MARKER, *logs}
    return {IMPORT_MARKER, *(p.name for p in folder.glob("*.mcap"))}


def _not_imported(folder: Path) -> list[Path]:
    """What else lives in an import's folder (annotate's ``annotations/``, a user's notes)."""
    written = _written(folder)
    return sorted(p for p in folder.iterdir() if p.name not in written)


def _publish(partial: Path, out: Path) -> None:
    """Replace the logs of an earlier import in ``out`` by those in ``partial``, keeping every
    other file of ``out``: the folders swap by two renames, then what the import did not write
    moves from ``<out>.old`` into the new folder; a kill at any step is finished by
    :func:`_recover`."""
    old = out.with_name(out.name + ".old")
    if old.is_dir() and not old.is_symlink():
        _recover(out)
    if out.exists():
        os.replace(out, old)
    os.replace(partial, out)
    atomic.fsync_dir(out.parent)
    if old.is_dir():
        _carry_over(old, out)


def _carry_over(old: Path, out: Path) -> None:
    for path in _not_imported(old):
        if not (out / path.name).exists():
            os.replace(path, out / path.name)
    atomic.fsync_dir(out)
    shutil.rmtree(old)


def _recover(out: Path) -> None:
    """Finish a :func:`_publish` that was stopped: between its renames the earlier import is
    put back; after them, what the import did not write is moved into the new folder."""
    old = out.with_name(out.name + ".old")
    if old.is_symlink() or not (old / IMPORT_MARKER).is_file():
        return
    if not out.exists() and not out.is_symlink():
        os.replace(old, out)
    elif (out / IMPORT_MARKER).is_file():
        _carry_over(old, out)


@dataclass(frozen=True)
class _Source:
    """The dataset being imported and how to read it."""

    root: Path
    info: L.DatasetInfo
    provenance: dict[int, dict[str, Any]]  # meta/dualres.json's checked episodes, by index
    fmap: FeatureMap
    jpeg_quality: int


def _import_all(
    source: _Source, refs: list[EpisodeRef], names: list[str], out: Path, progress: bool
) -> tuple[list[Path], int]:
    rows = Rows()
    logs, frames = [], 0
    bar = tqdm(refs, unit="episode", desc="import", file=sys.stderr, disable=not progress)
    for ref, name in zip(bar, names, strict=True):
        table = rows.episode(ref)
        path = out / name
        _write_log(path, source, ref, table, source.provenance.get(ref.index))
        logs.append(path)
        frames += ref.length
    return logs, frames


def _camera_keys(fmap: FeatureMap) -> list[str]:
    """The mapped camera features: left, then right when there is one."""
    roles = (Role.LEFT_IMAGE, Role.RIGHT_IMAGE)
    return [fmap.features[r] for r in roles if r in fmap.features]


def _calibrations(
    prov: dict[str, Any] | None, fmap: FeatureMap, size: tuple[int, int]
) -> tuple[CameraCalibration, CameraCalibration | None, bool]:
    """(left, right, nominal): the source log's calibration, else one from the map's
    [calibration] or nominal values (fx = fy = the image width, centred); no right one for a
    one-camera dataset."""
    c = (prov or {}).get("calibration") or {}
    if c.get("left") and c.get("right"):
        return CameraCalibration(**c["left"]), CameraCalibration(**c["right"]), False
    w, h = size
    cal = fmap.calibration
    fx, fy = cal.get("fx", float(w)), cal.get("fy", cal.get("fx", float(w)))
    cx, cy = cal.get("cx", w / 2), cal.get("cy", h / 2)
    left = CameraCalibration(w, h, fx, fy, cx, cy, 0.0, "camera_left")
    right = CameraCalibration(w, h, fx, fy, cx, cy, cal.get("baseline_m", 0.0), "camera_right")
    return left, right if fmap.stereo else None, not cal


def _metadata(
    prov: dict[str, Any] | None,
    source: _Source,
    ref: EpisodeRef,
    gaze: bool,
    nominal: bool,
) -> EpisodeMetadata:
    root, info, fmap = source.root, source.info, source.fmap
    base = EpisodeMetadata.from_record(prov["metadata"]) if prov else EpisodeMetadata(task=ref.task)
    tags = dict(base.tags)
    tags.update(
        source="lerobot",
        lerobot_dataset=str(root.resolve()),
        lerobot_episode_index=str(ref.index),
        lerobot_codebase_version=info.codebase_version,
        gaze="present" if gaze else "absent",
    )
    if nominal:
        tags["calibration"] = "nominal"
    if not fmap.stereo:
        tags["cameras"] = "left only"
    if fmap.kinematics is not None:
        kin = fmap.kinematics
        tags["ee_pose"] = f"forward kinematics: site {kin.site!r} of {kin.model}"
    return EpisodeMetadata(
        task=base.task,
        operator=base.operator,
        step_rate_hz=float(info.fps),
        seed=base.seed,
        tags=tags,
    )


def _write_log(
    path: Path, source: _Source, ref: EpisodeRef, table: pa.Table, prov: dict[str, Any] | None
) -> None:
    root, info, fmap = source.root, source.info, source.fmap
    sig = read_signals(table, fmap, ref, info, prov)
    cameras = [camera_frames(ref, table, key, info) for key in _camera_keys(fmap)]
    first_left = next(cameras[0], None)
    if first_left is None:
        raise ContractError(f"{root}: episode {ref.index} has no frames of {_camera_keys(fmap)[0]}")
    size = (int(first_left.shape[1]), int(first_left.shape[0]))
    gaze = gaze_of(sig, fmap, size)
    left_cal, right_cal, nominal = _calibrations(prov, fmap, size)
    metadata = _metadata(prov, source, ref, gaze is not None, nominal)
    log = LogWriter(
        path,
        metadata,
        left_cal,
        right_cal,
        start_time_ns=int(sig.t_ns[0]),
        jpeg_quality=source.jpeg_quality,
    )
    with log:
        if sig.action is not None:
            log.json_channel(ACTION_TOPIC, SCHEMA_ACTION, ACTION_SCHEMA)
        for i in range(ref.length):
            t = int(sig.t_ns[i])
            for camera, frames in zip(("left", "right"), cameras, strict=False):
                rgb = first_left if i == 0 and camera == "left" else next(frames, None)
                if rgb is None:  # pragma: no cover (camera_frames raises first)
                    raise ContractError(f"{root}: episode {ref.index} frame {i}: no {camera} frame")
                log.write_frame(camera, t, rgb)
            _write_step(log, sig, i, gaze, fmap)
        for event in (prov or {}).get("events", []):
            log.write_event(
                int(event["log_time_ns"]), str(event["kind"]), str(event.get("detail", ""))
            )
        for rest in cameras:  # a camera with more frames than rows: drained, ignored
            for _ in rest:
                pass


def _write_step(
    log: LogWriter,
    sig: Signals,
    i: int,
    gaze: tuple[np.ndarray, np.ndarray] | None,
    fmap: FeatureMap,
) -> None:
    """The small topics of step ``i``: pose, gripper, joints, the dataset's action, gaze."""
    t = int(sig.t_ns[i])
    log.write_ee_pose(t, sig.position[i], sig.orientation[i])
    opening = None if sig.opening is None else float(sig.opening[i, 0])
    if opening is not None and not np.isfinite(opening):
        opening = None  # not measured at this step
    log.write_gripper(t, float(sig.command[i]), opening)
    if sig.joints is not None:
        log.write_joints(t, sig.joint_names, sig.joints[i])
    if sig.action is not None:
        action = {
            "feature": fmap.features[Role.ACTION],
            "name": sig.action_names,
            "value": [float(v) for v in sig.action[i]],
        }
        log.write_json(ACTION_TOPIC, SCHEMA_ACTION, t, action)
    if gaze is not None:
        px, valid = gaze
        row = px[i].tolist()
        log.write_gaze(t, row[:2], bool(valid[i, 0]), row[2:], bool(valid[i, 1]))
