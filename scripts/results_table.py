"""Markdown rows of docs/results.md from run directories (metrics.json + EVAL/report.json).

    python scripts/results_table.py RUN[:EVAL_DIR_NAME]... [--paper]

Each argument is a run directory written by dualres-train, optionally with the name of its
evaluation folder (default ``eval``). Prints one row per argument: pick and thread with Wilson 95 %
intervals, steps per branch, recoveries started / ended in success, gaze median error on the
validation rows (Table III, % of width/height), classifier accuracies on the validation rows
(Table V), MACs per control step, training wall clock and control steps/s.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

HEADER = (
    "| run | pick | thread | steps fast/slow/recovery | recoveries started / ended in success "
    "| gaze median err. val (L H/V, R H/V, %) | recovery / speed / gripper acc. val (%) "
    "| GMACs per step | training | control steps/s |\n|---|---|---|---|---|---|---|---|---|---|"
)


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def _rate(block: dict[str, Any]) -> str:
    lo, hi = block["ci95"]
    return f"{block['successes']}/{block['n']} ({_pct(lo)}-{_pct(hi)})"


def row(run: Path, eval_name: str) -> str:
    metrics = json.loads((run / "metrics.json").read_text())
    report = json.loads((run / eval_name / "report.json").read_text())
    n = report["trials"]
    for key in ("pick", "thread"):
        report[key]["n"] = n
    nets = metrics["networks"]
    gaze = nets.get("gaze", {}).get("val", {})
    gaze_txt = (
        " / ".join(
            f"{gaze[f'gaze_median_error_pct_{eye}_{axis}']:.2f}"
            for eye in ("left", "right")
            for axis in ("horizontal", "vertical")
        )
        if gaze
        else "—"
    )

    def acc(name: str) -> str:
        value = nets.get(name, {}).get("val", {}).get("accuracy_pct")
        return f"{value:.1f}" if value is not None else "—"

    branches = report["steps_per_branch"]
    rec = report["recoveries"]
    macs = metrics.get("macs", {}).get("pipeline_gmacs")
    label = f"{report['ablation']}" + (" (oracle gaze)" if report.get("gaze") == "oracle" else "")
    return (
        f"| {label} | {_rate(report['pick'])} | {_rate(report['thread'])} "
        f"| {branches.get('fast', 0)} / {branches.get('slow', 0)} / {branches.get('recovery', 0)} "
        f"| {rec['started']} / {rec['ended_in_success']} | {gaze_txt} "
        f"| {acc('recovery_classifier')} / {acc('speed_classifier')} / {acc('gripper')} "
        f"| {macs:.3f} | {metrics['wall_clock_s'] / 60:.0f} min "
        f"| {report['control_steps_per_s']:.1f} |"
    )


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    print(HEADER)
    for arg in argv:
        run, _, name = arg.partition(":")
        print(row(Path(run), name or "eval"))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
