"""Export annotated logs to training shards: a per-log function run by a pool or by Ray.

:func:`run_export` checks every input first (logs, sidecars, the output directory), runs
:func:`export_log` over a local process pool (``jobs``) or Ray (``engine="ray"``; the same
function, each task writing its own shards; :func:`dualres.data.protocol.parallel.parallel_map`), then
gathers the results into ``manifest.json`` and publishes the export atomically
(:func:`dualres.data.protocol.atomic.publish_dir`). The run locks ``<out>`` (a second run refuses, or
waits with ``wait``) and builds the export in ``<out>.partial/``: a run that fails or is killed
leaves the previous export untouched, and the same command resumes, reusing the episodes already
finished. What a sample holds: see
:mod:`dualres.export._log` and docs/export.md.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TypedDict, Unpack

import cv2
import numpy as np
from tqdm import tqdm

from dualres.data import __version__
from dualres.data.cli.inputs import resolve_inputs
from dualres.data.errors import ContractError, DualresError, UsageError
from dualres.data.io.reader import LogReader
from dualres.data.io.topic_map import TopicMap
from dualres.data.jsontypes import JsonObject
from dualres.data.protocol import atomic, freshness
from dualres.data.protocol.parallel import ENGINES, WorkerSetup, check_engine, parallel_map
from dualres.data.shards import files as sh
from dualres.data.shards.manifest import MANIFEST_NAME, Manifest, load_manifest
from dualres.data.shards.variants import column_specs, require_cameras

from ._log import (
    DONE_DIR,
    EpisodeResult,
    SourceKey,
    export_log,
    reusable_results,
    source_key,
)
from ._manifest import assign_splits, build_manifest
from .config import GAZE_OUTSIDE, ExportConfig, LogTask

__all__ = [
    "ENGINES",
    "GAZE_OUTSIDE",
    "EpisodeResult",
    "ExportConfig",
    "ExportOptions",
    "ExportSummary",
    "LogTask",
    "assign_splits",
    "build_manifest",
    "export_log",
    "run_export",
    "source_key",
]


RUN_MARKER = "export.json"  # in the partial export: the config and tool version it is built for


# -- orchestration ----------------------------------------------------------------------------
def _init_worker() -> None:
    cv2.setNumThreads(1)


def _run_tasks(
    tasks: list[LogTask],
    jobs: int,
    engine: str,
    on_done: Callable[[EpisodeResult], None],
    on_error: Callable[[LogTask, DualresError], None],
) -> None:
    """:func:`export_log` over every task; pandas is preloaded because pyarrow imports it on
    its first array (0.3 s per worker otherwise)."""

    def report(i: int, result: EpisodeResult | DualresError) -> None:
        if isinstance(result, DualresError):
            on_error(tasks[i], result)
        else:
            on_done(result)

    parallel_map(
        export_log,
        tasks,
        jobs=jobs,
        engine=engine,
        workers=WorkerSetup(preload=["dualres.export._log", "pandas"], initializer=_init_worker),
        on_result=report,
        label=lambda task: task.log,
    )


@dataclass
class ExportSummary:
    out_dir: Path
    manifest: Manifest
    exported: int  # episodes exported in this run
    reused: int  # episodes reused from an interrupted run (resume)
    up_to_date: bool = False
    seconds: float = 0.0
    problems: list[str] = field(default_factory=list)


def _fingerprint(config: ExportConfig, keys: Iterable[SourceKey]) -> JsonObject:
    sources = sorted(keys, key=lambda k: str(k["log"]))
    return {"config": asdict(config), "sources": sources, "tool_version": __version__}


def _drop_partial(partial: Path) -> None:
    """Delete what a killed run of an export that is now up to date left behind."""
    if partial.is_dir() and _made_by_export(partial):
        shutil.rmtree(partial)


def _check_out_dir(out_dir: Path, fingerprint: JsonObject, force: bool) -> bool:
    """True when ``out_dir`` already holds exactly this export (nothing to do)."""
    if not out_dir.exists():
        return False
    if not out_dir.is_dir():
        raise UsageError(f"{out_dir} exists and is not a directory; choose another -o")
    if not (out_dir / MANIFEST_NAME).is_file():
        if any(out_dir.iterdir()):
            raise UsageError(
                f"{out_dir} is not empty and holds no dualres export (no "
                f"{MANIFEST_NAME}); choose an empty or new directory for -o"
            )
        return False
    if force:  # replaced whatever it holds, a damaged manifest included
        return False
    manifest = load_manifest(out_dir)
    if freshness.is_current(manifest.fingerprint, fingerprint):
        return True
    raise UsageError(
        f"{out_dir} holds a different export (variant {manifest.variant!r}, "
        f"{len(manifest.episodes)} episodes, made {manifest.created_utc}); "
        "pass --force to replace it, or choose another -o"
    )


def _made_by_export(partial: Path) -> bool:
    """True when ``partial`` holds only what an export writes (at any step of a killed run:
    its marker, manifest, shard and done/ folders, temporary files), so it may be deleted."""
    names = {RUN_MARKER, MANIFEST_NAME, sh.DATA_DIR, DONE_DIR}
    return all(p.name in names or atomic.temp_owner(p) is not None for p in partial.iterdir())


def _finish_publish(out: Path, fingerprint: JsonObject) -> None:
    """A run killed after it wrote the manifest in ``<out>.partial/`` and before it published
    it: publish it now if it is this run's export; otherwise delete what it left."""
    partial = sh.partial_dir(out)
    if not partial.is_dir() or not (partial / MANIFEST_NAME).is_file():
        return
    if (partial / RUN_MARKER).is_file() or not _made_by_export(partial):
        return  # still being built (the marker is removed last): resume it
    try:
        current = freshness.is_current(load_manifest(partial).fingerprint, fingerprint)
    except DualresError:
        current = False
    if current:
        atomic.publish_dir(partial, out)
    else:
        shutil.rmtree(partial)


