"""Fixtures for the fault-injection tests: tiny logs, sidecars and one clean export of them."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parents[1]
for helper in ("annotate", "train"):  # annot_synth, exportsynth, train_fixtures
    if str(TESTS / helper) not in sys.path:
        sys.path.insert(0, str(TESTS / helper))

from annot_synth import write_synth_log  # noqa: E402
from exportsynth import write_logs  # noqa: E402

from dualres.export import cli_export  # noqa: E402

EXPORT_LOGS = 6
EXPORT_STEPS = 40


@pytest.fixture(scope="package")
def export_logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Six 320x180 logs of 40 steps with their sidecars (annotations/ beside them)."""
    return write_logs(tmp_path_factory.mktemp("export_logs"), EXPORT_LOGS, EXPORT_STEPS)


@pytest.fixture(scope="package")
def clean_export(export_logs: list[Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The export of ``export_logs`` by one uninterrupted run."""
    out = tmp_path_factory.mktemp("clean") / "shards"
    argv = [*map(str, export_logs), "-o", str(out), "-q"]
    assert cli_export.main([*argv, "--fovea-margin", "0"]) == 0  # 320x180: too small for 48
    return out


@pytest.fixture(scope="package")
def annotate_logs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Eight synthetic episodes (32x24 frames) for dualres-annotate."""
    root = tmp_path_factory.mktemp("annotate_logs")
    for seed in range(8):
        write_synth_log(root / f"ep{seed}.mcap", seed, failures=seed % 2)
    return sorted(root.glob("*.mcap"))


@pytest.fixture
def export_copy(clean_export: Path, tmp_path: Path) -> Path:
    """A copy of the clean export that a test may damage."""
    out = tmp_path / "shards"
    shutil.copytree(clean_export, out)
    return out
