"""The install claims one import name, ``dualres``: from a folder outside the repository the old
top-level names fail, the namespaced packages import, and every console command answers ``--help``."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
COMMANDS = sorted(tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"])
OLD_NAMES = [
    "annotate",
    "export",
    "validate",
    "train",
    "viz",
    "dualres_data",
    "sim",
    "lerobot_bridge",
]
PACKAGES = [
    "dualres",
    "dualres.data",
    "dualres.sim",
    "dualres.data.io",
    "dualres.data.shards",
    "dualres.annotate",
    "dualres.export",
    "dualres.validate",
    "dualres.train",
    "dualres.viz",
    "dualres.lerobot",
]


def _python(code: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    # -I: no cwd, no PYTHON* variables on sys.path beyond what the install puts there
    return subprocess.run(
        [sys.executable, "-I", "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120
    )


@pytest.mark.parametrize("name", OLD_NAMES)
def test_old_top_level_names_are_not_installed(name: str, tmp_path: Path) -> None:
    done = _python(f"import {name}", tmp_path)
    assert done.returncode != 0, f"`import {name}` works from {tmp_path}"
    assert f"No module named {name!r}" in done.stderr


def test_the_namespaced_packages_import_from_a_neutral_folder(tmp_path: Path) -> None:
    code = "import importlib\n" + "".join(f"importlib.import_module({p!r})\n" for p in PACKAGES)
    code += "import dualres, dualres.data\nprint(dualres.__version__, dualres.data.__version__)\n"
    done = _python(code, tmp_path)
    assert done.returncode == 0, done.stderr
    version, data_version = done.stdout.split()
    assert version == data_version


def test_the_commands_are_the_ones_the_card_names() -> None:
    assert COMMANDS == [
        "dualres-annotate",
        "dualres-eval",
        "dualres-export",
        "dualres-import",
        "dualres-sim",
        "dualres-train",
        "dualres-validate",
        "dualres-viz",
    ]


@pytest.mark.slow
@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_answers_help_from_a_neutral_folder(command: str, tmp_path: Path) -> None:
    script = Path(sys.executable).parent / command
    exe = str(script) if script.exists() else shutil.which(command)
    assert exe, f"{command} is not installed next to {sys.executable}; run `make setup`"
    done = subprocess.run(
        [exe, "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage:"), done.stdout[:200]


def test_python_m_runs_the_training_command_from_a_neutral_folder(tmp_path: Path) -> None:
    """What torchrun runs: ``python -m dualres.train.cli_train``, whatever the cwd holds."""
    (tmp_path / "train.py").write_text("raise SystemExit('the user train.py was imported')\n")
    done = subprocess.run(
        [sys.executable, "-m", "dualres.train.cli_train", "--help"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "torchrun" in done.stdout
