"""One episode's numeric signals, read from its rows through the feature map and checked.

:func:`read_signals` gives the step times, the pose, the gripper, the joints and the raw gaze of
an episode, or one line saying what is wrong: a feature with the wrong number of values for its
role and layout, NaN or infinite samples where the contract needs numbers (the pose, the
gripper command, the joints; counted per episode), step times that go backwards, or timestamps
whose rate is not the dataset's ``fps``, a list feature whose frames hold different numbers of
values, a pose whose quaternion (or rotation matrix) is not a rotation. With the map's
``[kinematics]`` the pose is computed from the joint values by forward kinematics. The importer
runs it on every episode before it writes anything, and again as it writes each log.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa

from dualres.data.errors import ContractError, UsageError

from . import layout as L
from ._reading import EpisodeRef, declared_names, declared_width, feature_array
from .feature_map import FeatureMap, Role
from .kinematics import forward_kinematics

FPS_TOLERANCE = 0.05  # the timestamps' median step may differ from 1/fps by this fraction
_POSE_WIDTH = {"xyz_qxyzw": 7, "xyz_qwxyz": 7, "matrix4x4": 16}
ROTATION_TOLERANCE = 1e-3
"""How far a mapped quaternion's norm may be from 1 (a 4x4 pose's rotation block from
orthonormal, per element of R^T R - I) before the pose is refused; float32 poses are ~1e-7 off."""


@dataclass
class Signals:
    """An episode's signals, one row per frame."""

    t_ns: np.ndarray  # (N,) int64 ns
    position: np.ndarray  # (N, 3) m
    orientation: np.ndarray  # (N, 4) unit quaternion x, y, z, w
    command: np.ndarray  # (N,) 0 open .. 1 closed
    opening: np.ndarray | None  # (N, 1) m, NaN where unknown
    joints: np.ndarray | None  # (N, J) rad
    joint_names: list[str]
    action: np.ndarray | None  # (N, A) the dataset's own action, as it is
    action_names: list[str]
    eyes: list[tuple[np.ndarray, Role]] | None  # (N, 2) values of each eye and its role
    gaze_flags: np.ndarray | None  # (N, 2) the tracker saw each eye


@dataclass(frozen=True)
class _Episode:
    """The rows of one episode and what they are checked against."""

    table: pa.Table
    ref: EpisodeRef
    features: dict[str, dict[str, Any]]  # meta/info.json's features

    def array(self, name: str) -> np.ndarray:
        """(N, D) values of feature ``name``, every frame of ``info.json``'s shape."""
        return feature_array(self.table, name, self.ref, declared_width(self.features, name))


def values_of(ep: _Episode, fmap: FeatureMap, role: Role) -> np.ndarray | None:
    """(N, D) values of the feature the map names for ``role`` (its ``indices`` or ``index``
    picked), or None when the map names none."""
    name = fmap.feature(role)
    if name is None:
        return None
    values = ep.array(name)
    indices = fmap.option(role, "indices")
    if role in (Role.GRIPPER, Role.GRIPPER_OPENING):
        indices = [fmap.option(role, "index", 0)]
    if indices is not None:
        outside = [i for i in indices if i >= values.shape[1]]
        if outside:
            raise UsageError(
                f"{fmap.source}: [options.{role.value}] index {outside[0]} is outside "
                f"{name!r}, which has {values.shape[1]} values per frame; fix the feature map"
            )
        values = values[:, list(indices)]
    return values


def _width(values: np.ndarray, fmap: FeatureMap, role: Role, need: int, what: str) -> None:
    if values.shape[1] != need:
        raise UsageError(
            f"{fmap.source}: {role.value} = {fmap.feature(role)!r} gives {values.shape[1]} "
            f"value(s) per frame; {what} needs {need}: fix the feature map (its [options."
            f"{role.value}])"
        )


def _finite(values: np.ndarray, fmap: FeatureMap, role: Role, ref: EpisodeRef) -> None:
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ContractError(
            f"{ref.data_file}: episode {ref.index}: {role.value} feature "
            f"{fmap.feature(role)!r} has {int(bad.sum())} NaN or infinite sample(s) of "
            f"{len(bad)} (the first at frame {first}); a contract log needs a number at every "
            "step: repair those samples or leave the episode out of the dataset"
        )


