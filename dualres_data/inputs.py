"""Which logs a command's arguments name: files, directories (searched for ``*.mcap``) and glob
patterns, with one wording for an argument that names nothing (validate, annotate, export).

Sidecars (``*.annot.mcap``) and unfinished files (``*.partial``) found inside a directory are
left out; a file named explicitly or matched by a pattern is taken as given. Duplicates (two
spellings of one file) are dropped; the order is the order given, a directory's files sorted.
Each path comes back as outputs record it (:func:`dualres.data.paths.recorded`: relative to the
working directory when under it), so a manifest or summary names no machine's absolute paths.
"""

from __future__ import annotations

import glob
from collections.abc import Sequence
from pathlib import Path

from .paths import recorded
from .shards import PARTIAL_SUFFIX
from .sidecar import SIDECAR_SUFFIX

SKIP_SUFFIXES = (SIDECAR_SUFFIX, PARTIAL_SUFFIX)  # sidecars and unfinished files


def find_logs(inputs: Sequence[str | Path]) -> tuple[list[Path], list[str]]:
    """(the log files the arguments name, one problem line per argument that names none)."""
    files: list[Path] = []
    problems: list[str] = []
    for arg in map(str, inputs):
        found, problem = _one(arg)
        if problem:
            problems.append(f"{problem}; check the path")
        files.extend(recorded(p) for p in found)
    unique = {p.resolve(): p for p in reversed(files)}  # the first spelling of each file
    return [unique[r] for r in dict.fromkeys(p.resolve() for p in files)], problems


def _one(arg: str) -> tuple[list[Path], str]:
    path = Path(arg)
    if path.is_dir():
        found = sorted(p for p in path.rglob("*.mcap") if p.is_file() and _kept(p))
        return found, "" if found else f"{arg}: directory holds no .mcap file"
    if path.exists():
        return [path], ""
    if glob.has_magic(arg):
        matches = (Path(p) for p in glob.glob(arg, recursive=True))
        found = sorted(p for p in matches if p.is_file())
        return found, "" if found else f"{arg}: no file matches this pattern"
    return [], f"{arg}: no such file or directory"


def _kept(path: Path) -> bool:
    return not path.name.endswith(SKIP_SUFFIXES)
