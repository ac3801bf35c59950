"""``dualres-annotate``: fast/slow labels, failure/recovery windows and a sidecar per log.

Two per-log functions do the work, on a local process pool (``jobs``) or on Ray (``engine="ray"``)
alike (:func:`dualres.data.parallel.parallel_map`): :func:`read_track` reads a log's small topics (no image chunk is decompressed) and hashes
it; the mixture is fitted once on the speeds pooled over all logs; :func:`annotate_log` labels one
log and writes its sidecar (skipped when an up-to-date one exists, unless ``force``). The run
writes ``summary.json`` and ``speed_histogram.png`` into the output directory.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from tqdm import tqdm

from dualres.data import __version__, atomic
from dualres.data.annotation import Annotation, GmmParams, Window
from dualres.data.atomic import sha256_file
from dualres.data.episode import load_episode
from dualres.data.errors import ContractError, DualresError, UsageError
from dualres.data.parallel import ENGINES, WorkerSetup, parallel_map, ray_session
from dualres.data.records import TaskEvent
from dualres.data.segmentation import (
    FIXED,
    THRESHOLD_RULES,
    SpeedFitError,
    ThresholdChoice,
    count_shifts,
    fit_gmm,
    label_fast,
    speeds,
    threshold_value,
)
from dualres.data.sidecar import (
    DEFAULT_DIR,
    SIDECAR_SUFFIX,
    inputs_digest,
    read_sidecar_metadata,
    sidecar_path,
    write_sidecar,
)
from dualres.data.topic_map import TopicMap
from dualres.data.windows import (
    FAILURE,
    RECOVERY,
    SOURCE_PROPOSAL,
    RetreatDetector,
    WindowRow,
    format_windows_file,
    has_window_events,
    match_rows,
    propose_windows,
    read_windows_file,
    resolve_windows,
    window_labels,
    windows_from_rows,
)

MIN_LOG_STEPS = 5
"""A log with fewer steps is too short to annotate (it is not a demonstration)."""
SUMMARY_NAME = "summary.json"
HISTOGRAM_NAME = "speed_histogram.png"
WRITE_THREADS = 4  # with one job, sidecars are written on this many threads (I/O waits overlap)

HASH_CACHE_NAME = ".source-sha256.json"
"""Beside summary.json: {resolved log path: [size, mtime_ns, sha256]} from earlier runs."""
KnownHash = tuple[int, int, str]
R = TypeVar("R")


@dataclass(frozen=True)
class AnnotateConfig:
    """One run of dualres-annotate. The defaults annotate on a laptop."""

    logs: tuple[Path, ...]  # the input logs (duplicates are dropped, order does not matter)
    out_dir: Path | None = None  # None: annotations/ beside each log
    threshold: ThresholdChoice = ThresholdChoice("intersection")  # rule or fixed m per step
    windows_file: Path | None = None  # a person's windows CSV (log,kind,start,end[,unit])
    propose_file: Path | None = None  # write the automatic proposals here as a windows CSV
    jobs: int = 0  # worker processes; 0: one per CPU core, at most one per log
    engine: str = "local"  # "local" (process pool) or "ray"
    force: bool = False  # rewrite sidecars that are up to date
    progress: bool = True  # a progress bar on stderr when it is a terminal (False: --quiet)
    topic_map: TopicMap | None = None  # for logs with other topic names (--topics FILE)
    seed: int = 0  # seed of the mixture fit
    detector: RetreatDetector = field(default_factory=RetreatDetector)  # the proposal's settings

    def __post_init__(self) -> None:
        if not self.logs:
            raise UsageError("no input logs given; pass one or more .mcap files")
        if self.jobs < 0:
            raise UsageError(f"--jobs must be 0 (one per core) or more, got {self.jobs}")
        if self.engine not in ENGINES:
            raise UsageError(f"--engine must be one of {', '.join(ENGINES)}, got {self.engine!r}")


# -- stage 1: read one log ------------------------------------------------------------------------
@dataclass
class LogTrack:
    """What annotate needs from one log (small arrays only)."""

    path: Path
    sha256: str
    t_ns: np.ndarray  # (N,) int64 step times
    positions: np.ndarray  # (N, 3) m
    gripper: np.ndarray  # (N,) 0 open / 1 closed, NaN unknown
    events: list[TaskEvent]
    speed: np.ndarray  # (N,) m per step, last NaN
    file_hash: KnownHash  # (size, mtime_ns, sha256) of the file when it was read


@dataclass
class Failed:
    """A per-log error carried back from a worker (message is one line per problem)."""

    message: str
    exit_code: int


def read_track(
    path: Path, topic_map: TopicMap | None = None, known_sha: KnownHash | None = None
) -> LogTrack:
    """Read one log's step grid, end-effector track, gripper and events; hash the file.

    ``known_sha`` is (size, mtime_ns, sha256) from an earlier run: when the file's size and
    modification time still match, its hash is reused (the check make and rsync use); else the
    file's SHA-256 is computed (after the small topics, so a log that cannot be annotated fails
    before its bytes are all read).
    Raises DualresError for a log that cannot be annotated.
    """
    stat = path.stat()
    episode = load_episode(path, topic_map)
    if known_sha is not None and tuple(known_sha[:2]) == (stat.st_size, stat.st_mtime_ns):
        sha = known_sha[2]
    else:
        sha = sha256_file(path)
    n = len(episode)
    if n < MIN_LOG_STEPS:
        raise ContractError(
            f"{path}: only {n} step(s) (stereo frame pairs); annotate needs at least "
            f"{MIN_LOG_STEPS} to have speeds to fit — record a longer episode or leave it out"
        )
    return LogTrack(
        path,
        sha,
        episode.t_ns,
        episode.ee_position,
        episode.gripper_command,
        list(episode.events),
        speeds(episode.ee_position),
        (stat.st_size, stat.st_mtime_ns, sha),
    )


def _read_track_safe(job: tuple[Path, TopicMap | None, KnownHash | None]) -> LogTrack | Failed:
    path, topic_map, known_sha = job
    try:
        return read_track(path, topic_map, known_sha)
    except DualresError as exc:
        return Failed(str(exc), exc.exit_code)


# -- stage 2: label one log and write its sidecar ------------------------------------------------
@dataclass(frozen=True)
class Labelling:
    """What every log is labelled with (the same for the whole run)."""

    threshold: float  # m per step; fast when speed >= threshold
    rule: str
    gmm: GmmParams | None
    alternatives: dict[str, float]  # rule -> threshold, for the shift comparison
    out_dir: Path | None
    force: bool
    detector: RetreatDetector


@dataclass
class LogResult:
    summary: dict[str, Any]
    proposed: list[Window]  # the proposal's windows, when the proposal was the source


def label_track(
    track: LogTrack, rows: Sequence[WindowRow], labelling: Labelling
) -> tuple[Annotation, str, list[str]]:
    """The annotation of one log (no file is written); returns (annotation, source, problems)."""
    is_fast = label_fast(track.speed, labelling.threshold)
    windows, source, problems = resolve_windows(
        track.t_ns,
        track.events,
        rows,
        track.path,
        lambda: propose_windows(track.positions, is_fast, track.gripper, labelling.detector),
    )
    labels = window_labels(len(track.t_ns), windows)
    annotation = Annotation(
        source_log=track.path,
        source_sha256=track.sha256,
        t_ns=track.t_ns,
        speed=track.speed,
        is_fast=is_fast,
        is_failure=labels.is_failure,
        is_recovery=labels.is_recovery,
        recovery_steps_left=labels.recovery_steps_left,
        threshold=labelling.threshold,
        threshold_rule=labelling.rule,
        gmm=labelling.gmm,
        windows=windows,
        tool_version=__version__,
    )
    return annotation, source, problems + labels.problems


def annotate_log(track: LogTrack, rows: Sequence[WindowRow], labelling: Labelling) -> LogResult:
    """Label one log and write its sidecar unless an up-to-date one is there."""
    annotation, source, problems = label_track(track, rows, labelling)
    out = sidecar_path(track.path, labelling.out_dir)
    status = "written"
    if not labelling.force and out.exists():
        try:
            meta = read_sidecar_metadata(out)
        except DualresError:
            meta = None
        if meta is not None and meta.get("inputs_digest") == inputs_digest(annotation):
            status = "up to date"
    if status == "written":
        write_sidecar(annotation, out)
    windows = annotation.windows
    summary = {
        "log": str(track.path),
        "sidecar": str(out),
        "status": status,
        "source_sha256": track.sha256,
        "steps": len(annotation),
        "fast_steps": int(annotation.is_fast.sum()),
        "slow_steps": int((~annotation.is_fast).sum()),
        "shifts": annotation.shifts,
        "failure_windows": sum(w.kind == FAILURE for w in windows),
        "recovery_windows": sum(w.kind == RECOVERY for w in windows),
        "failure_steps": int(annotation.is_failure.sum()),
        "recovery_steps": int(annotation.is_recovery.sum()),
        "windows_source": source,
        "shifts_by_threshold": {
            rule: count_shifts(label_fast(track.speed, value))
            for rule, value in labelling.alternatives.items()
        },
        "problems": problems,
    }
    return LogResult(summary, windows if source == SOURCE_PROPOSAL else [])


def _annotate_log_safe(job: tuple[LogTrack, Sequence[WindowRow], Labelling]) -> LogResult | Failed:
    track, rows, labelling = job
    try:
        return annotate_log(track, rows, labelling)
    except DualresError as exc:
        return Failed(str(exc), exc.exit_code)


# -- engines --------------------------------------------------------------------------------------
def _map(
    fn: Callable[[Any], R],
    args: Sequence[Any],
    config: AnnotateConfig,
    desc: str,
    io_threads: int = 1,
) -> list[R]:
    """``[fn(a) for a in args]`` on the configured engine, in order, with a progress bar.

    ``io_threads`` > 1 runs a single local job on that many threads, so that the waits of
    one file's fsync and rename overlap the encoding of the next (they release the GIL).
    ``fn`` returns :class:`Failed` rather than raising a DualresError.
    """
    jobs = config.jobs or os.cpu_count() or 1
    with tqdm(
        total=len(args),
        desc=desc,
        unit="log",
        file=sys.stderr,
        disable=None if config.progress else True,
        leave=False,
    ) as bar:
        results = parallel_map(
            fn,
            args,
            jobs=jobs,
            engine=config.engine,
            threads=io_threads,
            workers=WorkerSetup(preload=[__name__]),
            on_result=lambda _i, _r: bar.update(),
            label=lambda a: str(a[0].path if isinstance(a[0], LogTrack) else a[0]),
        )
    out: list[R] = []
    for r in results:
        if isinstance(r, DualresError):  # not raised by the _safe functions: a bug
            raise r
        out.append(r)
    return out


# -- the run --------------------------------------------------------------------------------------
def _raise_failures(failures: Sequence[Failed]) -> None:
    if not failures:
        return
    code = max(f.exit_code for f in failures)
    error = UsageError if code == UsageError.exit_code else ContractError
    err = error("\n".join(f.message for f in failures))
    err.exit_code = code
    raise err


def summary_dir(config: AnnotateConfig) -> Path:
    """Where summary.json and the histogram go: ``-o DIR``, else annotations/ beside the logs."""
    if config.out_dir is not None:
        return config.out_dir
    parents = {str(p.resolve().parent) for p in config.logs}
    return Path(os.path.commonpath(sorted(parents))) / DEFAULT_DIR


def fit_threshold(
    tracks: Sequence[LogTrack], choice: ThresholdChoice, seed: int = 0
) -> tuple[float, GmmParams | None, dict[str, float]]:
    """Fit the mixture on the pooled speeds; returns (threshold, gmm, alternatives by rule)."""
    pooled = np.concatenate([t.speed for t in tracks]) if tracks else np.zeros(0)
    names = ", ".join(str(t.path) for t in tracks[:3]) + (" ..." if len(tracks) > 3 else "")
    try:
        gmm: GmmParams | None = fit_gmm(pooled, seed)
    except SpeedFitError as exc:
        if choice.needs_fit:
            raise ContractError(
                f"{names}: {exc}; pass --threshold NUMBER (m per step, e.g. 0.0057) instead"
            ) from exc
        gmm = None
    alternatives: dict[str, float] = {}
    if gmm is not None:
        for rule in THRESHOLD_RULES:
            try:
                alternatives[rule] = threshold_value(ThresholdChoice(rule), gmm)
            except ValueError as exc:
                if rule == choice.rule:
                    raise ContractError(f"{names}: {exc}") from exc
    if choice.rule == FIXED:
        assert choice.value is not None
        alternatives[FIXED] = choice.value
    return alternatives[choice.rule], gmm, alternatives


def _read_hash_cache(path: Path) -> dict[str, KnownHash]:
    """The hashes of earlier runs; a missing or unreadable cache is an empty one."""
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
        return {str(k): (int(v[0]), int(v[1]), str(v[2])) for k, v in raw.items()}
    except (OSError, ValueError, TypeError, KeyError, IndexError, AttributeError):
        return {}


def _write_json(path: Path, obj: Any) -> None:
    atomic.write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def write_histogram(
    path: Path, pooled: np.ndarray, gmm: GmmParams | None, threshold: float, rule: str
) -> None:
    """The paper's Fig. 3: histogram of speeds, both weighted Gaussians and the threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dualres.data.segmentation import weighted_density

    s = pooled[np.isfinite(pooled)]
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    lo, hi = (float(np.min(s)), float(np.max(s))) if s.size else (0.0, 1.0)
    if hi - lo < 1e-6:  # (nearly) identical speeds: give the bins a visible width
        lo, hi = max(0.0, lo - 1e-4), hi + 1e-4
    counts, edges = np.histogram(s, bins=80, range=(lo, hi), density=True)
    ax.stairs(counts, edges, fill=True, color="0.75", label=f"speeds ({s.size} steps)")
    if gmm is not None and s.size:
        x = np.linspace(0.0, float(np.max(s)), 600)
        for k, colour in ((0, "tab:orange"), (1, "tab:blue")):
            label = (
                f"{'slow' if k == 0 else 'fast'}: w={gmm.weights[k]:.3f}, "
                f"mu={gmm.means[k]:.5f}, sigma={gmm.stds[k]:.5f}"
            )
            ax.plot(
                x,
                weighted_density(x, gmm.weights[k], gmm.means[k], gmm.stds[k]),
                color=colour,
                label=label,
            )
    ax.axvline(threshold, color="k", linestyle="--", label=f"threshold ({rule}) = {threshold:.6f}")
    ax.set_xlabel("action speed (m per step)")
    ax.set_ylabel("density")
    ax.legend(fontsize=7)
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.14, top=0.97)
    try:
        with atomic.atomic_file(path) as f:
            fig.savefig(f, format="png", metadata={"Software": None})
    finally:
        plt.close(fig)


