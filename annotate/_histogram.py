"""The speed histogram of dualres-annotate (the paper's Fig. 3), drawn with matplotlib's Agg."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dualres.data.labels.segmentation import GmmParams
from dualres.data.protocol import atomic


def write_histogram(
    path: Path, pooled: np.ndarray, gmm: GmmParams | None, threshold: float, rule: str
) -> None:
    """The paper's Fig. 3: histogram of speeds, both weighted Gaussians and the threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dualres.data.labels.segmentation import weighted_density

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
