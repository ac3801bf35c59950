"""The Ray engine on a local instance: the same per-log function, the same shards."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.ipc as ipc
import pytest
from exportsynth import write_annotated_log, write_logs

from dualres.data.errors import ContractError
from dualres.data.shards import files as sh
from dualres.export import export as ex

ray = pytest.importorskip("ray", reason="the Ray engine is optional: pip install 'dualres[ray]'")


@pytest.fixture(scope="module")
def local_ray() -> object:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_engine_writes_the_same_export_as_the_pool(local_ray: object, tmp_path: Path) -> None:
    logs = write_logs(tmp_path / "logs", 2, steps=6)
    local = ex.run_export(logs, tmp_path / "local", progress=False)
    remote = ex.run_export(logs, tmp_path / "ray", engine="ray", jobs=2, progress=False)
    assert sh.verify(tmp_path / "ray") == []
    assert [s.sha256 for s in remote.manifest.shards] == [s.sha256 for s in local.manifest.shards]
    tables = [
        ipc.open_file(pa.memory_map(str(tmp_path / "ray" / s.path))).read_all()
        for s in remote.manifest.shards
    ]
    ds = ray.data.from_arrow(tables)  # Ray Data reads the shards as they are
    assert ds.count() == remote.manifest.rows.total == 10


def test_ray_engine_reports_a_task_error_in_one_line(local_ray: object, tmp_path: Path) -> None:
    log = write_annotated_log(tmp_path / "ep.mcap", 5)
    other = write_annotated_log(tmp_path / "other.mcap", 5, seed=3)
    (tmp_path / "annotations" / "ep.annot.mcap").write_bytes(
        (tmp_path / "annotations" / "other.annot.mcap").read_bytes()
    )
    with pytest.raises(ContractError, match=r"ep.annot.mcap: stale annotation"):
        ex.run_export([log, other], tmp_path / "out", engine="ray", jobs=2, progress=False)
