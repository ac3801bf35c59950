"""Checks of one log against the contract, gathering every problem before reporting.

:func:`validate_reader` is pure over an open :class:`LogReader`; :func:`validate_path` opens the
file and turns an unreadable one into a report. Each check has a status: ``ok``, ``warn`` (worth
knowing, not a contract violation: a dropped frame, an unpaired stereo frame, blinks) or ``fail``
(the log breaks the contract). Every ``fail`` and ``warn`` comes with one line naming the file,
the topic and the time, and the fix.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np

from ..contract import CONTRACT_VERSION, CameraCalibration
from ..errors import DualresError, LogReadError
from ..io.episode import GAP_STEPS, AlignmentReport, episode_from_reader, step_ns_of
from ..io.reader import LogReader, SmallRecords
from ..io.topic_map import ONE_CAMERA, REQUIRED_ROLES, Role, TopicMap
from ..shards.variants import VARIANTS, VariantName
from ..vision.image import gaze_inside
from ._report import FAIL, OK, WARN, Check, LogReport, TopicRow

EXPECTED_FAIL = (Role.LEFT_CALIBRATION, Role.RIGHT_CALIBRATION)  # needed by export and viz
EXPECTED_WARN = (Role.JOINT_STATES, Role.TASK_EVENTS)
MIN_GAZE_VALID = 0.5  # below this fraction of valid gaze samples, warn
RIGHT_CAMERA_ROLES = (Role.RIGHT_IMAGE, Role.RIGHT_CALIBRATION, Role.GAZE_RIGHT)
"""What a one-camera log does not have, and is not asked for."""
STEREO_REQUIRED_ROLES = (Role.LEFT_IMAGE, Role.RIGHT_IMAGE, Role.EE_POSE, Role.GRIPPER)
"""A stereo log's required roles in the order they are reported: ``REQUIRED_ROLES`` and the
right camera."""
assert set(STEREO_REQUIRED_ROLES) == {*REQUIRED_ROLES, Role.RIGHT_IMAGE}


def one_camera_note(path: object, right_topic: str | None) -> str:
    """The one line that says what a one-camera log cannot do, and what it can."""
    stereo = [str(name) for name, v in VARIANTS.items() if len(v.cameras) == 2]
    absent = f"no {right_topic!r}" if right_topic else "the topic map names no right_image"
    return (
        f"{path}: one camera ({absent}): export it with dualres-export --variant "
        f"{VariantName.MONO} (the left image alone, the paper's Table I(g)); the stereo variants "
        f"({', '.join(stereo)}) and --format lerobot need both cameras"
    )


__all__ = [
    "FAIL",
    "OK",
    "WARN",
    "Check",
    "LogReport",
    "TopicRow",
    "validate_path",
    "validate_reader",
]


def validate_path(
    path: str | os.PathLike[str],
    topic_map: TopicMap | None = None,
    *,
    sample_frames: int = 3,
    verify_chunks: bool = True,
) -> LogReport:
    """Validate one file; an unreadable file gives a report with ``readable=False``."""
    try:
        reader = LogReader(path, topic_map, read_damaged=True)
    except LogReadError as exc:
        report = LogReport(str(path), readable=False)
        report.add("readable", FAIL, "cannot be read", [str(exc)])
        return report
    except DualresError as exc:  # e.g. a ROS 2 bag without a topic map
        report = LogReport(str(path))
        report.add("topic map", FAIL, "needs --topics FILE", [str(exc)])
        return report
    with reader:
        return validate_reader(reader, sample_frames=sample_frames, verify_chunks=verify_chunks)


def validate_reader(
    reader: LogReader, *, sample_frames: int = 3, verify_chunks: bool = True
) -> LogReport:
    """Every check on one open log; never raises for a problem in the log."""
    path = reader.path
    summary = reader.summary
    report = LogReport(str(path), duration_s=summary.duration_s)

    # readable / truncated / chunk CRCs
    if summary.truncated:
        report.add(
            "readable",
            FAIL,
            f"truncated: ends at byte {summary.file_bytes} (no summary or footer)",
            [summary.truncated_line()],
        )
    else:
        bad = reader.verify_chunks() if verify_chunks else []
        detail = f"{summary.file_bytes / 1e6:.1f} MB, {summary.chunk_count} chunks"
        report.add(
            "readable",
            FAIL if bad else OK,
            f"{len(bad)} corrupted chunk(s) of {summary.chunk_count}" if bad else detail,
            bad,
        )

    def guard(name: str, check: Callable[..., object], *args: object) -> object:
        try:
            return check(reader, report, *args)
        except DualresError as exc:  # damaged data met inside a check: report it, go on
            report.add(name, FAIL, "unreadable", [str(exc)])
            return None

    guard("contract version", _check_version)
    guard("required topics", _check_topics)
    schemas_ok = bool(guard("schemas", _check_schemas))
    guard("timestamps monotonic", _check_timestamps)

    records = SmallRecords.empty()
    if schemas_ok:
        try:
            records = reader.small_records()
        except DualresError as exc:
            report.add("small topics", FAIL, "unreadable", [str(exc)])
    guard("calibration", _check_calibration, records)
    if reader.cameras == ONE_CAMERA:
        guard("frames", _check_frames, schemas_ok)
        report.notes.append(one_camera_note(path, reader.topic_map.topic(Role.RIGHT_IMAGE)))
    else:
        guard("stereo pairing", _check_alignment, schemas_ok)
    guard("gaze", _check_gaze, records)
    if schemas_ok:
        guard("images decodable", _check_images, records, sample_frames)
    return report


def _check_version(reader: LogReader, report: LogReport) -> None:
    meta = reader.metadata
    path = reader.path
    if meta is None:
        status = WARN if not reader.topic_map.is_native else FAIL
        report.add(
            "contract version",
            status,
            "no dualres.episode metadata",
            [
                f"{path}: no 'dualres.episode' metadata record (task, operator, step rate, contract "
                f"version); write logs with dualres.data.io.writer.LogWriter (contract {CONTRACT_VERSION})"
                + (
                    ", or ignore this for a ROS 2 bag (10 Hz steps are assumed)"
                    if status == WARN
                    else ""
                )
            ],
        )
        return
    report.contract_version = meta.contract_version
    major = meta.contract_version.split(".")[0]
    if major != CONTRACT_VERSION.split(".")[0]:
        report.add(
            "contract version",
            FAIL,
            f"{meta.contract_version or '?'} (this dualres reads {CONTRACT_VERSION})",
            [
                f"{path}: contract version {meta.contract_version!r} in metadata "
                f"'dualres.episode', this dualres reads {CONTRACT_VERSION}; convert the log "
                "or install the dualres version that wrote it"
            ],
        )
    elif meta.contract_version != CONTRACT_VERSION:
        report.add(
            "contract version",
            WARN,
            f"{meta.contract_version} (reader {CONTRACT_VERSION})",
            [
                f"{path}: contract version {meta.contract_version}, this dualres reads "
                f"{CONTRACT_VERSION}; minor versions are compatible"
            ],
        )
    else:
        report.add("contract version", OK, meta.contract_version)


def _check_topics(reader: LogReader, report: LogReport) -> None:
    path, summary, tmap = reader.path, reader.summary, reader.topic_map
    missing_fail: list[str] = []
    missing_warn: list[str] = []
    gaze_roles = (Role.GAZE,) if tmap.topic(Role.GAZE) else (Role.GAZE_LEFT, Role.GAZE_RIGHT)
    required = STEREO_REQUIRED_ROLES
    roles = (*required, *gaze_roles, *EXPECTED_FAIL)
    if reader.cameras == ONE_CAMERA:  # the right camera is optional: nothing of it is asked for
        roles = tuple(role for role in roles if role not in RIGHT_CAMERA_ROLES)
    for role in (*roles, *EXPECTED_WARN):
        topic = tmap.topic(role)
        info = summary.topics.get(topic) if topic else None
        if info is not None and info.message_count > 0:
            continue
        what = "not in the topic map" if topic is None else f"topic {topic!r}"
        line = (
            f"{path}: missing {'required ' if role in required else ''}topic for "
            f"{role.value} ({what}); record it, or map it with --topics FILE"
        )
        (missing_warn if role in EXPECTED_WARN else missing_fail).append(line)
    n_required = len(roles)
    present = n_required - len(missing_fail)
    if missing_fail:
        report.add("required topics", FAIL, f"{present}/{n_required} present", missing_fail)
    else:
        report.add("required topics", OK, f"{n_required}/{n_required} present")
    if missing_warn:
        report.add("expected topics", WARN, f"{len(missing_warn)} missing", missing_warn)

    for topic, info in sorted(summary.topics.items()):
        role = tmap.role_of(topic)
        times = reader.message_times(topic) if info.message_count > 1 else np.zeros(0)
        rate = (
            (times.size - 1) / ((times[-1] - times[0]) / 1e9)
            if times.size > 1 and times[-1] > times[0]
            else float("nan")
        )
        report.topics.append(
            TopicRow(
                topic, role.value if role else "", info.schema_name, info.message_count, float(rate)
            )
        )


def _check_schemas(reader: LogReader, report: LogReport) -> bool:
    bad = []
    for role in Role:
        try:
            reader.check_schema(role)
        except DualresError as exc:
            bad.append(str(exc))
    report.add(
        "schemas", FAIL if bad else OK, f"{len(bad)} unexpected" if bad else "as expected", bad
    )
    return not bad


def _check_timestamps(reader: LogReader, report: LogReport) -> None:
    """Per topic: log times never go backwards in file order, no duplicates, no long gaps."""
    path, step_ns = reader.path, step_ns_of(reader.metadata)
    backwards, duplicates, gaps = [], [], []
    for role in Role:
        topic = reader.topic(role)
        if topic is None or role in (
            Role.LEFT_CALIBRATION,
            Role.RIGHT_CALIBRATION,
            Role.TASK_EVENTS,
        ):
            continue
        try:
            times = reader.message_times(topic, file_order=True)
        except DualresError as exc:
            backwards.append(str(exc))
            continue
        if times.size < 2:
            continue
        dt = np.diff(times)
        if (dt < 0).any():
            i = int(np.flatnonzero(dt < 0)[0])
            backwards.append(
                f"{path}: topic {topic!r}: {int((dt < 0).sum())} log times go backwards, first "
                f"at t={int(times[i + 1])} ns after t={int(times[i])} ns; fix the recorder's clock "
                "(dualres reads in log-time order)"
            )
        if (dt == 0).any():
            i = int(np.flatnonzero(dt == 0)[0])
            duplicates.append(
                f"{path}: topic {topic!r}: {int((dt == 0).sum())} duplicate log times, first at "
                f"t={int(times[i])} ns; the recorder wrote a message twice"
            )
        sorted_dt = np.diff(np.sort(times))
        long = np.flatnonzero(sorted_dt > GAP_STEPS * step_ns)
        median = float(np.median(sorted_dt))
        if long.size and median <= step_ns:  # only streams at the step rate or faster
            st = np.sort(times)
            j = int(long[0])
            gaps.append(
                f"{path}: topic {topic!r}: {long.size} gap(s) longer than {GAP_STEPS} steps, "
                f"the longest {sorted_dt.max() / 1e9:.2f} s, first after t={int(st[j])} ns; "
                "steps there have no sample (see the alignment report)"
            )
    report.add(
        "timestamps monotonic",
        FAIL if backwards else OK,
        f"{len(backwards)} topic(s) go backwards" if backwards else "yes",
        backwards,
    )
    if duplicates:
        report.add("duplicate times", WARN, f"{len(duplicates)} topic(s)", duplicates)
    report.add(
        f"gaps > {GAP_STEPS} steps",
        WARN if gaps else OK,
        f"{len(gaps)} topic(s)" if gaps else "none",
        gaps,
    )


def _step_grid(reader: LogReader, report: LogReport, check: str) -> AlignmentReport | None:
    """The log's step grid (its alignment report, steps counted in ``report``), or None with
    ``check`` failed when the frames cannot be aligned."""
    try:
        ep = episode_from_reader(reader, require_pose=False)
    except DualresError as exc:
        report.add(check, FAIL, "alignment failed", [str(exc)])
        return None
    report.steps = ep.report.steps
    return ep.report


def _check_alignment(reader: LogReader, report: LogReport, schemas_ok: bool) -> None:
    if not (schemas_ok and reader.image_topic("left") and reader.image_topic("right")):
        report.add("stereo pairing", FAIL, "no stereo frames to pair")
        return
    rep = _step_grid(reader, report, "stereo pairing")
    if rep is None:
        return
    if rep.steps == 0:
        report.add(
            "stereo pairing",
            FAIL,
            "0 pairs",
            [
                f"{reader.path}: no left frame has a right frame within a quarter step; check the "
                "two cameras' clocks or topic map"
            ],
        )
        return
    unpaired = len(rep.unpaired_left_ns) + len(rep.unpaired_right_ns)
    detail = (
        f"{rep.steps} pairs of {rep.left_frames} left / {rep.right_frames} right, "
        f"{unpaired} unpaired, {rep.dropped_frames} dropped"
    )
    lines = []
    for camera, times in (("left", rep.unpaired_left_ns), ("right", rep.unpaired_right_ns)):
        if times:
            lines.append(
                f"{reader.path}: topic {reader.image_topic(camera)!r}: {len(times)} "
                f"{camera} frame(s) without a partner, first at t={times[0]} ns; "
                "they are left out of the steps"
            )
    for after_step, gap_ns, missing in rep.gaps[:1]:
        lines.append(
            f"{reader.path}: {len(rep.gaps)} gap(s) in the stereo frames, first after "
            f"step {after_step} ({gap_ns / 1e9:.2f} s, {missing} step(s) missing); "
            "dropped frames are not interpolated"
        )
    report.add("stereo pairing", WARN if lines else OK, detail, lines)


def _check_frames(reader: LogReader, report: LogReport, schemas_ok: bool) -> None:
    """A one-camera log's step grid: a step per left frame; gaps between them are warned."""
    if not (schemas_ok and reader.image_topic("left")):
        report.add("frames", FAIL, "no left camera frames")
        return
    rep = _step_grid(reader, report, "frames")
    if rep is None:
        return
    detail = f"one camera: {rep.left_frames} left frames, {rep.dropped_frames} dropped"
    lines = [
        f"{reader.path}: {len(rep.gaps)} gap(s) in the left camera's frames, first after step "
        f"{after_step} ({gap_ns / 1e9:.2f} s, {missing} step(s) missing); dropped frames are "
        "not interpolated"
        for after_step, gap_ns, missing in rep.gaps[:1]
    ]
    report.add("frames", WARN if lines else OK, detail, lines)


