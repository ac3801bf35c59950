"""Fixtures for the annotate tests: tiny synthetic logs (32x24 JPEGs) in tmp_path."""

from __future__ import annotations

from pathlib import Path

import pytest
from annot_synth import SynthEpisode, write_synth_log

# (seed, failed attempts, failure/recovery written as task events)
EPISODES = [(0, 1, True), (1, 1, False), (2, 0, True), (3, 2, False), (4, 0, False), (5, 1, True)]


@pytest.fixture(scope="module")
def log_dir(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[SynthEpisode]]:
    """Six synthetic episodes; some carry failure/recovery events, the others do not."""
    root = tmp_path_factory.mktemp("logs")
    episodes = [
        write_synth_log(root / f"ep{seed}.mcap", seed, failures=failures, write_events=events)
        for seed, failures, events in EPISODES
    ]
    return root, episodes
