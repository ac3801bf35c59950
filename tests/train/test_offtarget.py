"""Off-target crops for the gripper network (dualres.train.offtarget): which rows are swapped,
for which crop, with which label; the trainer's use of them and the report."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from train_fixtures import synthetic_source, tiny_config

from dualres.data.errors import UsageError
from dualres.data.shards import columns as S
from dualres.data.vision.gaze import StereoGaze
from dualres.train import offtarget as ot
from dualres.train import trainer
from dualres.train.data import DictDataset


def test_previous_command_is_the_step_before_in_the_same_episode() -> None:
    episode = np.array([1, 0, 0, 1, 0, 1])
    step = np.array([0, 2, 0, 1, 1, 2])
    gripper = np.array([1, 1, 0, 0, 1, 1], np.float32)
    # episode 0 in step order: rows 2 (0), 4 (1), 1 (1); episode 1: rows 0 (1), 3 (0), 5 (1)
    assert ot.previous_command(episode, step, gripper).tolist() == [0, 1, 0, 1, 0, 0]


def test_donors_are_far_rows_of_the_same_episode() -> None:
    episode = np.array([0, 0, 0, 1])
    packed = np.array([[0, 0, 0, 0], [100, 0, 100, 0], [300, 0, 300, 0], [300, 0, 300, 0]])
    donors = ot.donor_rows(episode, StereoGaze.from_packed(packed, (1280, 720)), min_px=142.0)
    assert [d.tolist() for d in donors] == [[2], [2], [0, 1], []]
    # the mean of both eyes: one eye 200 px away, the other 0 -> 100 px, not a donor
    one_eye = StereoGaze.from_packed(np.array([[0, 0, 0, 0], [200, 0, 0, 0]]), (1280, 720))
    both = ot.donor_rows(np.zeros(2, int), one_eye, min_px=142.0)
    assert [d.tolist() for d in both] == [[], []]


def _rows(n: int = 6) -> DictDataset:
    fovea = torch.arange(n, dtype=torch.uint8).reshape(n, 1, 1, 1).expand(n, 2, 3, 3).clone()
    return DictDataset({S.FOVEA: fovea, S.GRIPPER: torch.ones(n)})


def test_open_rows_get_a_donor_crop_and_the_label_open() -> None:
    ds = _rows()
    donors = [
        np.array([5]),
        np.array([4]),
        np.zeros(0, np.int64),
        np.array([0]),
        np.array([1]),
        np.array([0]),
    ]
    previous = np.array([0, 1, 0, 0, 1, 0], np.float32)
    swapped = ot.OffTargetFovea(
        ds, fraction=1.0, seed=0, donors=donors, previous=previous, fixed=True
    )
    got = [swapped[i] for i in range(6)]
    assert [int(r[S.FOVEA][0, 0, 0]) for r in got] == [5, 1, 2, 0, 4, 0]  # 1, 4: closed; 2: none
    assert [float(r[S.GRIPPER]) for r in got] == [0, 1, 1, 0, 1, 0]
    assert [swapped.donor(i) for i in range(6)] == [5, None, None, 0, None, 0]
    none = ot.OffTargetFovea(ds, fraction=0.0, seed=0, donors=donors, previous=previous)
    assert all(none.donor(i) is None for i in range(6))


def test_training_reads_draw_from_a_stream_each_epoch_restarts() -> None:
    n = 64
    ds = DictDataset({S.FOVEA: torch.zeros(n, 1, 1, 1), S.GRIPPER: torch.ones(n)})
    donors = [np.array([(i + 1) % n, (i + 2) % n]) for i in range(n)]
    swapped = ot.OffTargetFovea(
        ds, fraction=0.5, seed=3, donors=donors, previous=np.zeros(n, np.float32)
    )
    swapped.start_epoch(7, 0)
    first = [swapped.donor(i) for i in range(n)]
    swapped.start_epoch(7, 0)
    assert [swapped.donor(i) for i in range(n)] == first  # an interrupted epoch reads the same
    swapped.start_epoch(7, 1)
    assert [swapped.donor(i) for i in range(n)] != first
    assert 16 < sum(d is not None for d in first) < 48  # about half


def test_the_trainer_swaps_the_gripper_crops_and_reports_the_closes(tmp_path: Path) -> None:
    source = synthetic_source(n_train=48, n_val=32)
    for split in source.splits.values():  # two far fixations per episode: each row has donors
        gaze = split[S.GAZE]
        gaze[:, :] = torch.where((split[S.STEP] % 2 == 0)[:, None], -0.5, 0.5)
    config = tiny_config(epochs=1, networks=("gripper",), gripper_offtarget_fraction=0.5)
    metrics = trainer.train(source, config, tmp_path, device="cpu", log=lambda s: None)
    report = metrics["networks"]["gripper"]["offtarget"]
    assert report["min_px"] == ot.OFFTARGET_MIN_PX
    assert report["open"]["rows"] + report["close"]["rows"] > 0
    for part in ("open", "close"):
        if report[part]["rows"]:
            assert 0 <= report[part]["closes_off_target_pct"] <= 100


def test_the_fraction_is_checked() -> None:
    with pytest.raises(UsageError, match=r"gripper_offtarget_fraction must be in \[0, 1\)"):
        tiny_config(gripper_offtarget_fraction=1.0)
