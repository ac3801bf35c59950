"""dualres-viz --summary: histogram, Gaussians, thresholds and the Fig. 10 picture per rule."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader
from viz_fixtures import STEPS, annotate, write_log

from dualres_data.segmentation import THRESHOLD_RULES
from viz import blueprint as bp
from viz.cli import main
from viz.summary import FAST_SLOW_RGB, PAD_RGB, ROW_HEIGHT_PX, fig10_image, load_run


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    out = tmp_path / "annotations"
    for i in range(2):
        annotate(write_log(tmp_path / f"ep_{i}.mcap"), out)
    summary = {
        "threshold_m_per_step": 0.002,
        "threshold_rule": "intersection",
        "gmm": {"weights": [0.5, 0.5], "means": [0.0005, 0.004], "stds": [0.0002, 0.0008]},
        "thresholds_by_rule": {"intersection": 0.002, "mu1": 0.0005},
    }
    (out / "summary.json").write_text(json.dumps(summary))
    return out


def test_summary_view_is_saved(run_dir: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "summary.rrd"
    assert main(["--summary", str(run_dir), "--save", str(rrd)]) == 0
    reader = RrdReader(rrd)
    (store,) = reader.recordings()
    assert store.application_id == bp.SUMMARY_APPLICATION_ID
    assert reader.blueprints()
    paths = {chunk.entity_path for chunk in reader.stream(store=store)}
    for rule in THRESHOLD_RULES:
        assert bp.fig10_path(rule) in paths, rule
    assert bp.HISTOGRAM in paths and bp.SUMMARY_TABLE in paths
    for name in ("histogram_density", "slow_Gaussian", "fast_Gaussian", "mixture"):
        assert f"{bp.DENSITY}/{name}" in paths


def test_fig10_rows_are_episodes_columns_are_steps(run_dir: Path) -> None:
    run = load_run(run_dir)
    assert run.rule_names[0] == "intersection"
    assert run.thresholds["mu1"] == pytest.approx(0.0005)
    image = fig10_image(run, run.thresholds["intersection"])
    assert image.shape == (2 * ROW_HEIGHT_PX, STEPS, 3)
    row = image[0]
    assert (row[:4] == FAST_SLOW_RGB["fast"]).all() and (row[4:9] == FAST_SLOW_RGB["slow"]).all()
    # at the slowest rule every step is fast
    everything_fast = fig10_image(run, 0.0001)
    assert (everything_fast == np.array(FAST_SLOW_RGB["fast"], np.uint8)).all()
    assert PAD_RGB not in [tuple(p) for p in image.reshape(-1, 3)]


def test_summary_of_empty_directory_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--summary", str(tmp_path), "--save", str(tmp_path / "s.rrd")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "no *.annot.mcap sidecars" in line and "dualres-annotate" in line