def _calibrations(records: SmallRecords, camera: str) -> list[CameraCalibration]:
    return records.left_calibration if camera == "left" else records.right_calibration


def _image_size(records: SmallRecords, camera: str) -> tuple[int, int] | None:
    calibs = _calibrations(records, camera)
    return (calibs[0].width, calibs[0].height) if calibs else None


def _check_calibration(reader: LogReader, report: LogReport, records: SmallRecords) -> None:
    lines, parts = [], []
    for camera, role in (("left", Role.LEFT_CALIBRATION), ("right", Role.RIGHT_CALIBRATION)):
        calibs = _calibrations(records, camera)
        topic = reader.topic_map.topic(role)
        if not calibs:
            continue  # reported by the topic check
        c = calibs[0]
        if c.width <= 0 or c.height <= 0 or c.fx <= 0 or c.fy <= 0:
            lines.append(
                f"{reader.path}: topic {topic!r}: {camera} calibration is not usable "
                f"({c.width}x{c.height}, fx={c.fx}, fy={c.fy}); write the intrinsics"
            )
        parts.append(f"{camera} {c.width}x{c.height} fx={c.fx:.0f}")
        if camera == "right":
            parts.append(f"baseline {c.baseline_m * 1000:.1f} mm")
    if lines:
        report.add("calibration", FAIL, "unusable", lines)
    elif parts:
        report.add("calibration", OK, ", ".join(parts))
    else:
        report.add("calibration", FAIL, "missing")


