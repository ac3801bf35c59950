"""A ROS 2 bag (written with mcap-ros2-support) through every command that reads logs.

validate, annotate, export and viz each take ``--topics FILE``; each ends by naming what it wrote.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from logfactory import write_ros2_bag, zed_toml
from rerun.chunk import RrdReader

from dualres.annotate import cli_annotate
from dualres.export import cli_export
from dualres.validate import cli_validate
from dualres.viz import cli as viz_cli

STEPS = 40
# blocks of fast (4 mm/step) and slow (0.5 mm/step) steps: a two-component speed mixture
DISPLACEMENT_M = ([0.004] * 5 + [0.0005] * 5) * 4


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], Path]:
    root = tmp_path_factory.mktemp("bags")
    paths = [
        write_ros2_bag(
            root / f"bag_{i}.mcap", STEPS, step_displacement_m=DISPLACEMENT_M, size=(160, 128)
        )
        for i in range(2)
    ]
    return paths, zed_toml(root / "zed.toml")


def _last_line(text: str) -> str:
    return text.strip().splitlines()[-1]


def test_validate_annotate_export_viz_read_a_ros2_bag(
    bags: tuple[list[Path], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paths, topics = bags
    logs = [str(p) for p in paths]

    assert cli_validate.main([*logs, "--topics", str(topics), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["passed"] == 2 and all(r["steps"] == STEPS for r in doc["logs"])

    annotations = tmp_path / "annotations"
    assert cli_annotate.main([*logs, "--topics", str(topics), "-o", str(annotations)]) == 0
    out = capsys.readouterr().out
    assert "2 log(s), 80 steps" in out
    assert _last_line(out) == (
        f"wrote sidecars in {annotations}/, {annotations / 'summary.json'} and "
        f"{annotations / 'speed_histogram.png'}"
    )
    assert (annotations / "speed_histogram.png").is_file()

    shards = tmp_path / "shards"
    argv = [*logs, "--topics", str(topics), "--annotations", str(annotations), "-o", str(shards)]
    no_margin = ["--fovea-margin", "0"]  # 160x128 frames: no room for the default 48 px context
    assert cli_export.main([*argv, "--val-fraction", "0.5", "-q", *no_margin]) == 0
    out = capsys.readouterr().out
    assert _last_line(out).startswith("wrote ") and _last_line(out).endswith(
        f"shards in {shards}/ and {shards / 'manifest.json'}"
    )
    manifest = json.loads((shards / "manifest.json").read_text())
    assert len(manifest["episodes"]) == 2

    rrd = tmp_path / "bags.rrd"
    # the first bag twice: shown once
    argv = [logs[0], logs[0], logs[1], "--topics", str(topics), "--annotations", str(annotations)]
    assert viz_cli.main([*argv, "--save", str(rrd), "--network-stride", "0"]) == 0
    captured = capsys.readouterr()
    assert _last_line(captured.out) == f"wrote 2 recording(s) to {rrd}"
    assert captured.err.count(f"{paths[0]}: {STEPS} steps") == 1
    assert len(RrdReader(rrd).recordings()) == 2


def test_viz_without_the_topic_map_says_to_pass_one(
    bags: tuple[list[Path], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paths, _ = bags
    code = viz_cli.main([str(paths[0]), "--save", str(tmp_path / "x.rrd")])
    assert code != 0
    assert "--topics" in capsys.readouterr().err
