"""The per-step labels of one log, as annotate writes them and export/viz/train read them.

``dualres.data.labels.sidecar`` reads and writes them as ``<log stem>.annot.mcap``. All arrays have one
entry per step of the log's :class:`~dualres.data.io.episode.Episode` (same step grid).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .segmentation import GmmParams, count_shifts

FAILURE, RECOVERY = "failure", "recovery"
KINDS = (FAILURE, RECOVERY)
"""The kinds of :class:`Window`."""
SOURCE_EVENTS, SOURCE_FILE, SOURCE_PROPOSAL = "events", "file", "proposal"
"""Where a :class:`Window` comes from (see :mod:`dualres.data.labels.windows`, precedence)."""


@dataclass(frozen=True)
class Window:
    """A failure or recovery window, steps ``start_step`` .. ``end_step`` inclusive."""

    kind: str  # FAILURE or RECOVERY
    start_step: int
    end_step: int
    source: str  # SOURCE_EVENTS, SOURCE_FILE or SOURCE_PROPOSAL


@dataclass
class Annotation:
    """Labels of one log. A step is fast when ``speed >= threshold`` (the boundary is fast)."""

    source_log: Path
    source_sha256: str
    t_ns: np.ndarray  # (N,) int64 step times, equal to the episode's t_ns
    speed: np.ndarray  # (N,) float64, m per step; the last step has NaN (no next pose)
    is_fast: np.ndarray  # (N,) bool
    is_failure: np.ndarray  # (N,) bool
    is_recovery: np.ndarray  # (N,) bool
    recovery_steps_left: np.ndarray  # (N,) int64: at failure steps, the recovery steps that follow
    threshold_m_per_step: float  # the speed threshold: fast when speed >= it
    threshold_rule: str  # "intersection", "mu1", "mu1+sigma1", "mu2-sigma2/2", "mu2" or "fixed"
    gmm: GmmParams | None
    windows: list[Window] = field(default_factory=list)
    tool_version: str = ""

    def __len__(self) -> int:
        return int(self.t_ns.size)

    @property
    def shifts(self) -> int:
        """Number of fast->slow and slow->fast changes over the episode."""
        return count_shifts(self.is_fast)