def pose_of(values: np.ndarray, layout: str) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) position (m) and (N, 4) unit quaternion x, y, z, w from a pose feature."""
    if layout == "matrix4x4":
        from scipy.spatial.transform import Rotation

        m = values.reshape(-1, 4, 4)
        return m[:, :3, 3], Rotation.from_matrix(m[:, :3, :3]).as_quat()
    position = values[:, :3]
    q = values[:, 3:7] if layout == "xyz_qxyzw" else values[:, [4, 5, 6, 3]]
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    return position, q / np.where(norm > 0, norm, 1.0)


def gaze_px(values: np.ndarray, normalisation: str, size: tuple[int, int]) -> np.ndarray:
    """(N, 2) gaze in full-resolution pixels from (N, 2) values of one eye."""
    wh = np.array(size, np.float64)
    if normalisation == "pixels":
        return values
    if normalisation == "zero_one":
        return values * wh
    return (values + 1.0) / 2.0 * wh


def _times_ns(table: pa.Table, fmap: FeatureMap, ref: EpisodeRef, fps: float) -> np.ndarray:
    """(N,) step times, ns: the map's ``log_time_ns`` feature, else the frames' timestamp;
    checked to go forward, and the timestamps against ``fps``."""
    ts, source = None, "frame_index / fps"
    if L.TIMESTAMP in table.column_names:
        ts = feature_array(table, L.TIMESTAMP)[:, 0]
        source = f"{L.TIMESTAMP!r}"
        if not np.isfinite(ts).all():
            raise ContractError(
                f"{ref.data_file}: episode {ref.index}: {L.TIMESTAMP!r} has NaN or infinite "
                "values; the dataset is damaged"
            )
        if len(ts) > 1:
            step = float(np.median(np.diff(ts)))
            if step > 0 and abs(step * fps - 1.0) > FPS_TOLERANCE:
                raise ContractError(
                    f"{ref.root / L.INFO_PATH}: fps = {fps:g}, but the frames of episode "
                    f"{ref.index} are {step:g} s apart ({1 / step:g} Hz); fix fps in "
                    f"{L.INFO_PATH}"
                )
    name = fmap.feature(Role.LOG_TIME_NS)
    if name is not None:
        values = feature_array(table, name)
        _width(values, fmap, Role.LOG_TIME_NS, 1, "a time in ns")
        t_ns = np.asarray(table[name].combine_chunks().to_numpy(zero_copy_only=False), np.int64)
        source = repr(name)
    elif ts is not None:
        t_ns = np.round(ts * 1e9).astype(np.int64)
    else:
        t_ns = np.round(np.arange(table.num_rows) / fps * 1e9).astype(np.int64)
    back = np.flatnonzero(np.diff(t_ns) <= 0)
    if len(back):
        k = int(back[0]) + 1
        raise ContractError(
            f"{ref.data_file}: episode {ref.index}: the step time ({source}) does not go "
            f"forward at frame {k} ({int(t_ns[k - 1])} ns, then {int(t_ns[k])} ns); a log's "
            "steps must be in time order: repair the episode's times"
        )
    return t_ns


def _command(values: np.ndarray, fmap: FeatureMap) -> np.ndarray:
    open_value = float(fmap.option(Role.GRIPPER, "open_value", 0.0))
    closed_value = float(fmap.option(Role.GRIPPER, "closed_value", 1.0))
    return np.clip((values - open_value) / (closed_value - open_value), 0.0, 1.0)


def _names(ep: _Episode, fmap: FeatureMap, role: Role, values: np.ndarray | None) -> list[str]:
    """A role's value names: the map's ``names``, else ``info.json``'s names of the values the
    map picks, else ``<role>_0``, ..."""
    if values is None:
        return []
    width = values.shape[1]
    names = fmap.option(role, "names")
    if names is not None and len(names) != width:
        raise UsageError(
            f"{fmap.source}: [options.{role.value}] names has {len(names)} names, "
            f"{fmap.feature(role)!r} gives {width} values; fix the map"
        )
    if names:
        return [str(n) for n in names]
    feature = fmap.feature(role) or ""
    declared = declared_names(ep.features, feature, declared_width(ep.features, feature) or -1)
    picked = fmap.option(role, "indices")
    if declared is not None and picked is not None:
        declared = [declared[k] for k in picked]
    if declared is not None and len(declared) == width:
        return declared
    stem = "joint" if role is Role.JOINTS else role.value
    return [f"{stem}_{k}" for k in range(width)]


def _joint_names(
    ep: _Episode, fmap: FeatureMap, prov: dict[str, Any] | None, joints: np.ndarray | None
) -> list[str]:
    if joints is None:
        return []
    names = (prov or {}).get("joint_names")
    if not fmap.option(Role.JOINTS, "names") and names and len(names) == joints.shape[1]:
        return [str(n) for n in names]  # a dualres export's own joint names
    return _names(ep, fmap, Role.JOINTS, joints)


def _eyes(ep: _Episode, fmap: FeatureMap) -> list[tuple[np.ndarray, Role]] | None:
    both = values_of(ep, fmap, Role.GAZE)
    if both is not None:
        _width(both, fmap, Role.GAZE, 4, "gaze (left x, y, right x, y)")
        return [(both[:, :2], Role.GAZE), (both[:, 2:4], Role.GAZE)]
    left, right = values_of(ep, fmap, Role.GAZE_LEFT), values_of(ep, fmap, Role.GAZE_RIGHT)
    if left is None:
        return None
    _width(left, fmap, Role.GAZE_LEFT, 2, "an eye's gaze (x, y)")
    if right is not None:
        _width(right, fmap, Role.GAZE_RIGHT, 2, "an eye's gaze (x, y)")
    return [(left, Role.GAZE_LEFT), (right if right is not None else left, Role.GAZE_RIGHT)]


def _not_a_rotation(values: np.ndarray, layout: str) -> np.ndarray:
    """(N,) how far each pose's rotation is from one: | |q| - 1 | for a quaternion, the largest
    element of |R^T R - I| and |det R - 1| for a 4x4 transform."""
    if layout == "matrix4x4":
        r = values.reshape(-1, 4, 4)[:, :3, :3]
        off = np.abs(np.einsum("nji,njk->nik", r, r) - np.eye(3)).max(axis=(1, 2))
        return np.asarray(np.maximum(off, np.abs(np.linalg.det(r) - 1.0)), np.float64)
    return np.asarray(np.abs(np.linalg.norm(values[:, 3:7], axis=1) - 1.0), np.float64)


def _mapped_pose(ep: _Episode, fmap: FeatureMap) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) m and (N, 4) x, y, z, w from the map's ``ee_pose`` feature, checked to be poses."""
    layout = fmap.option(Role.EE_POSE, "layout", "xyz_qxyzw")
    pose = values_of(ep, fmap, Role.EE_POSE)
    if pose is None:  # pragma: no cover (the map loader requires ee_pose or [kinematics])
        raise UsageError(f"{fmap.source}: no feature for ee_pose and no [kinematics]")
    _width(pose, fmap, Role.EE_POSE, _POSE_WIDTH[layout], f"layout {layout}")
    _finite(pose, fmap, Role.EE_POSE, ep.ref)
    off = _not_a_rotation(pose, layout)
    bad = off > ROTATION_TOLERANCE
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        what = "rotation block is not orthonormal" if layout == "matrix4x4" else "quaternion norm"
        raise ContractError(
            f"{ep.ref.data_file}: episode {ep.ref.index}: ee_pose feature "
            f"{fmap.feature(Role.EE_POSE)!r} (layout {layout}) is not a pose at "
            f"{int(bad.sum())} of {len(bad)} frames (the first at frame {first}: {what} off by "
            f"{off[first]:.3g}, more than {ROTATION_TOLERANCE:g}); map a pose feature and its "
            "layout, or for joint values name a robot model in [kinematics] (docs/lerobot.md)"
        )
    return pose_of(pose, layout)


