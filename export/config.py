"""What one export is asked to do: its configuration and the task of one log.

:class:`ExportConfig` shapes the shards and is saved in the manifest; :class:`LogTask` is what
one per-log export task needs (picklable, for process pools and Ray).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from dualres.data.errors import UsageError
from dualres.data.io.topic_map import TopicMap
from dualres.data.shards import variants
from dualres.data.shards.variants import VariantName
from dualres.data.vision import network_input as ni


class GazeOutside(StrEnum):
    """What export does with a valid gaze sample outside the frame (``--gaze-outside``)."""

    ERROR = "error"  # refuse the log, naming the step
    INVALID = "invalid"  # treat it as a blink


GAZE_OUTSIDE = tuple(g.value for g in GazeOutside)  # the CLI's choices


@dataclass(frozen=True)
class ExportConfig:
    """What shapes the shards; saved in the manifest. Defaults follow the paper."""

    variant: VariantName = VariantName.DUAL  # dual | periphery | full | half | mono
    val_fraction: float = 0.1  # share of episodes in the validation split (paper: 148 of 1861)
    seed: int = 0  # seed of the episode split
    max_gaze_hold_steps: int = (
        ni.MAX_GAZE_HOLD_STEPS
    )  # a blink holds the last valid gaze this many steps at most
    gaze_outside: GazeOutside = GazeOutside.ERROR  # gaze outside the frame: refuse, or a blink
    max_shard_bytes: int = 256 * 1024 * 1024  # a shard file stays below this (one batch at least)
    batch_bytes: int = 8 * 1024 * 1024  # bytes per Arrow record batch (the writer's buffer)
    reduced_decode: bool = (
        False  # variants of pixels without a fovea: DCT-scaled decode, then resize
    )
    fovea_margin_px: int = 0  # > 0: keep the fovea plus this many px around it, for re-cropping
    sim_state: bool = False  # carry the logs' /sim/state as a column (every log must have it)
    after_takeover: bool = False  # leave out the steps before a log's takeover event

    @property
    def variant_spec(self) -> variants.Variant:
        """The variant the shards are written with: margin and state column included."""
        return (
            variants.variant(self.variant)
            .with_fovea_margin(self.fovea_margin_px)
            .with_sim_state(self.sim_state)
        )

    def __post_init__(self) -> None:
        # the enums' spellings are accepted too (a config rebuilt from JSON, a test)
        object.__setattr__(self, "variant", VariantName(variants.variant(self.variant).name))
        if not 0.0 <= self.val_fraction < 1.0:
            raise UsageError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.max_gaze_hold_steps < 0:
            raise UsageError(f"max_gaze_hold_steps must be >= 0, got {self.max_gaze_hold_steps}")
        if self.gaze_outside not in GAZE_OUTSIDE:
            raise UsageError(
                f"gaze_outside must be one of {GAZE_OUTSIDE}, got {self.gaze_outside!r}"
            )
        object.__setattr__(self, "gaze_outside", GazeOutside(self.gaze_outside))
        if self.fovea_margin_px < 0:
            raise UsageError(f"fovea_margin_px must be >= 0, got {self.fovea_margin_px}")
        if self.max_shard_bytes < 1 << 20:
            raise UsageError(f"max_shard_bytes must be at least 1 MiB, got {self.max_shard_bytes}")


@dataclass(frozen=True)
class LogTask:
    """Everything one export task needs (picklable, for process pools and Ray)."""

    log: str
    sidecar: str
    episode: str
    episode_index: int
    root: str  # the partial export directory the task writes into
    config: ExportConfig
    topic_map: TopicMap | None = None
