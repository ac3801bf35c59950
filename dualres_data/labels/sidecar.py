"""Annotation sidecars: ``<log stem>.annot.mcap`` beside a log, never inside it.

A sidecar is an MCAP file (profile ``dualres.annotation``) on the log's own step times:

- ``/annotation/speed`` (``dualres.ActionSpeed``) per step: ``speed_m_per_step`` (null for the
  last step), ``threshold_m_per_step``, ``step``;
- ``/annotation/action_label`` (``dualres.ActionLabel``) per step: ``fast`` (bool), ``label``
  (``"fast"``/``"slow"``; fast means ``speed >= threshold``), ``step``;
- ``/annotation/recovery`` (``dualres.RecoveryLabel``) per step: ``failure``, ``recovery`` (bools),
  ``recovery_steps_left`` (at failure steps, the recovery steps that follow), ``label``
  (``"failure"``/``"recovery"``/``"standard"``), ``step``;
- ``/annotation/action_shift`` (``dualres.ActionShift``), one event at the first step of each new
  label: ``direction`` (``"slow_to_fast"``/``"fast_to_slow"``), ``step``;
- ``/annotation/window`` (``dualres.AnnotationWindow``), one message at the start of each window:
  ``kind``, ``start_step``, ``end_step`` (inclusive), ``source``, ``end_time_ns``;
- a metadata record ``dualres.annotation``: threshold, rule, GMM weights/means/stds (JSON lists),
  the source log (path relative to the sidecar) and its SHA-256, the tool version, the number of
  steps and an ``inputs_digest`` over everything the content derives from.

Writing is deterministic (sorted-key JSON, log times only, no wall-clock time), so the same
annotation gives a byte-identical file; it is written to a temporary name and renamed.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import ContractError, DualresError
from ..io.episode import Episode
from ..io.reader import DecodedMessage, LogReader
from ..io.writer import McapFileWriter
from ..jsontypes import JsonValue
from ..protocol import freshness
from ..protocol.atomic import encode_json, sha256_bytes
from .annotation import Annotation, Window
from .segmentation import GmmParams, shift_steps

SIDECAR_SUFFIX = ".annot.mcap"
DEFAULT_DIR = "annotations"
PROFILE = "dualres.annotation"
METADATA_NAME = "dualres.annotation"
FORMAT_VERSION = "1"

TOPIC_SPEED = "/annotation/speed"
TOPIC_LABEL = "/annotation/action_label"
TOPIC_RECOVERY = "/annotation/recovery"
TOPIC_SHIFT = "/annotation/action_shift"
TOPIC_WINDOW = "/annotation/window"

_NUM, _INT, _BOOL, _STR = ({"type": t} for t in ("number", "integer", "boolean", "string"))
_SCHEMAS: dict[str, tuple[str, dict[str, JsonValue]]] = {
    TOPIC_SPEED: (
        "dualres.ActionSpeed",
        {
            "speed_m_per_step": {"type": ["number", "null"]},
            "threshold_m_per_step": _NUM,
            "step": _INT,
        },
    ),
    TOPIC_LABEL: ("dualres.ActionLabel", {"fast": _BOOL, "label": _STR, "step": _INT}),
    TOPIC_RECOVERY: (
        "dualres.RecoveryLabel",
        {
            "failure": _BOOL,
            "recovery": _BOOL,
            "recovery_steps_left": _INT,
            "label": _STR,
            "step": _INT,
        },
    ),
    TOPIC_SHIFT: ("dualres.ActionShift", {"direction": _STR, "step": _INT}),
    TOPIC_WINDOW: (
        "dualres.AnnotationWindow",
        {"kind": _STR, "start_step": _INT, "end_step": _INT, "source": _STR, "end_time_ns": _INT},
    ),
}


def _schema(name: str, properties: Mapping[str, JsonValue]) -> bytes:
    return encode_json(
        {"title": name, "type": "object", "properties": properties, "required": sorted(properties)}
    )


def sidecar_path(
    log_path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None
) -> Path:
    """``<out_dir>/<log stem>.annot.mcap``; ``out_dir`` defaults to ``annotations/`` beside the log."""
    log = Path(log_path)
    directory = Path(out_dir) if out_dir is not None else log.parent / DEFAULT_DIR
    return directory / f"{log.stem}{SIDECAR_SUFFIX}"


def _gmm_lists(gmm: GmmParams | None) -> dict[str, list[float] | None]:
    if gmm is None:
        return {"weights": None, "means": None, "stds": None}
    return {"weights": list(gmm.weights), "means": list(gmm.means), "stds": list(gmm.stds)}


def inputs_digest(annotation: Annotation) -> str:
    """SHA-256 over everything a sidecar's content derives from (:func:`sidecar_is_current`)."""
    a = annotation
    doc = {
        "format": FORMAT_VERSION,
        "tool_version": a.tool_version or __version__,
        "source_sha256": a.source_sha256,
        "threshold": repr(float(a.threshold_m_per_step)),
        "rule": a.threshold_rule,
        "gmm": _gmm_lists(a.gmm),
        "windows": [[w.kind, w.start_step, w.end_step, w.source] for w in a.windows],
        "t_ns": sha256_bytes(np.ascontiguousarray(a.t_ns, np.int64).tobytes()),
        "speed": sha256_bytes(np.ascontiguousarray(a.speed, np.float64).tobytes()),
    }
    return freshness.digest(doc)


