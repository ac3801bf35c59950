"""The block `make demo` ends on: what the best committed run achieves, what the demo just measured.

    python scripts/demo_result.py seeds [REPORT]        # the committed trials the demo replays
    python scripts/demo_result.py block OUT [REPORT]    # the result block, read from the reports

Every figure comes from a report.json at run time (REPORT defaults to the best committed run's
held-out report, models/proposed_dagger_gaze_refine/eval/report.json; OUT is the demo's output
folder), so the block stays true when the committed run is replaced.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

COMMITTED = Path("models/proposed_dagger_gaze_refine/eval/report.json")
REPLAYED = "eval_committed"  # the demo's folder for the committed trials it runs again


def load(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.is_file() else None


def replay_seeds(report: dict[str, Any]) -> list[int]:
    """Two of the report's trials to replay: its first pick (if any) and its first trial."""
    trials = report.get("per_trial") or []
    picked = [t["seed"] for t in trials if t.get("pick_success")]
    seeds = [*picked[:1], *(t["seed"] for t in trials[:2])]
    return list(dict.fromkeys(seeds))[:2]


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def rate(part: dict[str, Any], trials: int) -> str:
    """``1/20 (5 %, 95 % interval 1-24 %)``."""
    lo, hi = part.get("ci95") or (0.0, 0.0)
    return (
        f"{part['successes']}/{trials} ({_pct(part['rate'])}, 95 % interval "
        f"{100 * lo:.0f}-{_pct(hi)})"
    )


def _seed_list(seeds: list[int]) -> str:
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))  # the demo's two seeds, or a replay's


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def run_of(report: dict[str, Any], path: Path) -> str:
    """The run a report measured: the folder its ``eval*/report.json`` lies in (a committed
    run's report may name the folder it was measured from before it was committed)."""
    return str(path.parent.parent) if path.parent.name.startswith("eval") else str(report["run"])


def committed_lines(report: dict[str, Any], path: Path) -> list[str]:
    n, run, seeds = report["trials"], run_of(report, path), report["seeds"]
    offset = f" --seed-offset {seeds[0]}" if seeds else ""
    return [
        f"The committed run {run}/ ({report.get('ablation', '?')}; {path}):",
        f"  pick {rate(report['pick'], n)}, thread {rate(report['thread'], n)}",
        f"  on {n} held-out seeds {_seed_list(seeds)}, at most {report['max_steps']} steps each",
        f"  re-evaluate it: dualres-eval {run} --trials {n} --max-steps "
        f"{report['max_steps']}{offset}; how it was made: models/README.md, docs/results.md",
    ]


def replay_lines(replay: dict[str, Any] | None, report: dict[str, Any]) -> list[str]:
    """The committed run's trials this demo ran again, against what the report says."""
    if replay is None:
        return []
    said = {t["seed"]: t for t in report.get("per_trial") or []}
    parts, agree = [], 0
    for t in replay.get("per_trial") or []:
        before = said.get(t["seed"])
        same = before is not None and (before["pick_success"], before["thread_success"]) == (
            t["pick_success"],
            t["thread_success"],
        )
        agree += same
        parts.append(
            f"seed {t['seed']} pick {_yes(t['pick_success'])}, thread {_yes(t['thread_success'])}"
        )
    n = len(parts)
    verdict = (
        f"as the report says on {agree}/{n}"
        if agree == n
        else f"the report differs on {n - agree} of {n} (the code or the run changed since)"
    )
    return [f"This demo replayed {n} of those trials: {'; '.join(parts)}: {verdict}."]


def quick_lines(quick: dict[str, Any] | None, out: Path) -> list[str]:
    if quick is None:
        return []
    n = quick["trials"]
    lo, hi = quick["pick"].get("ci95") or (0.0, 0.0)
    return [
        f"The demo's own quick run ({out}/run, quick preset, trained on this demo's logs), "
        f"evaluated on seeds {_seed_list(quick['seeds'])}:",
        f"  pick {rate(quick['pick'], n)}, thread {rate(quick['thread'], n)}",
        "What a quick run can show: every stage runs and writes what the next one reads",
        "  (shards, checkpoints, rollouts, report.json). What it cannot: a policy. Each network "
        "sees",
        f"  a few dozen batches, and {n} trials bound a rate only loosely (pick "
        f"{quick['pick']['successes']}/{n} is {100 * lo:.0f}-{_pct(hi)}); the committed run's "
        "report is the measurement.",
    ]


def look_lines(out: Path) -> list[str]:
    return [
        "Look at the recordings:",
        f"  on a desktop: .venv/bin/rerun {out}/episode.rrd (also summary.rrd, rollout.rrd)",
        f"  on a headless machine: .venv/bin/rerun {out}/episode.rrd --serve-web --bind "
        "127.0.0.1, then open the http://127.0.0.1:9090?url=... address it prints",
        "    (from a desktop: ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876 HOST first); "
        "a log directly: dualres-viz LOG --serve",
        f"  pictures: {out}/run/training_curves.png, {out}/eval/success.png",
    ]


def block(out: Path, report_path: Path) -> str:
    report = load(report_path)
    lines = ["== result"]
    if report is not None:
        lines += committed_lines(report, report_path)
        lines += replay_lines(load(out / REPLAYED / "report.json"), report)
    lines += quick_lines(load(out / "eval" / "report.json"), out)
    lines += look_lines(out)
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if len(argv) >= 1 and argv[0] == "seeds":
        report = load(Path(argv[1]) if len(argv) > 1 else COMMITTED)
        print(",".join(map(str, replay_seeds(report))) if report else "")
        return 0
    if len(argv) >= 2 and argv[0] == "block":
        print(block(Path(argv[1]), Path(argv[2]) if len(argv) > 2 else COMMITTED))
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