def run_annotate(config: AnnotateConfig, *, wait: bool = False) -> dict[str, Any]:
    """Annotate every log; returns the summary (also written to ``summary.json``).

    The run holds the lock of its output directory (:func:`summary_dir`): another run into it
    raises :class:`~dualres.data.atomic.OutputBusyError`, or waits for it with ``wait``. With
    ``engine="ray"`` a Ray started here (none was running) is shut down at the end.
    """
    out_dir = summary_dir(config)
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(
            f"{out_dir}: exists and is not a directory; -o takes a directory (the sidecars and "
            f"{SUMMARY_NAME} go into it): choose another"
        )
    try:
        with (
            atomic.OutputLock(out_dir, wait=wait),
            ray_session(config.engine, config.jobs or os.cpu_count() or 1),
        ):
            atomic.remove_stale_temps(out_dir)  # files a killed run was writing
            return _run(config)
    except OSError as exc:
        raise atomic.write_error(
            exc, exc.filename or out_dir, "the sidecars already written are complete"
        ) from exc


def input_logs(paths: Sequence[Path], out_dir: Path | None) -> list[Path]:
    """The logs to annotate: files as given, ``*.mcap`` found under directories; sidecars
    (``*.annot.mcap``) are left out; duplicates dropped; sorted by resolved path.

    Raises UsageError for a missing path and for two logs whose sidecars would collide.
    """
    found: dict[Path, Path] = {}
    problems = []
    for path in map(Path, paths):
        if path.is_dir():
            candidates = sorted(path.rglob("*.mcap"))
        elif path.is_file():
            candidates = [path]
        else:
            problems.append(f"{path}: no such file or directory; check the path")
            continue
        for log in candidates:
            if not log.name.endswith(SIDECAR_SUFFIX):
                found.setdefault(log.resolve(), log)
    logs = [found[k] for k in sorted(found, key=str)]
    by_sidecar: dict[Path, Path] = {}
    for log in logs:
        target = sidecar_path(log, out_dir).resolve()
        if target in by_sidecar:
            problems.append(
                f"{log}: its sidecar {target} would overwrite that of {by_sidecar[target]} "
                "(same file name); annotate them with different -o directories"
            )
        by_sidecar[target] = log
    if problems:
        raise UsageError("\n".join(problems))
    if not logs:
        raise UsageError(f"no .mcap logs in {', '.join(map(str, paths))}")
    return logs


