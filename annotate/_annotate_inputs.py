"""Which logs dualres-annotate annotates: files as given, ``*.mcap`` found under directories."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from dualres.data.errors import UsageError
from dualres.data.sidecar import SIDECAR_SUFFIX, sidecar_path


def input_logs(paths: Sequence[Path], out_dir: Path | None) -> list[Path]:
    """The logs to annotate: files as given, ``*.mcap`` found under directories; sidecars
    (``*.annot.mcap``) are left out; duplicates dropped; sorted by resolved path.

    Raises UsageError for a missing path and for two logs whose sidecars would collide.
    """
    found: dict[Path, Path] = {}
    problems = []
    for path in map(Path, paths):
        if path.is_dir():
            candidates = sorted(path.rglob("*.mcap"))
        elif path.is_file():
            candidates = [path]
        else:
            problems.append(f"{path}: no such file or directory; check the path")
            continue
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
