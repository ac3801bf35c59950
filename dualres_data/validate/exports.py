"""``dualres-validate SHARDS/``: check an export directory against its manifest.

Every shard listed in ``manifest.json`` must exist, have the size and SHA-256 the manifest
records, open as an Arrow file and hold the rows it says. The result is a
:class:`~dualres.data.validate.logs.LogReport` like a log's, so the command prints and counts it the
same way.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import EXIT_UNREADABLE, DualresError
from ..shards import files as sh
from ..shards.manifest import MANIFEST_NAME, NO_DIGEST, load_manifest
from .logs import FAIL, OK, WARN, LogReport


def is_export(path: str | os.PathLike[str]) -> bool:
    """True for a directory holding an export's ``manifest.json``."""
    return (Path(path) / MANIFEST_NAME).is_file()


def validate_export(path: str | os.PathLike[str], *, checksums: bool = True) -> LogReport:
    """The report of one export directory (sha256 of every shard unless ``checksums=False``)."""
    report = LogReport(str(path), kind="export")
    try:
        manifest = load_manifest(path)
    except DualresError as exc:  # no manifest: unreadable (2); a damaged one: a problem (1)
        report.readable = exc.exit_code != EXIT_UNREADABLE
        report.add("manifest", FAIL, "damaged" if report.readable else "unreadable", [str(exc)])
        return report
    total = manifest.rows.total if manifest.rows else 0
    report.add("manifest", OK, f"{manifest.variant} export, {total} rows")
    if not manifest.digest:
        report.add(
            "manifest digest",
            WARN,
            "none (written before dualres recorded one)",
            [f"{Path(path) / MANIFEST_NAME}: {NO_DIGEST}"],
        )
    problems = sh.verify(path, checksums=checksums)
    what = "size, sha256 and rows" if checksums else "size and rows"
    n = len(manifest.shards)
    if problems:
        report.add("shards", FAIL, f"{len(problems)} problem(s) in {n} shards", problems)
    else:
        report.add("shards", OK, f"{n} shards match the manifest ({what})")
    report.steps = total
    return report