def _run(config: AnnotateConfig) -> dict[str, Any]:
    logs = input_logs(config.logs, config.out_dir)
    rows_by_log: dict[Path, list[WindowRow]] = {p: [] for p in logs}
    if config.windows_file is not None:
        rows_by_log = match_rows(read_windows_file(config.windows_file), logs)

    # read every log (small topics only); --force also recomputes every hash
    out_dir = summary_dir(config)
    known = {} if config.force else _read_hash_cache(out_dir / HASH_CACHE_NAME)
    jobs = [(p, config.topic_map, known.get(str(p.resolve()))) for p in logs]
    read = _map(_read_track_safe, jobs, config, "reading")
    _raise_failures([r for r in read if isinstance(r, Failed)])
    tracks = [r for r in read if isinstance(r, LogTrack)]

    # validate the windows file against the logs before anything is written
    problems = []
    for track in tracks:
        rows = rows_by_log[track.path]
        if rows and not has_window_events(track.events):
            try:
                windows_from_rows(rows, track.t_ns, track.path)
            except ContractError as exc:
                problems.append(Failed(str(exc), exc.exit_code))
    _raise_failures(problems)

    # one mixture over all logs
    threshold, gmm, alternatives = fit_threshold(tracks, config.threshold, config.seed)
    rule = config.threshold.rule
    labelling = Labelling(
        threshold, rule, gmm, alternatives, config.out_dir, config.force, config.detector
    )

    # label and write the sidecars
    done = _map(
        _annotate_log_safe,
        [(t, rows_by_log[t.path], labelling) for t in tracks],
        config,
        "annotating",
        io_threads=WRITE_THREADS,
    )
    _raise_failures([r for r in done if isinstance(r, Failed)])
    results = [r for r in done if isinstance(r, LogResult)]

    out_dir.mkdir(parents=True, exist_ok=True)
    known.update({str(t.path.resolve()): t.file_hash for t in tracks})
    _write_json(out_dir / HASH_CACHE_NAME, {k: list(v) for k, v in sorted(known.items())})
    per_log = [r.summary for r in results]
    mean_shifts = {
        rule_name: float(np.mean([s["shifts_by_threshold"][rule_name] for s in per_log]))
        for rule_name in alternatives
    }
    summary: dict[str, Any] = {
        "tool_version": __version__,
        "threshold_m_per_step": threshold,
        "threshold_rule": rule,
        "fast_rule": "speed >= threshold",
        "gmm": None
        if gmm is None
        else {"weights": list(gmm.weights), "means": list(gmm.means), "stds": list(gmm.stds)},
        "thresholds_by_rule": alternatives,
        "mean_shifts_per_episode": mean_shifts,
        "logs": per_log,
        "totals": {
            "logs": len(per_log),
            "steps": sum(s["steps"] for s in per_log),
            "fast_steps": sum(s["fast_steps"] for s in per_log),
            "failure_windows": sum(s["failure_windows"] for s in per_log),
            "recovery_windows": sum(s["recovery_windows"] for s in per_log),
            "sidecars_written": sum(s["status"] == "written" for s in per_log),
            "sidecars_up_to_date": sum(s["status"] == "up to date" for s in per_log),
        },
    }
    _write_json(out_dir / SUMMARY_NAME, summary)
    write_histogram(
        out_dir / HISTOGRAM_NAME, np.concatenate([t.speed for t in tracks]), gmm, threshold, rule
    )
    if config.propose_file is not None:
        write_proposals(config.propose_file, results)
    summary["summary_path"] = str(out_dir / SUMMARY_NAME)
    summary["histogram_path"] = str(out_dir / HISTOGRAM_NAME)
    return summary


def write_proposals(path: Path, results: Sequence[LogResult]) -> None:
    """Write the proposal's windows as an editable windows file (atomically)."""
    entries = []
    for r in results:
        if r.summary["windows_source"] != SOURCE_PROPOSAL:
            continue
        log = Path(os.path.relpath(Path(r.summary["log"]).resolve(), path.resolve().parent))
        entries.append((log.as_posix(), r.proposed))
    note = (
        f"failure/recovery windows proposed by dualres-annotate {__version__} (retreat "
        "detector)\nsteps are inclusive step indices; correct them, then pass this file "
        "with --windows"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(path, format_windows_file(entries, note))