def _check_gaze(reader: LogReader, report: LogReport, records: SmallRecords) -> None:
    samples = records.gaze
    if not samples:
        report.add("gaze", FAIL, "no gaze samples")
        return
    problems, warns, parts = [], [], []
    for eye in reader.cameras:  # each camera's own eye: a one-camera log has the left one
        eye_samples = sorted((s for s in samples if s.eye == eye), key=lambda s: s.log_time_ns)
        role = (
            Role.GAZE
            if reader.topic(Role.GAZE)
            else (Role.GAZE_LEFT if eye == "left" else Role.GAZE_RIGHT)
        )
        topic = reader.topic_map.topic(role)
        if not eye_samples:
            problems.append(
                f"{reader.path}: topic {topic!r}: no {eye}-eye gaze samples; record both eyes"
            )
            continue
        valid = [s for s in eye_samples if s.valid]
        valid_frac = len(valid) / len(eye_samples)
        size = _image_size(records, eye)
        part = f"{eye} {100 * valid_frac:.0f}% valid"
        if size is not None:
            w, h = size
            xy = np.array([(s.x, s.y) for s in valid], np.float64).reshape(-1, 2)
            inside = np.asarray(gaze_inside(xy, size))
            outside = [s for s, ok in zip(valid, inside, strict=True) if not ok]
            in_frac = 1 - len(outside) / max(1, len(valid))
            part += f", {100 * in_frac:.0f}% in frame"
            if outside:
                s = outside[0]
                problems.append(
                    f"{reader.path}: topic {topic!r}: {len(outside)} valid {eye} gaze point(s) "
                    f"outside the {w}x{h} image, first at t={s.log_time_ns} ns "
                    f"({s.x:.1f}, {s.y:.1f}) px; gaze must be in full-resolution pixels of the "
                    "camera image: mark them invalid or fix the tracker's calibration"
                )
        parts.append(part)
        if valid_frac < MIN_GAZE_VALID:
            warns.append(
                f"{reader.path}: topic {topic!r}: only {100 * valid_frac:.0f}% of "
                f"{eye} gaze samples are valid; check the eye tracker's fit"
            )
    detail = "; ".join(parts)
    if problems:
        report.add("gaze", FAIL, detail, problems)
    else:
        report.add("gaze", WARN if warns else OK, detail, warns)


def _check_images(
    reader: LogReader, report: LogReport, records: SmallRecords, sample_frames: int
) -> None:
    lines, decoded, sampled = [], 0, 0
    for camera in ("left", "right"):
        topic = reader.image_topic(camera)
        if topic is None:
            continue
        times = reader.message_times(topic)
        if times.size == 0:
            continue
        picks = np.unique(
            np.linspace(0, times.size - 1, max(1, sample_frames)).round().astype(np.int64)
        )
        size = _image_size(records, camera)
        for t in times[picks]:
            sampled += 1
            try:
                image = reader.read_image(camera, int(t))
            except LogReadError as exc:  # a damaged chunk: reported once per camera
                lines.append(str(exc))
                break
            except DualresError as exc:
                lines.append(str(exc))
                continue
            h, w = image.shape[:2]
            if size is None or (w, h) == size:
                decoded += 1
            else:
                lines.append(
                    f"{reader.path}: topic {topic!r} at t={int(t)} ns: frame is {w}x{h} "
                    f"but the calibration says {size[0]}x{size[1]}; fix the calibration"
                )
    report.add(
        "images decodable",
        FAIL if lines else OK,
        f"{decoded}/{sampled} sampled frames" if sampled else "no frames",
        lines,
    )
