"""The export's manifest: split by episode, action statistics, everything in one JSON file."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict

import numpy as np

from dualres.data import __version__
from dualres.data.jsontypes import JsonObject
from dualres.data.shards import columns as S
from dualres.data.shards import variants
from dualres.data.shards.manifest import (
    FORMAT,
    FORMAT_VERSION,
    ActionStats,
    EpisodeEntry,
    Geometry,
    Labels,
    Manifest,
    Rows,
    ShardEntry,
    Split,
)

from ._log import EpisodeResult
from .config import ExportConfig

ACTION_GROUPS = ("fast", "slow", "recovery")  # policy targets (failure steps excluded)


def assign_splits(
    episodes: Sequence[str],
    val_fraction: float,
    seed: int,
    strata: dict[str, str] | None = None,
) -> dict[str, str]:
    """Episode -> "train" | "val". A seeded permutation of the sorted names; at least one
    validation episode when ``val_fraction > 0`` and there are two or more episodes.

    With ``strata`` (episode -> group, e.g. whether it has failure steps) each group with two or
    more episodes is split on its own, so every group reaches the validation split (the recovery
    networks train only on the episodes with failures)."""
    names = sorted(episodes)
    groups: dict[str, list[str]] = {}
    for name in names:
        groups.setdefault((strata or {}).get(name, ""), []).append(name)
    if len(groups) > 1 and val_fraction > 0 and all(len(g) >= 2 for g in groups.values()):
        out: dict[str, str] = {}
        for i, key in enumerate(sorted(groups)):
            out.update(assign_splits(groups[key], val_fraction, seed + 7919 * i))
        return out
    n_val = int(round(val_fraction * len(names)))
    if val_fraction > 0 and len(names) >= 2:
        n_val = min(max(n_val, 1), len(names) - 1)
    order = np.random.default_rng(seed).permutation(len(names))
    val = {names[i] for i in order[:n_val]}
    return {name: ("val" if name in val else "train") for name in names}


def _failure_strata(results: list[EpisodeResult]) -> dict[str, str]:
    return {r.episode: "failure" if r.label_counts.get("failure", 0) else "clean" for r in results}


def build_manifest(
    config: ExportConfig, results: list[EpisodeResult], fingerprint: JsonObject
) -> Manifest:
    v = config.variant_spec
    splits = assign_splits(
        [r.episode for r in results], config.val_fraction, config.seed, _failure_strata(results)
    )
    ordered = sorted(results, key=lambda r: r.episode_index)
    shards = [
        ShardEntry(**s, split=splits[r.episode], episode=r.episode)
        for r in ordered
        for s in r.shards
    ]
    episodes = [_episode_entry(r, splits[r.episode]) for r in ordered]
    rows = {split: sum(e.rows for e in episodes if e.split == split) for split in ("train", "val")}
    dropped: dict[str, int] = {}
    for r in results:
        for reason, count in r.dropped.items():
            dropped[reason] = dropped.get(reason, 0) + count
    frame_sizes = {tuple(r.frame_size) for r in results}
    stats = _combine_stats([r for r in results if splits[r.episode] == "train"])
    return Manifest(
        format=FORMAT,
        format_version=FORMAT_VERSION,
        tool="dualres-export",
        tool_version=__version__,
        created_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        variant=v.name,
        variant_description=v.description,
        cameras=list(v.cameras),
        channels=v.channels,
        columns=variants.column_specs(v),
        geometry=Geometry(
            frame_size=list(next(iter(frame_sizes))) if len(frame_sizes) == 1 else None,
            periphery_size=list(S.PERIPHERY_SIZE),
            fovea_size=list(S.FOVEA_SIZE),
            fovea_margin_px=v.fovea_margin,
            half_size=list(S.HALF_SIZE),
            resize="cv2.INTER_AREA",
            fovea_center="gaze pixel floor(x), floor(y) at crop pixel (w // 2, h // 2)",
            fovea_border="shift: the window is clamped inside the frame; gaze stays true",
            gaze_normalisation="u = 2 x / W - 1, v = 2 y / H - 1 (image edges at -1 and +1)",
            channel_order="left RGB then right RGB, channels first (C, H, W)",
        ),
        config=asdict(config),
        labels=_labels(results),
        split=Split(
            by="episode, stratified by failure steps (yes/no)",
            seed=config.seed,
            val_fraction=config.val_fraction,
            train=sorted(e for e, s in splits.items() if s == "train"),
            val=sorted(e for e, s in splits.items() if s == "val"),
        ),
        rows=Rows(train=rows["train"], val=rows["val"], total=rows["train"] + rows["val"]),
        dropped=dropped,
        action_mean=stats["all"]["mean"],
        action_std=stats["all"]["std"],
        action_stats=stats,
        episodes=episodes,
        shards=shards,
        fingerprint=fingerprint,
    )


def _episode_entry(r: EpisodeResult, split: str) -> EpisodeEntry:
    return EpisodeEntry.of(
        r,
        split=split,
        seconds=r.seconds,
        cpu_seconds=r.cpu_seconds,
        shards=[s["path"] for s in r.shards],
    )


def _labels(results: list[EpisodeResult]) -> Labels:
    """The one threshold of all episodes, or ``per_episode`` when they differ."""
    # a record made in this run and one reloaded from done/*.json compare equal: the same numbers,
    # the GMM a dict of lists either way
    labels = [(r.threshold_m_per_step, r.threshold_rule, r.gmm) for r in results]
    if not labels or any(other != labels[0] for other in labels[1:]):
        return Labels(per_episode=True)
    threshold, rule, gmm = labels[0]
    return Labels(threshold_m_per_step=threshold, threshold_rule=rule, gmm=gmm, per_episode=False)


def _combine_stats(results: list[EpisodeResult]) -> dict[str, ActionStats]:
    """Mean/std of the policy targets (train split, failure steps excluded), per group and all.

    ``std`` is floored at ``ACTION_STD_FLOOR`` so that dividing by it is always safe.
    """
    sums: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}
    for group in ACTION_GROUPS:
        count, total, squares = 0, np.zeros(6), np.zeros(6)
        for r in results:
            g = r.action_stats[group]
            count += int(g["count"])
            total = total + np.asarray(g["sum"], np.float64)
            squares = squares + np.asarray(g["sumsq"], np.float64)
        sums[group] = (count, total, squares)
    sums["all"] = (
        sum(c for c, _, _ in sums.values()),
        np.sum([t for _, t, _ in sums.values()], axis=0),
        np.sum([q for _, _, q in sums.values()], axis=0),
    )
    out: dict[str, ActionStats] = {}
    for group, (count, total, squares) in sums.items():
        mean = total / max(count, 1)
        var = np.maximum(squares / max(count, 1) - mean * mean, 0.0)
        out[group] = {
            "count": count,
            "mean": mean.tolist(),
            "std": np.maximum(np.sqrt(var), S.ACTION_STD_FLOOR).tolist(),
        }
    return out
