"""Export annotated logs to training shards: a per-log function run by a pool or by Ray.

:func:`run_export` checks every input first (logs, sidecars, the output directory), runs
:func:`export_log` over a local process pool (``jobs``) or Ray (``engine="ray"``; the same
function, each task writing its own shards), then gathers the results into ``manifest.json``
and publishes the export atomically (:func:`dualres_data.shards.publish`). The export is built in
``<out>.partial/``: a run that fails or is killed leaves the previous export untouched, and the
same command resumes, reusing the episodes already finished. What a sample holds: see
:mod:`annotate._export_log` and docs/export.md.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import cv2
from tqdm import tqdm

from dualres_data import __version__
from dualres_data import shards as sh
from dualres_data.errors import ContractError, DualresError, UsageError
from dualres_data.topic_map import TopicMap

from ._export_log import (
    GAZE_OUTSIDE,
    EpisodeResult,
    ExportConfig,
    LogTask,
    check_annotation,
    export_log,
    source_key,
)
from ._export_manifest import assign_splits, build_manifest

__all__ = [
    "ENGINES",
    "GAZE_OUTSIDE",
    "EpisodeResult",
    "ExportConfig",
    "ExportSummary",
    "LogTask",
    "assign_splits",
    "build_manifest",
    "check_annotation",
    "export_log",
    "run_export",
    "source_key",
]

ENGINES = ("local", "ray")


# -- orchestration ----------------------------------------------------------------------------
def _init_worker() -> None:
    cv2.setNumThreads(1)


def _run_local(
    tasks: list[LogTask],
    jobs: int,
    on_done: Callable[[EpisodeResult], None],
    on_error: Callable[[LogTask, BaseException], None],
) -> None:
    if jobs <= 1 or len(tasks) <= 1:
        for task in tasks:
            try:
                on_done(export_log(task))
            except DualresError as exc:
                on_error(task, exc)
        return
    # forkserver: one clean server process imports the export code once, workers fork from it
    # (no per-worker import cost, and no fork of this possibly multi-threaded process); pandas
    # because pyarrow imports it on its first array (0.3 s)
    context = get_context("forkserver")
    context.set_forkserver_preload(["annotate._export_log", "pandas"])
    with ProcessPoolExecutor(
        max_workers=min(jobs, len(tasks)), mp_context=context, initializer=_init_worker
    ) as pool:
        pending: dict[Future[EpisodeResult], LogTask] = {
            pool.submit(export_log, t): t for t in tasks
        }
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                task = pending.pop(future)
                try:
                    on_done(future.result())
                except DualresError as exc:
                    on_error(task, exc)
                except BrokenProcessPool as exc:
                    raise DualresError(
                        f"{task.log}: a worker process died while exporting it (killed, or out "
                        "of memory?); the previous export is untouched — re-run to resume, with "
                        "fewer --jobs if memory is short"
                    ) from exc


def _run_ray(
    tasks: list[LogTask],
    jobs: int,
    on_done: Callable[[EpisodeResult], None],
    on_error: Callable[[LogTask, BaseException], None],
) -> None:
    try:
        import ray
    except ImportError:
        raise UsageError(
            "--engine ray needs Ray: pip install 'dualres[ray]' (ray[data]==2.60.0)"
        ) from None
    started_here = not ray.is_initialized()
    if started_here:
        address = os.environ.get("RAY_ADDRESS")
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=max(1, jobs), include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(export_log)
        refs = {remote.remote(t): t for t in tasks}
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            for ref in ready:
                task = refs.pop(ref)
                try:
                    on_done(ray.get(ref))
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause if isinstance(exc.cause, BaseException) else exc
                    if not isinstance(cause, DualresError):
                        raise
                    on_error(task, cause)
    finally:
        if started_here:
            ray.shutdown()


@dataclass
class ExportSummary:
    out_dir: Path
    manifest: dict[str, Any]
    exported: int  # episodes exported in this run
    reused: int  # episodes reused from an interrupted run (resume)
    up_to_date: bool = False
    seconds: float = 0.0
    problems: list[str] = field(default_factory=list)


def _fingerprint(config: ExportConfig, keys: Iterable[dict[str, Any]]) -> dict[str, Any]:
    return {
        "config": asdict(config),
        "sources": sorted(keys, key=lambda k: k["log"]),
        "tool_version": __version__,
    }


def resolve_inputs(
    logs: Sequence[str | os.PathLike[str]], annotations: str | None
) -> list[tuple[Path, Path, str]]:
    """(log, sidecar, episode name) for every log; every problem is gathered into one error."""
    from dualres_data.sidecar import sidecar_path

    missing_logs: list[str] = []
    missing_sidecars: list[str] = []
    seen: dict[str, Path] = {}
    out = []
    for item in logs:
        log = Path(item)
        if not log.is_file():
            missing_logs.append(str(log))
            continue
        sidecar = Path(sidecar_path(log, annotations))
        if not sidecar.is_file():
            missing_sidecars.append(f"{log} (expected {sidecar})")
        name = log.stem
        if name in seen:
            raise UsageError(
                f"{log} and {seen[name]} have the same name {name!r}; episode names "
                "must be unique: rename one of them"
            )
        seen[name] = log
        out.append((log, sidecar, name))
    if missing_logs:
        raise UsageError(f"no such log: {', '.join(missing_logs)}")
    if missing_sidecars:
        hint = f" --out {annotations}" if annotations else ""
        raise UsageError(
            f"{len(missing_sidecars)} log(s) have no annotation sidecar: "
            f"{'; '.join(missing_sidecars)}; make them with `dualres-annotate{hint} LOG...`"
        )
    if not out:
        raise UsageError("no logs given")
    return out


def _check_out_dir(out_dir: Path, fingerprint: dict[str, Any], force: bool) -> bool:
    """True when ``out_dir`` already holds exactly this export (nothing to do)."""
    old = out_dir.with_name(out_dir.name + ".old")
    if not out_dir.exists() and (old / sh.MANIFEST_NAME).is_file():
        os.replace(old, out_dir)  # a run stopped between the two renames of publish()
    if not out_dir.exists():
        return False
    if not out_dir.is_dir():
        raise UsageError(f"{out_dir} exists and is not a directory; choose another -o")
    if not (out_dir / sh.MANIFEST_NAME).is_file():
        if any(out_dir.iterdir()):
            raise UsageError(
                f"{out_dir} is not empty and holds no dualres export (no "
                f"{sh.MANIFEST_NAME}); choose an empty or new directory for -o"
            )
        return False
    manifest = sh.load_manifest(out_dir)
    previous = manifest.get("fingerprint")
    if previous == fingerprint and not force:
        return True
    if not force:
        before = manifest.get("config", {})
        raise UsageError(
            f"{out_dir} holds a different export (variant {before.get('variant')!r}, "
            f"{len(manifest.get('episodes', []))} episodes, made {manifest.get('created_utc')}); "
            "pass --force to replace it, or choose another -o"
        )
    return False


def _prepare_partial(partial: Path, fingerprint: dict[str, Any]) -> dict[str, EpisodeResult]:
    """Reuse what an interrupted run with the same inputs finished; else start clean."""
    marker = partial / "export.json"
    reusable: dict[str, EpisodeResult] = {}
    if partial.exists():
        if not marker.is_file():
            raise UsageError(f"{partial} exists but was not made by dualres-export; remove it")
        previous = json.loads(marker.read_text())
        same = (
            previous.get("config") == fingerprint["config"]
            and previous.get("tool_version") == fingerprint["tool_version"]
        )
        if same:
            keys = {k["log"]: k for k in fingerprint["sources"]}
            for path in sorted((partial / "done").glob("*.json")):
                result = EpisodeResult(**json.loads(path.read_text()))
                if keys.get(result.source_key["log"]) == result.source_key and all(
                    (partial / s["path"]).is_file()
                    and (partial / s["path"]).stat().st_size == s["bytes"]
                    for s in result.shards
                ):
                    reusable[result.source_key["log"]] = result
        else:
            shutil.rmtree(partial)
    partial.mkdir(parents=True, exist_ok=True)
    sh.write_json_atomic(
        marker, {"config": fingerprint["config"], "tool_version": fingerprint["tool_version"]}
    )
    return reusable


def run_export(
    logs: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    config: ExportConfig | None = None,
    *,
    annotations: str | None = None,
    jobs: int = 1,
    engine: str = "local",
    force: bool = False,
    topic_map: TopicMap | None = None,
    progress: bool = True,
) -> ExportSummary:
    """Export ``logs`` into ``out_dir`` (see the module docstring); returns what was done."""
    started = time.perf_counter()
    config = config or ExportConfig()
    if engine not in ENGINES:
        raise UsageError(f"engine must be one of {ENGINES}, got {engine!r}")
    if jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {jobs}")
    out = Path(out_dir)
    inputs = resolve_inputs(logs, annotations)
    keys = [source_key(log, sidecar) for log, sidecar, _ in inputs]
    fingerprint = _fingerprint(config, keys)
    if _check_out_dir(out, fingerprint, force):
        return ExportSummary(out, sh.load_manifest(out), 0, 0, up_to_date=True)

    partial = sh.partial_dir(out)
    reusable = _prepare_partial(partial, fingerprint)
    index = {name: i for i, name in enumerate(sorted(name for _, _, name in inputs))}
    results: dict[str, EpisodeResult] = {}
    tasks = []
    for (log, sidecar, name), key in zip(inputs, keys, strict=True):
        if key["log"] in reusable and reusable[key["log"]].episode_index == index[name]:
            results[name] = reusable[key["log"]]
        else:
            tasks.append(
                LogTask(str(log), str(sidecar), name, index[name], str(partial), config, topic_map)
            )
    reused = len(results)

    bar = tqdm(
        total=len(inputs),
        initial=reused,
        unit="log",
        desc="export",
        file=sys.stderr,
        disable=not progress,
    )
    errors: list[str] = []

    def on_done(result: EpisodeResult) -> None:
        results[result.episode] = result
        bar.update(1)
        bar.set_postfix(steps=sum(r.rows for r in results.values()))

    def on_error(task: LogTask, exc: BaseException) -> None:
        errors.append(str(exc))
        bar.update(1)

    try:
        (_run_ray if engine == "ray" else _run_local)(tasks, jobs, on_done, on_error)
    except OSError as exc:
        raise _disk_error(exc, out, partial) from exc
    finally:
        bar.close()
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise ContractError(errors[0] + more)

    try:
        manifest = build_manifest(config, [results[name] for _, _, name in inputs], fingerprint)
        shutil.rmtree(partial / "done", ignore_errors=True)
        (partial / "export.json").unlink(missing_ok=True)
        sh.write_json_atomic(partial / sh.MANIFEST_NAME, manifest)
        sh.publish(partial, out)
    except OSError as exc:
        raise _disk_error(exc, out, partial) from exc
    return ExportSummary(out, manifest, len(tasks), reused, seconds=time.perf_counter() - started)


def _disk_error(exc: OSError, out: Path, partial: Path) -> DualresError:
    what = "no space left on device" if exc.errno == errno.ENOSPC else str(exc)
    return DualresError(
        f"{partial}: writing failed ({what}); the previous export in {out} is untouched — free "
        "space and re-run the same command to resume"
    )