def _prepare_partial(
    partial: Path, fingerprint: JsonObject, keys: Sequence[SourceKey]
) -> dict[str, EpisodeResult]:
    """Reuse what an interrupted run with the same inputs (``fingerprint``, of the sources
    ``keys``) finished; else start clean."""
    marker = partial / RUN_MARKER
    run_inputs = {"config": fingerprint["config"], "tool_version": fingerprint["tool_version"]}
    reusable: dict[str, EpisodeResult] = {}
    if partial.exists():
        if marker.is_file() and freshness.is_current(json.loads(marker.read_text()), run_inputs):
            reusable = reusable_results(partial, {str(k["log"]): k for k in keys})
        elif partial.is_dir() and _made_by_export(partial):
            shutil.rmtree(partial)  # another config's, or killed before its marker was written
        else:
            raise UsageError(f"{partial} exists but was not made by dualres-export; remove it")
    partial.mkdir(parents=True, exist_ok=True)
    for folder in (partial, partial / sh.DATA_DIR, partial / DONE_DIR):
        atomic.remove_stale_temps(folder)  # files a killed run was writing
    atomic.write_json(marker, run_inputs)
    return reusable


class ExportOptions(TypedDict, total=False):
    """The keywords of :func:`run_export`: how an export runs. None of them changes the shards,
    so none is in the manifest; defaults and checks: :class:`_Run`."""

    annotations: str | None  # the sidecars' directory; None: annotations/ beside each log
    jobs: int  # worker processes (1)
    engine: str  # "local" (a process pool, the default) or "ray"
    force: bool  # replace an existing, different export in out_dir (False)
    topic_map: TopicMap | None  # for logs with other topic names (--topics FILE)
    progress: bool  # a progress bar on stderr (True)
    wait: bool  # queue behind another run into out_dir instead of refusing (False)


@dataclass(frozen=True)
class _Run:
    """:class:`ExportOptions` with their defaults, checked."""

    annotations: str | None = None
    jobs: int = 1
    engine: str = "local"
    force: bool = False
    topic_map: TopicMap | None = None
    progress: bool = True
    wait: bool = False

    def __post_init__(self) -> None:
        check_engine(self.engine)
        if self.jobs < 1:
            raise UsageError(f"--jobs must be >= 1, got {self.jobs}")