def sidecar_mismatch(
    annotation: Annotation,
    *,
    sidecar: str | os.PathLike[str],
    log: str | os.PathLike[str],
    log_sha256: str,
    t_ns: np.ndarray,
) -> str | None:
    """Why ``annotation`` (read from ``sidecar``) does not belong to the log whose SHA-256 and
    step times are given, as one line naming the fix; None when it does. A sidecar that records
    no source hash is judged by its step times alone. Export refuses such a sidecar; viz skips
    it with a note."""
    if annotation.source_sha256 and annotation.source_sha256 != log_sha256:
        return (
            f"{sidecar}: stale annotation: made from a log with sha256 "
            f"{annotation.source_sha256[:12]}..., but {log} now has sha256 {log_sha256[:12]}... "
            f"(the sidecar belongs to another log or an older version of it); "
            f"re-run `dualres-annotate {log}`"
        )
    if len(annotation) != len(t_ns) or not np.array_equal(annotation.t_ns, t_ns):
        return (
            f"{sidecar}: {len(annotation)} annotated steps do not match the {len(t_ns)} steps "
            f"of {log} (stale or from another log); re-run `dualres-annotate {log}`"
        )
    return None


def sidecar_is_current(path: str | os.PathLike[str], annotation: Annotation) -> bool:
    """True when the sidecar at ``path`` records the inputs of ``annotation`` (its
    ``inputs_digest``); False when there is none, or it cannot be read as a sidecar."""
    if not Path(path).exists():
        return False
    try:
        meta = read_sidecar_metadata(path)
    except DualresError:
        return False
    recorded = None if meta is None else meta.get("inputs_digest")
    return freshness.is_current(recorded, inputs_digest(annotation))


def _metadata(annotation: Annotation, path: Path) -> dict[str, str]:
    a = annotation
    relative = os.path.relpath(Path(a.source_log).resolve(), path.resolve().parent)
    gmm = _gmm_lists(a.gmm)
    return {
        "format_version": FORMAT_VERSION,
        "tool_version": a.tool_version or __version__,
        "threshold_m_per_step": repr(float(a.threshold_m_per_step)),
        "threshold_rule": a.threshold_rule,
        "fast_rule": "speed >= threshold",
        "gmm_weights": json.dumps(gmm["weights"]),
        "gmm_means": json.dumps(gmm["means"]),
        "gmm_stds": json.dumps(gmm["stds"]),
        "source_log": Path(relative).as_posix(),
        "source_sha256": a.source_sha256,
        "steps": str(len(a)),
        "inputs_digest": inputs_digest(a),
    }


def write_sidecar(annotation: Annotation, path: str | os.PathLike[str]) -> Path:
    """Write ``annotation`` as a sidecar MCAP at ``path`` (atomically); returns the path."""
    a = annotation
    path = Path(path)
    n = len(a)
    for name in ("speed", "is_fast", "is_failure", "is_recovery", "recovery_steps_left"):
        if getattr(a, name).shape != (n,):
            raise ValueError(
                f"annotation.{name} has shape {getattr(a, name).shape}, expected ({n},)"
            )
    t = np.asarray(a.t_ns, np.int64)
    with McapFileWriter(path, profile=PROFILE) as out:
        channel = {
            topic: out.json_channel(topic, name, _schema(name, props))
            for topic, (name, props) in _SCHEMAS.items()
        }
        threshold = float(a.threshold_m_per_step)
        for i in range(n):
            ti = int(t[i])
            s = float(a.speed[i])
            out.write_small(
                channel[TOPIC_SPEED],
                ti,
                encode_json(
                    {
                        "speed_m_per_step": s if math.isfinite(s) else None,
                        "threshold_m_per_step": threshold,
                        "step": i,
                    }
                ),
            )
            fast = bool(a.is_fast[i])
            out.write_small(
                channel[TOPIC_LABEL],
                ti,
                encode_json({"fast": fast, "label": "fast" if fast else "slow", "step": i}),
            )
            failure, recovery = bool(a.is_failure[i]), bool(a.is_recovery[i])
            label = "recovery" if recovery else "failure" if failure else "standard"
            out.write_small(
                channel[TOPIC_RECOVERY],
                ti,
                encode_json(
                    {
                        "failure": failure,
                        "recovery": recovery,
                        "recovery_steps_left": int(a.recovery_steps_left[i]),
                        "label": label,
                        "step": i,
                    }
                ),
            )
        shift_at, shift_to_fast = shift_steps(a.is_fast)
        for step, to_fast in zip(shift_at, shift_to_fast, strict=True):
            direction = "slow_to_fast" if to_fast else "fast_to_slow"
            out.write_small(
                channel[TOPIC_SHIFT],
                int(t[step]),
                encode_json({"direction": direction, "step": int(step)}),
            )
        for w in a.windows:
            out.write_small(
                channel[TOPIC_WINDOW],
                int(t[w.start_step]),
                encode_json(
                    {
                        "kind": w.kind,
                        "start_step": w.start_step,
                        "end_step": w.end_step,
                        "source": w.source,
                        "end_time_ns": int(t[w.end_step]),
                    }
                ),
            )
        out.add_metadata(METADATA_NAME, _metadata(a, path))
    return path


