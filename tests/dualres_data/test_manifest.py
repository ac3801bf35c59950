"""The manifest as a type: one loader, every field kept, one name per field, old versions read."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "annotate"))
from exportsynth import write_logs  # noqa: E402

from dualres.data.errors import ContractError  # noqa: E402
from dualres.data.shards import manifest as mf  # noqa: E402
from dualres.export.export import ExportConfig, run_export  # noqa: E402


@pytest.fixture(scope="module")
def export(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("manifest")
    logs = write_logs(root / "logs", 3, steps=8)
    run_export(logs, root / "shards", ExportConfig(val_fraction=0.34), progress=False)
    return root / "shards"


def _doc(export: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads((export / mf.MANIFEST_NAME).read_text())
    return doc


def test_the_type_keeps_every_field_of_the_file(export: Path) -> None:
    m = mf.load_manifest(export)
    assert m.to_json() == _doc(export)  # nothing dropped, nothing added, same names
    assert m.format_version == mf.FORMAT_VERSION == 2
    assert m.rows is not None and m.rows.total == m.rows.train + m.rows.val == sum(
        s.rows for s in m.shards
    )
    assert {s.episode for s in m.shards_in("val")} == set(m.split.val if m.split else [])


def test_the_threshold_has_one_name(export: Path) -> None:
    text = (export / mf.MANIFEST_NAME).read_text()
    assert "speed_threshold" not in text
    m = mf.load_manifest(export)
    assert m.labels.threshold_m_per_step == 0.005  # exportsynth's sidecars
    assert all(e.threshold_m_per_step == 0.005 for e in m.episodes)


def test_a_version_1_manifest_is_read_with_the_new_names(export: Path, tmp_path: Path) -> None:
    doc = _doc(export)
    doc.pop("digest")  # version 1 had none
    doc["format_version"] = 1
    doc["labels"]["speed_threshold"] = doc["labels"].pop("threshold_m_per_step")
    for episode in doc["episodes"]:
        episode["speed_threshold"] = episode.pop("threshold_m_per_step")
    (tmp_path / mf.MANIFEST_NAME).write_text(json.dumps(doc))
    old = mf.load_manifest(tmp_path)
    assert old.labels == mf.load_manifest(export).labels
    assert old.episodes == mf.load_manifest(export).episodes
    assert old.format_version == 2  # read as the current version


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda d: d.pop("rows"), r"manifest.json: the manifest has no rows \(Manifest\)"),
        (lambda d: d["shards"][0].pop("sha256"), r"has no sha256 \(ShardEntry\)"),
        (lambda d: d["episodes"][0].pop("seed"), r"has no seed \(EpisodeEntry\)"),
        (lambda d: d.update(format_version=3), r"version 3, expected 'dualres-shards' version 2"),
        (lambda d: d.update(shards={"a": 1}), r"malformed manifest"),
    ],
)
def test_a_damaged_manifest_is_one_line_naming_the_field(
    export: Path, tmp_path: Path, damage: Any, message: str
) -> None:
    doc = _doc(export)
    damage(doc)
    (tmp_path / mf.MANIFEST_NAME).write_text(json.dumps(doc))
    with pytest.raises(ContractError, match=message) as err:
        mf.load_manifest(tmp_path)
    assert "\n" not in str(err.value) and str(tmp_path) in str(err.value)


def test_an_in_memory_manifest_takes_defaults() -> None:
    m = mf.Manifest.from_json({"variant": "periphery"}, "<mem>", complete=False)
    assert m.variant == "periphery" and m.rows is None and m.training_seeds == []
    assert m.variant_spec.name == "periphery" and m.frame_size == (1280, 720)
