"""Bad input to the LeRobot bridge: one line each, the documented exit code, nothing half-written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from lerobot_synth import write_aloha_dataset, write_logs

from dualres.export import cli_export
from dualres.lerobot import cli_import

REPO = Path(__file__).resolve().parents[2]
ALOHA_MAP = str(REPO / "docs/lerobot-av-aloha.toml")


def _import(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    code = cli_import.main(["lerobot", *argv, "-q"])
    return code, capsys.readouterr().err.strip().splitlines()


def _nothing_written(out: Path) -> None:
    assert not out.exists()
    assert not out.with_name(out.name + ".partial").exists()


def test_a_folder_that_is_not_a_dataset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "notads").mkdir()
    code, err = _import([str(tmp_path / "notads"), "-o", str(tmp_path / "logs")], capsys)
    assert code == 2 and len(err) == 1
    assert "not a LeRobot dataset (no meta/info.json)" in err[0]
    _nothing_written(tmp_path / "logs")


def test_an_unsupported_codebase_version(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = write_aloha_dataset(tmp_path / "ds", lengths=(4,))
    info = json.loads((ds / "meta/info.json").read_text())
    info["codebase_version"] = "v1.6"
    (ds / "meta/info.json").write_text(json.dumps(info))
    code, err = _import([str(ds), "-o", str(tmp_path / "logs"), "--map", ALOHA_MAP], capsys)
    assert code == 2 and len(err) == 1
    assert "codebase_version 'v1.6' is not supported; dualres reads v2.1, v3.0" in err[0]
    _nothing_written(tmp_path / "logs")


def test_a_map_naming_a_missing_feature(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ds = write_aloha_dataset(tmp_path / "ds", lengths=(4,), gaze=False)  # no left_eye/right_eye
    code, err = _import([str(ds), "-o", str(tmp_path / "logs"), "--map", ALOHA_MAP], capsys)
    assert code == 2 and len(err) == 1
    assert "gaze_left = 'left_eye' is not a feature of the dataset" in err[0]
    assert "fix the feature map" in err[0]
    _nothing_written(tmp_path / "logs")


def test_a_foreign_dataset_without_a_map(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = write_aloha_dataset(tmp_path / "ds", lengths=(4,))
    code, err = _import([str(ds), "-o", str(tmp_path / "logs")], capsys)
    assert code == 2 and len(err) == 1 and "pass --map FILE" in err[0]


def test_a_bad_map_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ds = write_aloha_dataset(tmp_path / "ds", lengths=(4,))
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[features]\nleft_image = "a"\nright_image = "b"\nee_pose = "c"\ngripper = "d"\n'
        '[options.ee_pose]\nlayout = "euler"\n'
    )
    code, err = _import([str(ds), "-o", str(tmp_path / "logs"), "--map", str(bad)], capsys)
    assert code == 2 and len(err) == 1
    assert "layout = 'euler'; choose one of xyz_qxyzw, xyz_qwxyz, matrix4x4" in err[0]


def test_a_truncated_video_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = write_aloha_dataset(tmp_path / "ds", lengths=(6, 6))
    video = ds / "videos/observation.images.zed_cam_right/chunk-000/file-000.mp4"
    video.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    out = tmp_path / "logs"
    code, err = _import([str(ds), "-o", str(out), "--map", ALOHA_MAP], capsys)
    assert code == 1 and len(err) == 1, err
    assert str(video) in err[0] and ("truncated" in err[0])
    _nothing_written(out)


def test_an_import_keeps_a_folder_that_is_not_its_own(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = write_aloha_dataset(tmp_path / "ds", lengths=(4,))
    out = tmp_path / "logs"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    code, err = _import([str(ds), "-o", str(out), "--map", ALOHA_MAP, "--force"], capsys)
    assert code == 2 and "holds no dualres-import output" in err[0]
    assert (out / "mine.txt").read_text() == "keep"


def test_an_export_that_fails_leaves_the_previous_dataset(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    logs = write_logs(tmp_path / "logs", 1, steps=6)
    out = tmp_path / "ds"
    assert cli_export.main([str(logs[0]), "--format", "lerobot", "-o", str(out), "-q"]) == 0
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    bad = tmp_path / "logs" / "ep01.mcap"
    bad.write_bytes(b"not an mcap file")
    (tmp_path / "logs/annotations/ep01.annot.mcap").write_bytes(
        (tmp_path / "logs/annotations/ep00.annot.mcap").read_bytes()
    )
    argv = [str(logs[0]), str(bad), "--format", "lerobot", "-o", str(out), "-q", "--force"]
    code = cli_export.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and str(bad) in err[0]
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    assert not (tmp_path / "ds.partial").exists()
