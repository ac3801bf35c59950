"""The summary view of an annotation run: ``dualres-viz --summary annotations/``.

Reads every ``*.annot.mcap`` sidecar in the directory (and ``summary.json`` when present, for the
run's threshold and GMM) and shows the speed histogram with the fitted Gaussians and the
thresholds, and the paper's Fig. 10 picture — rows = episodes, columns = steps, colour = fast/slow —
once for each threshold rule (the intersection of the two Gaussians and the alternatives).
"""

from __future__ import annotations

import json
import math
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from dualres.data.errors import DualresError, LogReadError
from dualres.data.labels.annotation import Annotation
from dualres.data.labels.segmentation import (
    THRESHOLD_RULES,
    GmmParams,
    count_shifts,
    label_fast,
    threshold_value,
    weighted_density,
)
from dualres.data.labels.sidecar import SIDECAR_SUFFIX

from . import blueprint as bp
from .blueprint import MM_PER_M
from .sources import read_annotation

UM_PER_M = 1e6
ROW_HEIGHT_PX = 8  # each episode's row in the Fig. 10 image
PAD_RGB = (238, 238, 238)  # steps past an episode's end
FAST_SLOW_RGB = {
    "fast": ((bp.FAST_COLOR >> 24) & 255, (bp.FAST_COLOR >> 16) & 255, (bp.FAST_COLOR >> 8) & 255),
    "slow": ((bp.SLOW_COLOR >> 24) & 255, (bp.SLOW_COLOR >> 16) & 255, (bp.SLOW_COLOR >> 8) & 255),
}


def threshold_rules(gmm: GmmParams) -> dict[str, float]:
    """The paper's intersection threshold and its alternatives (m/step), where they exist."""
    rules: dict[str, float] = {}
    for rule in THRESHOLD_RULES:
        try:
            rules[rule] = threshold_value(rule, gmm)
        except ValueError:  # e.g. the weighted densities do not cross between the means
            continue
    return rules


@dataclass
class Run:
    """An annotation run: its sidecars, GMM and thresholds."""

    directory: Path
    episodes: list[tuple[str, Annotation]]  # (log stem, labels), sorted by name
    gmm: GmmParams | None
    thresholds: dict[str, float]  # rule -> m/step; the run's own rule first
    notes: list[str] = field(default_factory=list)

    @property
    def rule_names(self) -> list[str]:
        return list(self.thresholds)

    @property
    def recording_id(self) -> str:
        return str(uuid.uuid5(uuid.NAMESPACE_URL, f"dualres-summary:{self.directory.resolve()}"))


def _gmm_from_json(summary: dict[str, Any]) -> GmmParams | None:
    g = summary.get("gmm")
    if not isinstance(g, dict):
        return None
    try:
        return GmmParams(
            tuple(g["weights"]),
            tuple(g["means"]),
            tuple(g["stds"]),
        )
    except (KeyError, TypeError):
        return None


def load_run(directory: Path) -> Run:
    directory = Path(directory)
    if not directory.is_dir():
        raise LogReadError(
            f"{directory}: not a directory; --summary wants dualres-annotate's output"
        )
    paths = sorted(directory.glob(f"*{SIDECAR_SUFFIX}"))
    if not paths:
        raise LogReadError(
            f"{directory}: no *{SIDECAR_SUFFIX} sidecars; run dualres-annotate logs/*.mcap first"
        )
    notes: list[str] = []
    episodes: list[tuple[str, Annotation]] = []
    for path in paths:
        try:
            episodes.append((path.name.removesuffix(SIDECAR_SUFFIX), read_annotation(path)))
        except DualresError as exc:
            notes.append(f"{exc}; skipping it")
    if not episodes:
        raise LogReadError(f"{directory}: none of the {len(paths)} sidecars could be read")
    summary: dict[str, Any] = {}
    summary_path = directory / "summary.json"
    if summary_path.exists():
        try:
            summary = json.loads(summary_path.read_text())
        except (OSError, ValueError) as exc:
            notes.append(f"{summary_path}: unreadable ({exc}); using the sidecars' GMM")
    gmm = _gmm_from_json(summary) or next((a.gmm for _, a in episodes if a.gmm), None)
    first = episodes[0][1]
    own_rule = str(summary.get("threshold_rule", first.threshold_rule))
    own = float(summary.get("threshold_m_per_step", first.threshold_m_per_step))
    # the run's own rule first, then the paper's rules in order (summary.json's values first)
    found: dict[str, float] = threshold_rules(gmm) if gmm is not None else {}
    by_rule = summary.get("thresholds_by_rule")
    if isinstance(by_rule, dict):
        found.update({str(k): float(v) for k, v in by_rule.items() if isinstance(v, int | float)})
    order = [r for r in THRESHOLD_RULES if r in found] + [
        r for r in found if r not in THRESHOLD_RULES
    ]
    thresholds = {own_rule: own} | {r: found[r] for r in order if r != own_rule}
    if gmm is None:
        notes.append(f"{directory}: no GMM in summary.json or the sidecars; one threshold only")
    return Run(directory, episodes, gmm, thresholds, notes)


def log_summary(rec: rr.RecordingStream, run: Run) -> None:
    _log_histogram(rec, run)
    _log_fig10(rec, run)
    _log_table(rec, run)


