"""dualres-export: sample content, split, variants, manifest/shard consistency, bad input."""

from __future__ import annotations

import errno
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.ipc as ipc
import pytest
from exportsynth import SIZE, gaze_track, write_annotated_log, write_logs

from dualres.data.errors import ContractError, DualresError, UsageError
from dualres.data.io.episode import load_episode
from dualres.data.labels.sidecar import sidecar_path
from dualres.data.shards import columns as S
from dualres.data.shards import files as sh
from dualres.data.shards.manifest import MANIFEST_NAME, load_manifest
from dualres.export import export as ex
from dualres.export.cli_export import main


def table(out: Path, shard: dict) -> dict[str, list]:
    with open(out / shard["path"], "rb") as f:
        return ipc.open_file(f).read_all().to_pydict()


def rows_of(out: Path) -> dict[str, list]:
    manifest = load_manifest(out).to_json()
    merged: dict[str, list] = {}
    for shard in manifest["shards"]:
        for k, v in table(out, shard).items():
            merged.setdefault(k, []).extend(v)
    return merged


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], Path]:
    root = tmp_path_factory.mktemp("export")
    logs = write_logs(root / "logs", 3, steps=12)
    summary = ex.run_export(
        logs, root / "shards", ex.ExportConfig(val_fraction=0.34), progress=False
    )
    assert summary.exported == 3
    return logs, root / "shards"


def test_manifest_and_shards_agree(exported: tuple[list[Path], Path]) -> None:
    logs, out = exported
    manifest = load_manifest(out).to_json()
    assert sh.verify(out) == []
    assert manifest["variant"] == "dual"
    assert manifest["rows"]["total"] == sum(s["rows"] for s in manifest["shards"]) == 3 * 11
    assert manifest["dropped"]["last_step"] == 3
    assert sorted(p.name for p in (out / sh.DATA_DIR).iterdir()) == sorted(
        Path(s["path"]).name for s in manifest["shards"]
    )
    assert set(manifest["columns"][S.FOVEA]["shape"]) == {6, 120, 142}
    assert manifest["geometry"]["fovea_size"] == [142, 120]
    assert manifest["labels"]["threshold_m_per_step"] == 0.005
    assert manifest["labels"]["gmm"]["means"] == [0.002, 0.01]
    for episode, log in zip(manifest["episodes"], logs, strict=True):
        assert episode["log"] == str(log) and len(episode["log_sha256"]) == 64
    assert len(manifest["action_mean"]) == len(manifest["action_std"]) == 6
    assert not (out.parent / "shards.partial").exists()


def test_split_is_by_episode_and_reproducible(exported: tuple[list[Path], Path]) -> None:
    _, out = exported
    manifest = load_manifest(out).to_json()
    train, val = set(manifest["split"]["train"]), set(manifest["split"]["val"])
    assert len(val) == 1 and len(train) == 2 and not train & val
    for shard in manifest["shards"]:
        episodes = set(table(out, shard)[S.EPISODE])
        assert episodes == {shard["episode"]}
        assert shard["split"] == ("val" if shard["episode"] in val else "train")
    names = [f"ep{i:03d}" for i in range(40)]
    split = ex.assign_splits(names, 0.1, seed=7)
    assert split == ex.assign_splits(list(reversed(names)), 0.1, seed=7)
    assert sum(s == "val" for s in split.values()) == 4
    assert split != ex.assign_splits(names, 0.1, seed=8)
    assert ex.assign_splits(["a"], 0.5, 0) == {"a": "train"}