def run_export(
    logs: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    config: ExportConfig | None = None,
    **options: Unpack[ExportOptions],
) -> ExportSummary:
    """Export ``logs`` into ``out_dir`` (see the module docstring); returns what was done.

    The run holds the lock of ``out_dir`` throughout: another run into it raises
    :class:`~dualres.data.protocol.atomic.OutputBusyError`, or waits for it with ``wait``.
    """
    config = config or ExportConfig()
    run = _Run(**options)
    out = atomic.resolve_output(out_dir)  # a symlinked -o: the export goes into its target
    inputs = resolve_inputs(logs, run.annotations)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out} exists and is not a directory; choose another -o")
    _check_cameras(inputs, config, run.topic_map)
    with atomic.OutputLock(out, wait=run.wait):
        if sh.partial_dir(out).is_symlink():  # never followed: what it points to is not ours
            sh.partial_dir(out).unlink()
        try:
            return _export_locked(inputs, out, config, run)
        except BaseException:
            _drop_if_unstarted(sh.partial_dir(out))
            raise


def _check_cameras(
    inputs: Sequence[tuple[Path, Path, str]], config: ExportConfig, topic_map: TopicMap | None
) -> None:
    """Refuse, before anything is written, logs without a camera the variant needs (a one-camera
    log and a stereo variant): one line per log, each naming the fix. A log that cannot be read
    is left to its export, which reports it as before."""
    v, problems = config.variant_spec, []
    for log, _, _ in inputs:
        try:
            with LogReader(log, topic_map) as reader:  # the summary only
                cameras = reader.cameras
        except (DualresError, OSError):
            continue
        try:
            require_cameras(v, cameras, log)
        except ContractError as exc:
            problems.append(str(exc))
    if problems:
        raise ContractError("\n".join(problems))


def pixel_bytes_per_row(config: ExportConfig) -> int:
    """Bytes of the pixel columns of one row of the variant (its images as arrays; JPEG bytes
    and the small columns not counted): what the shards of a log take per exported step."""
    total = 0
    for spec in column_specs(config.variant_spec).values():
        if spec["dtype"] not in ("jpeg", "string") and len(spec["shape"]) == 3:
            total += int(np.prod(spec["shape"])) * np.dtype(spec["dtype"]).itemsize
    return total


def _check_space(
    tasks: Sequence[LogTask],
    config: ExportConfig,
    partial: Path,
    topic_map: TopicMap | None,
) -> None:
    """Refuse, before a shard is written, an export whose images alone would not fit in the free
    space of the output's file system: each log still to export has at most one row per frame
    of its left camera (the log's summary), each row :func:`pixel_bytes_per_row` bytes. An
    export that would fill the disk otherwise fails only after it has written all it could."""
    per_row = pixel_bytes_per_row(config)
    if not per_row or not tasks:
        return
    frames = 0
    for task in tasks:
        try:
            with LogReader(task.log, topic_map) as reader:  # the summary only
                topic = reader.image_topic("left")
                info = reader.summary.topics.get(topic) if topic else None
                frames += info.message_count if info else 0
        except (DualresError, OSError):
            continue  # its export reports it
    needed, free = frames * per_row, shutil.disk_usage(partial).free
    if needed > free:
        raise atomic.OutputWriteError(
            f"{partial}: not enough free space: {len(tasks)} log(s) with {frames:,} frames need "
            f"about {_size(needed)} of shards at {per_row / 1e6:.2f} MB per row (--variant "
            f"{config.variant}), and {_size(free)} are free; no shard written — free space, "
            "export fewer logs or a smaller variant, or write to another disk with -o"
        )


def _size(n: int) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e9 else f"{n / 1e6:.0f} MB"


def _drop_if_unstarted(partial: Path) -> None:
    """Delete ``<out>.partial/`` of a failed run when it holds no file but the marker (its
    folders empty): a run refused before it finished anything worth resuming (every log
    refused, a full disk at its first shard) leaves nothing behind."""
    if not partial.is_dir():
        return
    files = [p for p in partial.rglob("*") if not p.is_dir()]
    if all(p == partial / RUN_MARKER for p in files):
        shutil.rmtree(partial, ignore_errors=True)


