"""Paths as outputs record them: relative to the working directory when they lie under it.

A report, a manifest or a run's config names files (the run, the shards, the rollouts). Written as
absolute paths, they tie a committed file to the machine that made it; :func:`recorded` keeps a
relative path as given and turns an absolute one under the working directory (the repository,
when a command runs from its root) into a relative one. A path outside it stays absolute.
"""

from __future__ import annotations

import os
from pathlib import Path


def recorded(path: str | os.PathLike[str]) -> Path:
    """``path`` as an output should record it: relative to the working directory if under it."""
    p = Path(path)
    if not p.is_absolute():
        return p
    try:
        return p.relative_to(Path.cwd())
    except ValueError:
        return p
