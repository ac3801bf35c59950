"""What :mod:`dualres.data.validate.logs` reports about one log: its checks, topics and problem lines.

Re-exported by ``dualres.data.validate.logs``; import them from there.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field

from ..errors import EXIT_OK, EXIT_PROBLEMS, EXIT_UNREADABLE
from ..jsontypes import JsonObject

OK, WARN, FAIL = "ok", "warn", "fail"


@dataclass(frozen=True)
class Check:
    name: str
    status: str  # ok | warn | fail
    detail: str


@dataclass(frozen=True)
class TopicRow:
    topic: str
    role: str
    schema: str
    messages: int
    rate_hz: float  # messages per second between the first and last message; NaN if < 2


@dataclass
class LogReport:
    """The report of one input: a log, or an export directory (``kind="export"``: its steps
    are the manifest's rows, it has no topics, duration or contract version)."""

    path: str
    readable: bool = True
    checks: list[Check] = field(default_factory=list)
    topics: list[TopicRow] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)  # one line each, for fails
    warnings: list[str] = field(default_factory=list)  # one line each, for warns
    notes: list[str] = field(default_factory=list)  # one line each, neither fail nor warn
    steps: int = 0
    duration_s: float = 0.0
    contract_version: str = ""
    kind: str = "log"  # "log" or "export" (dualres-validate SHARDS/)

    @property
    def status(self) -> str:
        if not self.readable or any(c.status == FAIL for c in self.checks):
            return FAIL
        return WARN if any(c.status == WARN for c in self.checks) else OK

    def exit_code(self, strict: bool = False) -> int:
        if not self.readable:
            return EXIT_UNREADABLE
        if self.status == FAIL or (strict and self.status == WARN):
            return EXIT_PROBLEMS
        return EXIT_OK

    def to_dict(self) -> JsonObject:
        """The report as JSON; ``notes`` only when there are some (a one-camera log's)."""
        out = asdict(self)
        if not self.notes:
            del out["notes"]
        out["status"] = self.status
        for row in out["topics"]:  # JSON has no NaN
            row["rate_hz"] = None if math.isnan(row["rate_hz"]) else round(row["rate_hz"], 3)
        return out

    def add(self, name: str, status: str, detail: str, lines: Iterable[str] = ()) -> None:
        self.checks.append(Check(name, status, detail))
        target = self.problems if status == FAIL else self.warnings
        target.extend(line for line in dict.fromkeys(lines) if line not in target)


__all__ = ["FAIL", "OK", "WARN", "Check", "LogReport", "TopicRow"]
