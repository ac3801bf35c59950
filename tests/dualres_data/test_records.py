"""The contract's records are public types; the converters are one explicit, read-only table."""

from __future__ import annotations

import subprocess
import sys

import pytest

from dualres.data import records
from dualres.data.contract import ROS2_SCHEMAS, TOPIC_SCHEMAS
from dualres.data.io._convert import NATIVE_CONVERTERS, converters
from dualres.data.io.ros2 import ROS2_CONVERTERS
from dualres.data.io.topic_map import ROLE_SCHEMAS


def test_every_schema_a_role_accepts_has_one_converter() -> None:
    table = converters()
    native = {s for schemas in TOPIC_SCHEMAS.values() for s in schemas}
    assert set(NATIVE_CONVERTERS) == native
    assert set(ROS2_CONVERTERS) == set(ROS2_SCHEMAS)
    assert set(table) == native | set(ROS2_SCHEMAS)
    assert {s for schemas in ROLE_SCHEMAS.values() for s in schemas} <= set(table)
    with pytest.raises(TypeError):
        table["x/y"] = NATIVE_CONVERTERS["dualres.Gaze"]  # type: ignore[index]


def test_the_table_does_not_depend_on_what_was_imported_before() -> None:
    """Nothing is registered as an import side effect: a fresh interpreter that imports only
    the converters module sees the ROS 2 converters too."""
    script = (
        "from dualres.data.io._convert import converters\n"
        "import sys\n"
        "assert 'dualres.data.io.reader' not in sys.modules\n"
        "print(len(converters()))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=True
    )
    assert int(done.stdout) == len(converters())


def test_records_are_public_and_plain() -> None:
    gaze = records.GazeSample(5, "left", 1.5, 2.5, True)
    assert (gaze.log_time_ns, gaze.eye, gaze.valid) == (5, "left", True)
    with pytest.raises(AttributeError):
        gaze.x = 3.0  # type: ignore[misc]
    assert set(records.__all__) >= {
        "CameraCalibration",
        "EncodedImage",
        "GazeSample",
        "GripperSample",
        "JointSample",
        "PoseSample",
        "TaskEvent",
    }
    raw = records.EncodedImage(0, "bgr8", bytes([1, 2, 3, 4, 5, 6]), width=2, height=1)
    assert raw.decode().tolist() == [[[3, 2, 1], [6, 5, 4]]]