def _export_locked(
    inputs: list[tuple[Path, Path, str]], out: Path, config: ExportConfig, run: _Run
) -> ExportSummary:
    started = time.perf_counter()
    keys = [source_key(log, sidecar) for log, sidecar, _ in inputs]
    fingerprint = _fingerprint(config, keys)
    atomic.recover_dir(out, MANIFEST_NAME)  # a run stopped between publish's renames
    _finish_publish(out, fingerprint)
    if _check_out_dir(out, fingerprint, run.force):
        _drop_partial(sh.partial_dir(out))
        return ExportSummary(out, load_manifest(out), 0, 0, up_to_date=True)

    partial = sh.partial_dir(out)
    reusable = _prepare_partial(partial, fingerprint, keys)
    index = {name: i for i, name in enumerate(sorted(name for _, _, name in inputs))}
    results: dict[str, EpisodeResult] = {}
    tasks = []
    for (log, sidecar, name), key in zip(inputs, keys, strict=True):
        if key["log"] in reusable and reusable[key["log"]].episode_index == index[name]:
            results[name] = reusable[key["log"]]
        else:
            tasks.append(
                LogTask(
                    str(log), str(sidecar), name, index[name], str(partial), config, run.topic_map
                )
            )
    reused = len(results)
    _check_space(tasks, config, partial, run.topic_map)

    bar = tqdm(
        total=len(inputs),
        initial=reused,
        unit="log",
        desc="export",
        file=sys.stderr,
        disable=not run.progress,
    )
    errors: list[DualresError] = []

    def on_done(result: EpisodeResult) -> None:
        results[result.episode] = result
        bar.update(1)
        bar.set_postfix(steps=sum(r.rows for r in results.values()))

    def on_error(task: LogTask, exc: DualresError) -> None:
        errors.append(exc)
        bar.update(1)

    untouched = f"the previous export in {out} is untouched"
    try:
        _run_tasks(tasks, run.jobs, run.engine, on_done, on_error)
    except OSError as exc:
        raise atomic.write_error(exc, partial, untouched) from exc
    finally:
        bar.close()
    if errors:
        error = ContractError("\n".join(str(e) for e in errors))
        error.exit_code = max(e.exit_code for e in errors)  # an unreadable log: 2, as elsewhere
        raise error
    episodes = [results[name] for _, _, name in inputs]
    if sum(r.rows for r in episodes) == 0:
        raise ContractError(empty_export_message(episodes))

    try:  # the marker goes last: at every step the partial is recognisably an export's
        manifest = build_manifest(config, episodes, fingerprint)
        atomic.write_json(partial / MANIFEST_NAME, manifest.to_json())
        shutil.rmtree(partial / DONE_DIR, ignore_errors=True)
        (partial / RUN_MARKER).unlink(missing_ok=True)
        atomic.publish_dir(partial, out)
    except OSError as exc:
        raise atomic.write_error(exc, partial, untouched) from exc
    return ExportSummary(out, manifest, len(tasks), reused, seconds=time.perf_counter() - started)


DROP_CAUSES = {
    "gaze_invalid": "no valid gaze (a blink longer than --max-gaze-hold, or no gaze topic data)",
    "no_gripper": "no gripper command (is the gripper topic in the log, or in the --topics map?)",
    "no_pose": "no end-effector pose",
    "no_frame": "no stereo frame pair",
    "last_step": "the last step has no action",
}


def empty_export_message(episodes: Sequence[EpisodeResult]) -> str:
    """Why an export has no sample: every step dropped, counted by reason."""
    dropped: dict[str, int] = {}
    for r in episodes:
        for reason, count in r.dropped.items():
            dropped[reason] = dropped.get(reason, 0) + count
    reasons = "; ".join(
        f"{count} for {DROP_CAUSES.get(reason, reason)}"
        for reason, count in sorted(dropped.items(), key=lambda kv: -kv[1])
        if count
    )
    logs = ", ".join(r.log for r in episodes[:3]) + (" ..." if len(episodes) > 3 else "")
    return (
        f"{logs}: no sample to export, every step was dropped ({reasons or 'no steps'}); "
        "fix the logs (dualres-validate tells what is missing) or the topic map"
    )