def test_samples_hold_crops_actions_and_labels(exported: tuple[list[Path], Path]) -> None:
    logs, out = exported
    rows = rows_of(out)
    ep = load_episode(logs[0])
    track = gaze_track(12)
    with ep.frames() as frames:
        for i, (episode, step) in enumerate(zip(rows[S.EPISODE], rows[S.STEP], strict=True)):
            if episode != "ep00" or step not in (0, 6):
                continue
            left, right = frames[step]
            fovea = np.frombuffer(rows[S.FOVEA][i], np.uint8).reshape(6, 120, 142)
            for k, img in enumerate((left, right)):
                gx, gy = track[step, 2 * k : 2 * k + 2]
                x0 = min(max(math.floor(gx) - 71, 0), SIZE[0] - 142)  # by hand
                y0 = min(max(math.floor(gy) - 60, 0), SIZE[1] - 120)
                assert rows[S.FOVEA_ORIGIN][i][2 * k : 2 * k + 2] == [x0, y0]
                expected = img[y0 : y0 + 120, x0 : x0 + 142].transpose(2, 0, 1)
                assert np.array_equal(fovea[3 * k : 3 * k + 3], expected)
            periphery = np.frombuffer(rows[S.PERIPHERY][i], np.uint8).reshape(6, 72, 128)
            from dualres.data.vision.image import periphery as resize

            assert np.array_equal(periphery[3:], resize(right).transpose(2, 0, 1))
            gaze = np.array(rows[S.GAZE][i])
            assert np.allclose(gaze[:2], 2 * track[step, :2] / np.array(SIZE) - 1, atol=1e-6)
            assert np.allclose(rows[S.GAZE_PX][i], track[step], atol=1e-4)
            action = np.array(rows[S.ACTION][i])
            assert np.allclose(
                action[:3], ep.ee_position[step + 1] - ep.ee_position[step], atol=1e-6
            )
            assert abs(action[5] - 0.01) < 0.002 and np.allclose(action[3:5], 0, atol=1e-6)
            assert rows[S.PROPRIO][i][:3] == pytest.approx(list(ep.ee_position[step]))
            assert rows[S.LOG_TIME_NS][i] == int(ep.t_ns[step])
    steps = [s for e, s in zip(rows[S.EPISODE], rows[S.STEP], strict=True) if e == "ep00"]
    assert steps == list(range(11))  # the last step (no action) is dropped
    labelled = {
        s: (f, r, n)
        for e, s, f, r, n in zip(
            rows[S.EPISODE],
            rows[S.STEP],
            rows[S.IS_FAILURE],
            rows[S.IS_RECOVERY],
            rows[S.RECOVERY_STEPS_LEFT],
            strict=True,
        )
        if e == "ep00"
    }
    assert labelled[5] == (True, False, 2) and labelled[6] == (True, False, 2)  # failures kept
    assert labelled[7] == (False, True, 0) and labelled[4] == (False, False, 0)


def test_blinks_hold_the_gaze_for_a_bounded_time(tmp_path: Path) -> None:
    log = write_annotated_log(tmp_path / "blink.mcap", 12, blink_steps=(0, 3, 6, 7, 8, 9))
    summary = ex.run_export(
        [log], tmp_path / "out", ex.ExportConfig(max_gaze_hold_steps=3), progress=False
    )
    manifest = summary.manifest.to_json()
    assert manifest["dropped"]["gaze_invalid"] == 2  # step 0 (nothing to hold) and step 9
    rows = rows_of(tmp_path / "out")
    held = dict(zip(rows[S.STEP], rows[S.GAZE_HELD], strict=True))
    assert sorted(held) == [1, 2, 3, 4, 5, 6, 7, 8, 10]
    assert [s for s, h in held.items() if h] == [3, 6, 7, 8]
    gaze = dict(zip(rows[S.STEP], rows[S.GAZE_PX], strict=True))
    assert gaze[8] == gaze[5]  # held from the last valid step
    assert manifest["episodes"][0]["gaze_held_steps"] == 4


