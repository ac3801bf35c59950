"""Source 2 of the failure/recovery windows: a windows file a person wrote (or corrected).

CSV with a header ``log,kind,start,end[,unit]``; ``unit`` is ``step`` (the default when the
column is absent) or ``s``. Blank lines and lines starting with ``#`` are ignored. ``log`` names a
log by path (relative to the windows file or the working directory), file name or stem. Rows are
inclusive at both ends: in unit ``step`` the step indices ``start .. end``; in unit ``s`` the steps
whose time since the first step is in ``[start, end]`` seconds. Use it through
:mod:`dualres.data.labels.windows`.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ContractError, UsageError
from .annotation import KINDS, SOURCE_FILE, Window

UNITS = {"step": "step", "steps": "step", "s": "s", "sec": "s", "seconds": "s"}


@dataclass(frozen=True)
class WindowRow:
    """One row of a windows file, as written (``line`` is its 1-based line number)."""

    path: Path  # the windows file
    line: int
    log: str
    kind: str
    start: float
    end: float
    unit: str  # "step" or "s"

    @property
    def where(self) -> str:
        return f"{self.path}:{self.line}"


def read_windows_file(path: str | os.PathLike[str]) -> list[WindowRow]:
    """Parse a windows file. Raises ContractError listing every bad row (one line each)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{path}: cannot read the windows file ({exc.strerror})") from exc
    lines = [
        (i + 1, line)
        for i, line in enumerate(text.splitlines())
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        return []
    reader = csv.reader(io.StringIO("\n".join(line for _, line in lines)))
    header = [h.strip().lower() for h in next(reader)]
    missing = [c for c in ("log", "kind", "start", "end") if c not in header]
    if missing:
        raise ContractError(
            f"{path}:{lines[0][0]}: the header lacks column(s) {', '.join(missing)}; expected "
            "log,kind,start,end[,unit] (unit: step or s)"
        )
    rows: list[WindowRow] = []
    problems: list[str] = []
    for (number, _), fields in zip(lines[1:], reader, strict=True):
        row = _parse_row(path, number, header, [f.strip() for f in fields])
        if isinstance(row, WindowRow):
            rows.append(row)
        else:
            problems.append(row)
    if problems:
        raise ContractError("\n".join(problems))
    return rows


def _parse_row(path: Path, number: int, header: list[str], cells: list[str]) -> WindowRow | str:
    """One data row of a windows file: the row, or the line saying what is wrong with it."""
    where = f"{path}:{number}"
    if len(cells) < len(header):
        return f"{where}: {len(cells)} columns, expected {len(header)} ({','.join(header)})"
    col = {name: header.index(name) for name in header}
    kind = cells[col["kind"]].lower()
    unit_text = cells[col["unit"]].lower() if "unit" in col else "step"
    try:
        start, end = float(cells[col["start"]]), float(cells[col["end"]])
    except ValueError:
        return (
            f"{where}: start and end must be numbers, got "
            f"{cells[col['start']]!r}, {cells[col['end']]!r}"
        )
    problem = _value_problem(kind, unit_text, start, end, cells[col["log"]])
    if problem:
        return f"{where}: {problem}"
    return WindowRow(path, number, cells[col["log"]], kind, start, end, UNITS[unit_text or "step"])


def _value_problem(kind: str, unit_text: str, start: float, end: float, log: str) -> str:
    """What is wrong with a row's values ('' when nothing), the first problem only."""
    unit = UNITS.get(unit_text or "step")
    if kind not in KINDS:
        return f"kind must be failure or recovery, got {kind!r}"
    if unit is None:
        return f"unit must be step or s, got {unit_text!r}"
    if not (math.isfinite(start) and math.isfinite(end)) or start > end:
        return f"start {start:g} must not be after end {end:g}"
    if unit == "step" and (start != int(start) or end != int(end)):
        return f"step indices must be whole numbers, got {start:g}..{end:g}"
    if not log:
        return "the log column is empty"
    return ""


def match_rows(rows: Sequence[WindowRow], logs: Sequence[Path]) -> dict[Path, list[WindowRow]]:
    """Assign rows to the input logs. Raises ContractError for rows naming no input log."""
    out: dict[Path, list[WindowRow]] = {log: [] for log in logs}
    resolved = {log: log.resolve() for log in logs}
    problems: list[str] = []
    for row in rows:
        named = Path(row.log)
        candidates = {(row.path.parent / named).resolve(), named.resolve()}
        hits = [log for log in logs if resolved[log] in candidates]
        if not hits:
            hits = [log for log in logs if row.log in (log.name, log.stem)]
        if len(hits) == 1:
            out[hits[0]].append(row)
        elif not hits:
            problems.append(
                f"{row.where}: log {row.log!r} is not among the {len(logs)} input "
                "log(s); fix the name or add the log to the command"
            )
        else:
            problems.append(
                f"{row.where}: log {row.log!r} matches {len(hits)} input logs "
                f"({', '.join(str(h) for h in hits)}); give its path instead"
            )
    if problems:
        raise ContractError("\n".join(problems))
    return out


def windows_from_rows(rows: Sequence[WindowRow], t_ns: np.ndarray, log: Path) -> list[Window]:
    """Validate rows against the log's steps; raises ContractError listing every bad row."""
    t = np.asarray(t_ns, np.int64)
    n = int(t.size)
    windows: list[Window] = []
    problems: list[str] = []
    duration_s = (t[-1] - t[0]) / 1e9 if n else 0.0
    for row in rows:
        if row.unit == "step":
            first, last = int(row.start), int(row.end)
            if first < 0 or last > n - 1:
                problems.append(
                    f"{row.where}: {row.kind} window steps {first}..{last} is outside "
                    f"{log} (steps 0..{n - 1}); fix the row"
                )
                continue
        else:
            since = (t - t[0]) / 1e9
            eps = 1e-6
            inside = np.flatnonzero((since >= row.start - eps) & (since <= row.end + eps))
            if row.start < -eps or row.end > duration_s + eps or inside.size == 0:
                problems.append(
                    f"{row.where}: {row.kind} window {row.start:g}..{row.end:g} s is "
                    f"outside {log} (0..{duration_s:g} s from its first step); fix "
                    "the row"
                )
                continue
            first, last = int(inside[0]), int(inside[-1])
        windows.append(Window(row.kind, first, last, SOURCE_FILE))
    if problems:
        raise ContractError("\n".join(problems))
    windows.sort(key=lambda w: (w.start_step, w.kind))
    return windows


def format_windows_file(entries: Sequence[tuple[str, Sequence[Window]]], note: str) -> str:
    """A windows file (unit ``step``) for a person to edit: one row per window, a comment line for
    a log without any. ``entries`` pairs the ``log`` column text with that log's windows."""
    out = io.StringIO()
    for line in note.splitlines():
        out.write(f"# {line}\n")
    out.write("log,kind,start,end,unit\n")
    writer = csv.writer(out, lineterminator="\n")
    for log, windows in entries:
        if not windows:
            out.write(f"# {log}: no window proposed\n")
        for w in windows:
            writer.writerow([log, w.kind, w.start_step, w.end_step, "step"])
    return out.getvalue()
