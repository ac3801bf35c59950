"""RUN/config.json: one type, one loader, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dualres.data.errors import ContractError, LogReadError
from dualres.data.shards.manifest import EpisodeEntry, Geometry, Manifest
from dualres.train.config import TrainConfig
from dualres.train.run_config import RunConfig, load_run_config, run_config_path


def _manifest() -> Manifest:
    episode = {"seed": 7, "frame_size": [1280, 720]}
    fields = {f: None for f in EpisodeEntry.__dataclass_fields__} | episode
    return Manifest(
        geometry=Geometry(frame_size=[640, 360]),
        episodes=[EpisodeEntry(**fields)],  # type: ignore[arg-type]
    )


def test_what_train_writes_eval_reads(tmp_path: Path) -> None:
    config = TrainConfig(epochs=3)
    saved = RunConfig.for_run(config, "quick", tmp_path / "shards", _manifest())
    run_config_path(tmp_path).write_text(json.dumps(saved.to_json()))
    back = load_run_config(tmp_path)
    assert back.to_json() == json.loads(json.dumps(saved.to_json()))  # nothing lost
    assert back.train_config() == config
    assert back.training_seeds == [7] and back.frame_size == [640, 360]
    assert back.shards == str((tmp_path / "shards").resolve())
    assert set(back.shard_manifest) == {
        "variant",
        "labels",
        "tool_version",
        "created_utc",
        "split",
        "rows",
    }


def test_a_missing_or_damaged_run_config_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(LogReadError, match=r"no config.json, so this is not a dualres-train run"):
        load_run_config(tmp_path)
    run_config_path(tmp_path).write_text("{broken")
    with pytest.raises(ContractError, match=r"config.json: unreadable run configuration"):
        load_run_config(tmp_path)
    run_config_path(tmp_path).write_text(json.dumps({"shards": "/x"}))
    with pytest.raises(ContractError, match=r"no training configuration in it; train again"):
        load_run_config(tmp_path)
    assert load_run_config(tmp_path, need_config=False).shards == "/x"  # what --reuse asks