@pytest.mark.parametrize(
    ("variant", "columns"),
    [
        ("dual", {S.PERIPHERY: (6, 72, 128), S.FOVEA: (6, 120, 142)}),
        ("periphery", {S.PERIPHERY: (6, 72, 128)}),
        ("half", {}),  # the log's JPEG bytes, as full: decoded to 640x360 on read
        ("mono", {S.PERIPHERY: (3, 72, 128), S.FOVEA: (3, 120, 142)}),
        ("full", {}),
    ],
)
def test_each_variant_at_the_real_frame_size(
    tmp_path: Path, variant: str, columns: dict[str, tuple[int, ...]]
) -> None:
    log = write_annotated_log(
        tmp_path / "real.mcap",
        3,
        size=(1280, 720),
        gaze=np.array([[5.0, 700.0, 1275.0, 3.0]] * 3),
        failure=None,
        recovery=None,
    )
    out = tmp_path / variant
    summary = ex.run_export([log], out, ex.ExportConfig(variant=variant), progress=False)
    manifest = summary.manifest.to_json()
    assert manifest["variant"] == variant and manifest["rows"]["total"] == 2
    assert manifest["geometry"]["frame_size"] == [1280, 720]
    rows = rows_of(out)
    for name, shape in columns.items():
        assert manifest["columns"][name]["shape"] == list(shape)
        assert len(rows[name][0]) == int(np.prod(shape))
    image_columns = {S.PERIPHERY, S.FOVEA, S.HALF, *S.FULL_JPEG}
    assert image_columns & set(rows) == set(columns) | (
        set(S.FULL_JPEG) if variant in ("full", "half") else set()
    )
    if variant in ("full", "half"):
        with open(log, "rb"):
            pass
        with load_episode(log).frames() as frames:
            left, _ = frames.encoded(0)
        assert rows["full_left_jpeg"][0] == left.data  # the log's own bytes
    if variant in ("dual", "mono"):  # the border case at the real size
        assert rows[S.FOVEA_ORIGIN][0][:2] == [0, 600]
        if variant == "dual":
            assert rows[S.FOVEA_ORIGIN][0][2:] == [1138, 0]
    if variant == "periphery":
        reduced = tmp_path / "reduced"
        ex.run_export(
            [log], reduced, ex.ExportConfig(variant=variant, reduced_decode=True), progress=False
        )
        a = np.frombuffer(rows_of(reduced)[S.PERIPHERY][0], np.uint8).astype(int)
        b = np.frombuffer(rows[S.PERIPHERY][0], np.uint8).astype(int)
        assert a.shape == b.shape and np.abs(a - b).mean() < 4


def test_shards_read_with_pyarrow_and_pandas_without_dualres(
    exported: tuple[list[Path], Path],
) -> None:
    _, out = exported
    script = (
        "import sys, json; sys.modules['dualres'] = None\n"
        "import numpy as np, pyarrow as pa, pyarrow.ipc as ipc\n"
        f"root = {str(out)!r}\n"
        "m = json.load(open(root + '/manifest.json'))\n"
        "frames = [ipc.open_file(pa.memory_map(root + '/' + s['path'])).read_pandas()"
        " for s in m['shards']]\n"
        "import pandas as pd\n"
        "df = pd.concat(frames)\n"
        "shape = m['columns']['fovea']['shape']\n"
        "fovea = np.frombuffer(df['fovea'].iloc[0], np.uint8).reshape(shape)\n"
        "print(len(df), fovea.shape, df['action'].iloc[0].shape, df['episode'].nunique())\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=True
    )
    assert done.stdout.split() == ["33", "(6,", "120,", "142)", "(6,)", "3"]


# -- re-running, resuming, atomicity ----------------------------------------------------------
def test_rerun_is_up_to_date_and_a_different_export_needs_force(
    exported: tuple[list[Path], Path],
) -> None:
    logs, out = exported
    config = ex.ExportConfig(val_fraction=0.34)
    assert ex.run_export(logs, out, config, progress=False).up_to_date
    with pytest.raises(
        UsageError,
        match=r"holds a different export \(variant 'dual', 3 "
        r"episodes.*pass --force",
    ):
        ex.run_export(logs[:2], out, config, progress=False)
    before = load_manifest(out).to_json()
    assert before["rows"]["total"] == 33  # refused: nothing changed


def test_force_replaces_and_a_foreign_directory_is_refused(tmp_path: Path) -> None:
    logs = write_logs(tmp_path / "logs", 2, steps=5)
    out = tmp_path / "out"
    ex.run_export(logs, out, progress=False)
    summary = ex.run_export(logs[:1], out, force=True, progress=False)
    assert len(summary.manifest.episodes) == 1 and sh.verify(out) == []
    foreign = tmp_path / "home"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("precious")
    with pytest.raises(UsageError, match="holds no dualres export .*choose an empty or new"):
        ex.run_export(logs, foreign, force=True, progress=False)
    assert (foreign / "thesis.tex").read_text() == "precious"


def _fill_the_disk_at_batch(n: int, monkeypatch: pytest.MonkeyPatch) -> Any:
    """Make the ``n``-th shard batch written fail with ENOSPC; returns the real write."""
    real_write = sh.ShardWriter.write
    calls = {"n": 0}

    def full_disk(self: sh.ShardWriter, batch: object) -> None:
        calls["n"] += 1
        if calls["n"] == n:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_write(self, batch)  # type: ignore[arg-type]

    monkeypatch.setattr(sh.ShardWriter, "write", full_disk)
    return real_write