def _all_speeds(run: Run) -> np.ndarray:
    speeds = np.concatenate([a.speed for _, a in run.episodes])
    finite: np.ndarray = speeds[np.isfinite(speeds)]
    return finite


def _log_histogram(rec: rr.RecordingStream, run: Run) -> None:
    """Histogram (BarChart, mm/step) and, on the speed axis, density, Gaussians and thresholds."""
    speeds = _all_speeds(run)
    if speeds.size == 0:
        return
    top = max(float(np.quantile(speeds, 0.995)), *run.thresholds.values()) * 1.1 or 1e-3
    counts, edges = np.histogram(speeds, bins=60, range=(0.0, top))
    centres = (edges[:-1] + edges[1:]) / 2
    rec.log(
        bp.HISTOGRAM,
        rr.BarChart(counts, abscissa=centres * MM_PER_M, widths=np.diff(edges) * MM_PER_M),
        static=True,
    )
    # on the speed axis (µm/step, a sequence timeline): density and the fitted mixture
    x_um = np.arange(0, int(math.ceil(top * UM_PER_M)) + 1, max(1, int(top * UM_PER_M) // 400))
    x = x_um / UM_PER_M
    density = counts[np.clip(np.searchsorted(edges, x, side="right") - 1, 0, counts.size - 1)]
    density = density / (speeds.size * (edges[1] - edges[0]))
    series: dict[str, np.ndarray] = {"histogram density": density}
    if run.gmm is not None:
        (w1, w2), (m1, m2), (s1, s2) = run.gmm.weights, run.gmm.means, run.gmm.stds
        series["slow Gaussian"] = weighted_density(x, w1, m1, s1)
        series["fast Gaussian"] = weighted_density(x, w2, m2, s2)
        series["mixture"] = series["slow Gaussian"] + series["fast Gaussian"]
    index = [rr.TimeColumn(bp.SPEED_AXIS, sequence=x_um)]
    colors = {"slow Gaussian": bp.SLOW_COLOR, "fast Gaussian": bp.FAST_COLOR}
    for name, values in series.items():
        path = f"{bp.DENSITY}/{name.replace(' ', '_')}"
        rec.log(path, rr.SeriesLines(names=name, colors=colors.get(name, 0x616161FF)), static=True)
        rec.send_columns(path, indexes=index, columns=rr.Scalars.columns(scalars=values))
    peak = float(max(v.max() for v in series.values()))
    for rule, value in run.thresholds.items():
        # a vertical line: a spike from 0 to the peak density at the threshold
        t_um = int(round(value * UM_PER_M))
        path = f"{bp.THRESHOLDS}/{bp.fig10_path(rule).rsplit('/', 1)[1]}"
        rec.log(
            path,
            rr.SeriesLines(
                names=f"{rule}: {value * MM_PER_M:.3f} mm/step",
                widths=2.0,
                aggregation_policy="Off",  # keep the spike: no averaging within a pixel
            ),
            static=True,
        )
        rec.send_columns(
            path,
            indexes=[rr.TimeColumn(bp.SPEED_AXIS, sequence=[t_um - 1, t_um, t_um + 1])],
            columns=rr.Scalars.columns(scalars=[0.0, peak, 0.0]),
        )


def fig10_image(run: Run, threshold: float) -> np.ndarray:
    """(episodes * ROW_HEIGHT_PX, max steps, 3) uint8: fast/slow per step at ``threshold``."""
    width = max(len(a) for _, a in run.episodes)
    image = np.empty((len(run.episodes), width, 3), np.uint8)
    image[:] = PAD_RGB
    for row, (_, a) in enumerate(run.episodes):
        fast = label_fast(a.speed, threshold)
        image[row, : len(a)] = np.where(fast[:, None], FAST_SLOW_RGB["fast"], FAST_SLOW_RGB["slow"])
    return np.repeat(image, ROW_HEIGHT_PX, axis=0)


def _log_fig10(rec: rr.RecordingStream, run: Run) -> None:
    for rule, value in run.thresholds.items():
        rec.log(bp.fig10_path(rule), rr.Image(fig10_image(run, value)), static=True)


def _log_table(rec: rr.RecordingStream, run: Run) -> None:
    rules = list(run.thresholds)
    lines = [f"# {run.directory}", ""]
    lines.append("| threshold rule | mm/step | fast steps | shifts |")
    lines.append("|---|---|---|---|")
    for rule in rules:
        thr = run.thresholds[rule]
        fast = [label_fast(a.speed, thr) for _, a in run.episodes]
        n_fast = sum(int(f.sum()) for f in fast)
        shifts = sum(count_shifts(f) for f in fast)
        lines.append(f"| {rule} | {thr * MM_PER_M:.3f} | {n_fast} | {shifts} |")
    lines += [
        "",
        "| row | episode | steps | fast (own labels) | failure steps |",
        "|---|---|---|---|---|",
    ]
    for row, (name, a) in enumerate(run.episodes):
        lines.append(
            f"| {row} | {name} | {len(a)} | {int(a.is_fast.sum())} | {int(a.is_failure.sum())} |"
        )
    lines += ["", *(f"- **{note}**" for note in run.notes)]
    rec.log(
        bp.SUMMARY_TABLE, rr.TextDocument("\n".join(lines), media_type="text/markdown"), static=True
    )
