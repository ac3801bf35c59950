"""Two evaluation reports side by side: the committed run's and a reproduction's.

    python scripts/compare_reports.py COMMITTED/eval/report.json NEW/eval/report.json

Used by ``make reproduce``; prints pick and thread with Wilson 95 % intervals for each.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any


def _line(label: str, report: dict[str, Any]) -> str:
    def one(key: str) -> str:
        block = report[key]
        lo, hi = block["ci95"]
        return f"{block['successes']}/{report['trials']} ({100 * lo:.0f}-{100 * hi:.0f} %)"

    return f"{label:<10} pick {one('pick')}, thread {one('thread')} (gaze {report['gaze']})"


def compare(committed: Path, new: Path) -> str:
    a, b = (json.loads(p.read_text()) for p in (committed, new))
    return "\n".join(
        [
            "reproduce: the committed run and this reproduction, on the same held-out seeds",
            "  " + _line("committed", a),
            "  " + _line("this run", b),
        ]
    )


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    print(compare(Path(argv[0]), Path(argv[1])))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
