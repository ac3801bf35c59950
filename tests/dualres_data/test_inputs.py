"""Files, folders and globs name logs the same way in every command (dualres_data/cli/inputs.py)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from dualres.data.cli.inputs import find_logs
from dualres.data.paths import recorded


def test_files_folders_globs_and_the_not_found_lines(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    (logs / "annotations").mkdir(parents=True)
    a, b = logs / "a.mcap", logs / "b.mcap"
    for p in (a, b, logs / "annotations" / "a.annot.mcap", logs / "c.mcap.partial"):
        p.write_bytes(b"x")
    (tmp_path / "empty").mkdir()
    found, problems = find_logs(
        [
            str(logs),  # a folder: *.mcap, sidecars and unfinished files skipped
            str(a),  # named again: once
            str(tmp_path / "logs" / "*.mcap"),  # a glob
            str(tmp_path / "missing.mcap"),
            str(tmp_path / "empty"),
            str(tmp_path / "nothing" / "*.mcap"),
        ]
    )
    assert found == [a, b]
    assert problems == [
        f"{tmp_path}/missing.mcap: no such file or directory; check the path",
        f"{tmp_path}/empty: directory holds no .mcap file; check the path",
        f"{tmp_path}/nothing/*.mcap: no file matches this pattern; check the path",
    ]


def test_recorded_paths_are_relative_under_the_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert recorded(tmp_path / "runs" / "r") == Path("runs/r")
    assert recorded("runs/r") == Path("runs/r")
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "a.mcap").write_bytes(b"x")
    assert find_logs([str(tmp_path / "logs")]) == ([Path("logs/a.mcap")], [])
    outside = Path(os.path.dirname(tmp_path)) / "elsewhere"
    assert recorded(outside) == outside
