"""The dataloader: zero-copy views, per-network columns, labels, workers."""

from __future__ import annotations

import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "annotate"))
from exportsynth import write_annotated_log, write_logs  # noqa: E402

from dualres.data.errors import ContractError, UsageError  # noqa: E402
from dualres.data.io.episode import load_episode  # noqa: E402
from dualres.data.shards import columns as S  # noqa: E402
from dualres.data.shards import files as sh  # noqa: E402
from dualres.data.shards.dataset import ShardDataset  # noqa: E402
from dualres.data.shards.manifest import load_manifest  # noqa: E402
from dualres.data.shards.variants import VARIANTS, Variant, VariantName  # noqa: E402
from dualres.data.vision.image import decode_jpeg  # noqa: E402
from dualres.export.export import ExportConfig, run_export  # noqa: E402


@pytest.fixture(scope="module")
def shards(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("dataset")
    logs = write_logs(root / "logs", 3, steps=12)
    run_export(
        logs, root / "shards", ExportConfig(val_fraction=0.34, batch_bytes=1 << 20), progress=False
    )
    return root / "shards"


def test_samples_match_the_shards(shards: Path) -> None:
    manifest = load_manifest(shards).to_json()
    train = ShardDataset(shards, "train")
    val = ShardDataset(shards, "val")
    assert len(train) == manifest["rows"]["train"] and len(val) == manifest["rows"]["val"]
    assert len(ShardDataset(shards, "all")) == manifest["rows"]["total"]
    sample = train[0]
    assert sample[S.PERIPHERY].shape == (6, 72, 128) and sample[S.PERIPHERY].dtype == torch.uint8
    assert sample[S.FOVEA].shape == (6, 120, 142)
    assert sample[S.ACTION].shape == (6,) and sample[S.ACTION].dtype == torch.float32
    assert sample[S.IS_FAILURE].dtype == torch.bool and S.EPISODE not in sample
    val_episodes = {int(val[i][S.EPISODE_INDEX]) for i in range(len(val))}
    train_episodes = {int(train[i][S.EPISODE_INDEX]) for i in range(len(train))}
    assert not val_episodes & train_episodes
    named = ShardDataset(shards, "val", columns=[S.EPISODE, S.STEP])
    assert named[0][S.EPISODE] == manifest["split"]["val"][0]
    assert set(named[0]) == {S.EPISODE, S.STEP}


def test_images_are_zero_copy_views_of_the_mapping(shards: Path) -> None:
    ds = ShardDataset(shards, "train", columns=[S.FOVEA, S.STEP])
    tensor = ds[3][S.FOVEA]
    mapped = ds._mapped
    assert mapped is not None
    starts = [base for base in mapped.bases]
    sizes = [len(m) for m in mapped.maps]
    assert any(b <= tensor.data_ptr() < b + n for b, n in zip(starts, sizes, strict=True))
    tensor += 0  # writable (copy-on-write pages): the shard file never changes
    assert sh.verify(shards) == []


def test_a_peripheral_view_never_touches_fovea_bytes(shards: Path) -> None:
    ds = ShardDataset(shards, "train", columns=[S.PERIPHERY, S.ACTION, S.IS_FAST])
    assert set(ds[0]) == {S.PERIPHERY, S.ACTION, S.IS_FAST}
    assert all(set(v.images) == {S.PERIPHERY} for v in ds._views.values())  # no fovea view made
    fovea = ShardDataset(shards, "train", columns=[S.FOVEA])
    assert len(fovea) == len(ds) and set(fovea[0]) == {S.FOVEA}
    with pytest.raises(
        UsageError,
        match=r"no column 'half' in this dual export; available: "
        r"periphery, fovea",
    ):
        ShardDataset(shards, columns=["half"])
    with pytest.raises(UsageError, match="split must be one of"):
        ShardDataset(shards, split="test")
    with pytest.raises(UsageError, match="a dual export keeps no frames, only periphery, fovea"):
        ds.frames(0)


def test_exclude_failure_and_labels(shards: Path) -> None:
    ds = ShardDataset(shards, "all")
    policy = ShardDataset(shards, "all", exclude_failure=True)
    failures = int(ds.labels(S.IS_FAILURE).sum())
    assert failures == 3 * 2 and len(policy) == len(ds) - failures
    assert not policy.labels(S.IS_FAILURE).any()
    assert np.array_equal(
        policy.labels(S.STEP), [int(policy[i][S.STEP]) for i in range(len(policy))]
    )


def test_dataloader_with_workers_gives_the_same_batches(shards: Path) -> None:
    ds = ShardDataset(shards, "train", columns=[S.PERIPHERY, S.ACTION, S.STEP])
    plain = [b for b in DataLoader(ds, batch_size=8)]
    workers = [b for b in DataLoader(pickle.loads(pickle.dumps(ds)), batch_size=8, num_workers=2)]
    assert len(plain) == len(workers)
    for a, b in zip(plain, workers, strict=True):
        assert a[S.PERIPHERY].shape[1:] == (6, 72, 128)
        assert torch.equal(a[S.PERIPHERY], b[S.PERIPHERY]) and torch.equal(a[S.STEP], b[S.STEP])


def test_full_variant_decodes_the_jpeg_frames(tmp_path: Path) -> None:
    log = write_annotated_log(tmp_path / "ep.mcap", 3, failure=None, recovery=None)
    run_export(
        [log], tmp_path / "full", ExportConfig(variant="full", val_fraction=0.0), progress=False
    )
    run_export(
        [log], tmp_path / "half", ExportConfig(variant="half", val_fraction=0.0), progress=False
    )
    dataset = ShardDataset(tmp_path / "full", columns=[S.FULL, S.GAZE])
    full = dataset[0]
    assert full[S.FULL].shape == (6, 180, 320) and full[S.FULL].dtype == torch.uint8
    with load_episode(log).frames() as frames:
        left, right = frames.encoded(
            int(ShardDataset(tmp_path / "full", columns=[S.STEP])[0][S.STEP])
        )
    rgb = [decode_jpeg(image.data) for image in (left, right)]  # RGB, as the networks see it
    assert np.array_equal(full[S.FULL].numpy(), np.concatenate([f.transpose(2, 0, 1) for f in rgb]))
    assert all(f.flags.c_contiguous for f in dataset.frames(0))
    half = ShardDataset(tmp_path / "half", columns=[S.HALF])[1]
    assert half[S.HALF].shape == (6, 360, 640)


# the layout a half export had when it stored its 640x360 frames as pixels
PIXELS_HALF = Variant(VariantName.HALF, ("left", "right"), ((S.HALF, S.HALF_SIZE),))


@pytest.mark.parametrize("reduced_decode", [False, True])
def test_the_half_variant_reads_the_pixels_an_export_of_pixels_stored(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, reduced_decode: bool
) -> None:
    """The half variant keeps the JPEG bytes and decodes them on read: every row's ``half``
    tensor is, byte for byte, what the export stored when it kept the 640x360 frames as pixels
    (an exact decode and INTER_AREA, or with --reduced-decode libjpeg's 1/2-size decode)."""
    log = write_annotated_log(
        tmp_path / "ep.mcap", 4, size=(1280, 720), failure=None, recovery=None
    )
    config = ExportConfig(variant="half", val_fraction=0.0, reduced_decode=reduced_decode)
    with monkeypatch.context() as m:
        m.setitem(VARIANTS, VariantName.HALF, PIXELS_HALF)
        run_export([log], tmp_path / "pixels", config, progress=False)
        pixels = ShardDataset(tmp_path / "pixels", columns=[S.HALF, S.STEP])
        stored = [
            (int(r[S.STEP]), r[S.HALF].clone()) for r in map(pixels.__getitem__, range(len(pixels)))
        ]
    run_export([log], tmp_path / "jpeg", config, progress=False)
    jpeg = ShardDataset(tmp_path / "jpeg", columns=[S.HALF, S.STEP])
    assert load_manifest(tmp_path / "jpeg").columns[S.FULL_JPEG[0]]["dtype"] == "jpeg"
    assert jpeg.jpeg_reduce == (2 if reduced_decode else 1) and len(jpeg) == len(stored) > 0
    for i, (step, half) in enumerate(stored):
        assert int(jpeg[i][S.STEP]) == step
        assert jpeg[i][S.HALF].shape == (6, 360, 640) and jpeg[i][S.HALF].dtype == torch.uint8
        assert torch.equal(jpeg[i][S.HALF], half), f"row {i}"


def test_a_half_export_of_stored_pixels_asks_to_be_exported_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log = write_annotated_log(tmp_path / "ep.mcap", 3, failure=None, recovery=None)
    with monkeypatch.context() as m:
        m.setitem(VARIANTS, VariantName.HALF, PIXELS_HALF)
        run_export([log], tmp_path / "half", ExportConfig(variant="half"), progress=False)
    with pytest.raises(
        ContractError,
        match=r"half export without the frames' JPEG columns .*"
        r"export the logs again with dualres-export --variant half",
    ):
        ShardDataset(tmp_path / "half", columns=[S.HALF])


def test_gripper_state_is_the_previous_command_of_the_episode(shards: Path) -> None:
    ds = ShardDataset(shards, "all", columns=[S.GRIPPER, S.GRIPPER_STATE, S.STEP, S.EPISODE])
    assert S.GRIPPER_STATE not in ShardDataset(shards, "all").columns, "asked for by name"
    rows = [ds[i] for i in range(len(ds))]
    assert any(float(r[S.GRIPPER]) == 1.0 for r in rows), "the logs close the gripper"
    for before, row in zip([None, *rows], rows, strict=False):
        same = before is not None and before[S.EPISODE] == row[S.EPISODE]
        expected = float(before[S.GRIPPER]) if same else 0.0  # open at an episode's first step
        assert float(row[S.GRIPPER_STATE]) == expected, (row[S.EPISODE], int(row[S.STEP]))
    assert np.array_equal(ds.labels(S.GRIPPER_STATE), [float(r[S.GRIPPER_STATE]) for r in rows])


def test_a_split_is_checked_and_indexed_once_per_process_until_its_files_change(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A training opens a split once per column set and network: the second dataset of the same
    files reuses the first one's check and index (the same rows, labels and samples as a dataset
    read afresh); a shard rewritten since is checked and read again."""
    import dualres.data.shards.dataset as ds_module

    logs = write_logs(tmp_path / "logs", 3, steps=8)
    out = tmp_path / "shards"
    run_export(logs, out, ExportConfig(val_fraction=0.34, batch_bytes=1 << 20), progress=False)
    checks: list[int] = []
    real_check = sh.check_shards

    def counting(*args: object, **kwargs: object) -> None:
        checks.append(1)
        real_check(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(ds_module.sh, "check_shards", counting)
    first = ShardDataset(out, "train")
    second = ShardDataset(out, "train", columns=[S.STEP, S.IS_FAST], exclude_failure=True)
    assert len(checks) == 1
    monkeypatch.setattr(ds_module, "_INDEXES", {})
    fresh = ShardDataset(out, "train")
    assert len(checks) == 2 and len(first) == len(fresh)
    for name, column in fresh.small.items():
        assert np.array_equal(first.small[name], column), name
    for i in (0, len(fresh) - 1):
        for name, value in fresh[i].items():
            assert torch.equal(first[i][name], value), name
    assert len(second) == int((~fresh.small[S.IS_FAILURE].astype(bool)).sum())
    shard = out / load_manifest(out).shards_in("train")[0].path
    shard.write_bytes(shard.read_bytes())  # the same bytes, written again: a new mtime
    ShardDataset(out, "train")
    assert len(checks) == 3