def test_a_failure_mid_export_leaves_the_previous_export_and_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    logs = write_logs(tmp_path / "logs", 3, steps=5)
    out = tmp_path / "out"
    ex.run_export(logs[:1], out, progress=False)
    previous = (out / MANIFEST_NAME).read_text()
    real_write = _fill_the_disk_at_batch(3, monkeypatch)  # the third log's first batch
    with pytest.raises(
        DualresError,
        match=r"no space left on device\); the previous export in "
        r".*out is untouched",
    ):
        ex.run_export(logs, out, force=True, progress=False)
    assert (out / MANIFEST_NAME).read_text() == previous
    assert sh.verify(out) == []
    monkeypatch.setattr(sh.ShardWriter, "write", real_write)
    summary = ex.run_export(logs, out, force=True, progress=False)
    assert summary.reused == 2 and summary.exported == 1
    assert len(summary.manifest.episodes) == 3 and sh.verify(out) == []
    assert not sh.partial_dir(out).exists()


def test_an_export_that_cannot_fit_is_refused_before_a_shard_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The logs' frames times the variant's pixel bytes per row against the free space of -o's
    disk: too little, and nothing is written (exit 2, one line naming both and the fixes); a
    resumed export counts only the logs still to do."""
    logs = write_logs(tmp_path / "logs", 3, steps=5)
    out = tmp_path / "out"
    per_row = ex.pixel_bytes_per_row(ex.ExportConfig())
    real = shutil.disk_usage

    def free_bytes(n: int) -> Any:
        def usage(path: object) -> Any:
            total, used, _ = real(path)  # type: ignore[arg-type]
            return shutil._ntuple_diskusage(total, used, n)  # type: ignore[attr-defined]

        return usage

    monkeypatch.setattr(ex.shutil, "disk_usage", free_bytes(2 * 5 * per_row))  # 2 logs' frames
    with pytest.raises(
        DualresError, match=r"not enough free space: 3 log\(s\) with 15 frames"
    ) as e:
        ex.run_export(logs, out, progress=False)
    assert e.value.exit_code == 2 and "export fewer logs" in str(e.value)
    assert not out.exists() and not sh.partial_dir(out).exists()
    summary = ex.run_export(logs[:2], out, progress=False)  # two logs fit
    assert summary.exported == 2
    # a full disk at the third log: the resumed run needs room for that one only
    monkeypatch.setattr(ex.shutil, "disk_usage", real)
    real_write = _fill_the_disk_at_batch(3, monkeypatch)
    with pytest.raises(DualresError, match="no space left on device"):
        ex.run_export(logs, out, force=True, progress=False)
    monkeypatch.setattr(sh.ShardWriter, "write", real_write)
    monkeypatch.setattr(ex.shutil, "disk_usage", free_bytes(5 * per_row))
    assert ex.run_export(logs, out, force=True, progress=False).reused == 2


def test_a_resume_redoes_episodes_whose_done_records_cannot_be_read(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    logs = write_logs(tmp_path / "logs", 3, steps=5)
    out = tmp_path / "out"
    real_write = _fill_the_disk_at_batch(3, monkeypatch)  # the third log's first batch
    with pytest.raises(DualresError, match="no space left on device"):
        ex.run_export(logs, out, progress=False)
    monkeypatch.setattr(sh.ShardWriter, "write", real_write)
    first, second = sorted((sh.partial_dir(out) / "done").glob("*.json"))
    first.write_text(first.read_text()[:40])  # cut short (records are not fsynced)
    old = json.loads(second.read_text())
    old["speed_threshold"] = old.pop("threshold_m_per_step")  # written before format 2
    second.write_text(json.dumps(old))
    summary = ex.run_export(logs, out, progress=False)
    assert summary.reused == 0 and summary.exported == 3
    assert len(summary.manifest.episodes) == 3 and sh.verify(out) == []


def test_publish_recovers_a_run_stopped_between_the_renames(tmp_path: Path) -> None:
    logs = write_logs(tmp_path / "logs", 1, steps=4)
    out = tmp_path / "out"
    ex.run_export(logs, out, progress=False)
    shutil.move(out, tmp_path / "out.old")  # as if killed between the two renames
    assert ex.run_export(logs, out, progress=False).up_to_date
    assert (out / MANIFEST_NAME).is_file()


def test_a_damaged_manifest_names_force_and_force_replaces_it(tmp_path: Path) -> None:
    logs = write_logs(tmp_path / "logs", 1, steps=5)
    out = tmp_path / "out"
    ex.run_export(logs, out, progress=False)
    doc = json.loads((out / MANIFEST_NAME).read_text())
    del doc["rows"]
    (out / MANIFEST_NAME).write_text(json.dumps(doc))
    with pytest.raises(ContractError, match=r"has no rows .*re-run dualres-export --force"):
        ex.run_export(logs, out, progress=False)
    summary = ex.run_export(logs, out, force=True, progress=False)  # what the message says
    assert summary.exported == 1 and sh.verify(out) == []


def test_shards_roll_over_at_the_size_bound(tmp_path: Path) -> None:
    logs = write_logs(tmp_path / "logs", 1, steps=30)
    config = ex.ExportConfig(max_shard_bytes=1 << 20, batch_bytes=1 << 19)
    summary = ex.run_export(logs, tmp_path / "out", config, progress=False)
    shards = summary.manifest.to_json()["shards"]
    assert len(shards) > 1
    assert all(s["bytes"] <= (1 << 20) + (1 << 19) for s in shards)
    assert sum(s["rows"] for s in shards) == 29 and sh.verify(tmp_path / "out") == []


def test_jobs_2_gives_the_same_samples(exported: tuple[list[Path], Path], tmp_path: Path) -> None:
    logs, out = exported
    summary = ex.run_export(
        logs, tmp_path / "out", ex.ExportConfig(val_fraction=0.34), jobs=2, progress=False
    )
    first = load_manifest(out).to_json()
    assert [s.sha256 for s in summary.manifest.shards] == [s["sha256"] for s in first["shards"]]
    assert summary.manifest.to_json()["split"] == first["split"]


# -- bad input --------------------------------------------------------------------------------
def test_a_log_without_sidecar_names_the_command(tmp_path: Path) -> None:
    log = write_annotated_log(tmp_path / "raw.mcap", 4, sidecar=False)
    with pytest.raises(
        UsageError,
        match=r"1 log\(s\) have no annotation sidecar: .*raw.mcap "
        r"\(expected .*raw.annot.mcap\); make them with "
        r"`dualres-annotate LOG...`",
    ):
        ex.run_export([log], tmp_path / "out", progress=False)


def test_a_stale_sidecar_is_refused_naming_both_files(tmp_path: Path) -> None:
    log = write_annotated_log(tmp_path / "ep.mcap", 6)
    sidecar = sidecar_path(log)
    keep = sidecar.read_bytes()
    write_annotated_log(tmp_path / "ep.mcap", 6, seed=5, sidecar=False)  # the log changed
    sidecar.write_bytes(keep)
    with pytest.raises(
        ContractError,
        match=r"ep.annot.mcap: stale annotation: made from a log "
        r"with sha256 .* but .*ep.mcap now has sha256 .*"
        r"re-run `dualres-annotate",
    ):
        ex.run_export([log], tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


def test_gaze_outside_the_frame_is_refused_or_treated_as_a_blink(tmp_path: Path) -> None:
    track = gaze_track(6)
    track[2, 0] = 400.0  # the 320x180 frame ends at x = 320
    log = write_annotated_log(tmp_path / "ep.mcap", 6, gaze=track)
    with pytest.raises(
        ContractError,
        match=r"ep.mcap: left gaze \(400.0, .*\) px is outside the "
        r"320x180 frame at step 2 \(t=200000000 ns; 1 such "
        r"steps\).*--gaze-outside invalid",
    ):
        ex.run_export([log], tmp_path / "out", progress=False)
    summary = ex.run_export(
        [log], tmp_path / "out", ex.ExportConfig(gaze_outside="invalid"), progress=False
    )
    episode = summary.manifest.to_json()["episodes"][0]
    assert episode["gaze_outside_steps"] == 1 and episode["gaze_held_steps"] == 1


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=r"val_fraction must be in \[0, 1\), got 1.5"):
        ex.ExportConfig(val_fraction=1.5)
    with pytest.raises(UsageError, match="unknown variant 'quad'; choose one of dual"):
        ex.ExportConfig(variant="quad")
    with pytest.raises(UsageError, match="missing.mcap: no such file or directory; check the path"):
        ex.run_export([tmp_path / "missing.mcap"], tmp_path / "out", progress=False)
    with pytest.raises(UsageError, match="empty: directory holds no .mcap file; check the path"):
        (tmp_path / "empty").mkdir()
        ex.run_export([tmp_path / "empty"], tmp_path / "out", progress=False)


def test_cli_reports_one_line_and_exit_codes(
    exported: tuple[list[Path], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    logs, _ = exported
    out = tmp_path / "cli"
    # the default 48 px fovea context does not fit these 320x180 frames: one line with the fix
    assert main([str(logs[0]), "-o", str(tmp_path / "m48"), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pass --fovea-margin 30 or less" in err
    no_margin = ["-q", "--fovea-margin", "0"]
    assert (
        main(
            [str(logs[0].parent)]  # a folder of logs, as validate and annotate take
            + ["-o", str(out), *no_margin, "--val-fraction", "0.5", "--variant", "mono"]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "variant mono" in printed
    assert json.loads((out / "manifest.json").read_text())["channels"] == 3
    assert main([str(logs[0]), "-o", str(out), *no_margin]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dualres-export: error: ") and err.count("\n") == 1
    assert main([str(logs[0]), "-o", str(out), *no_margin, "--force"]) == 0


# -- crops centred on the gaze, away from every edge ----------------------------------------------
def _interior_track(steps: int, size: tuple[int, int]) -> np.ndarray:
    """Gaze whose 142x120 window never touches an edge: left and right walk different ways."""
    width, height = size
    t = np.linspace(0.0, 1.0, steps)
    cx, cy = width / 2, height / 2
    # the window is clamped for x in [71, W - 71) and y in [60, H - 60); stay well inside
    reach_x, reach_y = 0.5 * (width / 2 - 71), 0.5 * (height / 2 - 60)
    left = np.stack([cx - reach_x + 2 * reach_x * t + 0.37, cy - reach_y + 2 * reach_y * t], 1)
    right = np.stack([cx + reach_x - 2 * reach_x * t, cy + reach_y - 2 * reach_y * t + 0.81], 1)
    return np.hstack([left, right])


@pytest.mark.parametrize("size", [SIZE, (1280, 720)])
def test_crops_are_centred_on_a_gaze_away_from_every_edge(
    tmp_path: Path, size: tuple[int, int]
) -> None:
    steps = 6 if size == SIZE else 3
    track = _interior_track(steps, size)
    fw, fh = 142, 120
    for x, y in track.reshape(-1, 2):  # the fixture itself: every window strictly inside
        x0, y0 = math.floor(x) - fw // 2, math.floor(y) - fh // 2
        assert 0 < x0 < size[0] - fw and 0 < y0 < size[1] - fh, (x, y)
    assert len({math.floor(y) for y in track[:, 1::2].ravel()}) > 2  # several rows, both eyes
    log = write_annotated_log(
        tmp_path / "centre.mcap", steps, size=size, gaze=track, failure=None, recovery=None
    )
    out = tmp_path / "out"
    ex.run_export([log], out, ex.ExportConfig(val_fraction=0.0), progress=False)
    rows = rows_of(out)
    assert sorted(rows[S.STEP]) == list(range(steps - 1))
    ep = load_episode(log)
    with ep.frames() as frames:
        for i, step in enumerate(rows[S.STEP]):
            fovea = np.frombuffer(rows[S.FOVEA][i], np.uint8).reshape(6, fh, fw)
            for k, img in enumerate(frames[step]):
                gx, gy = track[step, 2 * k : 2 * k + 2]
                # the gaze pixel lands on crop pixel (71, 60): no clamping anywhere here
                x0, y0 = math.floor(gx) - fw // 2, math.floor(gy) - fh // 2
                assert rows[S.FOVEA_ORIGIN][i][2 * k : 2 * k + 2] == [x0, y0], (step, k)
                expected = img[y0 : y0 + fh, x0 : x0 + fw].transpose(2, 0, 1)
                assert np.array_equal(fovea[3 * k : 3 * k + 3], expected), (step, k)
                # one row or column off is visibly different (the frames are gradients)
                for dx, dy in ((0, 1), (0, -1), (1, 0), (-1, 0)):
                    shifted = img[y0 + dy : y0 + dy + fh, x0 + dx : x0 + dx + fw]
                    assert not np.array_equal(fovea[3 * k : 3 * k + 3], shifted.transpose(2, 0, 1))
            assert np.allclose(rows[S.GAZE_PX][i], track[step], atol=1e-4)
