"""Which logs dualres-annotate annotates: files, directories and globs (dualres.data.cli.inputs)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from dualres.data.cli.inputs import find_logs
from dualres.data.errors import UsageError
from dualres.data.labels.sidecar import SIDECAR_SUFFIX, sidecar_path


def input_logs(paths: Sequence[Path], out_dir: Path | None) -> list[Path]:
    """The logs to annotate: files as given, ``*.mcap`` found under directories, globs; sidecars
    (``*.annot.mcap``) are left out; duplicates dropped; sorted by resolved path.

    Raises UsageError for an argument that names no log and for two logs whose sidecars would collide.
    """
    found: dict[Path, Path] = {}
    candidates, problems = find_logs(paths)
    for log in candidates:
        if not log.name.endswith(SIDECAR_SUFFIX):
            found.setdefault(log.resolve(), log)
    logs = [found[k] for k in sorted(found, key=str)]
    by_sidecar: dict[Path, Path] = {}
    for log in logs:
        target = sidecar_path(log, out_dir).resolve()
        if target in by_sidecar:
            problems.append(
                f"{log}: its sidecar {target} would overwrite that of {by_sidecar[target]} "
                "(same file name); annotate them with different -o directories"
            )
        by_sidecar[target] = log
    if problems:
        raise UsageError("\n".join(problems))
    if not logs:
        raise UsageError(f"no .mcap logs in {', '.join(map(str, paths))}")
    return logs
