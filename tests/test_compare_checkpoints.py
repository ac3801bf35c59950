"""scripts/compare_checkpoints.py: make reproduce's check that the reproduction is the committed run."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]


def _script():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(
        "compare_checkpoints", REPO / "scripts/compare_checkpoints.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(root: Path, weight: float) -> Path:
    (root / "checkpoints").mkdir(parents=True)
    ckpt = {"model": {"w": torch.full((2, 2), weight)}, "epoch": 3}
    torch.save(ckpt, root / "checkpoints" / "slow.pt")
    torch.save(ckpt, root / "checkpoints" / "slow.progress.pt")  # an unfinished epoch: skipped
    return root


def test_identical_runs_pass_and_a_changed_weight_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    compare = _script().main
    a, b, c = _run(tmp_path / "a", 1.0), _run(tmp_path / "b", 1.0), _run(tmp_path / "c", 1.5)
    assert compare([str(a), str(b)]) == 0
    assert "slow                 epoch 3 vs 3, tensor-identical" in capsys.readouterr().out
    assert compare([str(a), str(c)]) == 1
    assert "different (max |diff| 0.5)" in capsys.readouterr().out
    (c / "checkpoints" / "slow.pt").unlink()
    assert compare([str(a), str(c)]) == 1
    assert "missing in" in capsys.readouterr().out