def read_sidecar_metadata(path: str | os.PathLike[str]) -> dict[str, str] | None:
    """The ``dualres.annotation`` metadata record of a sidecar, or None if it has none."""
    with LogReader(path) as reader:
        return reader.metadata_record(METADATA_NAME)


def read_sidecar(path: str | os.PathLike[str]) -> Annotation:
    """Read a sidecar back into an :class:`Annotation` (``source_log`` resolved to a path)."""
    path = Path(path)
    with LogReader(path) as reader:
        meta = reader.metadata_record(METADATA_NAME)
        if meta is None:
            raise ContractError(
                f"{path}: not a dualres annotation sidecar (no {METADATA_NAME!r} "
                "metadata record); run dualres-annotate on its log"
            )
        per_topic: dict[str, list[tuple[int, DecodedMessage]]] = {t: [] for t in _SCHEMAS}
        for topic, _, log_time_ns, msg in reader.iter_decoded(list(_SCHEMAS)):
            per_topic[topic].append((log_time_ns, msg))
    n = int(meta["steps"])
    speed_rows = sorted(per_topic[TOPIC_SPEED], key=lambda r: int(r[1]["step"]))
    if len(speed_rows) != n:
        raise ContractError(
            f"{path}: topic {TOPIC_SPEED!r} has {len(speed_rows)} messages but "
            f"the metadata says {n} steps; re-run dualres-annotate --force"
        )
    t_ns = np.array([t for t, _ in speed_rows], np.int64)

    def column(topic: str, key: str) -> list[DecodedMessage]:
        return [m[key] for _, m in sorted(per_topic[topic], key=lambda r: int(r[1]["step"]))]

    speed = np.array(
        [math.nan if v is None else float(v) for v in column(TOPIC_SPEED, "speed_m_per_step")],
        np.float64,
    )
    weights = json.loads(meta["gmm_weights"])
    gmm = None
    if weights is not None:
        means, stds = json.loads(meta["gmm_means"]), json.loads(meta["gmm_stds"])
        gmm = GmmParams(
            (float(weights[0]), float(weights[1])),
            (float(means[0]), float(means[1])),
            (float(stds[0]), float(stds[1])),
        )
    windows = [
        Window(str(m["kind"]), int(m["start_step"]), int(m["end_step"]), str(m["source"]))
        for _, m in per_topic[TOPIC_WINDOW]
    ]
    windows.sort(key=lambda w: (w.start_step, w.kind))
    return Annotation(
        source_log=(path.parent / meta["source_log"]).resolve(),
        source_sha256=meta["source_sha256"],
        t_ns=t_ns,
        speed=speed,
        is_fast=np.array(column(TOPIC_LABEL, "fast"), bool),
        is_failure=np.array(column(TOPIC_RECOVERY, "failure"), bool),
        is_recovery=np.array(column(TOPIC_RECOVERY, "recovery"), bool),
        recovery_steps_left=np.array(column(TOPIC_RECOVERY, "recovery_steps_left"), np.int64),
        threshold_m_per_step=float(meta["threshold_m_per_step"]),
        threshold_rule=meta["threshold_rule"],
        gmm=gmm,
        windows=windows,
        tool_version=meta["tool_version"],
    )


def check_annotation(
    annotation: Annotation, episode: Episode, log: Path, sidecar: Path, log_sha256: str
) -> None:
    """Refuse a sidecar that was made from another log, or another version of it."""
    problem = sidecar_mismatch(
        annotation, sidecar=sidecar, log=log, log_sha256=log_sha256, t_ns=episode.t_ns
    )
    if problem is not None:
        raise ContractError(problem)
