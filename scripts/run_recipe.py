"""The dualres-train arguments that retrain a run with its own recipe, and a result comparison.

    python scripts/run_recipe.py RUN             # one argument per line: --profile P, --set ...
    python scripts/run_recipe.py --compare COMMITTED/report.json NEW/report.json

The recipe is the run's profile plus a ``--set FIELD=VALUE`` for every training-config field
whose value differs from that profile's (``networks`` and ``threads`` excepted: a reproduction
trains every network, on this machine's threads). Used by ``make reproduce``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from dualres.train.config import make_config
from dualres.train.run_config import load_run_config

SKIPPED = ("networks", "threads", "extra")


def _text(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return ",".join(str(v) for v in value)
    return str(value)


def recipe(run: Path) -> list[str]:
    saved = load_run_config(run)
    config = saved.train_config().to_dict()
    profile = saved.profile or "paper"
    base = make_config(profile).to_dict()
    args = ["--profile", profile, "--threads", "1"]
    for name, value in config.items():
        if name in SKIPPED or _text(value) == _text(base.get(name)):
            continue
        args += ["--set", f"{name}={_text(value)}"]
    return args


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
    if argv[:1] == ["--compare"] and len(argv) == 3:
        print(compare(Path(argv[1]), Path(argv[2])))
        return 0
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    print("\n".join(recipe(Path(argv[0]))))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
