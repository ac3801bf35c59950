from __future__ import annotations

from pathlib import Path

import pytest
from viz_fixtures import write_log


@pytest.fixture
def log_path(tmp_path: Path) -> Path:
    """A 12-step stereo log with gaze, pose, gripper, joints and events."""
    return write_log(tmp_path / "ep_001.mcap")
