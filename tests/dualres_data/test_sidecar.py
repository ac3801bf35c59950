"""Annotation sidecars: round trip, determinism, paths, hashes."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import pytest

from dualres.data.errors import ContractError
from dualres.data.io.reader import LogReader
from dualres.data.io.writer import McapFileWriter
from dualres.data.labels.annotation import Annotation, Window
from dualres.data.labels.segmentation import GmmParams
from dualres.data.labels.sidecar import (
    METADATA_NAME,
    TOPIC_SHIFT,
    TOPIC_SPEED,
    inputs_digest,
    read_sidecar,
    read_sidecar_metadata,
    sidecar_is_current,
    sidecar_mismatch,
    sidecar_path,
    write_sidecar,
)
from dualres.data.protocol.atomic import sha256_file


def make_annotation(log: Path) -> Annotation:
    n = 12
    speed = np.array(
        [0.001, 0.002, 0.008, 0.009, 0.0011, 0.001, 0.0009, 0.0035, 0.003, 0.002, 0.001, np.nan]
    )
    fast = speed >= 0.005
    fast[-1] = fast[-2]
    failure = np.zeros(n, bool)
    failure[5:7] = True
    recovery = np.zeros(n, bool)
    recovery[7:10] = True
    left = np.where(failure, 3, 0).astype(np.int64)
    return Annotation(
        source_log=log,
        source_sha256="ab" * 32,
        t_ns=np.arange(n, dtype=np.int64) * 100_000_000,
        speed=speed,
        is_fast=fast,
        is_failure=failure,
        is_recovery=recovery,
        recovery_steps_left=left,
        threshold_m_per_step=0.005685,
        threshold_rule="intersection",
        gmm=GmmParams((0.766, 0.234), (0.00208, 0.00985), (0.00156, 0.0039)),
        windows=[Window("failure", 5, 6, "events"), Window("recovery", 7, 9, "events")],
        tool_version="0.1.0",
    )


def test_round_trip(tmp_path: Path) -> None:
    log = tmp_path / "logs" / "ep.mcap"
    log.parent.mkdir()
    log.write_bytes(b"not read")
    a = make_annotation(log)
    path = write_sidecar(a, sidecar_path(log))
    assert path == tmp_path / "logs" / "annotations" / "ep.annot.mcap"
    b = read_sidecar(path)
    assert b.source_log == log.resolve()
    np.testing.assert_array_equal(b.t_ns, a.t_ns)
    np.testing.assert_array_equal(b.speed, a.speed)  # NaN for the last step survives
    for name in ("is_fast", "is_failure", "is_recovery", "recovery_steps_left"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name))
    assert (b.threshold_m_per_step, b.threshold_rule, b.gmm, b.windows) == (
        a.threshold_m_per_step,
        a.threshold_rule,
        a.gmm,
        a.windows,
    )
    assert b.source_sha256 == a.source_sha256 and b.shifts == a.shifts == 2
    meta = read_sidecar_metadata(path)
    assert meta is not None and meta["source_log"] == "../ep.mcap"
    assert meta["fast_rule"] == "speed >= threshold"
    assert not list(path.parent.glob("*.partial"))


def test_channels_and_shift_events(tmp_path: Path) -> None:
    path = write_sidecar(make_annotation(tmp_path / "ep.mcap"), tmp_path / "ep.annot.mcap")
    with LogReader(path) as reader:
        assert reader.summary.topics[TOPIC_SPEED].message_count == 12
        shifts = [(t, m) for _, _, t, m in reader.iter_decoded([TOPIC_SHIFT])]
        assert reader.metadata_record(METADATA_NAME) is not None
    assert shifts == [
        (200_000_000, {"direction": "slow_to_fast", "step": 2}),
        (400_000_000, {"direction": "fast_to_slow", "step": 4}),
    ]


def test_rewriting_is_byte_identical(tmp_path: Path) -> None:
    a = make_annotation(tmp_path / "ep.mcap")
    first = write_sidecar(a, tmp_path / "one" / "ep.annot.mcap").read_bytes()
    second = write_sidecar(a, tmp_path / "one" / "ep.annot.mcap").read_bytes()
    assert first == second


def test_inputs_digest_and_the_up_to_date_check(tmp_path: Path) -> None:
    a = make_annotation(tmp_path / "ep.mcap")
    # pinned: sidecars written before the digest moved to dualres.data.protocol.freshness carry this value
    assert inputs_digest(a) == "20b099a0d5e9941ff556122183d8cebbae86a4e38018750134d459a6f75fcf4a"
    path = tmp_path / "ep.annot.mcap"
    assert not sidecar_is_current(path, a)  # no sidecar yet
    write_sidecar(a, path)
    assert sidecar_is_current(path, a)
    assert not sidecar_is_current(path, dataclasses.replace(a, threshold_m_per_step=0.006))
    path.write_bytes(b"not an mcap")
    assert not sidecar_is_current(path, a)


def test_sidecar_path_with_out_dir(tmp_path: Path) -> None:
    assert sidecar_path("logs/run 3.mcap", tmp_path) == tmp_path / "run 3.annot.mcap"


def test_sha256_file(tmp_path: Path) -> None:
    path = tmp_path / "blob"
    data = bytes(range(256)) * 5000
    path.write_bytes(data)
    assert sha256_file(path, block_bytes=4096) == hashlib.sha256(data).hexdigest()


def test_reading_a_file_that_is_not_a_sidecar(tmp_path: Path) -> None:
    path = tmp_path / "other.mcap"
    with McapFileWriter(path) as out:
        out.write_json("/x", "dualres.X", 0, {"a": 1})
    with pytest.raises(ContractError, match="not a dualres annotation sidecar"):
        read_sidecar(path)


def test_mismatched_arrays_are_refused(tmp_path: Path) -> None:
    a = make_annotation(tmp_path / "ep.mcap")
    a.is_fast = a.is_fast[:-1]
    with pytest.raises(ValueError, match=r"annotation.is_fast has shape \(11,\), expected \(12,\)"):
        write_sidecar(a, tmp_path / "ep.annot.mcap")
    assert not list(tmp_path.glob("*.mcap*"))


def test_one_rule_says_whether_a_sidecar_belongs_to_a_log(tmp_path: Path) -> None:
    a = make_annotation(tmp_path / "ep.mcap")
    where = {"sidecar": tmp_path / "ep.annot.mcap", "log": tmp_path / "ep.mcap"}
    assert sidecar_mismatch(a, **where, log_sha256="ab" * 32, t_ns=a.t_ns) is None
    other = sidecar_mismatch(a, **where, log_sha256="cd" * 32, t_ns=a.t_ns)
    assert other is not None and "\n" not in other
    assert "stale annotation: made from a log with sha256 abababababab" in other
    assert "now has sha256 cdcdcdcdcdcd" in other and "re-run `dualres-annotate" in other
    shifted = sidecar_mismatch(a, **where, log_sha256="ab" * 32, t_ns=a.t_ns + 1)
    assert shifted is not None and "12 annotated steps do not match the 12 steps" in shifted
    shorter = sidecar_mismatch(a, **where, log_sha256="ab" * 32, t_ns=a.t_ns[:-1])
    assert shorter is not None and "the 11 steps" in shorter
    unhashed = dataclasses.replace(a, source_sha256="")  # judged by its step times alone
    assert sidecar_mismatch(unhashed, **where, log_sha256="cd" * 32, t_ns=a.t_ns) is None
