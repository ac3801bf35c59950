"""dualres-validate: tables, --json, directories and globs, exit codes 0/1/2."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from logfactory import write_log, write_ros2_bag, zed_toml

from dualres.data.validate.logs import validate_path
from dualres.validate.cli_validate import main


def test_good_log_passes_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_log(tmp_path / "ep.mcap")
    assert main([str(path), str(path)]) == 0
    out = capsys.readouterr().out
    assert out.splitlines() == [
        f"{path}  OK  (contract 1.0, 10 steps, 1.0 s, 9 topics)",
        "1 log(s): 1 passed, 0 with problems, 0 unreadable",
    ]


def test_good_log_passes_with_a_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_log(tmp_path / "ep.mcap")
    assert main([str(path), "--tables"]) == 0
    out = capsys.readouterr().out
    assert f"{path}  OK  (contract 1.0, 10 steps, 1.0 s)" in out
    for check in (
        "required topics",
        "timestamps monotonic",
        "gaps > 1.5 steps",
        "stereo pairing",
        "gaze",
        "images decodable",
        "calibration",
        "contract version",
    ):
        assert f"  {check} " in out
    assert re.search(r"\n  /camera/left/image +foxglove\.CompressedImage +10 +10\.0\n", out)
    assert "1 log(s): 1 passed, 0 with problems, 0 unreadable" in out


def test_exit_codes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = write_log(tmp_path / "good.mcap")
    bad = write_log(tmp_path / "bad.mcap", pose=False)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert main([str(good)]) == 0
    assert main([str(good), str(bad)]) == 1
    assert main([str(good), str(bad), str(empty)]) == 2
    assert main([str(tmp_path / "missing.mcap")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err


def test_warnings_pass_unless_strict(tmp_path: Path) -> None:
    path = write_log(tmp_path / "ep.mcap", steps=10, skip_steps=(4, 5), drop_left=(7,))
    report = validate_path(path)
    assert report.status == "warn" and report.exit_code() == 0
    assert any("gap(s) in the stereo frames, first after step 3" in w for w in report.warnings)
    assert any("1 right frame(s) without a partner" in w for w in report.warnings)
    assert main([str(path)]) == 0
    assert main([str(path), "--strict"]) == 1


def test_json_directory_and_glob(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    logs = tmp_path / "logs"
    write_log(logs / "a.mcap")
    write_log(logs / "sub" / "b.mcap", gaze_xy=(999.0, 1.0))
    (logs / "annotations").mkdir()
    (logs / "annotations" / "a.annot.mcap").write_bytes(b"")  # sidecars are skipped
    assert main([str(logs), "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert [Path(r["path"]).name for r in doc["logs"]] == ["a.mcap", "b.mcap"]
    assert (doc["passed"], doc["with_problems"], doc["unreadable"], doc["exit_code"]) == (
        1,
        1,
        0,
        1,
    )
    assert doc["logs"][1]["status"] == "fail" and "outside" in doc["logs"][1]["problems"][0]
    rows = {r["topic"]: r for r in doc["logs"][0]["topics"]}
    assert rows["/gaze"]["messages"] == 30 and rows["/camera/left/calibration"]["rate_hz"] is None
    assert main([str(logs / "*.mcap"), "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["logs"]) == 1
    assert main([str(logs / "nothing*.mcap")]) == 2
    assert "no file matches this pattern" in capsys.readouterr().out


def test_ros2_bag_needs_and_takes_a_topic_map(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = write_ros2_bag(tmp_path / "bag.mcap", steps=4)
    assert main([str(bag)]) == 1
    assert "write a topic map TOML" in capsys.readouterr().out
    assert main([str(bag), "--topics", str(zed_toml(tmp_path / "zed.toml"))]) == 0


def test_bad_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_log(tmp_path / "ep.mcap")
    bad_map = tmp_path / "map.toml"
    bad_map.write_text("[topics]\nleft_eye = '/x'\n")
    assert main([str(path), "--topics", str(bad_map)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dualres-validate: error: ") and "unknown role 'left_eye'" in err
    assert main([str(path), "--sample-frames", "-1"]) == 2
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == 2


def test_console_entry_point_exit_code(tmp_path: Path) -> None:
    good = write_log(tmp_path / "good.mcap")
    bad = write_log(tmp_path / "bad.mcap", gripper=False)
    proc = subprocess.run(
        [sys.executable, "-m", "dualres.validate.cli_validate", str(good), str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1, proc.stderr
    assert "missing required topic for gripper" in proc.stdout
    assert "Traceback" not in proc.stderr


def test_backwards_and_duplicate_times(tmp_path: Path) -> None:
    from logfactory import STEP_NS, T0_NS, calibrations, frame

    from dualres.data.contract import EpisodeMetadata
    from dualres.data.io.writer import LogWriter

    path = tmp_path / "ep.mcap"
    order = [0, 1, 3, 2, 4, 4]  # frame 3 written before frame 2; frame 4 twice
    with LogWriter(path, EpisodeMetadata(), *calibrations(), start_time_ns=T0_NS) as log:
        for i in order:
            t = T0_NS + i * STEP_NS
            log.write_frame("left", t, frame(i))
        for i in range(5):
            t = T0_NS + i * STEP_NS
            log.write_frame("right", t, frame(i, "right"))
            log.write_ee_pose(t, (0, 0, 0), (0, 0, 0, 1))
            log.write_gripper(t, 0.0)
            log.write_gaze(t, (5, 5), True, (5, 5), True)
    report = validate_path(path)
    assert report.exit_code() == 1
    assert (
        f"{path}: topic '/camera/left/image': 1 log times go backwards, first at "
        f"t={T0_NS + 2 * STEP_NS} ns after t={T0_NS + 3 * STEP_NS} ns; fix the recorder's clock "
        "(dualres reads in log-time order)"
    ) in report.problems
    assert any("1 duplicate log times, first at" in w for w in report.warnings)


def test_topic_map_identity_survives_pickling() -> None:
    import pickle

    from dualres.data.io.topic_map import NATIVE

    assert pickle.loads(pickle.dumps(NATIVE)).is_native


def test_missing_folder_says_not_found(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = write_log(tmp_path / "good.mcap")
    assert main([str(good), str(tmp_path / "logs")]) == 2
    out = capsys.readouterr().out
    assert f"{tmp_path / 'logs'}: no such file or directory; check the path" in out
    assert out.strip().splitlines()[-1] == (
        "2 log(s): 1 passed, 0 with problems, 0 unreadable, 1 not found"
    )
    assert main([str(tmp_path / "logs"), "--json"]) == 2
    doc = json.loads(capsys.readouterr().out)
    assert (doc["unreadable"], doc["not_found"]) == (0, 1)


def test_no_progress_bar_off_a_terminal(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    logs = [str(write_log(tmp_path / f"{i}.mcap")) for i in range(3)]
    assert main(logs) == 0
    captured = capsys.readouterr()
    assert "validating" not in captured.err and "\r" not in captured.err
    assert captured.out.strip().splitlines()[-1].startswith("3 log(s): 3 passed")