def _kinematic_pose(ep: _Episode, fmap: FeatureMap) -> tuple[np.ndarray, np.ndarray]:
    """The pose by forward kinematics of the map's ``[kinematics]`` from the joint values."""
    spec = fmap.kinematics
    assert spec is not None
    name = spec.feature or fmap.feature(Role.JOINTS)
    assert name is not None  # the map loader requires one
    values = ep.array(name)
    outside = [i for i in spec.indices if i >= values.shape[1]]
    if outside:
        raise UsageError(
            f"{fmap.source}: [kinematics] index {outside[0]} is outside {name!r}, which has "
            f"{values.shape[1]} values per frame; fix the feature map"
        )
    q = values[:, list(spec.indices)]
    bad = ~np.isfinite(q).all(axis=1)
    if bad.any():
        raise ContractError(
            f"{ep.ref.data_file}: episode {ep.ref.index}: [kinematics] feature {name!r} has "
            f"{int(bad.sum())} NaN or infinite sample(s) of {len(bad)} (the first at frame "
            f"{int(np.flatnonzero(bad)[0])}); the pose needs every joint value: repair those "
            "samples or leave the episode out of the dataset"
        )
    return forward_kinematics(spec).poses(q)


def read_signals(
    table: pa.Table,
    fmap: FeatureMap,
    ref: EpisodeRef,
    info: L.DatasetInfo,
    prov: dict[str, Any] | None,
) -> Signals:
    """The checked signals of one episode (see the module docstring)."""
    ep = _Episode(table, ref, info.features)
    t_ns = _times_ns(table, fmap, ref, float(info.fps))
    gripper = values_of(ep, fmap, Role.GRIPPER)
    if gripper is None:  # pragma: no cover (the map loader requires it)
        raise UsageError(f"{fmap.source}: no feature for the gripper")
    _finite(gripper, fmap, Role.GRIPPER, ref)
    if fmap.kinematics is not None:
        position, orientation = _kinematic_pose(ep, fmap)
    else:
        position, orientation = _mapped_pose(ep, fmap)
    opening = values_of(ep, fmap, Role.GRIPPER_OPENING)
    if opening is None and prov and prov.get("gripper_opening_m"):
        opening = np.array([np.nan if v is None else v for v in prov["gripper_opening_m"]])[:, None]
    joints = values_of(ep, fmap, Role.JOINTS)
    if joints is not None:
        _finite(joints, fmap, Role.JOINTS, ref)
    action = values_of(ep, fmap, Role.ACTION)
    if action is not None:
        _finite(action, fmap, Role.ACTION, ref)
    flags = values_of(ep, fmap, Role.GAZE_VALID)
    if flags is not None:
        if flags.shape[1] not in (1, 2):
            _width(flags, fmap, Role.GAZE_VALID, 2, "gaze validity (left, right)")
        flags = np.repeat(flags, 2, axis=1) if flags.shape[1] == 1 else flags
        flags = np.nan_to_num(flags, nan=0.0).astype(bool)
    return Signals(
        t_ns,
        position,
        orientation,
        _command(gripper[:, 0], fmap),
        opening,
        joints,
        _joint_names(ep, fmap, prov, joints),
        action,
        _names(ep, fmap, Role.ACTION, action),
        _eyes(ep, fmap),
        flags,
    )


def gaze_of(
    signals: Signals, fmap: FeatureMap, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray] | None:
    """(N, 4) gaze px and (N, 2) validity in images of ``size``, or None without gaze. A
    one-camera dataset's right eye is invalid: there is no right image for it to be in."""
    if signals.eyes is None:
        return None
    px = np.hstack(
        [
            gaze_px(v, fmap.option(r, "normalisation", "minus_one_one"), size)
            for v, r in signals.eyes
        ]
    )
    flags = signals.gaze_flags
    valid = np.ones((len(px), 2), bool) if flags is None else flags.copy()
    w, h = size
    for eye in range(2):
        x, y = px[:, 2 * eye], px[:, 2 * eye + 1]
        valid[:, eye] &= np.isfinite(x) & np.isfinite(y) & (x >= 0) & (x < w) & (y >= 0) & (y < h)
    if not fmap.stereo:
        valid[:, 1] = False
    return px, valid
